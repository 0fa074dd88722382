"""Run a sweep on Ray: one task per (env, method, seed), resumable, with a live progress table.

Each run lives in ``<out_dir>/<env>/<method>/seed<k>``. A run that finished holds a ``done`` marker
and is skipped; one that a sweep named in ``reuse`` finished with the same config is read from
there (``reused``); one that stopped part-way resumes from its ``checkpoints/latest.pt``; one that
fails writes its traceback to ``error.txt`` and the others go on.

On a cluster, a run whose worker or node dies is started again by Ray on a node that is left (at
most :data:`MAX_ATTEMPTS` times) and resumes from its checkpoint; ``attempts.jsonl`` in the run
directory says where each attempt ran and which ended without finishing. A run that fails for
its own reasons (a NaN, a bad option) is reported and never retried.

A method named ``package.module:Class`` (a user's own reward) is imported on the workers from
the directory the driver imported it from (:func:`~noisy_agents.rewards.reward_import_root`),
which on a cluster must be a path every node sees, as the sweep's directory is.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import re
import socket
import sys
import time
import traceback
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import ray

from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError, stop_on_sigterm
from noisy_agents.experiments.spec import RunSpec, Sweep, reusable_run
from noisy_agents.resolution import continue_run
from noisy_agents.rewards import reward_import_root
from noisy_agents.runs import RunDirectory

ERROR_FILE = "error.txt"
#: One JSON line per attempt of a run: where and when it started, how it ended.
ATTEMPTS_FILE = "attempts.jsonl"
#: Attempts of a run's task when its worker or node dies (Ray's ``max_retries`` is one fewer).
MAX_ATTEMPTS = 3


@dataclass(frozen=True)
class RunResult:
    """How one run ended: ``done`` (trained now), ``skipped`` (finished before), ``reused``
    (finished by a sweep of ``reuse``), ``left`` (not this call's methods) or ``failed``."""

    name: str
    status: str
    global_step: int
    seconds: float
    error: str = ""


@dataclass(frozen=True)
class SweepSummary:
    """Every run's result, in the sweep's order."""

    name: str
    out_dir: Path
    results: tuple[RunResult, ...]
    seconds: float

    @property
    def failed(self) -> list[RunResult]:
        """The runs that ended with an error."""
        return [result for result in self.results if result.status == "failed"]

    def table(self) -> str:
        """A plain-text table of the runs, then one line of totals."""
        width = max([len("run"), *(len(result.name) for result in self.results)])
        lines = [f"{'run':<{width}}  {'status':<7}  {'steps':>10}  {'time':>8}  error"]
        for result in self.results:
            row = (
                f"{result.name:<{width}}  {result.status:<7}  {result.global_step:>10,}  "
                f"{_duration(result.seconds):>8}  {result.error}"
            )
            lines.append(row.rstrip())
        counts = {
            status: sum(r.status == status for r in self.results)
            for status in ("done", "skipped", "reused", "left", "failed")
        }
        lines.append(
            f"{len(self.results)} runs: {counts['done']} done, {counts['skipped']} skipped "
            f"(finished before), {counts['reused']} reused (another sweep's), {counts['left']} "
            f"left (other methods), {counts['failed']} failed, in {_duration(self.seconds)}; "
            f"results in {self.out_dir}"
        )
        return "\n".join(lines)


def train_run(name: str, config: TrainConfig, run_dir: Path) -> RunResult:
    """Create, resume or skip the run in ``run_dir`` and train it to the end; never raises.

    ``config`` is the sweep's config for the run (its run_dir and progress are set here). This
    is the body of each Ray task, and can be called in-process too.
    """
    from noisy_agents.agent.trainer import Trainer  # the heavy imports, in the worker only

    start = time.perf_counter()
    config = dataclasses.replace(config, run_dir=str(run_dir), progress=False)
    trainer: Trainer | None = None
    attempt = 0
    try:
        run, config, resume = continue_run(run_dir, config)
        finished_steps = run.finished_steps()
        if finished_steps is not None:
            return RunResult(name, "skipped", finished_steps, time.perf_counter() - start)
        config.progress = False
        trainer = Trainer(config, run, resume=resume)
        if trainer.finished:  # its last checkpoint was written, its done marker was not
            run.mark_finished(trainer.global_step)
            trainer.close()
            return RunResult(name, "skipped", trainer.global_step, time.perf_counter() - start)
        attempt = _begin_attempt(run_dir, trainer.update)
        trainer.train()
        _end_attempt(run_dir, attempt, "done")
        (run_dir / ERROR_FILE).unlink(missing_ok=True)
        return RunResult(name, "done", trainer.global_step, time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - a failed run is reported, the sweep goes on
        if attempt:
            _end_attempt(run_dir, attempt, "failed")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / ERROR_FILE).write_text(traceback.format_exc())
        if isinstance(exc, UserError):
            message = str(exc)
        else:
            message = f"{type(exc).__name__}: {exc} (traceback in {run_dir / ERROR_FILE})"
        steps = trainer.global_step if trainer is not None else 0
        return RunResult(name, "failed", steps, time.perf_counter() - start, message)


def train_run_on_worker(
    name: str, config: TrainConfig, run_dir: Path, import_path: Sequence[str]
) -> RunResult:
    """:func:`train_run` in a Ray worker, with ``import_path`` added to the end of ``sys.path``:
    the directories the driver imported the sweep's own reward modules from (a worker starts
    with its node's import path, which may lack them)."""
    sys.path.extend(directory for directory in import_path if directory not in sys.path)
    return train_run(name, config, run_dir)


def _attempts(run_dir: Path) -> list[dict]:
    path = run_dir / ATTEMPTS_FILE
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _begin_attempt(run_dir: Path, update: int) -> int:
    """Log an attempt's start (its node, process and update); if the last attempt never ended,
    say so: its process, its node or the sweep's driver died, and this one takes over."""
    from noisy_agents.provenance import now, ray_node_id

    attempts = _attempts(run_dir)
    started = [a for a in attempts if "ended" not in a]
    ended = {a["attempt"] for a in attempts if "ended" in a}
    unfinished = [a for a in started if a["attempt"] not in ended]
    number = len(started) + 1
    entry = {
        "attempt": number,
        "started": now(),
        "from_update": update,
        "hostname": socket.gethostname(),
        "ray_node_id": ray_node_id(),
        "pid": os.getpid(),
    }
    if unfinished:
        last = unfinished[-1]
        entry["retry_of"] = last["attempt"]
        entry["cause"] = (
            f"attempt {last['attempt']} (node {last['ray_node_id'] or last['hostname']}, process "
            f"{last['pid']}) ended without finishing: its worker, its node or the sweep's "
            "driver died"
        )
    _append_attempt(run_dir, entry)
    return number


def _end_attempt(run_dir: Path, attempt: int, status: str) -> None:
    from noisy_agents.provenance import now

    _append_attempt(run_dir, {"attempt": attempt, "ended": now(), "status": status})


def _append_attempt(run_dir: Path, entry: dict) -> None:
    with open(run_dir / ATTEMPTS_FILE, "a") as log:
        log.write(json.dumps(entry) + "\n")


def run_sweep(
    sweep: Sweep,
    out_dir: Path,
    address: str | None = None,
    max_parallel: int | None = None,
    cpus_per_run: int = 1,
    gpus_per_run: float = 0,
    progress_every: float = 10.0,
    methods: list[str] | None = None,
) -> SweepSummary:
    """Train every run of ``sweep`` under ``out_dir``, as Ray tasks, and return their results.

    Args:
        sweep: from :func:`noisy_agents.experiments.load_sweep`.
        out_dir: the sweep's directory; on a cluster, a path every node sees (shared storage).
        address: a running Ray cluster (``HEAD:6379``); ``None`` starts a local Ray for this call.
        max_parallel: at most this many runs at once (default: as many as the CPUs/GPUs allow).
        cpus_per_run: CPUs reserved per run, and its torch threads.
        gpus_per_run: GPUs reserved per run (a fraction shares one GPU between runs).
        progress_every: seconds between progress tables.
        methods: train only these methods' runs (a sweep in waves); the rest are ``left``.

    Finished runs are skipped and unfinished ones resumed, so rerunning a sweep after a crash or
    Ctrl-C continues it. A failed run is reported in the summary and does not stop the others.
    """
    if cpus_per_run < 1:
        raise UserError(f"--cpus-per-run must be at least 1, got {cpus_per_run}")
    if not math.isfinite(gpus_per_run) or gpus_per_run < 0:
        raise UserError(f"--gpus-per-run must be a finite number >= 0, got {gpus_per_run}")
    if max_parallel is not None and max_parallel < 1:
        raise UserError(f"--max-parallel must be at least 1, got {max_parallel}")
    unknown = sorted(set(methods or []) - {spec.config.method for spec in sweep.runs})
    if unknown:
        raise UserError(f"--methods: {', '.join(unknown)} not among the sweep's methods")
    out_dir = out_dir.resolve()  # Ray workers need not share the driver's working directory
    start = time.perf_counter()
    results: dict[str, RunResult] = {}
    reused: dict[str, str] = {}
    todo: list[RunSpec] = []
    for spec in sweep.runs:
        finished_steps = RunDirectory(out_dir / spec.name).finished_steps()
        other = reusable_run(out_dir, sweep, spec) if finished_steps is None else None
        if finished_steps is not None:
            results[spec.name] = RunResult(spec.name, "skipped", finished_steps, 0.0)
        elif other is not None:
            reused[spec.name] = os.path.relpath(other, out_dir)
            steps = RunDirectory(other).finished_steps() or 0
            results[spec.name] = RunResult(spec.name, "reused", steps, 0.0)
        elif methods and spec.config.method not in methods:
            results[spec.name] = RunResult(spec.name, "left", 0, 0.0)
        else:
            todo.append(spec)
    sweep.save(out_dir, reused)
    # Seed by seed: a sweep stopped part-way has every arm at the same number of seeds.
    todo.sort(key=lambda spec: spec.config.seed)
    counts = Counter(result.status for result in results.values())
    parts = [f"{counts['skipped']} finished before"]
    parts += [f"{counts['reused']} reused from {', '.join(sweep.reuse)}"] if reused else []
    parts += [f"{counts['left']} left for other --methods"] if counts["left"] else []
    print(
        f"sweep {sweep.name}: {len(sweep.runs)} runs ({sweep.total_steps():,} agent steps), "
        f"{', '.join(parts)}, {len(todo)} to train, in {out_dir}",
        flush=True,
    )

    started_ray = False
    if todo:
        started_ray = _connect(address, max_parallel, cpus_per_run)
    try:
        if todo:
            limit = _parallel_limit(max_parallel, cpus_per_run, gpus_per_run)
            # A task whose worker or node died runs again elsewhere and resumes its run;
            # train_run returns the run's own failures, which Ray never retries.
            remote = ray.remote(
                num_cpus=cpus_per_run,
                num_gpus=gpus_per_run,
                max_retries=MAX_ATTEMPTS - 1,
                retry_exceptions=False,
            )
            task = remote(train_run_on_worker)
            roots = {reward_import_root(spec.config.method) for spec in todo}
            import_path = sorted(root for root in roots if root is not None)
            _drive(
                task,
                todo,
                out_dir,
                import_path,
                limit,
                cpus_per_run,
                results,
                start,
                progress_every,
            )
    finally:
        if started_ray:
            ray.shutdown()
    ordered = tuple(results[spec.name] for spec in sweep.runs)
    return SweepSummary(sweep.name, out_dir, ordered, time.perf_counter() - start)


def _connect(address: str | None, max_parallel: int | None, cpus_per_run: int) -> bool:
    """Join ``address``, or start a light local Ray; True if this call started it."""
    if ray.is_initialized():
        return False
    if address is None:
        available = os.cpu_count() or 1
        if cpus_per_run > available:
            raise UserError(f"--cpus-per-run {cpus_per_run} is more than the {available} CPUs here")
        num_cpus = min(available, max_parallel * cpus_per_run) if max_parallel else available
        # "local": a Ray of its own, even where another Ray runs on this machine (without it,
        # ray.init joins the newest one it finds, and refuses num_cpus there).
        ray.init(
            address="local",
            num_cpus=num_cpus,
            include_dashboard=False,
            log_to_driver=False,
            logging_level=logging.WARNING,
        )
        stop_on_sigterm()  # Ray's handler dumps a C++ stack trace; ours stops in one line
    else:
        _check_reachable(address)
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
            stop_on_sigterm()
        except ConnectionError as exc:
            raise UserError(
                f"cannot reach a Ray cluster at {address} ({exc}); start one with "
                "'ray start --head' or drop --address"
            ) from None
    return True


def _check_reachable(address: str) -> None:
    """Fail fast on a HOST:PORT nobody listens on: ray.init retries such an address for minutes."""
    match = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)", address)
    if match is None:  # "auto", or a form Ray resolves itself
        return
    try:
        socket.create_connection((match[1], int(match[2])), timeout=5).close()
    except OSError as exc:
        raise UserError(
            f"no Ray cluster answers at {address} ({exc.strerror or exc}); start one with "
            "'ray start --head --port 6379' there, or drop --address to run locally"
        ) from None


