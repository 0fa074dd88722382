"""The guide's complete example reward (docs/own-reward.md) trains end to end, and a reward of
one's own that nothing registers trains by its ``package.module:Class`` name: through the
command line (train, resume, report) and through a sweep on Ray workers."""

from __future__ import annotations

import importlib.util
import json
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from rollouts import tiny_config, train

from noisy_agents.cli import main
from noisy_agents.rewards import REWARDS
from noisy_agents.runs import RunDirectory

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


# ------------------------------------------------ a reward named package.module:Class
OWN_MODULE = "own_reward"
OWN_METHOD = f"{OWN_MODULE}:Loudness"
#: A user's module: a reward registered nowhere, and things that are not rewards.
OWN_SOURCE = textwrap.dedent(
    """
    from dataclasses import dataclass

    import torch

    from noisy_agents.rewards import IntrinsicReward
    from noisy_agents.intrinsic.options import RewardOptions, option


    @dataclass(frozen=True)
    class LoudnessOptions(RewardOptions):
        scale: float = option(1.0, "reward per unit of the clip's mean square")


    class Loudness(IntrinsicReward):
        \"\"\"Reward: how loud each step's clip is; counts its updates.\"\"\"

        Options = LoudnessOptions
        uses_sound = True

        def __init__(self, spec, device, seed=0, **options):
            super().__init__(spec, device, seed, **options)
            self.updates = 0

        def compute(self, batch):
            return self.options.scale * batch.sounds.square().mean(1).float()

        def update(self, batch):
            self.updates += 1
            return {"updates": float(self.updates)}

        def state_dict(self):
            return {"updates": self.updates}

        def load_state_dict(self, state):
            self.updates = state["updates"]


    class Unfinished(IntrinsicReward):
        def compute(self, batch):
            return torch.zeros(len(batch))


    def helper():
        pass
    """
)
#: The smallest real runs: two updates of 64 steps on Pong.
TINY_FLAGS = ["--env", "Pong", "--steps", "128", "--num-envs", "2", "--rollout-steps", "32"]
TINY_FLAGS += ["--update-epochs", "1", "--vectorization", "sync", "--torch-threads", "1"]
TINY_TRAIN = {"steps": 128, "num_envs": 2, "rollout_steps": 32, "update_epochs": 1}


@pytest.fixture
def own_reward(tmp_path, monkeypatch) -> Path:
    """The directory holding ``own_reward.py``, on no import path yet; the import path and the
    imported module are restored after the test."""
    directory = tmp_path / "project"
    directory.mkdir()
    (directory / f"{OWN_MODULE}.py").write_text(OWN_SOURCE)
    monkeypatch.setattr(sys, "path", list(sys.path))
    yield directory
    sys.modules.pop(OWN_MODULE, None)


@pytest.mark.slow
def test_own_reward_by_module_and_class_name_trains_resumes_and_reports(
    own_reward, tmp_path, monkeypatch, capsys, error_line
):
    """``--method own_reward:Loudness`` from the directory that holds it, as the console script
    runs it (the working directory on no import path); config.json records the name."""
    monkeypatch.chdir(own_reward)
    run_dir = tmp_path / "runs" / "own"
    flags = [*TINY_FLAGS, "--method", OWN_METHOD, "--reward-option", "scale=2.0"]
    assert main(["train", *flags, "--no-progress", "--run-dir", str(run_dir)]) == 0
    config = json.loads((run_dir / "config.json").read_text())
    assert config["method"] == OWN_METHOD and config["reward_options"] == {"scale": 2.0}
    rows = RunDirectory(run_dir).metrics_log().rows()
    assert [float(row["reward/updates"]) for row in rows] == [1.0, 2.0]
    assert main(["resume", str(run_dir), "--no-progress"]) == 0  # builds it from config.json
    assert "already finished (128 steps)" in capsys.readouterr().out

    # Elsewhere, the module does not import: resume says so in one line, report needs no method.
    monkeypatch.chdir(tmp_path)
    sys.modules.pop(OWN_MODULE)
    sys.path.remove(str(own_reward))
    assert main(["resume", str(run_dir), "--no-progress"]) == 2
    assert f"no module '{OWN_MODULE}' to import; run from the directory" in error_line()
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "report.md")]) == 0
    assert f"| {OWN_METHOD} |" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize(
    ("method", "message"),
    [
        (f"{OWN_MODULE}:Nope", "has no 'Nope'; its IntrinsicReward classes: Loudness, Unfinished"),
        (f"{OWN_MODULE}:helper", "helper is a function, not a subclass of"),
        (f"{OWN_MODULE}:LoudnessOptions", "LoudnessOptions is a class, not a subclass of"),
        (f"{OWN_MODULE}:Unfinished", "Unfinished does not implement load_state_dict, state_dict"),
        ("not_a_module:Loudness", "no module 'not_a_module' to import"),
        (f"./{OWN_MODULE}.py:Loudness", "neither a registered method nor package.module:Class"),
    ],
)
def test_a_bad_module_and_class_name_is_one_error_line(
    method, message, own_reward, tmp_path, monkeypatch, capsys, error_line
):
    monkeypatch.chdir(own_reward)
    assert main(["train", "--method", method, "--run-dir", str(tmp_path / "never")]) == 2
    assert message in error_line()
    assert not (tmp_path / "never").exists()


@pytest.mark.slow
def test_own_reward_by_module_and_class_name_trains_on_ray_workers(
    own_reward, tmp_path, monkeypatch, capsys
):
    """A sweep file names the reward; the driver imports it from its import path (as PYTHONPATH
    would give it) and not from its working directory, which Ray shares with its workers
    anyway: the workers import it from where the driver found it."""
    monkeypatch.syspath_prepend(str(own_reward))
    document = {
        "version": 1,
        "name": "own",
        "envs": ["Pong"],
        "methods": [OWN_METHOD],
        "train": {**TINY_TRAIN, "env_options": {"max_episode_steps": 16}},
        "methods_train": {OWN_METHOD: {"reward_options": {"scale": 3.0}}},
    }
    sweep_file = tmp_path / "own.yaml"
    sweep_file.write_text(yaml.safe_dump(document))
    out = tmp_path / "sweeps" / "own"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--max-parallel", "1"]) == 0
    run = RunDirectory(out / "Pong" / f"{OWN_MODULE}-Loudness" / "seed0")
    assert run.finished_steps() == 128
    assert run.config().method == OWN_METHOD and run.config().reward_options == {"scale": 3.0}
    assert [float(row["reward/updates"]) for row in run.metrics_log().rows()] == [1.0, 2.0]
    assert main(["report", str(out), "--out", str(tmp_path / "report.md")]) == 0
    assert f"| {OWN_METHOD} |" in (tmp_path / "report.md").read_text()
