"""Our intrinsic rewards from other loops: Stable-Baselines3, a per-step vector wrapper, and the
single-file CleanRL-style example; each trains end to end on a real game."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from rollouts import TINY_AEP, tiny_config, train
from stable_baselines3 import A2C, PPO
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from noisy_agents.envs import make
from noisy_agents.integrations.sb3 import HearingVecEnv, IntrinsicRewardCallback
from noisy_agents.integrations.vector import IntrinsicRewardVectorWrapper
from noisy_agents.intrinsic.pipeline import IntrinsicRewardPipeline
from noisy_agents.rewards import REWARDS, EnvSpec, Transitions, make_reward
from noisy_agents.rewards.aep.method import PREDICT

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("one_thread")
#: The prefixes of SB3's own scalars.
SB3_TAGS = ("rollout/", "time/", "train/")


def tensorboard_tags(log_dir: Path) -> set[str]:
    tags: set[str] = set()
    for events in log_dir.rglob("events.out.tfevents.*"):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        tags |= set(accumulator.Tags()["scalars"])
    return tags


def tiny_sb3_aep(tmp_path) -> tuple[PPO, IntrinsicRewardCallback, HearingVecEnv]:
    """SB3's PPO on two Frostbite envs, 32-step rollouts, AEP's callback at a tiny size, and
    the envs."""
    env = HearingVecEnv("Frostbite", num_envs=2, seed=0)
    model = PPO(
        "CnnPolicy",
        env,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        seed=0,
        device="cpu",
        tensorboard_log=str(tmp_path / "tb"),
    )
    return model, IntrinsicRewardCallback("aep", reward_options=TINY_AEP), env


def test_sb3_ppo_with_aep_reaches_phase_two_and_logs_to_tensorboard(tmp_path):
    model, callback, env = tiny_sb3_aep(tmp_path)
    model.learn(128, callback=callback)
    assert callback.module.metrics()["phase"] == PREDICT  # phase 1 ended after 64 steps
    rewards = model.rollout_buffer.rewards
    assert np.isfinite(rewards).all() and rewards.std() > 0  # the normalised intrinsic reward
    tags = tensorboard_tags(tmp_path / "tb")
    # The trainer's names (test_sb3_and_our_trainer_end_phase_one_at_the_same_step compares).
    assert {"intrinsic_reward_mean", "phase", "n_events", "reward/clusters"} <= tags
    assert not any(tag.startswith("intrinsic/") for tag in tags)

    # The module's state is saved with the model, as the pipeline's state_dict (the one format
    # of every loop), and comes back when training starts: from there it continues the same.
    model.save(tmp_path / "model.zip")
    callback.save(tmp_path / "model.intrinsic.pt")
    saved = torch.load(tmp_path / "model.intrinsic.pt", weights_only=True)
    assert saved.keys() == {"method", "module", "normalizer"} == callback.state_dict().keys()
    restored = IntrinsicRewardCallback("aep", reward_options=TINY_AEP)
    restored.load(tmp_path / "model.intrinsic.pt")
    restored.init_callback(PPO.load(tmp_path / "model.zip", env=env, device="cpu"))  # as learn()
    batch = env.recorded()  # the last rollout's steps, scored and learned from twice more
    for _ in range(2):
        raw, normalised = callback.rewards.rewards(fresh(batch))
        again_raw, again_normalised = restored.rewards.rewards(fresh(batch))
        assert torch.equal(raw, again_raw) and torch.equal(normalised, again_normalised)
        assert callback.rewards.learn(fresh(batch)) == restored.rewards.learn(fresh(batch))
    assert restored.module.metrics() == callback.module.metrics()
    env.close()


def fresh(batch: Transitions) -> Transitions:
    """``batch`` without what a module cached in it, as a new rollout comes."""
    return dataclasses.replace(batch, derived={}, _frames={})


def test_sb3_a2c_with_rnd_adds_intrinsic_to_extrinsic_rewards():
    env = HearingVecEnv("Pong", num_envs=2, seed=0, max_episode_steps=20)
    callback = IntrinsicRewardCallback(
        "rnd",
        extrinsic=True,
        int_coef=0.5,
        reward_options={"init_steps": 16, "feature_dim": 32, "hidden_dim": 32},
    )
    model = A2C("CnnPolicy", env, n_steps=16, seed=0, device="cpu")
    model.learn(96, callback=callback)
    # RND's warm-up (a 32-step rollout of random actions) ran before SB3's step 0: SB3 trained
    # on its 96 steps, 3 rollouts, 3 updates, as it would with any other method.
    assert callback.module.warmup_steps == 32 and not callback.module.warming_up
    assert model.num_timesteps == 96 and model._n_updates == 3
    assert len(model.ep_info_buffer) >= 2  # episodes of 20 steps reached SB3's monitor
    assert np.isfinite(model.rollout_buffer.rewards).all()
    env.close()


@pytest.mark.parametrize("sb3_seed", [None, 7])
def test_sb3_episodes_after_a_warm_up_start_where_they_would_without_one(sb3_seed):
    """SB3's first reset (seeded by ``PPO(seed=...)`` or not), the pipeline's warm-up (random
    steps, then the envs reseeded as make() seeded them), then restart(): the first images SB3's
    first reset gave, and the same images after the same actions (the envs' generators too:
    no-op starts, sticky actions)."""
    fresh, warmed = (HearingVecEnv("Pong", num_envs=2, seed=0) for _ in range(2))
    for env in (fresh, warmed):
        if sb3_seed is not None:
            env.seed(sb3_seed)  # what SB3 does with its seed before its first reset
    first = fresh.reset()
    warmed.reset()
    rnd = make_reward("rnd", EnvSpec.of(warmed.envs), torch.device("cpu"), init_steps=40)
    pipeline = IntrinsicRewardPipeline(rnd, 2, 0.99)
    steps = pipeline.warm_up(warmed.envs, 20, np.random.default_rng(0), env_seed=warmed.env_seed)
    assert steps == 40
    np.testing.assert_array_equal(warmed.restart(), first)
    for actions in np.random.default_rng(1).integers(0, 6, (30, 2)):
        np.testing.assert_array_equal(warmed.step(actions)[0], fresh.step(actions)[0])
    fresh.close()
    warmed.close()


def test_sb3_and_our_trainer_end_phase_one_at_the_same_step_and_log_the_same_names(tmp_path):
    ours = train(tiny_config(tmp_path, steps=128, reward_options=TINY_AEP)).metrics_log().rows()
    # Each row holds the phase after its update: phase 1 ended with the first row in phase 2.
    phase_one_steps = next(int(r["global_step"]) for r in ours if float(r["phase"]) == PREDICT)
    model, callback, env = tiny_sb3_aep(tmp_path)
    model.learn(phase_one_steps, callback=callback)
    assert phase_one_steps == 64 and callback.module.metrics()["phase"] == PREDICT
    # What the callback logs beside SB3's own scalars is named as the trainer's columns.
    ours_logged = {tag for tag in tensorboard_tags(tmp_path / "tb") if not tag.startswith(SB3_TAGS)}
    assert "reward/clusters" in ours_logged and ours_logged <= set(ours[0])
    env.close()


def test_vector_wrapper_gives_a_reward_every_step_and_learns_every_n():
    envs = IntrinsicRewardVectorWrapper(
        make("Frostbite", num_envs=2, seed=0),
        method="rnd",
        learn_every=8,
        reward_options={"init_steps": 16, "feature_dim": 32, "hidden_dim": 32},
    )
    envs.reset(seed=0)  # runs RND's 16-step warm-up first: random actions, before step 0
    assert not envs.module.warming_up and envs.module.warmup_steps == 16
    learned, rewards = [], []
    for step in range(1, 33):
        _, reward, _, _, info = envs.step(envs.action_space.sample())
        assert info["intrinsic_reward"].shape == (2,) and np.isfinite(reward).all()
        rewards.append(reward)
        if "intrinsic_metrics" in info:
            learned.append(step)
            assert info["intrinsic_metrics"].keys() == {"reward/predictor_loss"}  # the trainer's
    assert learned == [8, 16, 24, 32]
    assert np.abs(np.stack(rewards)).sum(1).all()  # past the warm-up: every step is rewarded
    envs.close()


def test_vector_wrapper_gives_billiards_audio_visual_reward_every_step():
    envs = IntrinsicRewardVectorWrapper(
        make("Billiard", num_envs=2, seed=0),
        method="audio-visual",
        learn_every=16,
        reward_options={"init_steps": 32, "feature_dim": 32, "hidden_dim": 32},
    )
    envs.reset(seed=0)
    learned = 0
    for _ in range(32):
        _, reward, _, _, info = envs.step(envs.action_space.sample())
        assert np.isfinite(reward).all() and (info["intrinsic_reward"] != 0).all()
        learned += "intrinsic_metrics" in info
    assert learned == 2 and "reward/discriminator_loss" in info["intrinsic_metrics"]
    envs.close()


def test_vector_wrapper_runs_aep_through_its_phase_switch():
    envs = IntrinsicRewardVectorWrapper(
        make("Frostbite", num_envs=2, seed=0), method="aep", learn_every=32, reward_options=TINY_AEP
    )
    envs.reset(seed=0)
    for _ in range(64):
        _, reward, *_ = envs.step(envs.action_space.sample())
    assert envs.module.metrics()["phase"] == PREDICT and np.isfinite(reward).all()
    envs.close()


def test_cleanrl_style_example_trains(capsys):
    spec = importlib.util.spec_from_file_location("ppo_aep", ROOT / "examples" / "ppo_aep.py")
    example = importlib.util.module_from_spec(spec)
    sys.modules["ppo_aep"] = example  # dataclasses resolve the module's annotations through it
    spec.loader.exec_module(example)
    assert len((ROOT / "examples" / "ppo_aep.py").read_text().splitlines()) < 300
    args = example.Args(total_timesteps=128, num_envs=2, num_steps=32, update_epochs=1)
    result = example.main(args)
    assert result["global_step"] == 128
    assert "update 2/2" in capsys.readouterr().out


SMALL_OPTIONS = {
    "aep": TINY_AEP,
    "aep-random-collection": TINY_AEP,
    "sound-regression": TINY_AEP,
    "sound-novelty": {},
}


#: Methods whose agent acts at random in its own steps, with no policy update, and options.
ACTING_RANDOMLY = {"random": {}, "aep-random-collection": TINY_AEP}


@pytest.mark.parametrize("method", sorted(m for m in REWARDS if m not in ("ppo", *ACTING_RANDOMLY)))
def test_every_method_runs_through_the_sb3_callback(method):
    options = SMALL_OPTIONS.get(method, {"init_steps": 32, "feature_dim": 32, "hidden_dim": 32})
    env = HearingVecEnv("Frostbite", num_envs=2, seed=0)
    callback = IntrinsicRewardCallback(method, reward_options=options)
    model = PPO("CnnPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(96, callback=callback)
    assert np.isfinite(model.rollout_buffer.rewards).all()
    env.close()


@pytest.mark.parametrize("method", list(ACTING_RANDOMLY))
def test_loops_whose_policy_always_learns_refuse_a_method_that_acts_at_random(method):
    """SB3's PPO and a step-by-step loop cannot act at random in the agent's own steps."""
    env = HearingVecEnv("Frostbite", num_envs=2, seed=0)
    model = PPO("CnnPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    with pytest.raises(ValueError, match=f"'{method}' acts at random .* SB3's PPO cannot do"):
        model.learn(
            32, callback=IntrinsicRewardCallback(method, reward_options=ACTING_RANDOMLY[method])
        )
    env.close()
    envs = make("Frostbite", num_envs=2, seed=0)
    with pytest.raises(ValueError, match=f"noisy-agents train --method {method}"):
        IntrinsicRewardVectorWrapper(envs, method=method, reward_options=ACTING_RANDOMLY[method])
    envs.close()
