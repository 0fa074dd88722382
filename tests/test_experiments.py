"""Experiments: sweep files and presets, skip/resume of runs, a real sweep on local Ray,
aggregation over seeds, plots and reports."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml
from matplotlib.figure import Figure

from noisy_agents.agent.sinks import TrainingLog
from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError
from noisy_agents.experiments import list_presets, load_sweep
from noisy_agents.experiments.aggregate import (
    Curve,
    curves,
    final_score,
    final_scores,
    find_run_dirs,
    load_runs,
    run_series,
    score_columns,
    whole_run_score,
    whole_run_scores,
)
from noisy_agents.experiments.claims import _separation_lines
from noisy_agents.experiments.plots import _draw, plot_runs
from noisy_agents.experiments.report import write_report
from noisy_agents.experiments.spec import preset_config, preset_files, reusable_run
from noisy_agents.experiments.statistics import probability_of_improvement, published_scores
from noisy_agents.experiments.sweep import ERROR_FILE, run_sweep, train_run
from noisy_agents.resolution import config_differences, create_run
from noisy_agents.runs import DONE_MARKER, RunDirectory

#: A run of four updates that takes a few seconds on two cores.
TINY = {"steps": 256, "num_envs": 2, "rollout_steps": 32, "update_epochs": 1}


def write_sweep(path: Path, document: dict) -> Path:
    path.write_text(yaml.safe_dump(document))
    return path


def good_document() -> dict:
    return {
        "version": 1,
        "name": "test",
        "description": "a test sweep",
        "envs": ["Pong"],
        "methods": ["ppo", "aep"],
        "num_seeds": 2,
        "train": {**TINY, "env_options": {"max_episode_steps": 16}},
        "methods_train": {"aep": {"reward_options": {"collect_steps": 64}}},
    }


# --------------------------------------------------------------------------- sweep files
def test_every_shipped_preset_loads():
    presets = dict(list_presets())
    expected = {"paper-intrinsic", "paper-hard", "paper-ablations", "paper-sound-baselines",
                "paper-billiard", "cpu-small", "smoke"}  # fmt: skip
    assert expected <= set(presets) and all(presets.values())
    for name in presets:
        sweep = load_sweep(name)
        names = [run.name for run in sweep.runs]
        assert len(names) == len(set(names)) and sweep.name == name
        assert all(run.config.run_dir is None for run in sweep.runs)
        assert yaml.safe_load(preset_files()[name].read_text())["version"] == 1
    intrinsic = load_sweep("paper-intrinsic")
    assert len(intrinsic.runs) == 20 * 5 * 3 and intrinsic.runs[0].config.steps == 10_000_000
    hard = {run.config.method: run.config for run in load_sweep("paper-hard").runs}
    assert hard["aep"].extrinsic and not hard["ppo"].extrinsic and hard["aep"].num_envs == 32
    assert load_sweep("paper-hard").metric == "max"


def test_train_presets_are_the_first_runs_of_the_sweep_presets():
    """``train --preset NAME`` takes its choices from the YAML presets, and starts from the run
    the sweep makes of NAME's first env and seed for the method."""
    from noisy_agents.cli import build_parser, config_from_args

    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--preset", "paper-atari"])  # config.py's old name
    for name in preset_files():
        assert config_from_args(parser.parse_args(["train", "--preset", name])).steps > 0
        sweep = load_sweep(name)
        assert preset_config(name) == sweep.runs[0].config
        for method in {run.config.method for run in sweep.runs}:
            first = next(run.config for run in sweep.runs if run.config.method == method)
            assert preset_config(name, method) == first
    # What the old presets of config.py held: paper-atari is paper-intrinsic's budget.
    billiard, intrinsic = preset_config("paper-billiard"), preset_config("paper-intrinsic")
    assert (billiard.env, billiard.steps, billiard.num_envs) == ("Billiard", 200_000, 8)
    assert (intrinsic.steps, intrinsic.num_envs, intrinsic.extrinsic) == (10_000_000, 8, False)
    # A method the preset does not list takes its train block alone.
    rnd = preset_config("smoke", "rnd")
    assert (rnd.method, rnd.steps, rnd.reward_options) == ("rnd", 256, {})
    with pytest.raises(UserError, match="unknown method 'curiosity'"):
        preset_config("smoke", "curiosity")
    with pytest.raises(UserError, match="no preset 'paper-atari'"):
        preset_config("paper-atari")


def test_sweep_file_expands_the_grid_with_method_overrides(tmp_path):
    sweep = load_sweep(str(write_sweep(tmp_path / "s.yaml", good_document())))
    assert [run.name for run in sweep.runs] == [
        "Pong/ppo/seed0", "Pong/ppo/seed1", "Pong/aep/seed0", "Pong/aep/seed1",
    ]  # fmt: skip
    aep = sweep.runs[2].config
    assert aep.reward_options == {"collect_steps": 64}
    assert aep.env_options == {"max_episode_steps": 16}  # merged, not replaced
    assert sweep.runs[0].config.reward_options == {} and sweep.metric == "mean"


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (lambda d: d.update(bogus=1), "bogus"),
        (lambda d: d["train"].update(stepz=10), "train.stepz"),
        (lambda d: d["train"].update(seed=3), "train.seed"),
        (lambda d: d.update(envs=["Frostbyte"]), "envs"),
        (lambda d: d.update(methods=["ppo", "curiosity"]), "methods"),
        (lambda d: d["train"].update(steps=-5), "train"),
        (lambda d: d["train"].update(learning_rate="fast"), "train"),
        (lambda d: d.update(metric="median"), "metric"),
        (lambda d: d.update(seeds=[0, 1]), "seeds"),  # both seeds and num_seeds
        (lambda d: d["methods_train"].update(rnd={}), "methods_train.rnd"),
        (lambda d: d["methods_train"]["aep"]["reward_options"].update(k=3), "methods_train.aep"),
        (lambda d: d.update(version=2), "version"),
    ],
)
def test_bad_sweep_files_name_the_file_and_key(tmp_path, change, key):
    document = good_document()
    change(document)
    path = write_sweep(tmp_path / "bad.yaml", document)
    with pytest.raises(UserError) as error:
        load_sweep(str(path))
    message = str(error.value)
    assert message.startswith(f"{path}: {key}") and "\n" not in message


