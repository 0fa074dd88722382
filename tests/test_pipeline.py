"""One reward pipeline for every loop: the trainer's collection and Stable-Baselines3's callback
give the same raw and normalised intrinsic rewards for the same game and actions, through AEP's
phase switch and episode ends; the per-step vector wrapper gives the same predictions, each
normalised as it comes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

from noisy_agents.agent.collection import RolloutCollector
from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.rollout import Rollout
from noisy_agents.envs import make
from noisy_agents.integrations.sb3 import HearingVecEnv, IntrinsicRewardCallback
from noisy_agents.integrations.vector import IntrinsicRewardVectorWrapper
from noisy_agents.intrinsic.actors import ActorOutput
from noisy_agents.intrinsic.normalization import IntrinsicRewardNormalizer
from noisy_agents.intrinsic.pipeline import IntrinsicRewardPipeline, clip_extrinsic, combine
from noisy_agents.intrinsic.recorder import TransitionRecorder
from noisy_agents.rewards import EnvSpec, make_reward
from noisy_agents.rewards.aep.method import PREDICT

GAME, NUM_ENVS, STEPS, ROLLOUTS, SEED, GAMMA = "Frostbite", 2, 16, 3, 0, 0.99
#: Episodes end on the time limit inside the second and third rollouts.
ENV_OPTIONS = {"max_episode_steps": 24}
#: Phase 1 ends with the first rollout (2 envs x 16 steps).
AEP = {"collect_steps": 32, "encoder_dim": 32, "hidden_dim": 32}
#: RND with a one-rollout warm-up.
RND = {"init_steps": 32}


pytestmark = pytest.mark.usefixtures("one_thread")


def spy_on_rewards(pipeline: IntrinsicRewardPipeline) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """What ``pipeline.rewards`` returns from now on, call by call (it still does its work)."""
    returned: list[tuple[torch.Tensor, torch.Tensor]] = []
    rewards = pipeline.rewards

    def recording(batch):
        returned.append(rewards(batch))
        return returned[-1]

    pipeline.rewards = recording
    return returned


class RecordingCallback(IntrinsicRewardCallback):
    """SB3's callback, keeping each rollout's actions and the pipeline's rewards."""

    def _init_callback(self) -> None:
        super()._init_callback()
        self.actions: list[np.ndarray] = []
        self.stages: list[int] = []
        self.returned = spy_on_rewards(self.rewards)

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        self.actions.append(buffer.actions.reshape(STEPS, NUM_ENVS).astype(np.int64))
        super()._on_rollout_end()
        self.stages.append(self.rewards.reward_stage)


