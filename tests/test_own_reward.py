"""The guide's complete example reward (docs/own-reward.md) trains end to end."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from rollouts import tiny_config, train

from noisy_agents.cli import main
from noisy_agents.rewards import REWARDS

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "loudness_reward.py"


@pytest.fixture
def loudness():
    spec = importlib.util.spec_from_file_location("loudness_reward", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules["loudness_reward"] = module
    spec.loader.exec_module(module)  # registers "loudness"
    yield "loudness"
    del REWARDS["loudness"]
    del sys.modules["loudness_reward"]


def test_own_reward_trains_end_to_end(loudness, tmp_path, capsys):
    run = train(tiny_config(tmp_path, method=loudness, steps=192, reward_options={}))
    rows = run.metrics_log().rows()
    assert [int(r["update"]) for r in rows] == [1, 2, 3]
    losses = [float(r["reward/loudness_loss"]) for r in rows]
    assert all(loss >= 0 for loss in losses)
    assert main(["train", "--method", loudness, "--help-options"]) == 0
    assert "learning_rate        0.001" in capsys.readouterr().out


def test_own_reward_learns_and_its_reward_falls(loudness):
    import torch

    from noisy_agents.rewards import make_reward, random_transitions

    batch, spec = random_transitions("Frostbite", 32)
    module = make_reward(loudness, spec, torch.device("cpu"), seed=0)
    before = module.compute(batch).mean().item()
    for _ in range(30):
        module.update(batch)
    assert module.compute(batch).mean().item() < 0.5 * before