def test_unreadable_sweep_files(tmp_path):
    with pytest.raises(UserError, match="no preset or file"):
        load_sweep("no-such-preset")
    (tmp_path / "broken.yaml").write_text("envs: [Pong\n")
    with pytest.raises(UserError, match="not valid YAML"):
        load_sweep(str(tmp_path / "broken.yaml"))


# ---------------------------------------------------------------- skip and resume, in-process
@pytest.mark.slow
def test_failed_run_resumes_from_its_checkpoint_then_is_skipped(tmp_path, monkeypatch):
    config = TrainConfig(env="Pong", method="ppo", torch_threads=1, **TINY)
    run_dir = tmp_path / "Pong/ppo/seed0"
    log = TrainingLog.update

    def crash_at_update_3(self, row, global_step):  # after update 3's PPO, before its checkpoint
        if row["update"] == 3:
            raise RuntimeError("simulated crash")
        log(self, row, global_step)

    monkeypatch.setattr(TrainingLog, "update", crash_at_update_3)
    failed = train_run("r", config, run_dir)
    assert failed.status == "failed" and "simulated crash" in failed.error
    assert "simulated crash" in (run_dir / ERROR_FILE).read_text()
    assert RunDirectory.open(run_dir).load_checkpoint()["update"] == 2

    monkeypatch.setattr(TrainingLog, "update", log)
    resumed = train_run("r", config, run_dir)
    assert (resumed.status, resumed.global_step) == ("done", 256)
    updates = [int(row["update"]) for row in RunDirectory(run_dir).metrics_log().rows()]
    assert updates == [1, 2, 3, 4]  # no row twice
    assert RunDirectory(run_dir).finished_steps() == 256 and not (run_dir / ERROR_FILE).exists()

    assert train_run("r", config, run_dir).status == "skipped"
    (run_dir / DONE_MARKER).unlink()  # finished by its checkpoint alone: skipped and re-marked
    assert train_run("r", config, run_dir).status == "skipped"
    assert (run_dir / DONE_MARKER).exists()

    other = train_run("r", dataclasses.replace(config, steps=512), run_dir)
    assert other.status == "failed" and "differs in: steps" in other.error


# ------------------------------------------------------------------- a real sweep on Ray
@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    """Two PPO runs, two random-policy runs and two runs that fail (a bad env option), through
    a local Ray."""
    root = tmp_path_factory.mktemp("sweep")
    document = good_document()
    document["methods"] = ["ppo", "random", "rnd"]
    document["methods_train"] = {"rnd": {"env_options": {"no_such_option": 1}}}
    sweep = load_sweep(str(write_sweep(root / "s.yaml", document)))
    summary = run_sweep(sweep, root / "out", max_parallel=2, progress_every=2.0)
    statuses = {result.name: result.status for result in summary.results}
    assert statuses == {"Pong/ppo/seed0": "done", "Pong/ppo/seed1": "done",
                        "Pong/random/seed0": "done", "Pong/random/seed1": "done",
                        "Pong/rnd/seed0": "failed", "Pong/rnd/seed1": "failed"}  # fmt: skip
    assert "no_such_option" in summary.failed[0].error
    assert "6 runs: 4 done, 0 skipped" in summary.table()
    return root / "out"


@pytest.mark.slow
def test_train_and_resume_share_the_sweeps_run_lifecycle(tmp_path, capsys):
    """A run trained by `train` is marked finished as a sweep's is (so `report --finished` finds
    it); `resume` of a failed start starts it afresh; a finished run resumes to nothing."""
    from noisy_agents.cli import main

    run_dir = tmp_path / "runs" / "pong"
    flags = ["--env", "Pong", "--method", "ppo", "--steps", "64", "--num-envs", "2"]
    flags += ["--rollout-steps", "16", "--vectorization", "sync", "--no-progress"]
    assert main(["train", *flags, "--run-dir", str(run_dir)]) == 0
    run = RunDirectory(run_dir)
    assert run.finished_steps() == 64
    assert [r.path for r in load_runs([tmp_path / "runs"], finished_only=True)] == [run_dir]
    assert main(["resume", str(run_dir), "--no-progress"]) == 0
    assert "already finished (64 steps)" in capsys.readouterr().out

    # A run that stopped before its first checkpoint: `resume` trains it from the start.
    (run_dir / DONE_MARKER).unlink()
    for checkpoint in run.checkpoints.iterdir():
        checkpoint.unlink()
    assert run.failed_start()
    assert main(["resume", str(run_dir), "--no-progress"]) == 0
    assert "starting it afresh" in capsys.readouterr().out
    assert run.finished_steps() == 64
    assert [int(row["update"]) for row in run.metrics_log().rows()] == [1, 2]


