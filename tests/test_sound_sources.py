"""What AEP's event classes hear in Billiard: each step's contacts label its clip, and each class
reports the contact kinds of its clips and the phase-2 reward earned on them."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from rollouts import TINY_AEP, TinyHearingEnv, tiny_config, train

from noisy_agents.envs import make, make_single_env
from noisy_agents.envs.physics import ObjectVisitor
from noisy_agents.experiments.report import COUNTER_NAMES, write_report
from noisy_agents.experiments.sound_sources import SoundSources
from noisy_agents.intrinsic.recorder import TransitionRecorder, concatenate
from noisy_agents.rewards import EnvSpec, Transitions, make_reward
from noisy_agents.rewards.aep.clusters import OnlineSoundClusters
from noisy_agents.rewards.aep.sources import NO_SOURCE, tally

CPU = torch.device("cpu")
PHASE_ONE, PHASE_TWO = 256, 128


class BellAtTheEnd(TinyHearingEnv):
    """A bell rings on an episode's third and last step, and only then."""

    metadata = {**TinyHearingEnv.metadata, "sound_sources": ("bell", "drum")}

    def _obs(self) -> dict[str, np.ndarray]:
        return {"image": np.zeros((4, 84, 84), np.uint8), "sound": np.zeros(64, np.float32)}

    def reset(self, *, seed=None, options=None):
        observation, _ = super().reset(seed=seed)
        return observation, {"bell": 0, "drum": 0}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t == 3, {"bell": int(self.t == 3), "drum": 0}


def test_an_episodes_last_step_is_labelled_with_its_own_sources_not_the_resets() -> None:
    envs = SyncVectorEnv([BellAtTheEnd] * 2, autoreset_mode=AutoresetMode.SAME_STEP)
    recorder = TransitionRecorder.for_env(envs)
    recorder.start(envs.reset(seed=0)[0])
    steps = []
    for _ in range(6):
        observation, _, terminated, truncated, info = envs.step(np.zeros(2, int))
        steps.append(recorder.record(np.zeros(2), observation, terminated, truncated, info))
    assert recorder.sound_sources == ("bell", "drum")
    bells = concatenate(steps).sound_sources[:, 0].reshape(6, 2)
    assert bells.tolist() == [[0, 0], [0, 0], [1, 1]] * 2
    unlabelled = TransitionRecorder()  # a loop that does not ask for sources gets none
    unlabelled.start(observation)
    step = unlabelled.record(np.zeros(2), observation, terminated, truncated, info)
    assert step.sound_sources is None and concatenate([step, steps[0]]).sound_sources is None


def test_recorded_sources_add_up_to_each_episodes_contact_counters() -> None:
    """Per-step counts recorded through a vector env's autoreset (the ended step's from its
    final info) total what Billiard's own episode counters count."""
    envs = make("Billiard", num_envs=2, seed=0, max_episode_steps=40)
    names = EnvSpec.of(envs).sound_sources
    recorder = TransitionRecorder.for_env(envs)
    observation, _ = envs.reset(seed=0)
    recorder.start(observation)
    rng = np.random.default_rng(0)
    running = np.zeros((2, len(names)), dtype=np.int64)
    episodes, contacts = 0, 0
    for _ in range(100):
        actions = rng.integers(0, 9, 2)
        observation, _, terminated, truncated, info = envs.step(actions)
        step = recorder.record(actions, observation, terminated, truncated, info)
        assert step.sound_sources.dtype == torch.int16
        running += step.sound_sources.numpy()
        for env_index in np.flatnonzero(terminated | truncated):
            counters = info["final_info"]["episode_counters"]
            expected = [counters[name][env_index] for name in names]
            assert running[env_index].tolist() == expected
            contacts += sum(expected)
            running[env_index] = 0
            episodes += 1
    envs.close()
    assert episodes == 4 and contacts > 0
    assert concatenate([step, step]).sound_sources.shape == (4, len(names))


