"""A comparison's arms differ only in what their names say: phase switches, time limits, seeds,
discounts, warm-ups and the ablations' inputs and targets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from rollouts import TINY_AEP, StatelessReward, TinyHearingEnv, tiny_config, train
from test_aep import SPEC, synthetic_batch

from noisy_agents.agent.setup import value_streams
from noisy_agents.agent.trainer import Trainer
from noisy_agents.config import TrainConfig
from noisy_agents.envs import env_seeds
from noisy_agents.resolution import create_run
from noisy_agents.rewards import REWARDS, Transitions, make_reward, random_transitions, register
from noisy_agents.rewards.aep.method import PREDICT
from noisy_agents.rewards.baselines.prediction import WARMUP_STEPS
from noisy_agents.rewards.registry import reward_options
from noisy_agents.runs import RunDirectory

CPU = torch.device("cpu")


# ----------------------------------------------------------------------- phase switch
def test_phase_two_statistics_see_only_phase_two_rewards(tmp_path):
    """AEP's phase 1 ends on the first rollout (64 steps); the normaliser of the two phase-2
    rollouts must have seen their 2 x 64 rewards, not the switching rollout's novelty too."""
    config = tiny_config(tmp_path, steps=192, reward_options=TINY_AEP)
    trainer = Trainer(config, create_run(config.run_dir, config))
    trainer.train()
    assert trainer.rewards.reward_stage == trainer.rewards.module.reward_stage == PREDICT
    assert trainer.rewards.normalizer.return_stats.count == 2 * 64


# ------------------------------------------------------------------------ time limits
class ThreeStepEnv(TinyHearingEnv):
    """Reward 1 on each of 3 steps; the game ends on the time limit's last step (terminated and
    truncated at once). The final image equals the first, so a wrong bootstrap from V(final)
    turns the finite return 1 + g + g^2 into an infinite-horizon one."""

    def _obs(self) -> dict[str, np.ndarray]:
        image = np.full((4, 84, 84), 80 * (self.t % 3), dtype=np.uint8)
        return {"image": image, "sound": np.zeros(64, dtype=np.float32)}

    def step(self, action):
        self.t += 1
        over = self.t == 3
        return self._obs(), 1.0, over, over, {}


