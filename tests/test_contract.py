"""The protocol every registered intrinsic reward keeps (intrinsic/protocol.py), checked on a tiny
batch of real Pong steps, and the Gymnasium ids of the package's envs (envs/registration.py).

Fast: every method at small option values, a 32-step batch, no training loop."""

from __future__ import annotations

import dataclasses
import io
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from rollouts import TINY_AEP

from noisy_agents.envs import DOOM_SCENARIOS, PAPER_GAMES, make_single_env, resolve_env_name
from noisy_agents.envs.registration import ENTRY_POINT, registered_names
from noisy_agents.intrinsic.pipeline import require_policy_learning
from noisy_agents.rewards import REWARDS, EnvSpec, Transitions, make_reward, random_transitions

#: Small values for every option that sizes a method's models or budgets; each method takes the
#: ones it has. ``init_steps`` is one batch (below), so a warm-up is one rollout.
TINY_OPTIONS = {
    **TINY_AEP,
    "feature_dim": 32,
    "init_steps": 32,
    "epochs": 1,
    "minibatches": 2,
    "ensemble_size": 2,
}
#: More rollouts than any tiny warm-up or random phase takes.
MAX_ROLLOUTS = 8
METHODS = sorted(REWARDS)

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def pong() -> tuple[Transitions, EnvSpec]:
    batch, spec = random_transitions("Pong", steps=16, seed=0, num_envs=2)
    assert len(batch) == 32 and batch.sounds.abs().max() > 0  # the ball is heard
    return batch, spec


def copy_of(batch: Transitions) -> Transitions:
    """The batch with its own tensors and no cached results, as a new rollout would be."""
    tensors = {
        f.name: getattr(batch, f.name).clone()
        for f in dataclasses.fields(batch)
        if isinstance(getattr(batch, f.name), torch.Tensor)
    }
    return dataclasses.replace(batch, **tensors, derived={}, _frames={})


def tiny(name: str, **overrides) -> dict:
    defaults = REWARDS[name].Options.defaults()
    return {k: v for k, v in {**TINY_OPTIONS, **overrides}.items() if k in defaults}


def rollout(module, batch: Transitions) -> tuple[torch.Tensor, dict[str, float]]:
    """One rollout as every loop feeds it: rewards first, then training on the same batch."""
    rewards = module.compute(batch)
    return rewards, module.update(batch)


def assert_finite_floats(metrics: dict) -> None:
    for key, value in metrics.items():
        assert isinstance(key, str)
        assert type(value) is float, f"{key} is {type(value).__name__}, not float"
        assert math.isfinite(value), f"{key} = {value}"


@pytest.mark.parametrize("name", METHODS)
def test_rewards_and_metrics_in_every_phase(name, pong):
    batch, spec = pong
    module = make_reward(name, spec, "cpu", seed=0, **tiny(name))
    for _ in range(4):  # past every tiny warm-up and AEP's phase 1 (64 steps)
        rewards, metrics = rollout(module, copy_of(batch))
        assert rewards.shape == (len(batch),)
        assert rewards.dtype == torch.float32
        assert rewards.device.type == "cpu"
        assert torch.isfinite(rewards).all()
        assert_finite_floats(metrics)
        assert_finite_floats(module.metrics())
        assert isinstance(module.reward_stage, int)