def test_sweep_on_ray_reruns_only_what_is_unfinished(sweep_dir, monkeypatch):
    import noisy_agents.experiments.sweep as sweep_module

    # The finished runs are skipped before any Ray task; here the failed ones fail again.
    document = good_document()
    document["methods"] = ["ppo"]
    del document["methods_train"]
    sweep = load_sweep(str(write_sweep(sweep_dir.parent / "again.yaml", document)))
    monkeypatch.setattr(sweep_module, "_connect", lambda *args: pytest.fail("started Ray"))
    summary = run_sweep(sweep, sweep_dir)
    assert [result.status for result in summary.results] == ["skipped", "skipped"]
    assert json.loads((sweep_dir / "sweep.json").read_text())["name"] == "test"


def test_a_sweep_reuses_another_sweeps_finished_runs_of_the_same_config(sweep_dir, monkeypatch):
    """``reuse`` reads a sibling sweep's finished run of the same config instead of training
    it; ``--methods`` trains one wave and leaves the rest; neither starts Ray here."""
    import noisy_agents.experiments.sweep as sweep_module

    monkeypatch.setattr(sweep_module, "_connect", lambda *args: pytest.fail("started Ray"))
    document = good_document()
    del document["methods_train"]
    document.update(name="wider", methods=["ppo", "aep"], reuse=[sweep_dir.name])
    sweep = load_sweep(str(write_sweep(sweep_dir.parent / "wider.yaml", document)))
    summary = run_sweep(sweep, sweep_dir.parent / "wider", methods=["ppo"])
    statuses = [(result.name, result.status) for result in summary.results]
    assert statuses == [("Pong/ppo/seed0", "reused"), ("Pong/ppo/seed1", "reused"),
                        ("Pong/aep/seed0", "left"), ("Pong/aep/seed1", "left")]  # fmt: skip
    assert "2 reused (another sweep's), 2 left (other methods)" in summary.table()
    info = json.loads((sweep_dir.parent / "wider" / "sweep.json").read_text())
    assert info["reused"] == {
        f"Pong/ppo/seed{k}": f"../{sweep_dir.name}/Pong/ppo/seed{k}" for k in (0, 1)
    }
    report = write_report(sweep_dir.parent / "wider", sweep_dir.parent / "wider.md").read_text()
    assert "2 runs in `wider/`" in report and "| ppo |" in report

    # Another config is another experiment: nothing to reuse, the run would be trained.
    document.update(name="longer", train={**document["train"], "steps": 512})
    longer = load_sweep(str(write_sweep(sweep_dir.parent / "longer.yaml", document)))
    assert reusable_run(sweep_dir.parent / "longer", longer, longer.runs[0]) is None
    with pytest.raises(UserError, match="--methods: rnd not among the sweep's methods"):
        run_sweep(longer, sweep_dir.parent / "longer", methods=["rnd"])


def test_aggregation_plots_and_report_of_real_runs(sweep_dir, tmp_path):
    runs = load_runs([sweep_dir])
    # The failed runs have no metrics.
    assert sorted((run.config.method, run.config.seed) for run in runs) == [
        ("ppo", 0), ("ppo", 1), ("random", 0), ("random", 1),
    ]  # fmt: skip
    curve = curves(runs, "return")[("Pong", "ppo")]
    assert curve.count.max() == 2 and len(curve.steps) == 4
    scores = final_scores(runs)[("Pong", "ppo")]
    assert len(scores) == 2 and all(math.isfinite(s) for s in scores)
    png = plot_runs([sweep_dir], tmp_path / "curves.png", kind="return")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5_000
    report = write_report(sweep_dir, tmp_path / "report.md").read_text()
    assert "## Pong" in report and "| ppo | " in report and "| random | " in report
    assert "](report-curves.png)" in report
    assert (tmp_path / "report-intrinsic.png").stat().st_size > 5_000
    # The trainer's provenance.json, read back: one commit for the four runs.
    commit = runs[0].provenance["git_commit"]
    assert all(run.provenance["git_commit"] == commit for run in runs)
    assert f"Provenance: all 4 runs: commit {(commit or 'unknown')[:7]}" in report
    assert "no inexact resume" in report


# --------------------------------------------------------- aggregation on handwritten logs
def handwritten_run(root: Path, env: str, method: str, seed: int, metrics: list[tuple],
                    episodes: list[tuple] = (), provenance: dict | None = None,
                    ) -> Path:  # fmt: skip
    """A run directory with the given (step, return, intrinsic) rows and (step, return[,
    counters]) episodes (counters: per-episode counts by name, as Billiard logs them), written
    through the run directory's own logs, and its ``provenance.json``."""
    path = root / env / method / f"seed{seed}"
    run = create_run(path, TrainConfig(env=env, method=method, seed=seed))
    metrics_log, episodes_log = run.metrics_log(), run.episodes_log()
    for update, (step, ret, intrinsic) in enumerate(metrics, start=1):
        metrics_log.append({"update": update, "global_step": step, "sps": 1.0,
                            "intrinsic_reward_mean": intrinsic, "extrinsic_return_mean": ret,
                            "phase": 0, "n_events": 0})  # fmt: skip
    for step, ret, *counters in episodes:
        row = {"global_step": step, "env_index": 0, "extrinsic_return": ret, "length": 10}
        episodes_log.append({**row, **(counters[0] if counters else {})})
    if provenance is not None:
        run.write_provenance(provenance)
    return path


