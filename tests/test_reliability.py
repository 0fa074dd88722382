"""Bad input is one error line before anything is created; faults lose no run and leave no
process: checkpoints, TensorBoard after resume, locks, env workers, half-written logs."""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from rollouts import StatelessReward, tiny_config, train
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from noisy_agents.agent.trainer import Trainer
from noisy_agents.atomic import replaced_directory, replaced_file
from noisy_agents.cli import main
from noisy_agents.config import TrainConfig
from noisy_agents.envs import replay
from noisy_agents.errors import UserError
from noisy_agents.recording import write_video
from noisy_agents.resolution import create_run
from noisy_agents.rewards import REWARDS, register
from noisy_agents.runs import LOCK_FILE, CsvLog, RunDirectory

SMALL = ["--env", "Pong", "--num-envs", "2", "--rollout-steps", "32", "--no-progress"]

BAD_TRAIN_INPUTS = [
    (["--seed", "-1"], "--seed must be an integer in [0, 2**32 - 1]"),
    (["--seed", str(2**32)], "--seed must be an integer in [0, 2**32 - 1]"),
    (["--learning-rate", "nan"], "--learning-rate must be a finite number"),
    (["--learning-rate", "inf"], "--learning-rate must be a finite number"),
    (["--learning-rate", "-1"], "--learning-rate must be in (0, 1]"),
    (["--torch-threads", "-1"], "--torch-threads must be an integer in [0, "),
    (["--torch-threads", "100000"], "--torch-threads must be an integer in [0, "),
    (["--run-dir", ""], "--run-dir must name a directory, got ''"),
    (["--env-option", "noop_max=-1"], "noop_max must be an integer >= 0"),
    (["--env-option", "sticky_actions=1.5"], "sticky_actions must be in [0, 1]"),
    (["--env-option", "frame_skip=0"], "frame_skip must be a positive integer"),
    (["--env-option", "max_episode_steps=0"], "max_episode_steps must be a positive integer"),
    (["--env-option", "bogus=1"], "bad option for environment"),
    (["--reward-option", "minibatches=0"], "minibatches must be a positive integer"),
    (["--reward-option", "minibatches=2.5"], "option minibatches of method 'aep' takes an integer"),
    (["--reward-option", "novelty_threshold=nan"], "must be finite"),
    (["--reward-option", "learning_rate=fast"], "option learning_rate of method 'aep' takes a"),
    (["--reward-option", "features=wave"], "features must be one of"),
    (["--reward-option", "event_count=elbow"], "event_count must be one of"),
    (["--reward-option", "max_events=1"], "max_events must be at least 2"),
    (["--reward-option", "novelty_threshold=-1"], "novelty_threshold must be positive"),
    (["--method", "rnd", "--reward-option", "predictor_proportion=2.0"], "predictor_proportion"),
    (["--method", "rnd", "--reward-option", "init_steps=0"], "init_steps must be a positive"),
    (["--method", "icm", "--reward-option", "feature_dim=0"], "feature_dim and hidden_dim"),
    (["--method", "ppo", "--reward-option", "epochs=2"], "method 'ppo' has no option epochs"),
    (["--env", "Frostbyte"], "unknown environment 'Frostbyte'"),
    (["--num-envs", "3", "--rollout-steps", "5"], "must be divisible by num_minibatches"),
]
if not torch.cuda.is_available():
    BAD_TRAIN_INPUTS.append((["--device", "cuda"], "torch sees no CUDA device"))


@pytest.mark.parametrize(("flags", "message"), BAD_TRAIN_INPUTS)
def test_bad_train_input_is_one_error_line_and_creates_nothing(
    flags, message, tmp_path, capsys, error_line
):
    run_dir = tmp_path / "run"
    assert main(["train", *SMALL, "--run-dir", str(run_dir), *flags]) == 2
    assert message in error_line()
    assert not run_dir.exists()


@pytest.fixture
def unbuildable_reward():
    """A method whose module refuses the env only when it is built, after the envs start."""

    @register("test-unbuildable")
    class UnbuildableReward(StatelessReward):
        """Refuses every env."""

        def __init__(self, spec, device, seed=0, **options):
            raise UserError("test-unbuildable refuses this env")

        def compute(self, batch):
            return torch.zeros(len(batch))

    yield "test-unbuildable"
    del REWARDS["test-unbuildable"]


