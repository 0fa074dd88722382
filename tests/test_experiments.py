"""Experiments: sweep files and presets, skip/resume of runs, a real sweep on local Ray,
aggregation over seeds, plots and reports."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from noisy_agents.agent.trainer import Trainer
from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError
from noisy_agents.experiments import list_presets, load_sweep
from noisy_agents.experiments.aggregate import (
    curves,
    final_score,
    final_scores,
    find_run_dirs,
    load_runs,
    mean_std,
    run_series,
)
from noisy_agents.experiments.plots import plot_runs
from noisy_agents.experiments.report import write_report
from noisy_agents.experiments.spec import preset_files
from noisy_agents.experiments.sweep import DONE_MARKER, ERROR_FILE, run_sweep, train_run
from noisy_agents.runs import RunDirectory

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
    log = Trainer._log

    def crash_at_update_3(self, *args):
        if self.update == 3:
            raise RuntimeError("simulated crash")
        log(self, *args)

    monkeypatch.setattr(Trainer, "_log", crash_at_update_3)
    failed = train_run("r", config, run_dir)
    assert failed.status == "failed" and "simulated crash" in failed.error
    assert "simulated crash" in (run_dir / ERROR_FILE).read_text()
    assert RunDirectory.open(run_dir).load_checkpoint()["update"] == 2

    monkeypatch.setattr(Trainer, "_log", log)
    resumed = train_run("r", config, run_dir)
    assert (resumed.status, resumed.global_step) == ("done", 256)
    updates = [int(row["update"]) for row in RunDirectory(run_dir).metrics_log().rows()]
    assert updates == [1, 2, 3, 4]  # no row twice
    assert (run_dir / DONE_MARKER).exists() and not (run_dir / ERROR_FILE).exists()

    assert train_run("r", config, run_dir).status == "skipped"
    (run_dir / DONE_MARKER).unlink()  # finished by its checkpoint alone: skipped and re-marked
    assert train_run("r", config, run_dir).status == "skipped"
    assert (run_dir / DONE_MARKER).exists()

    other = train_run("r", dataclasses.replace(config, steps=512), run_dir)
    assert other.status == "failed" and "differs in: steps" in other.error


# ------------------------------------------------------------------- a real sweep on Ray
@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    """Two PPO runs and two runs that fail (a bad env option), through a local Ray."""
    root = tmp_path_factory.mktemp("sweep")
    document = good_document()
    document["methods"] = ["ppo", "rnd"]
    document["methods_train"] = {"rnd": {"env_options": {"no_such_option": 1}}}
    sweep = load_sweep(str(write_sweep(root / "s.yaml", document)))
    summary = run_sweep(sweep, root / "out", max_parallel=2, progress_every=2.0)
    statuses = {result.name: result.status for result in summary.results}
    assert statuses == {"Pong/ppo/seed0": "done", "Pong/ppo/seed1": "done",
                        "Pong/rnd/seed0": "failed", "Pong/rnd/seed1": "failed"}  # fmt: skip
    assert "no_such_option" in summary.failed[0].error
    assert "4 runs: 2 done, 0 skipped" in summary.table()
    return root / "out"


@pytest.mark.slow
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


def test_aggregation_plots_and_report_of_real_runs(sweep_dir, tmp_path):
    runs = load_runs([sweep_dir])
    assert sorted(run.config.seed for run in runs) == [0, 1]  # the failed runs have no metrics
    curve = curves(runs, "return")[("Pong", "ppo")]
    assert curve.count.max() == 2 and len(curve.steps) == 4
    scores = final_scores(runs)[("Pong", "ppo")]
    assert len(scores) == 2 and all(math.isfinite(s) for s in scores)
    png = plot_runs([sweep_dir], tmp_path / "curves.png", kind="return")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5_000
    report = write_report(sweep_dir, tmp_path / "report.md").read_text()
    assert "## Pong" in report and "| ppo | **" in report and "](report-curves.png)" in report
    assert (tmp_path / "report-intrinsic.png").stat().st_size > 5_000


# --------------------------------------------------------- aggregation on handwritten logs
def handwritten_run(root: Path, env: str, method: str, seed: int, metrics: list[tuple],
                    episodes: list[tuple] = ()) -> Path:  # fmt: skip
    """A run directory with the given (step, return, intrinsic) rows and (step, return[,
    collisions]) episodes, written through the run directory's own logs."""
    path = root / env / method / f"seed{seed}"
    run = RunDirectory.create(path, TrainConfig(env=env, method=method, seed=seed))
    metrics_log, episodes_log = run.metrics_log(), run.episodes_log()
    for update, (step, ret, intrinsic) in enumerate(metrics, start=1):
        metrics_log.append({"update": update, "global_step": step, "sps": 1.0,
                            "intrinsic_reward_mean": intrinsic, "extrinsic_return_mean": ret,
                            "phase": 0, "n_events": 0})  # fmt: skip
    for step, ret, *collisions in episodes:
        row = {"global_step": step, "env_index": 0, "extrinsic_return": ret, "length": 10}
        episodes_log.append({**row, **({"collisions": collisions[0]} if collisions else {})})
    return path


