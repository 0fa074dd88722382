"""Sweep files: a YAML grid of envs x methods x seeds, read into one :class:`TrainConfig` per run.

Format (version 1)::

    version: 1
    name: paper-hard
    description: one line
    envs: [Venture, Solaris]
    methods: [aep, ppo]       # or your own reward as package.module:Class
    seeds: [0, 1, 2]          # or num_seeds: 3 (seeds 0..N-1)
    metric: max               # what reports rank runs by: mean (default) or max
    train: {steps: 4000000, num_envs: 32, extrinsic: true}   # any TrainConfig key
    methods_train:            # per-method overrides of train
      ppo: {extrinsic: false}
    reuse: [cpu-100k]         # sibling sweeps whose finished runs of the same config count here

``methods_train`` replaces ``train``'s values key by key; its ``reward_options`` and
``env_options`` are merged into ``train``'s rather than replacing them. ``reuse`` names sweep
directories beside this one (``<out>/../<name>``): a run of this grid that one of them has
finished, with the same config, is read from there instead of trained again
(:func:`reusable_run`).

The shipped presets (``presets/*.yaml``) are also the presets of a single run,
``noisy-agents train --preset NAME`` (:func:`preset_config`).
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from noisy_agents.atomic import replaced_file
from noisy_agents.config import TrainConfig
from noisy_agents.envs import make_single_env, resolve_env_name
from noisy_agents.errors import UserError
from noisy_agents.experiments.aggregate import METRICS
from noisy_agents.resolution import config_differences
from noisy_agents.rewards import check_reward_options, reward_class

FORMAT_VERSION = 1
TOP_KEYS = (
    "version",
    "name",
    "description",
    "envs",
    "methods",
    "seeds",
    "num_seeds",
    "train",
    "methods_train",
    "metric",
    "reuse",
)
#: Keys a sweep sets itself: the grid gives env, method and seed; the sweep's directory gives
#: run_dir; run_sweep gives progress and torch_threads (from cpus_per_run).
SWEEP_KEYS = {
    "env": "list it under envs",
    "method": "list it under methods",
    "seed": "use seeds or num_seeds",
    "run_dir": "the sweep puts each run under its --out directory",
    "progress": "sweeps never draw progress bars",
    "torch_threads": "run_sweep sets it from cpus_per_run",
}
MERGED_KEYS = ("reward_options", "env_options")
PRESET_DIR = Path(__file__).parent / "presets"
#: Written into a sweep's directory so that reports know the sweep's metric.
SWEEP_FILE = "sweep.json"


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its place under the sweep's directory and its config (no run_dir)."""

    #: relative run directory, ``<env>/<method>/seed<k>`` (each as :func:`directory_name` writes it)
    name: str
    config: TrainConfig


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file: every run it asks for, env by env, then method, then seed."""

    name: str
    description: str
    metric: str
    runs: tuple[RunSpec, ...]
    source: str  #: the file it was read from
    #: Sweep directories beside this one whose finished runs of the same config count here.
    reuse: tuple[str, ...] = ()

    def total_steps(self) -> int:
        """Agent steps of all the sweep's runs together."""
        return sum(run.config.steps for run in self.runs)

    def save(self, out_dir: Path, reused: dict[str, str] | None = None) -> None:
        """Record what the sweep is (name, metric, runs) in ``out_dir/sweep.json``; ``reused``:
        run name -> where its finished run is, relative to ``out_dir``."""
        out_dir.mkdir(parents=True, exist_ok=True)
        info = {
            "name": self.name,
            "description": self.description,
            "metric": self.metric,
            "source": self.source,
            "runs": [run.name for run in self.runs],
            **({"reused": reused} if reused else {}),
        }
        with replaced_file(out_dir / SWEEP_FILE) as partial:  # the record's committer reads it
            partial.write_text(json.dumps(info, indent=2) + "\n")


def saved_info(sweep_dir: Path) -> dict[str, Any]:
    """What :meth:`Sweep.save` recorded in ``sweep_dir`` (name, description, metric, runs); ``{}``
    for a directory no sweep wrote."""
    path = sweep_dir / SWEEP_FILE
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        raise UserError(f"{path} is not valid JSON; delete it or rerun the sweep") from None


def reusable_run(out_dir: Path, sweep: Sweep, run: RunSpec) -> Path | None:
    """Where a sweep of ``sweep.reuse`` beside ``out_dir`` holds ``run`` finished, with the same
    config (runtime keys aside), if one does; ``None`` otherwise."""
    from noisy_agents.runs import RunDirectory

    for name in sweep.reuse:
        other = RunDirectory(out_dir.parent / name / run.name)
        if other.finished_steps() is None:
            continue
        try:
            same = not config_differences(run.config, other.config())
        except UserError:  # unreadable config: not this run
            same = False
        if same:
            return other.path
    return None