def test_mean_and_sample_std_over_seeds_on_a_common_grid(tmp_path):
    nan = math.nan
    handwritten_run(tmp_path, "Pong", "aep", 0, [(100, nan, 5.0), (200, 2.0, 5.0), (300, 3.0, 5.0)])
    handwritten_run(tmp_path, "Pong", "aep", 1, [(100, 1.0, 1.0), (300, 5.0, 3.0)])
    handwritten_run(tmp_path, "Pong", "aep", 2, [(100, 4.0, 0.0), (200, 6.0, 0.0)])
    handwritten_run(tmp_path, "Pong", "icm", 0, [(100, 1.0, 1.0), (200, 2.0, 1.0)])
    runs = load_runs([tmp_path])
    curve = curves(runs, "return")[("Pong", "aep")]
    # Seed 1 interpolates to 3.0 at step 200; seed 0 has no return at 100, seed 2 ends at 200.
    np.testing.assert_array_equal(curve.steps, [100, 200, 300])
    np.testing.assert_array_equal(curve.count, [2, 3, 2])
    np.testing.assert_allclose(curve.mean, [2.5, 11 / 3, 4.0])
    sample_stds = [np.std(values, ddof=1) for values in ([1.0, 4.0], [2.0, 3.0, 6.0], [3.0, 5.0])]
    np.testing.assert_allclose(curve.std, sample_stds)
    intrinsic = curves(runs, "intrinsic")[("Pong", "aep")]
    np.testing.assert_allclose(intrinsic.mean, [2.0, 7 / 3, 4.0])
    assert np.isnan(curves(runs, "return")[("Pong", "icm")].std).all()  # one seed: no std


def test_end_and_whole_run_scores_and_what_billiard_is_scored_on(tmp_path):
    returns = [(10 * i, float(i)) for i in range(1, 21)]  # 20 episodes, returns 1..20
    handwritten_run(tmp_path, "Pong", "aep", 0, [(200, 1.0, 0.0)], returns)
    handwritten_run(tmp_path, "Pong", "ppo", 0, [(200, 1.0, 0.0)])  # no episode yet
    old = [(10, 0.0, {"collisions": 4}), (20, 0.0, {"collisions": 2}),
           (20, 0.0, {"collisions": 6})]  # fmt: skip
    handwritten_run(tmp_path / "old", "Billiard", "rnd", 0, [(20, 0.0, 1.0)], old)
    new = [(10 * i, 0.0, {"collisions": 9, "agent_object_contacts": i}) for i in range(1, 11)]
    handwritten_run(tmp_path / "new", "Billiard", "aep", 0, [(100, 0.0, 1.0)], new)
    runs = {run.key: run for run in load_runs([tmp_path / "Pong"])}
    assert len(find_run_dirs([tmp_path])) == 4
    assert final_score(runs[("Pong", "aep")]) == 19.5  # mean of the last 10%: 19, 20
    assert final_score(runs[("Pong", "aep")], "max") == 20.0
    assert whole_run_score(runs[("Pong", "aep")]) == 10.5  # mean over all 20 episodes
    assert math.isnan(final_score(runs[("Pong", "ppo")]))
    assert math.isnan(whole_run_scores(runs.values())[("Pong", "ppo")][0])

    (old_run,) = load_runs([tmp_path / "old"])
    assert score_columns([old_run]) == {"Billiard": "collisions"}  # made before contact kinds
    # On collisions, by steps: both episodes that ended at the last step (two envs ending
    # together), not only the one logged last.
    assert final_score(old_run) == 4.0
    steps, values = run_series(old_run, "collisions")
    # Moving average 4, 3, 4; the last of the two episodes that ended at step 20 stands.
    np.testing.assert_array_equal(steps, [10, 20])
    np.testing.assert_allclose(values, [4.0, 4.0])
    (new_run,) = load_runs([tmp_path / "new"])
    assert score_columns([new_run]) == {"Billiard": "agent_object_contacts"}
    assert final_score(new_run) == 10.0 and whole_run_score(new_run) == 5.5
    assert final_score(new_run, column="collisions") == 9.0
    assert run_series(new_run, "agent-object")[1][-1] == 5.5  # moving average of 1..10
    # One table compares like with like: a game holding both scores all its runs on collisions.
    both = load_runs([tmp_path / "old", tmp_path / "new"])
    assert score_columns(both) == {"Billiard": "collisions"}
    assert final_scores(both)[("Billiard", "aep")] == [9.0]


#: Per game and method, one score per seed: a run's last episode scores it, the nine before
#: it score half of it (so its end is the score, its whole run 0.55 times the score).
HAND_SCORES = {
    "Frostbite": {"aep": [10, 11, 12], "icm": [5, 6, 7], "random": [1, 2, 3]},
    "Pong": {"aep": [4, 5, 6], "icm": [5, 6, 7], "random": [0, 0, 0]},
    "Billiard": {"aep": [6, 7, 8], "icm": [2, 3, 4], "random": [1, 1, 1]},
}
BILLIARD_OTHERS = {"object_object_contacts": 1, "agent_cushion_contacts": 2,
                   "object_cushion_contacts": 3, "felt_contacts": 4}  # fmt: skip