def scripted_batches(steps: int) -> tuple[EnvSpec, list[Transitions], np.ndarray]:
    """``steps`` of the scripted object visitor in one Billiard env, as batches of 128 steps
    with each step's contact counts, and those counts."""
    env = make_single_env("Billiard", max_episode_steps=steps)
    spec = EnvSpec.of(env)
    observation, _ = env.reset(seed=1)
    visitor = ObjectVisitor(env.unwrapped)
    rows = []
    for _ in range(steps):
        action = visitor.act()
        following, _, _, _, info = env.step(action)
        visitor.observe(info)
        rows.append((observation, action, following, [info[name] for name in spec.sound_sources]))
        observation = following
    env.close()
    sources = np.array([row[3] for row in rows], dtype=np.int16)
    batches = [
        Transitions(
            observations=torch.from_numpy(np.stack([r[0]["image"] for r in part])),
            actions=torch.tensor([r[1] for r in part]),
            next_observations=torch.from_numpy(np.stack([r[2]["image"] for r in part])),
            sounds=torch.from_numpy(np.stack([r[2]["sound"] for r in part])),
            num_envs=1,
            observation_sounds=torch.from_numpy(np.stack([r[0]["sound"] for r in part])),
            sound_sources=torch.from_numpy(sources[i : i + 128]),
        )
        for i in range(0, steps, 128)
        for part in [rows[i : i + 128]]
    ]
    return spec, batches, sources


@pytest.fixture(scope="module")
def scripted_aep():
    """AEP through a phase 1 and a phase 2 of a scripted rollout whose contacts are known."""
    spec, batches, sources = scripted_batches(PHASE_ONE + PHASE_TWO)
    module = make_reward("aep", spec, CPU, 0, collect_steps=PHASE_ONE, max_collected=1024)
    for batch in batches:
        module.compute(batch)
        module.update(batch)
    assert module.target is not None and module.phase == 2
    return module, sources


def kinds_present(sources: np.ndarray) -> np.ndarray:
    """Steps with each kind of contact, and with none."""
    return np.append((sources > 0).sum(axis=0), (sources.sum(axis=1) == 0).sum())


def test_each_event_class_counts_the_contact_kinds_of_its_clips(scripted_aep) -> None:
    module, sources = scripted_aep
    summary = module.target.summary()["sound_sources"]
    assert summary["names"] == [*module.spec.sound_sources, NO_SOURCE]
    clips = np.array(summary["phase_one"]["clips"])
    share = np.array(summary["phase_one"]["share"])
    assert clips.shape == (module.target.num_events,) and clips.sum() == PHASE_ONE
    # Summed over the classes, each kind's clips are the phase-1 steps with that kind.
    counted = np.round((clips[:, None] * share).sum(axis=0))
    np.testing.assert_array_equal(counted, kinds_present(sources[:PHASE_ONE]))
    # The visitor's hits have classes of their own: the clips of a hit are not silence's.
    agent_object = summary["names"].index("agent_object_contacts")
    assert share[:, agent_object].max() > 0.5 and share[clips.argmax(), -1] > 0.9

    steps = np.array(summary["phase_two"]["steps"])
    counted = np.round((steps[:, None] * np.array(summary["phase_two"]["share"])).sum(axis=0))
    np.testing.assert_array_equal(counted, kinds_present(sources[PHASE_ONE:]))
    assert sum(summary["phase_two"]["reward_share"]) == pytest.approx(1.0, abs=1e-3)
    by_source = summary["phase_two"]["reward_share_by_source"]
    assert len(by_source) == len(summary["names"]) and 0.0 < by_source[-1] <= 1.0


def test_the_tallies_survive_a_checkpoint(scripted_aep) -> None:
    module, _ = scripted_aep
    restored = make_reward("aep", module.spec, CPU, 0, collect_steps=PHASE_ONE)
    restored.load_state_dict(module.state_dict())
    assert restored.target.summary() == module.target.summary()