@pytest.mark.slow
def test_game_over_on_the_time_limits_last_step_is_not_bootstrapped(tmp_path):
    """SB3's ``test_infinite_horizon`` idea with the opposite case: V(s_0) must learn the finite
    return 1 + 0.9 + 0.81 = 2.71, not 10 (what bootstrapping at every episode end gives)."""
    envs = SyncVectorEnv(
        [lambda: gym.wrappers.RecordEpisodeStatistics(ThreeStepEnv())] * 2,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    config = tiny_config(
        tmp_path,
        method="ppo",
        steps=64 * 40,
        gamma_ext=0.9,
        learning_rate=1e-3,
        clip_coef=10.0,  # no value clipping: the head may move as far as the targets say
        update_epochs=4,
    )
    trainer = Trainer(config, create_run(config.run_dir, config), envs=envs)
    trainer.train()
    start = torch.zeros((1, 4, 84, 84), dtype=torch.uint8)
    with torch.no_grad():
        value = trainer.policy.values(start)["ext"].item()
    # What the test shows is which return V(s_0) learned, the finite one or the bootstrapped
    # one, not how close 160 updates get to it: the value differs by host (2.84 with oneDNN's
    # AVX2 kernels, 3.26 with AVX-512's on an AMD EPYC), so the margin is a quarter of the gap
    # between the two candidates.
    finite, bootstrapped = 1 + 0.9 + 0.81, 1 / (1 - 0.9)
    assert abs(value - finite) < 0.25 * (bootstrapped - finite), value


# ---------------------------------------------------------------------------- seeds
def test_run_seeds_share_no_env_seed():
    seeds = [set(env_seeds(seed, 8)) for seed in range(5)]
    assert all(len(s) == 8 for s in seeds)
    for i in range(5):
        for j in range(i + 1, 5):
            assert not seeds[i] & seeds[j]
    assert env_seeds(3, 8) == env_seeds(3, 8)
    assert not set(env_seeds(3, 8)) & set(env_seeds(3, 8, generation=1))


# ------------------------------------------------------------------------ devices
def test_checkpoint_holds_the_cuda_rng_and_resumes_on_another_device(tmp_path):
    """A GPU run resumes on a CPU-only machine: the minibatch generator is a CPU one and the
    CUDA generators' states travel in ``rng["cuda"]`` (empty where torch sees no GPU)."""
    config = tiny_config(tmp_path, method="ppo", steps=128, device="auto", checkpoint_every=1)
    run = train(config)
    state = torch.load(run.checkpoints / "update_000001.pt", weights_only=True)
    expected = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []
    assert len(state["rng"]["cuda"]) == len(expected)
    assert state["rng"]["generator"].shape == torch.Generator().get_state().shape
    (run.checkpoints / "update_000001.pt").replace(run.latest_checkpoint)
    on_cpu = TrainConfig(**{**config.to_dict(), "device": "cpu"})
    Trainer(on_cpu, RunDirectory.open(run.path), resume=True).train()
    assert [int(r["update"]) for r in run.metrics_log().rows()] == [1, 2]


# ------------------------------------------------------------------------ discounts
def test_plain_ppo_and_an_extrinsic_arm_share_the_extrinsic_stream():
    plain = value_streams(TrainConfig(method="ppo", extrinsic=True))
    combined = value_streams(TrainConfig(method="aep", extrinsic=True))
    assert plain == tuple(s for s in combined if s.head == "ext")
    assert plain[0].gamma == TrainConfig().gamma_ext


# ---------------------------------------------------------------------------- warm-up
@pytest.mark.slow
@pytest.mark.parametrize("name", ["icm", "rnd", "rf", "disagreement"])
def test_baselines_warm_up_on_as_many_random_steps_as_aep_collects(name):
    """About 10K random steps fit the statistics (as large-scale curiosity and RND), whatever
    the number of envs, and that is AEP's phase-1 budget."""
    assert (
        reward_options(name)["init_steps"] == WARMUP_STEPS == reward_options("aep")["collect_steps"]
    )
    batch, spec = random_transitions("Frostbite", 32)
    rollout = Transitions(  # 1,024 transitions, as many as an 8-env rollout
        batch.observations.repeat(16, 1, 1, 1),
        batch.actions.repeat(16),
        batch.next_observations.repeat(16, 1, 1, 1),
        batch.sounds.repeat(16, 1),
        batch.num_envs,
        batch.observation_sounds.repeat(16, 1),
    )
    module = make_reward(name, spec, CPU, feature_dim=32, hidden_dim=32)
    warm_up_rollouts = 0
    while module.warming_up:
        module.update(rollout)
        warm_up_rollouts += 1
    assert warm_up_rollouts == 10


# ------------------------------------------------------------------- equal updates
#: Every method of a family, with options that make its warm-up or phase 1 one tiny rollout.
SMALL_BASELINE = {"init_steps": 64, "feature_dim": 32, "hidden_dim": 32}
FAMILIES = {
    "baselines": {
        name: SMALL_BASELINE
        for name in (
            "icm",
            "rnd",
            "rf",
            "disagreement",
            "icm-sound",
            "rnd-sound",
            "rf-sound",
            "disagreement-sound",
            "audio-visual",
        )
    },
    "aep": {
        **{name: TINY_AEP for name in ("aep", "aep-random-collection", "sound-regression")},
        "sound-novelty": {},  # phase 1 all along: no budget, no network
    },
}


def policy_steps(trainer: Trainer) -> int:
    """Adam steps the policy's optimiser took: PPO's minibatch updates."""
    states = trainer.optimizer.state.values()
    return max((int(state["step"]) for state in states), default=0)


def train_arm(tmp_path, env: str, method: str, options: dict, steps: int = 128) -> Trainer:
    config = tiny_config(
        tmp_path / method, env=env, method=method, steps=steps, reward_options=options
    )
    trainer = Trainer(config, create_run(config.run_dir, config))
    trainer.train()
    return trainer


@pytest.mark.slow
@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_arm_of_a_family_makes_as_many_ppo_updates_as_plain_ppo(tmp_path, family):
    """Over one budget (128 steps: 2 rollouts of 64) every method makes plain PPO's 2 x 2
    minibatch updates; a warm-up of random actions runs before step 0 and is not charged.
    ``aep-random-collection`` acts at random in its phase 1 (the first rollout), inside the
    budget, and makes no update on it."""
    reference = train_arm(tmp_path, "Frostbite", "ppo", {})
    assert policy_steps(reference) == 2 * 2 and reference.warmup_steps == 0
    for method, options in FAMILIES[family].items():
        trainer = train_arm(tmp_path, "Frostbite", method, options)
        random_phase_one = 2 if method == "aep-random-collection" else 0
        assert policy_steps(trainer) == policy_steps(reference) - random_phase_one, method
        assert trainer.global_step == reference.global_step == 128, method
        rows = trainer.run.metrics_log().rows()
        assert [int(r["global_step"]) for r in rows] == [64, 128], method
        # Phase 1 is the AEP family's own, in its budget; the baselines act at random before
        # step 0.
        warmup = 0 if family == "aep" else 64
        assert {int(r["warmup_steps"]) for r in rows} == {warmup}, method
        assert trainer.run.provenance()["warmup_steps"] == trainer.warmup_steps, method


@pytest.mark.slow
def test_aep_and_its_random_collection_ablation_start_phase_two_together(tmp_path):
    """They differ only in who acts in phase 1: both spend it inside the budget, cluster the
    same number of clips, switch to phase 2 at the same step and make the same phase-2 PPO
    updates; the ablation's random phase 1 makes none."""
    options = {**TINY_AEP, "max_collected": 1_000}
    arms = {
        method: train_arm(tmp_path, "Frostbite", method, options, steps=192)
        for method in ("aep", "aep-random-collection")
    }
    for trainer in arms.values():
        assert trainer.rewards.module.collected_steps == 64
        assert trainer.rewards.module.phase == PREDICT
        assert trainer.warmup_steps == 0
        phases = [
            (int(r["global_step"]), int(r["phase"])) for r in trainer.run.metrics_log().rows()
        ]
        assert phases == [(64, PREDICT), (128, PREDICT), (192, PREDICT)]  # after each update
    # 2 minibatches a rollout: AEP updates on all 3 rollouts, the ablation on phase 2's 2.
    assert policy_steps(arms["aep"]) == 6
    assert policy_steps(arms["aep-random-collection"]) == 4


@pytest.mark.slow
def test_billiard_arms_make_equal_updates_and_the_random_reference_none(tmp_path):
    counts = {
        method: policy_steps(train_arm(tmp_path, "Billiard", method, options))
        # AEP in phase 1 all along: the table's first steps may be silent.
        for method, options in {
            "aep": {**TINY_AEP, "collect_steps": 1_000},
            "rnd": SMALL_BASELINE,
            "audio-visual": SMALL_BASELINE,
            "ppo": {},
        }.items()
    }
    assert counts == {"aep": 4, "rnd": 4, "audio-visual": 4, "ppo": 4}
    random = train_arm(tmp_path, "Billiard", "random", {})
    assert policy_steps(random) == 0 and random.global_step == 128
    assert all(p.grad is None for p in random.policy.parameters())


def test_warm_up_episodes_are_never_scored_and_scored_ones_start_afresh(tmp_path):
    """On 3-step episodes, a baseline's 64-step warm-up finishes many episodes: none reaches
    episodes.csv, and each env's logged episodes start at the run's step 0 (a reset after the
    warm-up), so they all have the full length 3."""
    config = tiny_config(tmp_path, method="rnd", steps=64, reward_options=SMALL_BASELINE)
    trainer = Trainer(config, create_run(config.run_dir, config), envs=counting_envs())
    trainer.train()
    assert trainer.warmup_steps == 64
    episodes = trainer.run.episodes_log().rows()
    # 32 steps per env from a fresh start: episodes end at steps 3, 6, ..., 30 of each env.
    assert len(episodes) == 2 * 10
    assert {int(row["length"]) for row in episodes} == {3}
    assert max(int(row["global_step"]) for row in episodes) <= 64


# ------------------------------------------------------------------ sound baselines
@pytest.mark.parametrize("name", ["icm-sound", "rf-sound", "disagreement-sound"])
def test_forward_models_hear_the_clip_of_s_t_not_the_outcome(name):
    """The clip an action produces arrives with s_{t+1}: it must not be the forward model's
    input. Silencing it leaves the reward unchanged; silencing the clip heard at s_t does not."""
    batch, spec = random_transitions("Frostbite", 32)
    module = make_reward(name, spec, CPU, feature_dim=32, hidden_dim=32, init_steps=64)
    module.update(batch)
    module.update(batch)

    def silenced(field: str) -> Transitions:
        clips = {"sounds": batch.sounds, "observation_sounds": batch.observation_sounds}
        clips[field] = torch.zeros_like(clips[field])
        return Transitions(
            batch.observations,
            batch.actions,
            batch.next_observations,
            clips["sounds"],
            batch.num_envs,
            clips["observation_sounds"],
        )

    rewards = module.compute(batch)
    assert torch.equal(module.compute(silenced("sounds")), rewards)
    assert not torch.equal(module.compute(silenced("observation_sounds")), rewards)


def test_observation_sounds_are_the_previous_clip_and_silence_after_a_reset():
    # Pong: a point ends no episode, but sounds.
    batch, _ = random_transitions("Pong", 40, num_envs=2)
    steps = len(batch) // 2
    sounds = batch.sounds.reshape(steps, 2, -1)
    heard = batch.observation_sounds.reshape(steps, 2, -1)
    assert torch.equal(heard[1:], sounds[:-1])
    assert not heard[0].any()  # the reset observation: no step produced it


# -------------------------------------------------------------------- sound regression
def test_sound_regression_is_aep_with_another_target():
    event_classes = {"max_events", "event_count"}
    assert reward_options("sound-regression") == {
        key: value for key, value in reward_options("aep").items() if key not in event_classes
    }
    options = dict(collect_steps=256, encoder_dim=32, hidden_dim=32, learning_rate=1e-2)
    aep = make_reward("aep", SPEC, CPU, **options)
    regression = make_reward("sound-regression", SPEC, CPU, **options)
    rng_a, rng_b = np.random.default_rng(0), np.random.default_rng(0)
    for _ in range(2):  # the same phase 1: the same novelty, the same switch
        a, b = synthetic_batch(rng_a), synthetic_batch(rng_b)
        assert torch.equal(aep.compute(a), regression.compute(b))
        aep.update(a)
        regression.update(b)
    assert aep.metrics()["phase"] == regression.metrics()["phase"] == PREDICT
    torch.testing.assert_close(aep.target.event_scale, regression.target.event_scale)

    # Targets live in AEP's family-weighted space: the reward is the squared distance there.
    batch = synthetic_batch(rng_b)
    rewards = regression.compute(batch)
    features = regression.sound_features(batch)
    with torch.no_grad():
        prediction = regression.target.classifier(batch.observations, batch.actions)
    target = (features - regression.target.event_mean) * regression.target.event_scale
    expected = (prediction - target).square().sum(1)
    torch.testing.assert_close(rewards, expected, rtol=1e-4, atol=1e-6)

    first = rewards.mean().item()
    for _ in range(6):
        batch = synthetic_batch(rng_b)
        last = regression.compute(batch).mean().item()
        metrics = regression.update(batch)
    assert "regression_loss" in metrics
    assert last < 0.5 * first  # the sounds follow the actions: they become predictable


# ------------------------------------------------- the trainer's own rollout bookkeeping
class CountingEnv(ThreeStepEnv):
    """Image 60 * t and clip t / 10 at step t of 3 (t = 0 after reset): the final observation
    (180, 0.3) differs from the next episode's first (0, 0.0)."""

    def _obs(self) -> dict[str, np.ndarray]:
        image = np.full((4, 84, 84), 60 * self.t, dtype=np.uint8)
        return {"image": image, "sound": np.full(64, self.t / 10, dtype=np.float32)}

    def step(self, action):
        self.t += 1
        return self._obs(), 1.0, self.t == 3, False, {}


@pytest.fixture
def recorder():
    """A reward module that keeps the batches it is given and pays 1 + (row index mod 5)."""

    @register("test-recorder")
    class Recorder(StatelessReward):
        batches: list[Transitions] = []

        def compute(self, batch):
            Recorder.batches.append(batch)
            return 1.0 + torch.arange(len(batch), dtype=torch.float32) % 5

    yield Recorder
    del REWARDS["test-recorder"]


def counting_envs(num_envs: int = 2) -> SyncVectorEnv:
    return SyncVectorEnv(
        [lambda: gym.wrappers.RecordEpisodeStatistics(CountingEnv())] * num_envs,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )


def test_the_trainer_puts_each_episodes_true_last_observation_in_its_transitions(
    tmp_path, recorder
):
    config = tiny_config(tmp_path, method="test-recorder", steps=64)
    Trainer(config, create_run(config.run_dir, config), envs=counting_envs()).train()
    (batch,) = recorder.batches
    steps = torch.arange(32).repeat_interleave(2)  # time-major rows: t * num_envs + env
    first = steps % 3 == 0
    ends = steps % 3 == 2  # the step whose action ended an episode
    assert (batch.observations[:, 0, 0, 0] == 60 * (steps % 3)).all()
    # At an episode's end the transition leads to its true last frame and clip (180, 0.3), not
    # to the next episode's first observation, which SAME_STEP autoreset returned instead.
    assert (batch.next_observations[ends, 0, 0, 0] == 180).all()
    assert torch.allclose(batch.sounds[ends, 0], torch.tensor(0.3))
    assert (batch.next_observations[~ends, 0, 0, 0] == 60 * (steps[~ends] % 3 + 1)).all()
    # The clip heard with each observation: silence after a reset, else the last step's.
    assert (batch.observation_sounds[first] == 0).all()
    assert torch.allclose(batch.observation_sounds[~first, 0], (steps[~first] % 3) / 10)


@pytest.mark.parametrize(("changed", "weight"), [("gamma", "int_coef"), ("gamma_ext", "ext_coef")])
def test_each_streams_coefficient_weights_its_advantages(tmp_path, recorder, changed, weight):
    """With value losses off, the policy's weights after training depend on a stream's discount
    only through its advantages: not at all when the stream's coefficient is 0."""

    def policy_after(discount: float, coefficient: float) -> dict[str, torch.Tensor]:
        config = tiny_config(
            tmp_path / f"{discount}-{coefficient}",
            method="test-recorder",
            steps=128,
            extrinsic=True,
            vf_coef=0.0,
            **{changed: discount, weight: coefficient},
        )
        run = create_run(config.run_dir, config)
        trainer = Trainer(config, run, envs=counting_envs())
        trainer.train()
        return {k: v.clone() for k, v in trainer.policy.state_dict().items()}

    def differs(a: dict, b: dict) -> float:
        return max((a[k] - b[k]).abs().max().item() for k in a)

    assert differs(policy_after(0.5, 0.0), policy_after(0.95, 0.0)) == 0.0
    assert differs(policy_after(0.5, 1.0), policy_after(0.95, 1.0)) > 1e-4