class ReplayedActions:
    """An actor that plays given actions in the trainer's collector."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = iter(torch.from_numpy(actions))

    def act(self, images: torch.Tensor) -> ActorOutput:
        return ActorOutput(next(self.actions))


def sb3_rollouts() -> RecordingCallback:
    envs = HearingVecEnv(GAME, num_envs=NUM_ENVS, seed=SEED, **ENV_OPTIONS)
    callback = RecordingCallback("aep", seed=SEED, reward_options=AEP)
    model = PPO("CnnPolicy", envs, n_steps=STEPS, batch_size=32, n_epochs=1, gamma=GAMMA)
    model.learn(ROLLOUTS * STEPS * NUM_ENVS, callback=callback)
    return callback


def trainer_rollouts(actions: list[np.ndarray]):
    envs = make(GAME, NUM_ENVS, SEED, **ENV_OPTIONS)
    spec = EnvSpec.of(envs)
    module = make_reward("aep", spec, torch.device("cpu"), SEED, **AEP)
    pipeline = IntrinsicRewardPipeline(module, NUM_ENVS, GAMMA)
    policy = ActorCritic(spec.num_actions, value_heads=())
    collector = RolloutCollector(envs, policy, torch.device("cpu"), None)
    collector.start(envs.reset()[0])
    returned, stages, episodes = [], [], 0
    for rollout_actions in actions:
        rollout = Rollout.empty(STEPS, NUM_ENVS, spec.observation_shape, spec.sound_samples, ())
        episodes += len(collector.collect(rollout, ReplayedActions(rollout_actions)))
        batch = rollout.transitions()
        returned.append(pipeline.rewards(batch))
        pipeline.learn(batch)
        stages.append(pipeline.reward_stage)
    envs.close()
    return returned, stages, episodes


def wrapper_rollouts(actions: list[np.ndarray]):
    envs = IntrinsicRewardVectorWrapper(
        make(GAME, NUM_ENVS, SEED, **ENV_OPTIONS),
        "aep",
        learn_every=STEPS,
        gamma=GAMMA,
        seed=SEED,
        reward_options=AEP,
    )
    envs.reset()
    returned = spy_on_rewards(envs.rewards)
    stages = []
    for rollout_actions in actions:
        for action in rollout_actions:
            envs.step(action)
        stages.append(envs.rewards.reward_stage)
    envs.close()
    steps = [zip(*returned[r * STEPS : (r + 1) * STEPS], strict=True) for r in range(len(actions))]
    return [tuple(torch.cat(parts) for parts in rollout) for rollout in steps], stages


def test_trainer_sb3_and_vector_wrapper_give_the_same_intrinsic_rewards():
    sb3 = sb3_rollouts()
    assert len(sb3.actions) == ROLLOUTS
    trainer, trainer_stages, episodes = trainer_rollouts(sb3.actions)
    wrapper, wrapper_stages = wrapper_rollouts(sb3.actions)

    # The comparison crosses the phase switch (after the first rollout) and episode ends.
    assert sb3.stages == trainer_stages == wrapper_stages == [PREDICT] * ROLLOUTS
    assert episodes == 2 * NUM_ENVS

    # SB3 and the trainer: the same batches through the same code, bit for bit.
    for rollout in range(ROLLOUTS):
        sb3_raw, sb3_normalised = sb3.returned[rollout]
        raw, normalised = trainer[rollout]
        assert torch.equal(sb3_raw, raw), rollout
        assert torch.equal(sb3_normalised, normalised), rollout
    # After the switch the statistics restarted: the first phase-2 rewards are normalised by
    # their own returns only.
    raw, normalised = trainer[1]
    assert torch.equal(normalised, IntrinsicRewardNormalizer(NUM_ENVS, GAMMA)(raw))

    # The wrapper scores step by step: phase 2's predictions are the same (its networks see 2
    # rows at a time instead of 32, which may round otherwise in the last bits). Phase 1's
    # novelty is not: its feature scale learns from each batch it scores, here every step.
    for rollout in (1, 2):
        torch.testing.assert_close(wrapper[rollout][0], trainer[rollout][0], rtol=1e-5, atol=1e-6)
    # Each step is normalised by the statistics so far, which restart at the switch.
    normalizer = IntrinsicRewardNormalizer(NUM_ENVS, GAMMA)
    for rollout, (raw, normalised) in enumerate(wrapper):
        if rollout == 1:
            normalizer = IntrinsicRewardNormalizer(NUM_ENVS, GAMMA)
        expected = torch.cat([normalizer(raw[t : t + 1]) for t in range(STEPS)])
        assert torch.equal(normalised, expected), rollout


def test_the_recorder_keeps_final_observations_and_the_sound_each_observation_came_with():
    envs = make(GAME, NUM_ENVS, SEED, max_episode_steps=3)
    recorder = TransitionRecorder()
    recorder.start(envs.reset()[0])
    steps = []
    for _ in range(3):
        following, _, terminated, truncated, info = envs.step(np.zeros(NUM_ENVS, dtype=np.int64))
        steps.append(recorder.record(np.zeros(NUM_ENVS), following, terminated, truncated, info))
    last = steps[-1]
    assert truncated.all()
    for env_index in range(NUM_ENVS):
        final = info["final_obs"][env_index]
        assert np.array_equal(last.next_observations[env_index].numpy(), final["image"])
        assert np.array_equal(last.sounds[env_index].numpy(), final["sound"])
        # The reset observation the step returned is where the envs stand now, heard silent.
        assert not np.array_equal(recorder.observation["image"][env_index], final["image"])
        assert not recorder.observation["sound"][env_index].any()
    # Each step's observation is the previous step's next one, with the clip it arrived with.
    assert torch.equal(steps[1].observations, steps[0].next_observations)
    assert torch.equal(steps[1].observation_sounds, steps[0].sounds)
    assert not steps[0].observation_sounds.any()
    envs.close()


class ScoringClicks(gym.Env):
    """Every step scores 3 and clicks as loud as the action; episodes never end."""

    metadata = {"sound_sample_rate": 8000, "render_modes": []}
    observation_space = spaces.Dict(
        image=spaces.Box(0, 255, (84, 84), np.uint8),
        sound=spaces.Box(-1.0, 1.0, (64,), np.float32),
    )
    action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return {"image": np.zeros((84, 84), np.uint8), "sound": np.zeros(64, np.float32)}, {}

    def step(self, action):
        image = self.np_random.integers(0, 255, (84, 84), dtype=np.uint8)
        sound = np.full(64, 0.3 * int(action), np.float32)
        return {"image": image, "sound": sound}, 3.0, False, False, {}


gym.register("ScoringClicks-v0", entry_point=ScoringClicks)


@pytest.mark.parametrize("extrinsic", [True, False])
def test_sb3_optimises_the_clipped_extrinsic_plus_the_intrinsic_reward_or_the_intrinsic_alone(
    extrinsic,
):
    class KeepingRewards(IntrinsicRewardCallback):
        def _on_rollout_end(self) -> None:
            self.extrinsic_rewards = self.model.rollout_buffer.rewards.copy()
            self.returned = spy_on_rewards(self.rewards)
            super()._on_rollout_end()

    # Episodes end on the time limit at step 10: SB3 bootstraps them with its value head.
    envs = HearingVecEnv("ScoringClicks-v0", num_envs=NUM_ENVS, seed=SEED, max_episode_steps=10)
    callback = KeepingRewards("rnd", extrinsic=extrinsic, int_coef=0.5, reward_options=RND)
    model = PPO("CnnPolicy", envs, n_steps=STEPS, batch_size=32, n_epochs=1, gamma=GAMMA)
    model.learn(STEPS * NUM_ENVS, callback=callback)
    [(_, normalised)] = callback.returned
    intrinsic = 0.5 * normalised.numpy()
    assert np.abs(intrinsic).sum() > 0
    buffer = model.rollout_buffer
    # The game's 3 per step, clipped; at the time-limit ends the value bootstraps, unclipped.
    ends = np.zeros((STEPS, NUM_ENVS), dtype=bool)
    ends[9] = True
    assert (callback.extrinsic_rewards[~ends] == 1.0).all()
    assert (callback.extrinsic_rewards[ends] != 1.0).all()
    if extrinsic:
        expected = callback.extrinsic_rewards + intrinsic
        np.testing.assert_allclose(buffer.rewards, expected, rtol=1e-6)
    else:
        np.testing.assert_array_equal(buffer.rewards, intrinsic)
        assert not buffer.episode_starts.any()  # non-episodic intrinsic returns


@pytest.mark.parametrize("extrinsic", [True, False])
def test_the_vector_wrapper_returns_the_clipped_extrinsic_plus_the_intrinsic_or_it_alone(
    extrinsic,
):
    envs = IntrinsicRewardVectorWrapper(
        make("ScoringClicks-v0", NUM_ENVS, SEED),
        "rnd",
        learn_every=STEPS,
        int_coef=0.5,
        extrinsic=extrinsic,
        reward_options=RND,
    )
    envs.reset()
    for _ in range(4):
        _, reward, _, _, info = envs.step(envs.action_space.sample())
        intrinsic = 0.5 * info["intrinsic_reward"]
        assert np.abs(intrinsic).sum() > 0
        np.testing.assert_allclose(reward, intrinsic + 1.0 if extrinsic else intrinsic, rtol=1e-6)
    envs.close()


def test_the_integrations_take_the_deprecated_opposite_flag_with_a_warning():
    with pytest.warns(DeprecationWarning, match="pass extrinsic=True"):
        assert IntrinsicRewardCallback("rnd", intrinsic_only=False).extrinsic
    with pytest.warns(DeprecationWarning, match="pass extrinsic=False"):
        envs = IntrinsicRewardVectorWrapper(
            make("ScoringClicks-v0", NUM_ENVS, SEED), "rnd", intrinsic_only=True
        )
    assert not envs.extrinsic
    envs.close()
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="contradicts"):
        IntrinsicRewardCallback("rnd", extrinsic=True, intrinsic_only=True)


def test_a_pipeline_refuses_the_state_of_another_method():
    spec = EnvSpec((4, 84, 84), 3, 64, 8000)
    rnd, icm = (
        IntrinsicRewardPipeline(make_reward(name, spec, "cpu", feature_dim=32), NUM_ENVS, GAMMA)
        for name in ("rnd", "icm")
    )
    state = rnd.state_dict()
    with pytest.raises(ValueError, match="of method 'rnd', not 'icm'"):
        icm.load_state_dict(state)
    rnd.load_state_dict({key: value for key, value in state.items() if key != "method"})


def test_extrinsic_rewards_are_clipped_alike_in_torch_and_numpy():
    rewards = [-5.0, -0.5, 0.0, 0.25, 10.0]
    expected = [-1.0, -0.5, 0.0, 0.25, 1.0]
    assert clip_extrinsic(torch.tensor(rewards)).tolist() == expected
    assert clip_extrinsic(np.array(rewards)).tolist() == expected

    # Bootstraps are values, not rewards: added unclipped, and dropped with the extrinsic reward.
    intrinsic, bootstraps = np.full(5, 0.5), np.array([0.0, 0.0, 0.0, 0.0, 3.0])
    mixed = combine(intrinsic, np.array(rewards), True, 2.0, bootstraps)
    assert mixed.tolist() == [0.0, 0.5, 1.0, 1.25, 5.0]
    assert combine(torch.tensor(intrinsic), torch.tensor(rewards), True, 2.0).tolist()[-1] == 2.0
    assert combine(intrinsic, np.array(rewards), False, 2.0, bootstraps).tolist() == [1.0] * 5