PROVENANCE = {
    "package_version": "0.1.0", "git_commit": "a" * 40, "git_dirty": False, "python": "3.11.7",
    "packages": {"torch": "2.13.0", "ale-py": "0.12.1", "gymnasium": "1.2.0"},
    "cpu": "a CPU", "precision": "float32", "device": "cpu", "torch_threads": 1,
    "started": "2026-12-17T03:10:00+00:00", "warmup_steps": 0, "resumes": [],
}  # fmt: skip
INEXACT = {
    "update": 2, "global_step": 200, "exact": False,
    "reason": "env(s) 0 replayed to other observations",
    "git_commit": "b" * 40, "git_dirty": False, "cpu": "another CPU", "time": "t",
}  # fmt: skip


def hand_episodes(env: str, score: float) -> list[tuple]:
    episodes = []
    for index in range(10):
        value = score if index == 9 else score / 2
        if env == "Billiard":
            counts = {"agent_object_contacts": value, **BILLIARD_OTHERS}
            # The sum first, as the trainer logs it; the report's table puts it last.
            episodes.append((10 * (index + 1), 0.0, {"collisions": sum(counts.values()), **counts}))
        else:
            episodes.append((10 * (index + 1), value))
    return episodes


def hand_sweeps(root: Path) -> Path:
    """A record of two sweeps: ``hand`` (HAND_SCORES, with random runs and mixed provenance)
    and ``old`` (no random, Billiard on collisions alone, metric max, uniform provenance)."""
    special = {
        "Frostbite/aep/seed2": {**PROVENANCE, "resumes": [INEXACT]},
        "Pong/icm/seed1": {**PROVENANCE, "git_dirty": True},
        "Pong/random/seed0": {**PROVENANCE, "packages": {"torch": "2.12.0"}},
        "Billiard/random/seed2": None,  # made before provenance.json
    }
    for env, methods in HAND_SCORES.items():
        for method, scores in methods.items():
            for seed, score in enumerate(scores):
                name = f"{env}/{method}/seed{seed}"
                provenance = special.get(name, PROVENANCE)
                metrics = [(100, score, 1.0)]
                episodes = hand_episodes(env, score)
                handwritten_run(root / "hand", env, method, seed, metrics, episodes, provenance)
    (root / "hand" / "sweep.json").write_text(json.dumps({"name": "hand", "metric": "mean"}))
    for seed in (0, 1):
        for method, score in (("aep", 3 + seed), ("icm", 1 + seed)):
            handwritten_run(root / "old", "Pong", method, seed, [(100, score, 1.0)],
                            [(50, 0.0), (100, float(score))], PROVENANCE)  # fmt: skip
        for method, score in (("aep", 20 + 2 * seed), ("rnd", 10 + 2 * seed)):
            collisions = [(50, 0.0, {"collisions": score}), (100, 0.0, {"collisions": score})]
            handwritten_run(root / "old", "Billiard", method, seed, [(100, 0.0, 1.0)],
                            collisions, PROVENANCE)  # fmt: skip
    (root / "old" / "sweep.json").write_text(json.dumps({"name": "old", "metric": "max"}))
    return root


def section(report: str, title: str) -> str:
    """The part of a report under the heading ``title``, up to the next heading as deep."""
    match = re.search(rf"^(#+) {re.escape(title)}\n", report, re.MULTILINE)
    assert match, title
    rest = report[match.end() :]
    end = re.search(rf"^#{{1,{len(match.group(1))}}} ", rest, re.MULTILINE)
    return rest[: end.start()] if end else rest