def test_a_run_whose_method_fails_to_build_leaves_no_directory_worker_or_lock(
    tmp_path, error_line, unbuildable_reward
):
    run_dir = tmp_path / "run"
    flags = ["--method", unbuildable_reward, "--vectorization", "async", "--run-dir", str(run_dir)]
    assert main(["train", *SMALL, *flags]) == 2
    assert "test-unbuildable refuses this env" in error_line()
    assert not run_dir.exists()
    assert multiprocessing.active_children() == []  # the async envs' workers were closed
    # The same failure inside a directory that holds other things: only the run's files go.
    (tmp_path / "shared").mkdir()
    config = tiny_config(
        tmp_path,
        method=unbuildable_reward,
        vectorization="async",
        run_dir=str(tmp_path / "shared"),
    )
    run = create_run(config.run_dir, config)
    (run.events / "notes.txt").write_text("mine")
    with pytest.raises(UserError) as failure:  # its traceback keeps the trainer alive:
        Trainer(config, run)  # what it took is released by it, not by the garbage collector
    assert multiprocessing.active_children() == []
    run.discard()
    assert sorted(p.name for p in run.path.rglob("*")) == ["events", "notes.txt"]
    with RunDirectory(run.path).lock():  # the failed trainer let go of it
        assert failure.value


def test_run_directories_that_cannot_hold_a_run(tmp_path, capsys, error_line):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a run")
    assert main(["train", *SMALL, "--run-dir", str(a_file)]) == 2
    assert "is a file" in error_line()
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(["train", *SMALL, "--run-dir", str(other)]) == 2
    assert "other files and no run" in error_line()
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]


def test_a_failed_start_is_started_afresh_by_the_same_command(tmp_path, capsys, error_line):
    """A run killed before its first checkpoint: the same train command takes its directory."""
    run_dir = tmp_path / "run"
    config = TrainConfig(env="Pong", method="ppo", run_dir=str(run_dir))
    create_run(run_dir, config)
    (run_dir / "metrics.csv").write_text("update,global_step\n1,6")  # a partial log
    argv = ["train", *SMALL, "--method", "ppo", "--steps", "64", "--run-dir", str(run_dir)]
    assert main(argv) == 0
    rows = RunDirectory(run_dir).metrics_log().rows()
    assert [int(r["global_step"]) for r in rows] == [64]
    assert main(argv) == 2  # now it holds a run
    assert "already holds a run" in error_line()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "{dir}", "--seed", "-1"], "a seed is an integer in [0, 2**32 - 1], got -1"),
        (["record", "{dir}", "--out", "x.mp4", "--seed", str(2**32)], "a seed is an integer"),
        (["sounds", "Pong", "--seed", "-1"], "a seed is an integer in [0, 2**32 - 1]"),
        (["record", "{dir}", "--out", ""], "expected a file name, got ''"),
        (["plot", "{dir}", "--out", "{dir}"], "is a directory; name a file in it"),
        (["report", "{dir}", "--out", ""], "expected a file name, got ''"),
        (["sounds", "Pong", "--out", ""], "expected a directory name, got ''"),
        (["sweep", "smoke", "--out", "{dir}/file"], "is a file; name a directory"),
        (["bench", "--torch-threads", "100000"], "--torch-threads must be an integer in [0, "),
        (["resume", "{dir}/file"], "is a file, not a run directory"),
    ],
)
def test_bad_input_to_other_commands_is_one_error_line(argv, message, tmp_path, capsys, error_line):
    """Before: tracebacks from gymnasium or numpy (seeds), pathlib (an empty report name) or
    thread creation (a huge thread count), or files written as '.png' or into '.'."""
    (tmp_path / "file").write_text("not a run")
    before = sorted(tmp_path.iterdir())
    try:
        code = main([part.replace("{dir}", str(tmp_path)) for part in argv])
    except SystemExit as exit_:  # argparse's checks
        code = exit_.code
    assert code == 2
    assert message in error_line()
    assert sorted(tmp_path.iterdir()) == before


def test_steps_that_are_not_whole_batches_are_announced(tmp_path, capsys):
    argv = ["train", *SMALL, "--method", "ppo", "--steps", "100", "--run-dir", str(tmp_path / "r")]
    assert main(argv) == 0
    assert "the run trains 1 updates, 64 steps" in capsys.readouterr().err


