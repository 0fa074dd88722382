"""Sweeps on a real multi-node Ray cluster: a head and a second raylet on this machine (Ray's
own cluster utilities start real processes), runs placed on both, a node lost mid-run, and a
driver killed and started again."""

from __future__ import annotations

import csv
import fcntl
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from ray.cluster_utils import Cluster

from noisy_agents.config import TrainConfig
from noisy_agents.experiments import load_sweep
from noisy_agents.experiments.sweep import ATTEMPTS_FILE, run_sweep, train_run
from noisy_agents.runs import DONE_MARKER, LOCK_FILE, RunDirectory

pytestmark = pytest.mark.slow

#: Pong, two envs, 64 steps an update: a few seconds a run on a loaded 2-core machine.
TRAIN = {"num_envs": 2, "rollout_steps": 32, "update_epochs": 1, "checkpoint_every": 1}


@pytest.fixture(scope="module")
def cluster():
    """A head node and one worker node, one CPU each; torn down by the test module."""
    nodes = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    nodes.worker = nodes.add_node(num_cpus=1)
    yield nodes
    nodes.shutdown()


def sweep_file(path: Path, steps: int, seeds: int = 2) -> Path:
    document = {
        "version": 1,
        "name": "cluster",
        "envs": ["Pong"],
        "methods": ["ppo"],
        "num_seeds": seeds,
        "train": {**TRAIN, "steps": steps},
    }
    path.write_text(yaml.safe_dump(document))
    return path


def rows(path: Path) -> list[dict[str, str]]:
    """A CSV log's rows without its timings."""
    with open(path) as log:
        return [{k: v for k, v in row.items() if k != "sps"} for row in csv.DictReader(log)]


def start_sweep(file: Path, out: Path, address: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "noisy_agents", "sweep", str(file), "--out", str(out)]
    return subprocess.Popen(
        [*command, "--address", address],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.1)


def node_of(run_dir: Path) -> str | None:
    try:
        return json.loads((run_dir / "provenance.json").read_text())["ray_node_id"]
    except (OSError, ValueError, KeyError):
        return None


def updates_logged(run_dir: Path) -> list[int]:
    return [int(row["update"]) for row in rows(run_dir / "metrics.csv")]


def test_a_sweep_on_two_nodes_uses_both_and_equals_a_local_sweep(cluster, tmp_path):
    sweep = load_sweep(str(sweep_file(tmp_path / "s.yaml", steps=256)))
    on_cluster = run_sweep(sweep, tmp_path / "cluster", address=cluster.address)
    local = run_sweep(sweep, tmp_path / "local", max_parallel=2)
    assert {r.status for r in on_cluster.results} == {r.status for r in local.results} == {"done"}
    names = [spec.name for spec in sweep.runs]
    nodes = {node_of(tmp_path / "cluster" / name) for name in names}
    assert nodes == {cluster.head_node.node_id, cluster.worker.node_id}
    for name in names:
        for log in ("metrics.csv", "episodes.csv"):
            assert rows(tmp_path / "cluster" / name / log) == rows(tmp_path / "local" / name / log)


def test_a_lost_node_costs_no_human_step(cluster, tmp_path):
    """SIGKILL the worker node (its raylet and workers) while it trains: Ray runs its task again
    on the head, which resumes the run from its checkpoint, exactly (Atari replays), and the
    sweep ends with every run done, no update lost or logged twice."""
    file = sweep_file(tmp_path / "s.yaml", steps=64 * 24)
    out = tmp_path / "out"
    driver = start_sweep(file, out, cluster.address)
    runs = [out / "Pong" / "ppo" / f"seed{seed}" for seed in (0, 1)]

    def worker_run_checkpointed() -> bool:
        on_worker = [r for r in runs if node_of(r) == cluster.worker.node_id]
        return bool(on_worker) and len(updates_logged(on_worker[0])) >= 3

    wait_for(worker_run_checkpointed, 180, "a run on the worker node to checkpoint")
    (killed,) = [r for r in runs if node_of(r) == cluster.worker.node_id]
    killed_at = len(updates_logged(killed))
    cluster.remove_node(cluster.worker, allow_graceful=False)
    output, _ = driver.communicate(timeout=300)
    assert driver.returncode == 0, output
    assert all((run / DONE_MARKER).exists() for run in runs)

    attempts = [json.loads(line) for line in (killed / ATTEMPTS_FILE).read_text().splitlines()]
    starts = [a for a in attempts if "started" in a]
    assert len(starts) == 2 and starts[1]["retry_of"] == 1
    assert starts[1]["ray_node_id"] == cluster.head_node.node_id
    assert "ended without finishing" in starts[1]["cause"]
    (resume,) = RunDirectory(killed).provenance()["resumes"]
    assert resume["exact"] and resume["ray_node_id"] == cluster.head_node.node_id
    # The retry went on from the last checkpoint, at least where the run was seen before the
    # kill (metrics.csv gets an update's row just before its checkpoint; the node takes a
    # moment to die, in which the run may train on).
    assert starts[1]["from_update"] == resume["update"] >= killed_at - 1
    assert updates_logged(killed) == list(range(1, 25))

    # The killed run is the run an unkilled one is: the same logs, timings aside.
    config = load_sweep(str(file)).runs[runs.index(killed)].config
    config.torch_threads = 1  # as the sweep's tasks (--cpus-per-run 1): the same float sums
    reference = tmp_path / "reference"
    assert train_run("reference", config, reference).status == "done"
    for log in ("metrics.csv", "episodes.csv"):
        assert rows(killed / log) == rows(reference / log)


def lock_is_free(run_dir: Path) -> bool:
    """No process holds the run directory (a dead driver's workers have exited)."""
    if not (run_dir / LOCK_FILE).exists():
        return True
    with open(run_dir / LOCK_FILE, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        fcntl.flock(handle, fcntl.LOCK_UN)
    return True


def test_a_killed_driver_starts_again_without_redoing_finished_runs(cluster, tmp_path):
    file = sweep_file(tmp_path / "s.yaml", steps=64 * 12)
    out = tmp_path / "out"
    first, second = (out / "Pong" / "ppo" / f"seed{seed}" for seed in (0, 1))
    driver = start_sweep(file, out, cluster.address)
    # One CPU is left on the cluster: the runs go one after the other.
    wait_for(lambda: (first / DONE_MARKER).exists(), 180, "the first run to finish")
    finished = (first / "metrics.csv").read_bytes()
    driver.send_signal(signal.SIGKILL)
    driver.wait(timeout=30)
    wait_for(lambda: lock_is_free(second), 60, "the killed driver's workers to exit")

    again = start_sweep(file, out, cluster.address)
    output, _ = again.communicate(timeout=300)
    assert again.returncode == 0, output
    assert "1 finished before, 1 to train" in output
    assert (first / "metrics.csv").read_bytes() == finished  # not trained again
    assert (second / DONE_MARKER).exists()
    assert updates_logged(second) == list(range(1, 13))
    assert TrainConfig.load(second / "config.json").seed == 1