def test_mean_and_std_over_seeds_on_a_common_grid(tmp_path):
    nan = math.nan
    handwritten_run(tmp_path, "Pong", "aep", 0, [(100, nan, 5.0), (200, 2.0, 5.0), (300, 3.0, 5.0)])
    handwritten_run(tmp_path, "Pong", "aep", 1, [(100, 1.0, 1.0), (300, 5.0, 3.0)])
    handwritten_run(tmp_path, "Pong", "aep", 2, [(100, 4.0, 0.0), (200, 6.0, 0.0)])
    runs = load_runs([tmp_path])
    curve = curves(runs, "return")[("Pong", "aep")]
    # Seed 1 interpolates to 3.0 at step 200; seed 0 has no return at 100, seed 2 ends at 200.
    np.testing.assert_array_equal(curve.steps, [100, 200, 300])
    np.testing.assert_array_equal(curve.count, [2, 3, 2])
    np.testing.assert_allclose(curve.mean, [2.5, 11 / 3, 4.0])
    np.testing.assert_allclose(curve.std, [1.5, np.std([2.0, 3.0, 6.0]), 1.0])
    intrinsic = curves(runs, "intrinsic")[("Pong", "aep")]
    np.testing.assert_allclose(intrinsic.mean, [2.0, 7 / 3, 4.0])
    assert mean_std([1.0, 3.0, nan]) == (2.0, 1.0, 2)
    assert math.isnan(mean_std([nan])[0])


def test_final_scores_and_collisions(tmp_path):
    returns = [(10 * i, float(i)) for i in range(1, 21)]  # 20 episodes, returns 1..20
    handwritten_run(tmp_path, "Pong", "aep", 0, [(200, 1.0, 0.0)], returns)
    handwritten_run(tmp_path, "Pong", "ppo", 0, [(200, 1.0, 0.0)])  # no episode yet
    billiard = [(10, 0.0, 4), (20, 0.0, 2), (20, 0.0, 6)]
    handwritten_run(tmp_path, "Billiard", "rnd", 0, [(20, 0.0, 1.0)], billiard)
    runs = {run.key: run for run in load_runs([tmp_path])}
    assert len(find_run_dirs([tmp_path])) == 3
    assert final_score(runs[("Pong", "aep")]) == 19.5  # mean of the last 10%: 19, 20
    assert final_score(runs[("Pong", "aep")], "max") == 20.0
    assert math.isnan(final_score(runs[("Pong", "ppo")]))
    assert final_score(runs[("Billiard", "rnd")]) == 6.0  # on collisions: the last episode
    steps, values = run_series(runs[("Billiard", "rnd")], "collisions")
    # Moving average 4, 3, 4; the last of the two episodes that ended at step 20 stands.
    np.testing.assert_array_equal(steps, [10, 20])
    np.testing.assert_allclose(values, [4.0, 4.0])


def test_plot_and_report_of_handwritten_runs(tmp_path):
    runs_dir = tmp_path / "runs"
    for seed in (0, 1):
        for method, base in (("aep", 10.0), ("icm", 5.0)):
            for env, bonus in (("Frostbite", 0.0), ("Pong", -20.0 if method == "aep" else 0.0)):
                metrics = [(s, base + bonus + s / 100 + seed, 1.0 / s) for s in (100, 200, 300)]
                episodes = [(s, base + bonus + seed) for s in (150, 250)]
                handwritten_run(runs_dir, env, method, seed, metrics, episodes)
    billiard = [(50, 0.0, 3), (100, 0.0, 3)]
    handwritten_run(runs_dir, "Billiard", "aep", 0, [(100, 0.0, 1.0)], billiard)
    (runs_dir / "sweep.json").write_text(json.dumps({"name": "hand", "metric": "max"}))

    png = plot_runs([runs_dir], tmp_path / "plot.png")
    assert png.stat().st_size > 10_000
    with pytest.raises(UserError, match="unknown plot kind"):
        plot_runs([runs_dir], tmp_path / "x.png", kind="loss")
    report = write_report(runs_dir, tmp_path / "out" / "report.md").read_text()
    assert "# Sweep report: hand" in report and "metric `max`" in report
    assert "| aep | **10.5 ± 0.5** | 2 of 2 |" in report  # Frostbite: aep best
    assert "| icm | **5.50 ± 0.50** | 2 of 2 |" in report  # Pong: icm best (small: 2 digits)
    assert "AEP beats every baseline in 1 of 2 games" in report  # Billiard has no baseline
    assert "collisions / episode" in report
    assert (tmp_path / "out" / "report-curves.png").exists()
    with pytest.raises(UserError, match="no run directories"):
        load_runs([tmp_path / "out"])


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
    run = RunDirectory.create(config.run_dir, config)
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
    assert config.differences(run.config()) == []
    assert config.differences(dataclasses.replace(config, reward_options={"epochs": 2})) == []
    # ... while a default that has changed since the run is another experiment.
    saved["reward_options"]["learning_rate"] = 5e-4
    saved["env_options"]["noop_max"] = 0
    run.config_path.write_text(json.dumps(saved))
    assert config.differences(run.config()) == [
        "env_options.noop_max",
        "reward_options.learning_rate",
    ]
    result = train_run("Pong/rnd/seed0", config, run.path)
    assert result.status == "failed"
    assert "differs in: env_options.noop_max, reward_options.learning_rate" in result.error


def test_sweep_yaml_reads_exponent_floats_as_flags_do(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(
        "envs: [Pong]\nmethods: [rnd]\ntrain:\n  learning_rate: 1e-4\n  steps: 64\n"
        "  reward_options: {learning_rate: 5E-5}\n"
    )
    (run,) = load_sweep(str(path)).runs
    assert run.config.learning_rate == 1e-4  # PyYAML alone reads the string '1e-4'
    assert run.config.reward_options == {"learning_rate": 5e-5}
    assert run.config.steps == 64