def test_sweep_files_cannot_write_outside_out(tmp_path, capsys, error_line):
    for document, message in (
        ({"envs": ["../../Frostbite"], "methods": ["ppo"]}, "cannot name a directory"),
        ({"name": "../x", "envs": ["Pong"], "methods": ["ppo"]}, "cannot name a directory"),
        ({"envs": ["/tmp/Pong"], "methods": ["ppo"]}, "cannot name a directory"),
        ({"envs": ["Pong"], "methods": ["ppo"], "train": {"learning_rate": "1e-2"}}, "a number"),
        ({"envs": ["Pong"], "methods": ["ppo"], "train": {"gamma": 1.5}}, "--gamma must be in"),
        (
            {"envs": ["Pong"], "methods": ["ppo"], "train": {"env_options": {"noop_max": -3}}},
            "env_options of Pong: env option noop_max must be an integer >= 0, got -3",
        ),
    ):
        path = tmp_path / "sweep.yaml"
        path.write_text(json.dumps(document))  # JSON is YAML
        assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
        assert message in error_line()
        assert not (tmp_path / "out").exists()
    assert main(["sweep", "smoke", "--gpus-per-run", "nan", "--out", str(tmp_path / "o")]) == 2
    assert "--gpus-per-run must be a finite number" in error_line()