def reused_runs(sweep_dir: Path) -> list[Path]:
    """The run directories that ``sweep_dir``'s sweep read from other sweeps (``sweep.json``'s
    ``reused``)."""
    return [sweep_dir / path for path in saved_info(sweep_dir).get("reused", {}).values()]


def preset_files() -> dict[str, Path]:
    """Shipped preset name -> its YAML file."""
    return {path.stem: path for path in sorted(PRESET_DIR.glob("*.yaml"))}


def list_presets() -> list[tuple[str, str]]:
    """``(name, description)`` of every shipped preset, sorted by name."""
    return [(name, load_sweep(name).description) for name in sorted(preset_files())]


class SweepLoader(yaml.SafeLoader):
    """PyYAML's safe loader reading floats as YAML 1.2 and flags do: PyYAML (YAML 1.1) reads
    ``1e-2`` or ``3e-4`` as strings, since it wants a dot in every float."""


SweepLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_sweep(name_or_path: str) -> Sweep:
    """A shipped preset by name, or a sweep YAML file by path; raises :class:`UserError` on any
    mistake, naming the file and the key."""
    path, document = _read_sweep(name_or_path)
    return parse_sweep(document, source=str(path), default_name=path.stem)


def preset_config(name: str, method: str | None = None) -> TrainConfig:
    """What ``noisy-agents train --preset NAME`` starts from: the first run of shipped preset
    ``name`` (its first env and seed) for ``method``, by default its first method, with the
    values the sweep gives that method (``train`` and the method's ``methods_train``). A method
    the preset does not list takes ``train`` alone. Raises :class:`UserError`."""
    presets = preset_files()
    if name not in presets:
        raise UserError(f"no preset '{name}'; presets: {', '.join(sorted(presets))}")
    path, document = _read_sweep(name)
    if method is None:
        method = document["methods"][0]
    reward_class(method)  # an unknown method is the usual error, not one of the file's
    # The grid narrowed to this method, its own overrides kept: the run the sweep makes of it.
    overrides = document.get("methods_train", {})
    own = {method: overrides[method]} if method in overrides else {}
    document = {**document, "methods": [method], "methods_train": own}
    return parse_sweep(document, source=str(path), default_name=name).runs[0].config