def test_report_statistics_random_rows_provenance_and_billiard_contacts(tmp_path):
    root = hand_sweeps(tmp_path / "results")
    report = write_report(root, tmp_path / "out" / "results.md").read_text()
    hand, old = section(report, "Sweep report: hand"), section(report, "Sweep report: old")

    # Per game: mean [95% t-interval], the bootstrap interval, sample std, both scores; random
    # is a row, the last. 3 seeds a side: the smallest permutation p is 0.1, nothing is called.
    frostbite = section(hand, "Frostbite")
    assert (
        "| aep | 11.0 [8.5, 13.5] | [10.0, 12.0] | 1.0 | 6.0 [4.7, 7.4] | 0.5 | 3 of 3 |"
        in frostbite
    )
    assert frostbite.index("| icm |") < frostbite.index("| random |")
    assert "| icm | 1.00 [1.00, 1.00] | 0.10 | 0.60 | not separated |" in frostbite
    pong = section(hand, "Pong")
    assert "| icm | 6.00 [3.52, 8.48] | [5.00, 7.00] | 1.00 | 3.30 [1.93, 4.67] | 0.55 |" in pong
    assert "**" not in pong
    assert "| icm | 0.22 [0.00, 0.67] | 0.50 |" in pong  # P(aep > icm): 2 of 9 pairs
    assert "**AEP is above every other method (Holm-adjusted permutation p < 0.05) in 0 of 3 " \
           "games at the end and in 0 of 3 games over the whole run.**" in hand  # fmt: skip
    # The family: aep against icm and random in 3 games (the end), 2 more pairs in `old`.
    assert "The page's family of tests: 6 for the end and 8 for the whole run and 2 for the " \
           "best" in report  # fmt: skip

    # Across games: human-normalised by the published pairs; Billiard has none.
    across = section(hand, "Across games")
    assert "Left out of the aggregates: Billiard" in across
    frostbite_pair, pong_pair = published_scores()["Frostbite"], published_scores()["Pong"]
    normalised = [
        (s - low) / (high - low)
        for (low, high), scores in ((frostbite_pair, (10, 11, 12)), (pong_pair, (4, 5, 6)))
        for s in scores
    ]
    iqm = scipy.stats.trim_mean(normalised, 0.25)
    assert f"| aep | {iqm:.3f} [" in across
    assert f"| icm | {(1 + 1 + 2 / 9) / 3:.2f} [" in across  # P(aep > icm), mean over games
    assert "| random | 1.00 [1.00, 1.00] | 1.00 [1.00, 1.00] | 3 |" in across
    assert "](results-hand-intervals.png)" in across and "](results-hand-profiles.png)" in across
    assert (tmp_path / "out" / "results-hand-intervals.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "results-hand-profiles.png").stat().st_size > 10_000

    # Billiard: scored on agent-object contacts, every kind beside it.
    billiard = section(hand, "Billiard")
    assert "Scored on agent-object contacts per episode" in billiard
    assert "| method | agent-object | object-object | agent-cushion | object-cushion | felt " \
           "| all (collisions) |" in billiard  # fmt: skip
    assert "| aep | 7.00 / 3.85 | 1.00 / 1.00 | 2.00 / 2.00 | 3.00 / 3.00 | 4.00 / 4.00 " \
           "| 17.00 / 13.85 |" in billiard  # fmt: skip
    # ...and each kind's curve over training, for the games that count several kinds.
    assert "![contacts per episode by kind over training](results-hand-contacts.png)" in hand
    assert (tmp_path / "out" / "results-hand-contacts.png").stat().st_size > 10_000
    assert not (tmp_path / "out" / "results-old-contacts.png").exists()

    # Provenance: commits, dirty runs, inexact resumes, differing libraries, runs without.
    line = next(line for line in hand.splitlines() if line.startswith("Provenance:"))
    assert line.startswith("Provenance: 26 of 27 runs: more than one commit: aaaaaaa (26 runs), "
                           "bbbbbbb (1 run); resumed under another commit: 1 run "
                           "(Frostbite/aep/seed2); more than one CPU model: a CPU (26 runs), "
                           "another CPU (1 run); resumed on another CPU: 1 run "
                           "(Frostbite/aep/seed2); uncommitted changes in 1 run "
                           "(Pong/icm/seed1); inexact resumes (fresh episodes): "
                           "Frostbite/aep/seed2 at step 200 (env(s) 0 replayed to other "
                           "observations); torch differs (2.12.0: 1, 2.13.0: 25); ")  # fmt: skip
    assert line.endswith("no `provenance.json` (they predate it) in the other 1 run "
                         "(Billiard/random/seed2).")  # fmt: skip

    # A sweep without random runs, made before contacts were counted by kind, metric max.
    assert "Provenance: all 8 runs: commit aaaaaaa, clean, no inexact resume." in old
    assert "Fewer than 2 games with published scores: no aggregate across games." in old
    old_billiard = section(old, "Billiard")
    assert "Scored on collisions per episode: these runs predate contacts" in old_billiard
    assert "| method | best [95% t-CI] | best [95% bootstrap] | best std | whole run [95% " in old
    assert "| aep | 21.0 [8.3, 33.7] | [20.0, 22.0] | 1.4 |" in old_billiard
    # Scored by the best episode: every seed's best, and AEP's as a multiple of the others'.
    assert "Each seed's best episode, in seed order: aep 20.0, 22.0; rnd 10.0, 12.0. Mean " \
           "best: aep 21.0, rnd 11.0 (aep/rnd 1.91x)." in old_billiard  # fmt: skip
    assert "best episode, in seed order: aep 3.00, 4.00; icm 1.00, 2.00. Mean best: aep 3.50, " \
           "icm 1.50 (aep/icm 2.33x)." in section(old, "Pong")  # fmt: skip
    assert "Each seed's best episode" not in hand
    assert "Contacts per episode" not in old

    again = write_report(root, tmp_path / "again" / "results.md").read_text()
    assert again == report  # the bootstrap is seeded: the same report, byte for byte


def test_a_hard_exploration_pilot_shows_zero_against_non_zero_seed_by_seed(tmp_path):
    """Scored by the best episode, 3 seeds a side: no test calls Venture, but the page lists
    each seed's best, and gives no ratio to an arm whose best is 0 on every seed."""
    root = tmp_path / "pilot"
    for seed, (aep, ppo) in enumerate(((100.0, 0.0), (0.0, 0.0), (200.0, 0.0))):
        for method, best in (("aep", aep), ("ppo", ppo)):
            episodes = [(50, 0.0), (100, best)]
            handwritten_run(root, "Venture", method, seed, [(100, best, 1.0)], episodes)
    (root / "sweep.json").write_text(json.dumps({"name": "pilot", "metric": "max"}))
    venture = section(write_report(root, tmp_path / "pilot.md").read_text(), "Venture")
    assert "| ppo | 0.83 [0.50, 1.00] | 0.40 | 0.40 | not separated |" in venture
    assert "Each seed's best episode, in seed order: aep 100.0, 0.0, 200.0; ppo 0.0, 0.0, 0.0. " \
           "Mean best: aep 100.0, ppo 0.0 (no ratio: ppo's is not above 0)." in venture  # fmt: skip


def test_a_gap_at_five_seeds_is_called_only_in_a_small_family(tmp_path):
    """AEP above random in every pair of 5 seeds (p = 2/252): alone in its family it is called
    above, in bold; beside 6 more such comparisons, Holm's correction calls none of them."""

    def record(root: Path, games: list[str]) -> str:
        for env in games:
            for seed in range(5):
                for method, score in (("aep", 10.0 + seed), ("random", float(seed))):
                    episodes = [(50, score / 2), (100, score)]
                    handwritten_run(root, env, method, seed, [(100, score, 1.0)], episodes)
        (root / "sweep.json").write_text(json.dumps({"name": root.name, "metric": "mean"}))
        return write_report(root, root.parent / f"{root.name}.md").read_text()

    alone = record(tmp_path / "alone", ["Pong"])
    assert "| aep | **12.0** [10.0, 14.0] |" in alone
    assert "| random | 1.00 [1.00, 1.00] | 0.008 | 0.008 | above |" in alone  # a family of 1
    assert "in 1 of 1 games at the end (Pong)" in alone
    crowded = record(tmp_path / "crowded", ["Pong", "Breakout", "Boxing", "Freeway",
                                             "Enduro", "Bowling", "Tennis"])  # fmt: skip
    assert "| random | 1.00 [1.00, 1.00] | 0.008 | 0.056 | not separated |" in crowded  # 7 x p
    assert "**" not in section(crowded, "Pong")


def test_the_papers_claims_are_checked_game_by_game_and_against_the_measured_sounds(tmp_path):
    """Three of the paper's games, 5 seeds, AEP and RND only (a family of 3 per score): AEP far
    above RND in Amidar (bold in Table 1: supported) and in Asteroids (not bold: contradicted),
    level in Freeway (not separated); P(aep > rnd) set beside the measured sound statistics."""
    root = tmp_path / "paper"
    gaps = {"Amidar": 20.0, "Asteroids": 20.0, "Freeway": 0.0}
    for env, gap in gaps.items():
        for seed in range(5):
            for method, score in (("aep", 10.0 + gap + seed), ("rnd", 10.0 + (seed * 7) % 5)):
                episodes = [(50, score / 2), (100, score)]
                handwritten_run(root, env, method, seed, [(100, score, 1.0)], episodes)
    (root / "sweep.json").write_text(json.dumps({"name": "paper", "metric": "mean"}))
    (root / "sounds").mkdir()
    statistics = {"Amidar": (0.5, 0.001, 0.03), "Asteroids": (0.2, 0.01, 0.8),
                  "Freeway": (0.1, 0.005, 1.0)}  # fmt: skip
    rows = ["env,policy,steps,event_share,action_information,sound_fraction,category"]
    rows += [f"{env},random,4096,{e},{a},{f},{'event-driven' if e > 0.3 else 'background'}"
             for env, (e, a, f) in statistics.items()]  # fmt: skip
    (root / "sounds" / "sounds.csv").write_text("\n".join(rows) + "\n")
    report = write_report(root, tmp_path / "paper.md").read_text()
    claims = section(report, "The paper's claims, game by game")
    assert "| Amidar | event-driven | yes | 1.00 [1.00, 1.00] | 0.008 | above |" in claims
    amidar = next(line for line in claims.splitlines() if line.startswith("| Amidar |"))
    assert amidar.endswith("| supported |")
    assert "| Asteroids | background | no | 1.00 [1.00, 1.00] | 0.008 | above |" in claims
    assert "| above | – | – | no runs yet | contradicted |" in claims
    assert "| Freeway | background | no |" in claims and "| not separated |" in claims
    assert (
        "**AEP above RND in 2 of 3 games (Holm-adjusted), beside the paper's 15 of 20**" in claims
    )
    assert "3 of these 3 games have the seeds for a call against RND at all" in claims
    assert (
        "AEP's mean is above RND's in 2 of 3 games (a two-sided sign test over the 2 games "
        "whose means differ: p = 0.50)" in claims  # Freeway's means are level: 12 and 12
    )
    assert "No AEP runs yet: Carnival, NameThisGame" in claims
    sounds = section(report, "Does the kind of sound predict the win?")
    wins = [1.0, 1.0, probability_of_improvement(
        [np.array([10.0, 11, 12, 13, 14])], [np.array([10.0, 12, 14, 11, 13])]).value]  # fmt: skip
    rho = scipy.stats.spearmanr([0.5, 0.2, 0.1], wins).statistic
    assert f"| event share | {rho:.2f} [" in sounds
    assert "| event-driven | 1.00 [1.00, 1.00] | 1 | 1.00 [1.00, 1.00] | 1 |" in sounds
    assert "| Table 1's | 0.50 | 0.25 | 1.00 | 1.00 |" in sounds  # 3 games cannot separate
    assert "**Neither Table 1's nor the measured categories separate AEP's wins" in sounds
    assert (tmp_path / "paper-sound-statistics.png").stat().st_size > 10_000


def test_the_labelling_that_splits_wins_from_losses_is_the_one_that_separates_them():
    """12 games, AEP winning in the 6 that one labelling calls event-driven and losing in the
    rest: that labelling separates the wins (permutation p near 2/924, the two perfect splits
    of 6 and 6); one that mixes wins and losses evenly in its categories does not."""
    wins = {f"game{i}": 0.9 - 0.01 * i if i < 6 else 0.1 + 0.01 * i for i in range(12)}
    split = {env: "event-driven" if win > 0.5 else "background" for env, win in wins.items()}
    mixed = {env: ("action-driven", "background")[i % 2] for i, env in enumerate(wins)}
    lines = "\n".join(_separation_lines(wins, {"Table 1's": split, "the measured": mixed}))
    table = {line.split(" | ")[0]: line.split(" | ")[1:] for line in lines.splitlines()
             if line.startswith("| Table 1's") or line.startswith("| the measured")}  # fmt: skip
    statistic, effect, p, adjusted = (float(v.strip(" |")) for v in table["| Table 1's"])
    assert statistic == pytest.approx(8.31, abs=0.01)
    assert effect == pytest.approx(statistic / 11, abs=0.005)
    assert p < 0.01 and adjusted < 0.02
    assert float(table["| the measured"][2]) > 0.5
    assert "**Only Table 1's categories separate AEP's wins over RND.**" in lines
    order = next(line for line in lines.splitlines() if line.startswith("- Table 1's"))
    assert order.startswith("- Table 1's categories, AEP's best first: event-driven 0.8")
    assert ", background 0.1" in order
    assert order.endswith(": the paper's order (event-driven, action-driven, background).")
    equal = _separation_lines(dict.fromkeys(wins, 0.5), {"Table 1's": split})
    assert equal[0] == "No labelling puts the games in 2 categories with unequal P(aep > rnd)."


def test_normalised_scores_do_not_move_when_a_method_leaves_the_table(tmp_path):
    root = hand_sweeps(tmp_path / "results")
    before = section(write_report(root / "hand", tmp_path / "a.md").read_text(), "Across games")
    for run in (root / "hand").glob("*/icm"):
        shutil.rmtree(run)
    after = section(write_report(root / "hand", tmp_path / "b.md").read_text(), "Across games")
    rows = [line for line in before.splitlines() if line.startswith(("| aep | 0", "| random | 0"))]
    assert len(rows) == 2 and all(row in after for row in rows)


def test_the_band_of_a_contact_count_stops_at_zero_and_a_returns_band_does_not():
    curve = Curve(
        steps=np.array([0.0, 100.0]),
        mean=np.array([0.5, 3.0]),
        std=np.array([1.0, 1.0]),
        count=np.array([2, 2]),
    )
    lowest = {}
    for kind in ("agent-object", "return"):
        ax = Figure().subplots()
        assert _draw(ax, curve, kind, "C0") == 1
        lowest[kind] = min(path.vertices[:, 1].min() for path in ax.collections[0].get_paths())
    assert lowest == {"agent-object": 0.0, "return": -0.5}


def test_plots_of_handwritten_runs(tmp_path):
    root = hand_sweeps(tmp_path)
    png = plot_runs([root / "hand"], tmp_path / "plot.png")
    assert png.stat().st_size > 10_000
    assert plot_runs([root / "hand"], tmp_path / "contacts.png", kind="agent-object").exists()
    with pytest.raises(UserError, match="no run logged agent_object_contacts"):
        plot_runs([root / "old"], tmp_path / "x.png", kind="agent-object")
    with pytest.raises(UserError, match="unknown plot kind"):
        plot_runs([root], tmp_path / "x.png", kind="loss")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="no run directories"):
        load_runs([tmp_path / "empty"])