def test_record_out_is_a_file_path_not_an_ffmpeg_protocol(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    frames = [np.zeros((16, 16, 3), dtype=np.uint8)] * 4
    write_video("pipe:1", frames, np.zeros(800, dtype=np.float32), 8000, fps=20.0)
    assert (tmp_path / "pipe:1").stat().st_size > 0


# --------------------------------------------------------------------------- faults
@pytest.mark.slow
def test_tensorboard_after_resume_keeps_every_step_once(tmp_path):
    """Killed after update 2 was logged but with update 1's checkpoint: the resumed run logs
    update 2 again; TensorBoard must hold steps 64, 128, 192 once each (before, purge_step was
    in updates and every resume hid the history before it)."""
    config = tiny_config(tmp_path, method="ppo", steps=192, checkpoint_every=1)
    run = train(config)
    (run.checkpoints / "update_000001.pt").replace(run.latest_checkpoint)
    for name in ("update_000002.pt", "update_000003.pt"):
        (run.checkpoints / name).unlink()
    Trainer(config, RunDirectory.open(run.path), resume=True).train()
    # The directory, as TensorBoard reads it: all event files in order, purges applied.
    accumulator = EventAccumulator(str(run.tensorboard))
    accumulator.Reload()
    assert [event.step for event in accumulator.Scalars("sps")] == [64, 128, 192]


def test_periodic_checkpoints_are_pruned_to_the_newest(tmp_path):
    run = train(
        tiny_config(tmp_path, method="ppo", steps=256, checkpoint_every=1, keep_checkpoints=2)
    )
    assert [p.name for p in run.periodic_checkpoints()] == ["update_000003.pt", "update_000004.pt"]
    assert run.latest_checkpoint.exists()


def test_a_malformed_checkpoint_is_an_error_line(tmp_path, capsys, error_line):
    run = train(tiny_config(tmp_path, method="ppo", steps=64))
    for path in (run.latest_checkpoint, *run.periodic_checkpoints()):
        torch.save({"weights": torch.zeros(1)}, path)  # loadable, but not ours
    assert main(["resume", str(run.path)]) == 2
    assert "not a noisy-agents training checkpoint" in error_line()


def test_two_writers_on_one_run_directory_are_refused(tmp_path):
    config = tiny_config(tmp_path, method="ppo", steps=64)
    run = create_run(config.run_dir, config)
    held = run.lock()
    try:
        with pytest.raises(UserError, match="is being written by process"):
            Trainer(config, run)
        run.discard()  # what train does when its trainer fails: not to another process's run
        assert run.config_path.exists() and (run.path / LOCK_FILE).exists()
        with pytest.raises(UserError, match="is being written by process"):
            create_run(config.run_dir, config)  # a failed start being started again
    finally:
        held.close()
    Trainer(config, run).train()  # free again


def test_a_half_written_row_is_not_read(tmp_path):
    log = CsvLog(Path(tmp_path) / "metrics.csv", ("update", "global_step", "sps"))
    log.create()
    log.append({"update": 1, "global_step": 64, "sps": 100.0})
    with log.path.open("a") as handle:
        handle.write("2,12")  # a writer killed mid-row
    assert [row["update"] for row in log.rows()] == ["1"]


def resumed_copy(run: RunDirectory, update: int, path: Path) -> RunDirectory:
    """A copy of ``run`` as a SIGKILL right after update ``update``'s checkpoint leaves it: the
    logs and TensorBoard files of the later updates stay (the resume must drop them)."""
    shutil.copytree(run.path, path)
    copy = RunDirectory.open(path)
    (copy.checkpoints / f"update_{update:06d}.pt").replace(copy.latest_checkpoint)
    for checkpoint in copy.periodic_checkpoints():
        if int(checkpoint.stem.split("_")[1]) > update:
            checkpoint.unlink()
    return copy


def assert_identical(a, b, where: str) -> None:
    """``a == b`` through dicts, lists and tensors (same dtype, shape and bits)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_identical(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{where}[{index}]")
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b), where
    else:
        assert a == b or (a != a and b != b), where  # NaN equals NaN here


def assert_same_run(first: RunDirectory, second: RunDirectory) -> None:
    """Same weights, reward module, metrics (timings aside) and episodes, bit for bit."""
    a, b = (torch.load(r.latest_checkpoint, weights_only=True) for r in (first, second))
    for key in ("policy", "optimizer", "reward", "normalizer", "envs", "rng"):
        assert_identical(a[key], b[key], key)
    untimed = [{k: v for k, v in row.items() if k != "sps"} for row in first.metrics_log().rows()]
    assert untimed == [
        {k: v for k, v in row.items() if k != "sps"} for row in second.metrics_log().rows()
    ]
    assert first.episodes_log().rows() == second.episodes_log().rows()


@pytest.mark.parametrize(
    ("env", "method", "resume_at", "overrides"),
    [
        # Two shards: the records travel through the worker. Segments of 50 steps and 30-step
        # episodes: at update 2 (64 steps per env) the envs are 4 steps into their second
        # segment, AEP in its phase 2.
        ("Frostbite", "aep", 2, {"torch_threads": 2, "env_options": {"max_episode_steps": 30}}),
        # Billiard's PyBullet world, and impact sounds still ringing at the checkpoint; RND's
        # random warm-up before step 0.
        (
            "Billiard",
            "rnd",
            1,
            {
                "vectorization": "sync",
                "env_options": {"max_episode_steps": 40},
                "reward_options": {"init_steps": 64, "feature_dim": 32, "hidden_dim": 32},
            },
        ),
    ],
    ids=["atari-aep", "billiard-rnd"],
)
def test_a_resumed_run_is_the_run_it_would_have_been(
    env, method, resume_at, overrides, tmp_path, monkeypatch
):
    monkeypatch.setattr(replay, "SEGMENT_STEPS", 50)
    config = tiny_config(
        tmp_path, env=env, method=method, steps=256, checkpoint_every=1, **overrides
    )
    straight = train(config)
    resumed = resumed_copy(straight, resume_at, tmp_path / "resumed")
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="resuming with fresh episodes")
        Trainer(replace(config, run_dir=str(resumed.path)), resumed, resume=True).train()
    assert len(straight.episodes_log().rows()) >= 4  # episodes ended before and after update 1
    assert_same_run(straight, resumed)
    (resume,) = resumed.provenance()["resumes"]
    assert resume["exact"] and resume["reason"] is None
    assert resume["cpu"] == resumed.provenance()["cpu"]  # this machine's, as at the start
    assert (resume["update"], resume["global_step"]) == (resume_at, resume_at * 64)


def flip_first_action(state: dict) -> None:
    history = state["envs"]["records"][1]["history"]
    history[0] = 1 - history[0]


@pytest.mark.parametrize(
    ("tamper", "reason"),
    [
        (flip_first_action, r"env\(s\) 1 replayed to other observations"),
        (
            lambda state: state["envs"]["records"][0]["history"].append(999),
            "the checkpoint.s env records are malformed",
        ),
        (
            lambda state: state["envs"].update(records="all of them"),
            "the checkpoint.s env records are malformed",
        ),
        (lambda state: state.pop("envs"), "the checkpoint predates replay records"),
    ],
    ids=["another-action", "no-such-action", "not-a-list", "older-checkpoint"],
)
def test_envs_that_cannot_replay_resume_with_fresh_episodes(tamper, reason, tmp_path):
    """A replay that arrives elsewhere is not trusted, a malformed record is not played, and a
    checkpoint from before replay records still resumes: each says why, then plays fresh
    episodes."""
    config = tiny_config(tmp_path, method="ppo", steps=128, checkpoint_every=1)
    run = train(config)
    state = torch.load(run.checkpoints / "update_000001.pt", weights_only=True)
    tamper(state)
    torch.save(state, run.latest_checkpoint)
    with pytest.warns(UserWarning, match=rf"resuming with fresh episodes \({reason}"):
        Trainer(config, RunDirectory.open(run.path), resume=True).train()
    assert [int(row["update"]) for row in run.metrics_log().rows()] == [1, 2]
    (resume,) = run.provenance()["resumes"]  # the report lists the run as resumed inexactly
    assert not resume["exact"] and re.match(reason, resume["reason"])


@pytest.mark.slow
def test_a_full_disk_is_one_error_line_and_leaves_a_run_that_restarts(tmp_path):
    # RLIMIT_FSIZE makes every write past the limit fail, as on a full disk (EFBIG for ENOSPC):
    # the run's config and logs fit, its first checkpoint (~20 MB with Adam's state) does not.
    limit = 8_000_000

    def small_disk() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    run_dir = tmp_path / "run"
    argv = [*SMALL, "--method", "ppo", "--steps", "128", "--torch-threads", "1"]
    command = [sys.executable, "-m", "noisy_agents", "train", *argv, "--run-dir", str(run_dir)]
    full = subprocess.run(command, preexec_fn=small_disk, capture_output=True, text=True)
    assert full.returncode == 2, full.stderr
    last = full.stderr.strip().splitlines()[-1]
    assert last.startswith("error: cannot write a checkpoint") and "File too large" in last
    assert "Traceback" not in full.stderr
    assert not list((run_dir / "checkpoints").iterdir()), "no half-written checkpoint is left"
    # The same command, with room on the disk, trains the run from its start.
    assert subprocess.run(command, capture_output=True).returncode == 0
    assert [int(r["update"]) for r in RunDirectory.open(run_dir).metrics_log().rows()] == [1, 2]


# ------------------------------------------------------------------- a run's files are sacred
def exit_code(argv: list[str]) -> int:
    """The command's exit status, argparse's own checks (which exit from the parser) included."""
    try:
        return main(argv)
    except SystemExit as exit_:
        return int(exit_.code)


@pytest.mark.slow
def test_no_output_option_writes_into_a_run_directory(tmp_path, error_line):
    """Every output flag refuses a path that is one of a run's files or lies in its directory,
    with one error line, before anything is written; the run's files stay as they were."""
    run = train(tiny_config(tmp_path / "run", method="ppo", steps=64))
    before = {path: path.read_bytes() for path in run.path.rglob("*") if path.is_file()}
    commands = [
        ["report", str(run.path), "--out", str(run.path / "metrics.csv")],
        ["report", str(run.path), "--out", str(run.path / "report.md")],
        ["report", str(run.path), "--html", str(run.path / "site")],
        ["plot", str(run.path), "--out", str(run.path / "events" / "curves.png")],
        ["record", str(run.path), "--out", str(run.path / "config.json")],
        ["sounds", "Pong", "--out", str(run.path / "sounds")],
        ["sweep", "smoke", "--out", str(run.path)],
    ]
    for command in commands:
        assert exit_code(command) == 2, command
        assert f"lies in the run directory {run.path.resolve()}" in error_line(), command
    after = {path: path.read_bytes() for path in run.path.rglob("*") if path.is_file()}
    assert after == before


def test_unusable_output_names_are_one_error_line(tmp_path, error_line):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    read_only = tmp_path / "read-only"
    read_only.mkdir()
    read_only.chmod(0o500)
    try:
        cases = [
            (["report", str(sweep), "--out", str(tmp_path / "report.png")], "name a .md file"),
            (["plot", str(sweep), "--out", str(tmp_path / "curves.jpg")], "name a .png file"),
            (["record", "--scripted", "--out", str(tmp_path / "a.gif")], "name a .mp4 file"),
            (["report", str(sweep), "--out", str(read_only / "a" / "r.md")], "permission denied"),
            (["report", str(sweep), "--html", str(read_only / "site")], "permission denied"),
        ]
        if os.geteuid() == 0:  # root writes anywhere: the permission cases cannot fail here
            cases = cases[:3]
        for command, message in cases:
            assert exit_code(command) == 2, command
            assert message in error_line(), command
    finally:
        read_only.chmod(0o700)
    assert list(tmp_path.glob("*.png")) == list(tmp_path.glob("*.gif")) == []


@pytest.mark.slow
def test_provenance_is_append_only_and_never_replaced_when_corrupt(tmp_path, capsys, error_line):
    """A resume that trains nothing writes nothing to provenance.json; a corrupt file stops a
    resume with one error line and stays as it was; the report calls it corrupt."""
    run = train(tiny_config(tmp_path / "run", method="ppo", steps=128, checkpoint_every=1))
    before = run.provenance_path.read_bytes()
    assert main(["resume", str(run.path), "--no-progress"]) == 0
    assert "already finished" in capsys.readouterr().out
    assert run.provenance_path.read_bytes() == before  # no resume entry for nothing trained

    # Stopped after update 1: a resume would train, but the file it appends to is corrupt.
    (run.checkpoints / "update_000001.pt").replace(run.latest_checkpoint)
    (run.path / "done").unlink()
    run.provenance_path.write_text('{"git_commit": "abc", "resum')
    assert main(["resume", str(run.path), "--no-progress"]) == 2
    assert "provenance.json is corrupt (JSONDecodeError" in error_line()
    assert run.provenance_path.read_text() == '{"git_commit": "abc", "resum'
    assert int(run.metrics_log().rows()[-1]["update"]) == 2  # nothing trained either

    report = tmp_path / "report.md"
    assert main(["report", str(run.path), "--out", str(report)]) == 0
    assert "a corrupt `provenance.json` in 1 run" in report.read_text()


def wait_for_rows(metrics: Path, rows: int, process: subprocess.Popen) -> None:
    """Until ``metrics`` holds ``rows`` data rows (a run that checkpointed that many updates)."""
    deadline = time.monotonic() + 180
    while not (metrics.exists() and len(metrics.read_text().splitlines()) > rows):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "timed out waiting for the run's updates"
        time.sleep(0.2)


@pytest.mark.slow
def test_sigterm_stops_train_and_sweep_with_one_line_that_says_how_to_go_on(tmp_path):
    """`kill` (SIGTERM) stops a training run and a sweep driver as Ctrl-C does: exit 143, one
    line naming the real run directory (or the sweep command), no Ray stack dump, and the
    run goes on from its checkpoint."""
    run_dir = tmp_path / "run"
    small = ["--env", "Pong", "--method", "ppo", "--num-envs", "2", "--rollout-steps", "32",
             "--torch-threads", "1", "--no-progress"]  # fmt: skip
    # Long enough to stop mid-run (16 updates), short enough that the resume trains little.
    command = [sys.executable, "-m", "noisy_agents", "train", *small, "--steps", "1024"]
    train_process = subprocess.Popen(
        [*command, "--run-dir", str(run_dir)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    wait_for_rows(run_dir / "metrics.csv", 2, train_process)
    train_process.send_signal(signal.SIGTERM)
    _, err = train_process.communicate(timeout=60)
    assert train_process.returncode == 143, err
    assert err.strip().splitlines()[-1] == (
        f"terminated (SIGTERM): 'noisy-agents resume {run_dir}' continues from the last checkpoint"
    )
    assert main(["resume", str(run_dir), "--no-progress", "--torch-threads", "1"]) == 0

    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(
        "envs: [Pong]\nmethods: [ppo]\nseeds: [0]\ntrain: {steps: 4096, num_envs: 2, "
        "rollout_steps: 32, vectorization: sync}\n"
    )
    out = tmp_path / "sweep"
    sweep = subprocess.Popen(
        [sys.executable, "-m", "noisy_agents", "sweep", str(sweep_file), "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    wait_for_rows(out / "Pong" / "ppo" / "seed0" / "metrics.csv", 2, sweep)
    sweep.send_signal(signal.SIGTERM)
    _, err = sweep.communicate(timeout=120)
    assert sweep.returncode == 143, err
    assert "*** SIGTERM received" not in err
    assert (
        err.strip()
        .splitlines()[-1]
        .startswith(
            f"terminated (SIGTERM): 'noisy-agents sweep {sweep_file} --out {out}' goes on where it "
            "stopped"
        )
    )
    assert (out / "Pong" / "ppo" / "seed0" / "checkpoints" / "latest.pt").exists()


def test_a_bool_is_never_taken_for_an_integer_nor_a_float_for_one(tmp_path, error_line):
    """One checker (`noisy_agents.checks`) for every way in: a sweep file, --env-option,
    --reward-option and a run's config.json."""
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("envs: [Pong]\nmethods: [ppo]\ntrain: {steps: 64, num_envs: yes}\n")
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out")]) == 2
    assert "--num-envs must be a positive integer, got True" in error_line()
    base = ["train", "--steps", "64", "--num-envs", "2", "--rollout-steps", "32", "--no-progress"]
    cases = [
        (
            ["--env", "Billiard", "--env-option", "num_objects=True"],
            "env option num_objects of 'Billiard' takes an integer (default 6), got True",
        ),
        (
            ["--env", "Billiard", "--env-option", "agent_speed=True"],
            "env option agent_speed of 'Billiard' takes a number (default 1.0), got True",
        ),
        (["--env", "Pong", "--env-option", "noop_max=2.0"], "noop_max of 'Pong' takes an integer"),
        (["--method", "aep", "--reward-option", "max_clusters=True"], "takes an integer"),
        (["--method", "aep", "--reward-option", "max_clusters=8.0"], "takes an integer"),
        (["--method", "aep", "--reward-option", "novelty_threshold=True"], "takes a number"),
    ]
    for flags, message in cases:
        run_dir = tmp_path / "runs" / str(len(flags) + hash(message) % 1000)
        assert main([*base, *flags, "--run-dir", str(run_dir)]) == 2, flags
        assert message in error_line(), flags
        assert not run_dir.exists(), flags
    config = TrainConfig(env="Pong", method="ppo", steps=64, num_envs=2, rollout_steps=32)
    run = create_run(tmp_path / "run", config)
    saved = json.loads(run.config_path.read_text())
    run.config_path.write_text(json.dumps({**saved, "num_envs": True}))
    assert main(["resume", str(run.path), "--no-progress"]) == 2
    assert "must be a positive integer, got True" in error_line()


def test_checks_come_before_the_first_side_effect(tmp_path, error_line, monkeypatch):
    """A first rollout larger than the whole budget, one larger than memory, and --track wandb
    without wandb, are one error line before the envs are built, and leave no directory."""
    base = ["train", "--env", "Pong", "--method", "ppo", "--no-progress"]
    run_dir = tmp_path / "run"
    argv = [*base, "--num-envs", "100000", "--steps", "2048", "--run-dir", str(run_dir)]
    assert main(argv) == 2
    assert "--steps 2,048 is less than one rollout (128 steps x 100,000 envs" in error_line()
    assert not run_dir.exists()
    argv = [*base, "--num-envs", "100000", "--steps", "12800000", "--run-dir", str(run_dir)]
    assert main(argv) == 2  # 0.9 PB of rollout
    assert re.search(
        r"a rollout of 100,000 envs x 128 steps needs [\d,.]+ GiB \(a transition of Pong takes "
        r"[\d,]+ bytes: two frame stacks and two sound clips\), more than the [\d.]+ GiB",
        error_line(),
    )
    assert not run_dir.exists()
    monkeypatch.setitem(sys.modules, "wandb", None)  # as if wandb were not installed
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None)
    argv = [*base, "--steps", "64", "--num-envs", "2", "--rollout-steps", "32", "--track", "wandb"]
    assert main([*argv, "--run-dir", str(run_dir)]) == 2
    assert "--track wandb needs the wandb package" in error_line()
    assert not run_dir.exists()


def files_under(folder: Path) -> dict[Path, bytes]:
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_an_output_is_replaced_whole_or_left_as_it_was(tmp_path):
    """A file or folder written through noisy_agents.atomic: a write that fails part-way
    leaves the old one byte for byte and nothing beside it; one that ends leaves only the new
    one, without the old folder's files."""
    report = tmp_path / "report.md"
    report.write_text("old")
    with pytest.raises(OSError), replaced_file(report) as partial:
        partial.write_text("half of the ne")
        raise OSError(28, "No space left on device")
    assert report.read_text() == "old" and sorted(tmp_path.iterdir()) == [report]
    with replaced_file(report) as partial:
        partial.write_text("new")
    assert report.read_text() == "new" and sorted(tmp_path.iterdir()) == [report]

    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("old index")
    (site / "stale.png").write_bytes(b"a run no longer reported")
    with (
        pytest.raises(KeyboardInterrupt),
        replaced_directory(site, "the site", "index.html") as new,
    ):
        (new / "index.html").write_text("new ind")
        raise KeyboardInterrupt
    assert files_under(site) == {
        Path("index.html"): b"old index",
        Path("stale.png"): b"a run no longer reported",
    }
    assert sorted(tmp_path.iterdir()) == [report, site]
    with replaced_directory(site, "the site", "index.html") as new:
        (new / "index.html").write_text("new index")
    assert files_under(site) == {Path("index.html"): b"new index"}
    assert sorted(tmp_path.iterdir()) == [report, site]


def test_a_folder_of_other_files_is_never_replaced_by_a_report_or_sound_analysis(
    tmp_path, error_line, monkeypatch
):
    """The web report and the sound analysis replace their folder whole: a folder holding
    files of another kind is refused before anything is written."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    papers = tmp_path / "papers"
    papers.mkdir()
    (papers / "draft.tex").write_text("mine")
    report = tmp_path / "report.md"
    for command in (
        ["report", str(sweep), "--out", str(report), "--html", str(papers)],
        ["sounds", "Pong", "--steps", "64", "--out", str(papers)],
    ):
        assert exit_code(command) == 2, command
        assert f"{papers} holds files but no " in error_line()
    monkeypatch.chdir(papers)  # the folder one is in, empty or not, is never swapped away
    assert exit_code(["report", str(sweep), "--html", "."]) == 2
    assert "the web report replaces its folder whole: name a folder below ., not it" in error_line()
    assert files_under(papers) == {Path("draft.tex"): b"mine"}
    assert not report.exists()


@pytest.mark.slow
def test_a_web_report_stopped_part_way_leaves_the_old_site_and_a_whole_one_drops_stale_pages(
    tmp_path,
):
    """SIGTERM while `report --html` builds: exit 143, one line, and the old site byte for
    byte with nothing beside it. Built to the end from fewer runs, the site keeps no page of
    the runs it no longer reports."""
    root = tmp_path / "runs"
    for seed in (0, 1):
        train(
            tiny_config(
                root, method="random", seed=seed, steps=64, run_dir=str(root / f"seed{seed}")
            )
        )
    site = tmp_path / "site"
    assert main(["report", str(root), "--html", str(site)]) == 0
    before = files_under(site)
    assert Path("runs/seed1/index.html") in before

    report = subprocess.Popen(
        [sys.executable, "-m", "noisy_agents", "report", str(root / "seed0"), "--html", str(site)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".site.*.partial/*")):  # the new site's first files
        assert report.poll() is None, "the site was rewritten in place, not built beside it"
        assert time.monotonic() < deadline
        time.sleep(0.005)
    report.send_signal(signal.SIGTERM)
    _, err = report.communicate(timeout=60)
    assert report.returncode == 143, err
    assert err.strip().splitlines()[-1] == "terminated (SIGTERM)"
    assert files_under(site) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs", "site"]

    assert main(["report", str(root / "seed0"), "--html", str(site)]) == 0
    assert not (site / "runs" / "seed1").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs", "site"]


def test_no_progress_prints_a_plain_line_every_interval(tmp_path, capsys, monkeypatch):
    """--no-progress draws no bar, yet says how training goes (a line a minute; every update
    here, with the interval set to zero)."""
    monkeypatch.setattr("noisy_agents.agent.sinks.PROGRESS_LINE_SECONDS", 0.0)
    argv = ["train", *SMALL, "--method", "ppo", "--steps", "192", "--torch-threads", "1"]
    assert main([*argv, "--run-dir", str(tmp_path / "run")]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("update ")]
    assert [line.split(":")[0] for line in lines] == [
        "update 1/3, 64/192 steps",
        "update 2/3, 128/192 steps",
        "update 3/3, 192/192 steps",
    ]
    assert all(re.search(r": sps=\d+ return=", line) for line in lines), lines