def _parallel_limit(max_parallel: int | None, cpus_per_run: int, gpus_per_run: float) -> int:
    """How many runs to keep in flight: what the cluster holds, capped by ``max_parallel``."""
    resources = ray.cluster_resources()
    fits = int(resources.get("CPU", 0) // cpus_per_run)
    if gpus_per_run:
        fits = min(fits, int(resources.get("GPU", 0) // gpus_per_run))
    if fits < 1:
        raise UserError(
            f"no Ray node has {cpus_per_run} CPU(s) and {gpus_per_run} GPU(s) for a run "
            f"(cluster: {resources.get('CPU', 0):g} CPUs, {resources.get('GPU', 0):g} GPUs)"
        )
    return min(fits, max_parallel) if max_parallel else fits


def _drive(
    task: ray.remote_function.RemoteFunction,
    todo: list[RunSpec],
    out_dir: Path,
    import_path: list[str],
    limit: int,
    cpus_per_run: int,
    results: dict[str, RunResult],
    start: float,
    progress_every: float,
) -> None:
    """Keep ``limit`` runs in flight until all have ended, printing progress as they go."""
    queue = list(todo)
    in_flight: dict[ray.ObjectRef, RunSpec] = {}
    last_table = time.perf_counter()
    while queue or in_flight:
        while queue and len(in_flight) < limit:
            spec = queue.pop(0)
            config = dataclasses.replace(spec.config, torch_threads=cpus_per_run)
            in_flight[task.remote(spec.name, config, out_dir / spec.name, import_path)] = spec
        ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=progress_every)
        for ref in ready:
            spec = in_flight.pop(ref)
            try:
                result = ray.get(ref)
            except ray.exceptions.RayError as exc:  # the worker died (killed, out of memory...)
                first_line = (str(exc).splitlines() or ["worker died"])[0]
                error = f"{type(exc).__name__}: {first_line}"
                result = RunResult(spec.name, "failed", 0, 0.0, error)
            results[spec.name] = result
            detail = f": {result.error}" if result.error else ""
            stamp = _duration(time.perf_counter() - start)
            print(
                f"[{stamp:>7}] {result.name} {result.status} "
                f"({result.global_step:,} steps, {_duration(result.seconds)}){detail}",
                flush=True,
            )
        if time.perf_counter() - last_table >= progress_every and in_flight:
            print(
                _progress_table(
                    list(in_flight.values()),
                    out_dir,
                    results,
                    len(queue),
                    time.perf_counter() - start,
                ),
                flush=True,
            )
            last_table = time.perf_counter()


def _progress_table(
    running: list[RunSpec],
    out_dir: Path,
    results: dict[str, RunResult],
    queued: int,
    elapsed: float,
) -> str:
    """Counts, total steps/s, and where each running run is (from its metrics.csv)."""
    rows, total_sps = [], 0.0
    for spec in running:
        metrics = RunDirectory(out_dir / spec.name).metrics_log().rows()
        step = int(metrics[-1]["global_step"]) if metrics else 0
        sps = float(metrics[-1]["sps"]) if metrics else 0.0
        total_sps += sps
        rows.append(f"    {spec.name:<40} {step:>10,}/{spec.config.steps:<10,} {sps:>6.0f} steps/s")
    ended = list(results.values())
    head = (
        f"[{_duration(elapsed):>7}] {sum(r.status not in ('failed', 'left') for r in ended)} "
        "finished, "
        f"{len(running)} running, {sum(r.status == 'failed' for r in ended)} failed, "
        f"{queued} queued | {total_sps:.0f} steps/s"
    )
    return "\n".join([head, *rows])


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f}s"
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"