@pytest.mark.parametrize("name", METHODS)
def test_state_dict_round_trip_continues_the_same(name, pong):
    batch, spec = pong
    options = tiny(name)
    trained = make_reward(name, spec, "cpu", seed=0, **options)
    for _ in range(3):
        rollout(trained, copy_of(batch))
    buffer = io.BytesIO()
    torch.save(trained.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)  # what a checkpoint must allow

    restored = make_reward(name, spec, "cpu", seed=0, **options)
    before = restored.compute(copy_of(batch))  # and its state, which loading must replace
    restored.load_state_dict(state)

    expected, expected_metrics = rollout(trained, copy_of(batch))
    got, got_metrics = rollout(restored, copy_of(batch))
    if expected.any():  # else a module that learns nothing: nothing to tell apart
        assert not torch.allclose(before, expected), "a fresh module scores like a trained one"
    torch.testing.assert_close(got, expected)
    assert got_metrics.keys() == expected_metrics.keys()
    for key, value in expected_metrics.items():
        assert got_metrics[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key
    assert restored.warming_up == trained.warming_up
    assert restored.acting_randomly == trained.acting_randomly
    assert restored.reward_stage == trained.reward_stage
    # The next rollout too: the optimiser and generators came back with the weights.
    torch.testing.assert_close(restored.compute(copy_of(batch)), trained.compute(copy_of(batch)))


@pytest.mark.parametrize("name", METHODS)
def test_warm_up_lasts_the_declared_budget(name, pong):
    """A module asks for random-action warm-up rollouts exactly when it has an ``init_steps``
    budget, and for as many rollouts as that budget takes (two batches here)."""
    batch, spec = pong
    module = make_reward(name, spec, "cpu", seed=0, **tiny(name, init_steps=2 * len(batch)))
    rollouts = 0
    while module.warming_up and rollouts < MAX_ROLLOUTS:
        rollout(module, copy_of(batch))  # as IntrinsicRewardPipeline.warm_up feeds it
        rollouts += 1
    expected = 2 if "init_steps" in REWARDS[name].Options.defaults() else 0
    assert rollouts == expected
    assert not module.warming_up
    rollout(module, copy_of(batch))
    assert not module.warming_up, "asked for a warm-up again after it ended"


@pytest.mark.parametrize("name", METHODS)
def test_acting_randomly_ends_unless_the_policy_never_learns(name, pong):
    batch, spec = pong
    module = make_reward(name, spec, "cpu", seed=0, **tiny(name))
    acting = []
    for _ in range(MAX_ROLLOUTS):
        acting.append(module.acting_randomly)
        if module.acting_randomly:
            with pytest.raises(ValueError, match="acts at random"):
                require_policy_learning(module, "this loop")
        else:
            require_policy_learning(module, "this loop")
        rollout(module, copy_of(batch))
    if not REWARDS[name].trains_policy:
        assert all(acting)
    else:
        assert not acting[-1], f"still acting at random after {MAX_ROLLOUTS} rollouts"
        # A random phase comes first and, once over, stays over.
        assert acting == sorted(acting, reverse=True)
    if name == "aep-random-collection":
        assert acting[:3] == [True, True, False]  # collect_steps 64: two batches of 32


# ------------------------------------------------------------------ Gymnasium ids


@pytest.mark.parametrize(("env_id", "name"), [("Billiard-v0", "Billiard"), ("Pong-v0", "Pong")])
def test_gymnasium_ids_make_the_packages_envs(env_id, name):
    env = gym.make(f"noisy_agents/{env_id}")
    try:
        observation, _ = env.reset(seed=0)
        assert observation["image"].shape == (4, 84, 84)
        assert observation["image"].dtype == np.uint8
        assert observation["sound"].dtype == np.float32 and observation["sound"].ndim == 1
        observation, *_ = env.step(env.action_space.sample())
        assert observation in env.observation_space
        assert np.abs(observation["sound"]).max() <= 1.0
        package = make_single_env(name)
        assert EnvSpec.of(env) == EnvSpec.of(package)
        package.close()
    finally:
        env.close()


def test_every_game_and_scenario_has_an_id():
    names = registered_names()
    assert names["noisy_agents/Billiard-v0"] == "Billiard"
    for game in PAPER_GAMES:
        assert f"noisy_agents/{game}-v0" in names
    for scenario in DOOM_SCENARIOS:
        assert names[f"noisy_agents/Doom-{scenario}-v0"] == f"Doom/{scenario}"
    for env_id, name in names.items():
        spec = gym.spec(env_id)
        assert spec.entry_point == ENTRY_POINT and spec.kwargs == {"env_name": name}
        # --env and sweep files take the ids too, as the envs they name (not wrapped twice)
        assert resolve_env_name(env_id) == resolve_env_name(name)


def test_ids_need_no_prior_import_and_leave_vizdoom_unloaded():
    script = (
        "import sys, gymnasium as gym\n"
        "env = gym.make('noisy_agents.envs:noisy_agents/Billiard-v0')\n"
        "assert env.reset(seed=0)[0]['image'].shape == (4, 84, 84)\n"
        "assert 'noisy_agents/Doom-Basic-v0' in gym.registry\n"
        "assert 'vizdoom' not in sys.modules, 'registering imported vizdoom'\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