# ------------------------------------------------------------------ the committed record
def test_committed_results_page_is_what_report_makes_of_the_committed_runs(tmp_path):
    """docs/results.md is generated, never typed: regenerating it from results/ changes nothing
    (commit a finished run together with the regenerated page)."""
    root = Path(__file__).resolve().parents[1]
    fresh = write_report(root / "results", tmp_path / "results.md", finished_only=True)
    committed = (root / "docs" / "results.md").read_text()
    assert fresh.read_text() == committed, (
        "docs/results.md is stale: run 'noisy-agents report results --out docs/results.md "
        "--finished'"
    )
    for image in re.findall(r"\]\(([^)]+\.png)\)", committed):
        assert (root / "docs" / image).is_file(), image


def test_config_json_records_every_option_and_comparisons_use_resolved_values(tmp_path):
    from noisy_agents.rewards import reward_class

    config = TrainConfig(
        env="Pong", method="rnd", reward_options={"epochs": 2}, run_dir=str(tmp_path)
    )
    run = create_run(config.run_dir, config)
    saved = json.loads(run.config_path.read_text())
    defaults = reward_class("rnd").Options.defaults()
    assert saved["reward_options"] == {**defaults, "epochs": 2}
    assert saved["env_options"] == {
        "frame_skip": 4,
        "sticky_actions": 0.25,
        "noop_max": 30,
        "max_episode_steps": 4500,
        "full_action_space": False,
    }
    # The same overrides are the same experiment as their resolved record, and as a record of
    # overrides only (runs saved before options were resolved) ...
    assert config_differences(config, run.config()) == []
    assert (
        config_differences(config, dataclasses.replace(config, reward_options={"epochs": 2})) == []
    )
    # ... while a default that has changed since the run is another experiment.
    saved["reward_options"]["learning_rate"] = 5e-4
    saved["env_options"]["noop_max"] = 0
    run.config_path.write_text(json.dumps(saved))
    assert config_differences(config, run.config()) == [
        "env_options.noop_max",
        "reward_options.learning_rate",
    ]
    result = train_run("Pong/rnd/seed0", config, run.path)
    assert result.status == "failed"
    assert "differs in: env_options.noop_max, reward_options.learning_rate" in result.error


def test_sweep_yaml_reads_exponent_floats_as_flags_do(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(
        "envs: [Pong]\nmethods: [rnd]\ntrain:\n  learning_rate: 1e-4\n  steps: 64\n  num_envs: 2\n"
        "  rollout_steps: 32\n"
        "  reward_options: {learning_rate: 5E-5}\n"
    )
    (run,) = load_sweep(str(path)).runs
    assert run.config.learning_rate == 1e-4  # PyYAML alone reads the string '1e-4'
    assert run.config.reward_options == {"learning_rate": 5e-5}
    assert run.config.steps == 64