def _read_sweep(name_or_path: str) -> tuple[Path, Any]:
    """The file of a shipped preset or sweep file, and its YAML document."""
    presets = preset_files()
    if name_or_path in presets:
        path = presets[name_or_path]
    else:
        path = Path(name_or_path)
        if not path.is_file():
            known = ", ".join(sorted(presets))
            raise UserError(f"no preset or file '{name_or_path}'; presets: {known}")
    try:
        document = yaml.load(path.read_text(), Loader=SweepLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise UserError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    return path, document


def parse_sweep(document: Any, source: str, default_name: str) -> Sweep:
    """Check a loaded sweep document and expand its grid into run configs."""

    def fail(key: str, message: str) -> UserError:
        return UserError(f"{source}: {key}: {message}")

    if not isinstance(document, dict):
        raise UserError(f"{source}: a sweep file is a mapping with envs, methods and train keys")
    unknown = sorted(set(document) - set(TOP_KEYS))
    if unknown:
        raise fail(unknown[0], f"unknown key; known keys: {', '.join(TOP_KEYS)}")
    if document.get("version", FORMAT_VERSION) != FORMAT_VERSION:
        raise fail("version", f"must be {FORMAT_VERSION}, got {document['version']!r}")
    metric = document.get("metric", "mean")
    if metric not in METRICS:
        raise fail("metric", f"must be one of {', '.join(METRICS)}, got {metric!r}")

    envs = _names(document, "envs", fail, directory=directory_name)
    for env in envs:
        try:
            resolve_env_name(env)
        except UserError as exc:
            raise fail("envs", str(exc)) from None
    methods = _names(document, "methods", fail, directory=directory_name)
    for method in methods:
        try:
            reward_class(method)
        except UserError as exc:
            raise fail("methods", str(exc)) from None
    seeds = _seeds(document, fail)

    train = document.get("train", {})
    _check_train_mapping(train, "train", fail)
    methods_train = document.get("methods_train", {})
    if not isinstance(methods_train, dict):
        raise fail("methods_train", "must map method names to train overrides")
    for method, overrides in methods_train.items():
        if method not in methods:
            listed = ", ".join(methods)
            raise fail(f"methods_train.{method}", f"not one of this sweep's methods ({listed})")
        _check_train_mapping(overrides, f"methods_train.{method}", fail)

    per_method = {}
    for method in methods:
        values = _merge(train, methods_train.get(method, {}))
        key = f"methods_train.{method}" if method in methods_train else "train"
        try:
            check_reward_options(method, values["reward_options"])
        except UserError as exc:
            raise fail(f"{key}.reward_options", str(exc)) from None
        per_method[method] = (key, values)

    # Games outermost, as the paper's figures are laid out.
    runs = []
    for env in envs:
        for method in methods:
            key, values = per_method[method]
            for seed in seeds:
                try:
                    grid = {"env": env, "method": method, "seed": seed}
                    config = TrainConfig.from_dict({**values, **grid})
                    config.validate()
                except UserError as exc:
                    raise fail(key, str(exc)) from None
                except TypeError as exc:  # a value of the wrong type that validate() trips on
                    raise fail(key, f"bad value ({exc})") from None
                path = f"{directory_name(env)}/{directory_name(method)}/seed{seed}"
                runs.append(RunSpec(path, config))
    name = document.get("name", default_name)
    check_path_name(str(name), lambda message: fail("name", message))
    reuse = _names(document, "reuse", fail) if "reuse" in document else []
    if name in reuse:
        raise fail("reuse", f"names the sweep itself ('{name}')")
    description = str(document.get("description", ""))
    return Sweep(str(name), description, metric, tuple(runs), source, tuple(reuse))


def check_envs(sweep: Sweep) -> None:
    """Build and close one env of each env and env options the sweep trains on, so that an
    option out of range is one :class:`UserError` before Ray starts or a directory is made
    (the file's own checks cannot see the envs' ranges)."""
    checked = set()
    for run in sweep.runs:
        env, options = run.config.env, run.config.env_options
        key = (env, json.dumps(options, sort_keys=True))
        if key in checked:
            continue
        checked.add(key)
        try:
            make_single_env(env, **options).close()
        except UserError as exc:
            raise UserError(f"{sweep.source}: env_options of {env}: {exc}") from None


def directory_name(name: str) -> str:
    """The directory of an env or a method in a sweep (and in ``train``'s default run
    directory): ``Doom/DefendTheCenter`` -> ``Doom-DefendTheCenter``, ``my_pkg:Beep-v0`` ->
    ``my_pkg-Beep-v0``, ``my_pkg.rewards:Loudness`` -> ``my_pkg.rewards-Loudness`` (names with
    ``/`` or ``:`` are real names). A name with ``..``, a backslash or a leading ``/`` keeps them,
    so that :func:`check_path_name` refuses it."""
    if ".." in name or "\\" in name or name.startswith("/"):
        return name
    return name.replace("/", "-").replace(":", "-")


def _names(
    document: dict[str, Any], key: str, fail: Any, directory: Any = lambda name: name
) -> list[str]:
    values = document.get(key)
    if not isinstance(values, list) or not values or not all(isinstance(v, str) for v in values):
        raise fail(key, "must be a non-empty list of names")
    if len(set(values)) != len(values):
        raise fail(key, "lists a name twice")
    for value in values:
        check_path_name(directory(value), lambda message: fail(key, message))
    return values


def check_path_name(name: str, fail: Any) -> None:
    """``name`` becomes a directory name: no separators, no ``..``, nothing absolute, so a sweep
    never writes outside its ``--out``. ``fail(message)`` returns the error to raise."""
    if not name or name in (".", "..") or any(c in name for c in "/\\\0") or ":" in name:
        raise fail(f"'{name}' cannot name a directory (no path separators, '..' or ':')")


def _seeds(document: dict[str, Any], fail: Any) -> list[int]:
    if "seeds" in document and "num_seeds" in document:
        raise fail("seeds", "give seeds or num_seeds, not both")
    if "num_seeds" in document:
        count = document["num_seeds"]
        if not isinstance(count, int) or isinstance(count, bool) or count <= 0:
            raise fail("num_seeds", f"must be a positive integer, got {count!r}")
        return list(range(count))
    seeds = document.get("seeds", [0])
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
    ):
        raise fail("seeds", "must be a non-empty list of integers")
    if len(set(seeds)) != len(seeds):
        raise fail("seeds", "lists a seed twice")
    return seeds


def _check_train_mapping(values: Any, where: str, fail: Any) -> None:
    if not isinstance(values, dict):
        raise fail(where, "must be a mapping of TrainConfig keys to values")
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in values:
        if key in SWEEP_KEYS:
            raise fail(f"{where}.{key}", f"set by the sweep: {SWEEP_KEYS[key]}")
        if key not in known:
            raise fail(f"{where}.{key}", "not a TrainConfig key")
    for key in MERGED_KEYS:
        if key in values and not isinstance(values[key], dict):
            raise fail(f"{where}.{key}", "must be a mapping")


def _merge(train: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    merged = {**train, **overrides}
    for key in MERGED_KEYS:
        merged[key] = {**train.get(key, {}), **overrides.get(key, {})}
    return merged