def test_clips_whose_sources_are_unknown_count_nowhere() -> None:
    """A loop that does not record sources, or a checkpoint from before they were kept."""
    clusters = OnlineSoundClusters(["a", "b"], 1.0, 8, 4, seed=0, source_count=2)
    clusters.observe(np.ones((2, 2), np.float32), np.array([[1, 0], [0, 0]], np.int16))
    clusters.observe(np.zeros((1, 2), np.float32))
    assert clusters.collected_sources.tolist() == [[1, 0], [0, 0], [-1, -1]]
    total, with_source = tally(
        torch.tensor([0, 0, 1]), torch.from_numpy(clusters.collected_sources), torch.ones(3), 2
    )
    assert total.tolist() == [2.0, 0.0]
    assert with_source.tolist() == [[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]]
    state = clusters.state_dict()
    del state["collected_sources"]
    clusters.load_state_dict(state)
    assert clusters.collected_sources.tolist() == [[-1, -1]] * 3


def test_a_billiard_run_writes_the_sources_of_its_classes(tmp_path) -> None:
    # A random agent's first few dozen steps can be silent: a phase 1 of 256 steps hears hits.
    options = {**TINY_AEP, "collect_steps": 256}
    config = tiny_config(tmp_path, env="Billiard", steps=384, num_envs=4, reward_options=options)
    run = train(config)
    summary = json.loads((run.path / "events" / "summary.json").read_text())
    assert summary["phase"] == 2
    sources = summary["sound_sources"]
    assert sum(sources["phase_one"]["clips"]) == 256
    assert sum(sources["phase_two"]["steps"]) == 384 - 256

    page = write_report(run.path, tmp_path / "report.md").read_text()
    kinds = len(sources["names"])
    assert "What the event classes hear" in page
    lines = page.splitlines()
    start = lines.index(
        "| Billiard/aep/seed0: class | clips | "
        + " | ".join(COUNTER_NAMES.get(n, n) for n in sources["names"])
        + " | reward |"
    )
    rows = list(itertools.takewhile(lambda line: line.startswith("|"), lines[start + 2 :]))
    assert len(rows) == summary["n_events"]
    per_run = next(line for line in lines if line.startswith("| Billiard/aep/seed0 | "))
    cells = per_run.strip("|").split("|")[2:-1]
    assert len(cells) == kinds and all(len(cell.split(" / ")) == 3 for cell in cells)
    first = rows[0].strip("|").split("|")
    assert int(first[1]) == sources["phase_one"]["clips"][0] and len(first) == kinds + 3


def test_a_kinds_reward_per_step_is_its_share_of_the_reward_over_its_share_of_the_steps(
    tmp_path,
) -> None:
    # 4 phase-2 steps: class 0's 3 (one with an agent-object hit, two silent), class 1's 1
    # (silent); no step hit a cushion. The hit earned half the reward: twice the mean step's.
    entry = {
        "names": ["agent_object_contacts", "agent_cushion_contacts", NO_SOURCE],
        "phase_one": {"clips": [5, 2], "share": [[0.2, 0.0, 0.8], [0.0, 0.5, 0.5]]},
        "phase_two": {
            "steps": [3, 1],
            "share": [[1 / 3, 0.0, 2 / 3], [0.0, 0.0, 1.0]],
            "reward_share": [0.75, 0.25],
            "reward_share_by_source": [0.5, 0.0, 0.5],
        },
    }
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"sound_sources": entry}))
    sources = SoundSources.read(summary)
    assert sources is not None and sources.names == ("agent-object", "agent-cushion", "none")
    per_step = sources.reward_per_step()
    assert per_step[0] == pytest.approx(2.0) and per_step[2] == pytest.approx(2 / 3)
    assert np.isnan(per_step[1])
    del entry["phase_two"]
    summary.write_text(json.dumps({"sound_sources": entry}))
    assert SoundSources.read(summary).reward_per_step() is None
