"""The ``noisy-agents`` command line: train, resume, evaluate, events, record, sweep, plot,
report, bench, sounds."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from noisy_agents import __version__
from noisy_agents.config import CHOICES, MAX_SEED, POSITIVE_INTS, TrainConfig, check_torch_threads
from noisy_agents.errors import Terminated, UserError, sigterm_received, stop_on_sigterm
from noisy_agents.experiments.aggregate import CURVE_KINDS, run_summary
from noisy_agents.experiments.spec import directory_name, preset_config, preset_files
from noisy_agents.nn import DEVICES, PRECISIONS, select_device
from noisy_agents.runs import check_output


def parse_key_values(pairs: list[str], flag: str) -> dict[str, Any]:
    """``["a=1", "b=x"]`` -> ``{"a": 1, "b": "x"}``; values are Python literals where they parse,
    else floats where ``float`` reads them (``nan``, ``inf``), else strings."""
    values: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise UserError(f"{flag} takes KEY=VALUE, got '{pair}'")
        values[key.replace("-", "_")] = _literal(raw)
    return values


def _literal(raw: str) -> Any:
    try:
        return ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        pass
    try:
        return float(raw)
    except ValueError:
        return raw


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got '{text}'") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def seed_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got '{text}'") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed is an integer in [0, 2**32 - 1], got {value}")
    return value


def output_file(what: str, *suffixes: str) -> Callable[[str], str]:
    """The argparse type of a file a command writes: a name, not an existing directory, not in
    a run directory, with one of ``suffixes``, in a folder that can be written
    (:func:`~noisy_agents.runs.check_output`)."""

    def check(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError("expected a file name, got ''")
        if Path(text).is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a directory; name a file in it")
        try:
            check_output(text, what, suffixes)
        except UserError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    return check


def output_directory(what: str) -> Callable[[str], str]:
    """The argparse type of a directory a command writes into: not empty, not an existing file,
    not in a run directory, and writable."""

    def check(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError("expected a directory name, got ''")
        if Path(text).is_file():
            raise argparse.ArgumentTypeError(f"{text} is a file; name a directory")
        try:
            check_output(text, what)
        except UserError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    return check


class ErrorLineParser(argparse.ArgumentParser):
    """argparse with our error format: one ``error:`` line on stderr, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``message`` as one ``error:`` line and exit with status 2."""
        print(f"error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(2)


# ------------------------------------------------------------------------------ train
#: TrainConfig fields that are not a flag of their own: options come as KEY=VALUE, and the
#: progress bar is turned off with --no-progress.
NOT_FLAGS = ("reward_options", "env_options", "progress")


def config_flags() -> list[dataclasses.Field]:
    """The TrainConfig fields that are flags of ``train``, in the dataclass's order."""
    return [f for f in dataclasses.fields(TrainConfig) if f.name not in NOT_FLAGS]


def add_train_parser(commands: argparse._SubParsersAction) -> None:
    defaults = TrainConfig()
    train = commands.add_parser("train", help="train an agent (default: AEP on Frostbite, minutes)")
    train.add_argument(
        "--preset",
        choices=sorted(preset_files()),
        metavar="PRESET",
        help="start from the first run of a sweep preset (its env, method, seed and train "
        "values; 'sweep --list' lists them), then the flags",
    )
    for spec in config_flags():
        flag = "--" + spec.name.replace("_", "-")
        default = getattr(defaults, spec.name)
        help_text = f"{spec.metadata['help']} (default {default})"
        if isinstance(default, bool):
            train.add_argument(flag, action=argparse.BooleanOptionalAction, help=help_text)
        elif spec.name in POSITIVE_INTS:
            train.add_argument(flag, type=positive_int, help=help_text)
        elif spec.name in CHOICES:
            train.add_argument(flag, choices=CHOICES[spec.name], help=help_text)
        else:
            kind = str if default is None else type(default)
            train.add_argument(flag, type=kind, help=help_text)
    train.add_argument(
        "--reward-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the method, repeatable (--help-options lists them)",
    )
    train.add_argument(
        "--env-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="environment option, e.g. sticky_actions=0 (repeatable)",
    )
    train.add_argument(
        "--help-options", action="store_true", help="list the method's options and exit"
    )
    train.add_argument(
        "--no-progress", action="store_true", help="no progress bar: a plain line a minute"
    )
    train.set_defaults(run=run_train)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    values = preset_config(args.preset, args.method).to_dict() if args.preset else {}
    for spec in config_flags():
        if getattr(args, spec.name) is not None:
            values[spec.name] = getattr(args, spec.name)
    reward_options = dict(values.get("reward_options", {}))
    reward_options.update(parse_key_values(args.reward_option, "--reward-option"))
    values["reward_options"] = reward_options
    values["env_options"] = {
        **values.get("env_options", {}),
        **parse_key_values(args.env_option, "--env-option"),
    }
    values["progress"] = not args.no_progress
    config = TrainConfig.from_dict(values)
    if config.run_dir is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        env, method = directory_name(config.env), directory_name(config.method)
        config.run_dir = str(Path("runs") / f"{env}-{method}-s{config.seed}-{stamp}")
    return config


def method_options_help(method: str) -> str:
    """The options of ``method`` with their defaults, types and docs."""
    from noisy_agents.rewards import reward_class

    cls = reward_class(method)
    summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
    lines = [f"{method}: {summary}", "options (--reward-option KEY=VALUE):"]
    docs = cls.Options.docs()
    for key, default in cls.Options.defaults().items():
        lines.append(f"  {key:<20} {default!r:<12} {type(default).__name__:<6} {docs[key]}")
    if len(lines) == 2:
        lines.append("  none")
    return "\n".join(line.rstrip() for line in lines)


def run_train(args: argparse.Namespace) -> int:
    from noisy_agents.agent.trainer import Trainer
    from noisy_agents.resolution import create_run
    from noisy_agents.tracking import check_tracker

    if args.help_options:
        print(method_options_help(args.method or TrainConfig.method))
        return 0
    config = config_from_args(args)
    config.validate()
    check_tracker(config.track)
    note = config.steps_note()
    if note:  # before anything is built: the rounding is the user's to know first
        print(f"note: {note}", file=sys.stderr)
    run = create_run(config.run_dir, config)
    try:
        trainer = Trainer(config, run)
    except UserError:
        run.discard()  # an env or method that does not build leaves no run behind
        raise
    print(f"run directory: {run.path}")
    args.go_on = f"'noisy-agents resume {run.path}' continues from the last checkpoint"
    # A run stopped before its first checkpoint leaves a directory this command starts afresh.
    trainer.train()
    print(run_summary(run.path))
    return 0


# ----------------------------------------------------------------------------- resume
def run_resume(args: argparse.Namespace) -> int:
    from noisy_agents.agent.trainer import Trainer
    from noisy_agents.resolution import continue_run

    run, config, resume = continue_run(args.run_dir)
    config.progress = not args.no_progress
    if args.torch_threads is not None:
        config.torch_threads = args.torch_threads
    trainer = Trainer(config, run, resume=resume)  # checks the checkpoint against config.json
    if trainer.finished:
        run.mark_finished(trainer.global_step)
        trainer.close()
        print(f"{run.path} already finished ({trainer.global_step} steps)")
        return 0
    if resume:
        print(f"resuming {run.path} at update {trainer.update} ({trainer.global_step} steps)")
    else:
        print(f"{run.path} stopped before its first checkpoint: starting it afresh")
    args.go_on = f"'noisy-agents resume {run.path}' continues from the last checkpoint"
    trainer.train()
    print(run_summary(run.path))
    return 0


# --------------------------------------------------------------------------- evaluate
def run_evaluate(args: argparse.Namespace) -> int:
    from noisy_agents.evaluation import evaluate_run

    print(
        json.dumps(evaluate_run(args.run_dir, args.episodes, args.seed, args.max_steps), indent=2)
    )
    return 0


def run_events(args: argparse.Namespace) -> int:
    from noisy_agents.gallery import draw_event_gallery

    path = draw_event_gallery(args.run_dir)
    print(f"event gallery: {path}")
    return 0


def run_record(args: argparse.Namespace) -> int:
    if args.scripted:
        from noisy_agents.envs.physics import record_scripted_rollout

        if args.run_dir is not None:
            raise UserError("--scripted plays a scripted Billiard rollout: give no RUN_DIR with it")
        record = record_scripted_rollout(args.out, seed=args.seed, steps=args.steps)
        print(f"video with sound: {record.path} (collisions at steps {record.collision_steps})")
        return 0
    if args.run_dir is None:
        raise UserError("give a RUN_DIR to record its policy, or --scripted for a Billiard demo")
    from noisy_agents.evaluation import record_run

    path = record_run(args.run_dir, args.out, args.steps, args.seed)
    print(f"video with sound: {path}")
    return 0


def run_sweep(args: argparse.Namespace) -> int:
    from noisy_agents.experiments import list_presets, load_sweep
    from noisy_agents.experiments.spec import check_envs

    if args.list:
        for name, description in list_presets():
            print(f"{name:<22} {description}")
        return 0
    if args.preset is None:
        raise UserError("give a preset name or a sweep YAML file (see 'noisy-agents sweep --list')")
    sweep = load_sweep(args.preset)
    check_envs(sweep)
    from noisy_agents.experiments.sweep import run_sweep as run

    out = Path(args.out) if args.out else Path("runs") / sweep.name
    args.go_on = (
        f"'noisy-agents sweep {args.preset} --out {out}' goes on where it stopped (finished "
        "runs are skipped, the others resume from their checkpoints)"
    )
    summary = run(
        sweep,
        out,
        args.address,
        args.max_parallel,
        args.cpus_per_run,
        args.gpus_per_run,
        methods=args.methods,
    )
    print(summary.table())
    return 1 if summary.failed else 0


def run_plot(args: argparse.Namespace) -> int:
    from noisy_agents.experiments.plots import plot_runs

    print(f"plot: {plot_runs([Path(d) for d in args.run_dirs], Path(args.out), args.kind)}")
    return 0


def run_report(args: argparse.Namespace) -> int:
    if not (args.out or args.html):
        raise UserError("report writes --out F.md, --html DIR or both: name at least one")
    if args.sounds and not args.html:
        raise UserError("--sounds adds pages to the web report: give --html DIR too")
    if args.html:
        from noisy_agents.atomic import check_replaceable
        from noisy_agents.experiments.site import INDEX

        check_replaceable(args.html, "the web report", INDEX)  # before --out is written
    if args.out:
        from noisy_agents.experiments.report import write_report

        path = write_report(Path(args.sweep_dir), Path(args.out), args.metric, args.finished)
        print(f"report: {path}")
    if args.html:
        from noisy_agents.experiments.site import write_site

        sounds = [Path(d) for d in args.sounds]
        index = write_site(
            Path(args.sweep_dir), Path(args.html), args.metric, args.finished, sounds
        )
        print(f"web report: {index} (open it in a browser: no server needed)")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    from noisy_agents.bench import WARMUP_UPDATES, run_benchmarks
    from noisy_agents.rewards import REWARDS, reward_class

    check_torch_threads(args.torch_threads)
    if args.updates <= WARMUP_UPDATES:
        raise UserError(
            f"--updates must be more than the {WARMUP_UPDATES} untimed warm-up updates, "
            f"got {args.updates}"
        )
    unknown = [m for m in args.methods or () if m not in REWARDS and ":" not in m]
    if unknown:
        raise UserError(f"unknown method(s) {', '.join(unknown)}; choose from {', '.join(REWARDS)}")
    for method in args.methods or ():
        reward_class(method)  # a package.module:Class method imports, or says why not
    table = run_benchmarks(
        args.methods or list(REWARDS),
        updates=args.updates,
        seconds=args.seconds,
        repeats=args.repeats,
        device=select_device(args.device).type,
        torch_threads=args.torch_threads,
        precision=args.precision,
    )
    print(table)
    if args.out:
        from noisy_agents.atomic import replaced_file

        with replaced_file(args.out) as partial:
            partial.write_text(table + "\n")
    return 0


def run_sounds(args: argparse.Namespace) -> int:
    from noisy_agents.envs import resolve_env_name
    from noisy_agents.experiments.sounds import analyse

    for env in args.envs:
        resolve_env_name(env)  # every name checked before anything is recorded
    policy = None if args.policy == "random" else args.policy
    if policy is not None:
        from noisy_agents.runs import RunDirectory

        RunDirectory.open(policy)
    profiles = analyse(args.envs, args.out, args.steps, args.num_envs, args.seed, policy)
    width = max(len(p.env) for p in profiles)
    for p in profiles:
        print(f"{p.env:<{width}}  {p.category:<13}  {p.reason}")
    print(f"sound analysis: {Path(args.out) / 'sounds.md'} (and sounds.csv, per-env figures)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = ErrorLineParser(prog="noisy-agents", description=__doc__)
    parser.add_argument("--version", action="version", version=f"noisy-agents {__version__}")
    commands = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=ErrorLineParser
    )
    add_train_parser(commands)

    resume = commands.add_parser("resume", help="continue a killed run from its last checkpoint")
    resume.add_argument("run_dir")
    resume.add_argument(
        "--no-progress", action="store_true", help="no progress bar: a plain line a minute"
    )
    resume.add_argument(
        "--torch-threads", type=int, help="instead of the run's own (say, on a smaller machine)"
    )
    resume.set_defaults(run=run_resume)

    evaluate = commands.add_parser("evaluate", help="play the saved policy, print JSON returns")
    evaluate.add_argument("run_dir")
    evaluate.add_argument("--episodes", type=positive_int, default=5)
    evaluate.add_argument("--seed", type=seed_int, default=12345)
    evaluate.add_argument("--max-steps", type=positive_int, default=4500, help="per episode")
    evaluate.set_defaults(run=run_evaluate)

    events = commands.add_parser("events", help="draw the event gallery (frames + spectrograms)")
    events.add_argument("run_dir")
    events.set_defaults(run=run_events)

    record = commands.add_parser("record", help="MP4 with sound of the saved policy playing")
    record.add_argument("run_dir", nargs="?", help="a run directory (omit with --scripted)")
    record.add_argument("--scripted", action="store_true", help="a scripted Billiard rollout")
    record.add_argument(
        "--out", required=True, type=output_file("the video", ".mp4"), help="MP4 file"
    )
    record.add_argument("--steps", type=positive_int, default=600)
    record.add_argument("--seed", type=seed_int, default=0)
    record.set_defaults(run=run_record)

    sweep = commands.add_parser("sweep", help="run a preset or YAML sweep of runs on Ray")
    sweep.add_argument("preset", nargs="?", metavar="PRESET|FILE.yaml")
    sweep.add_argument("--list", action="store_true", help="list the shipped presets")
    sweep.add_argument(
        "--out",
        type=output_directory("the sweep directory"),
        help="sweep directory (default runs/<sweep name>)",
    )
    sweep.add_argument("--address", help="join a Ray cluster (default: start a local Ray)")
    sweep.add_argument("--max-parallel", type=positive_int, help="runs at a time")
    sweep.add_argument("--cpus-per-run", type=positive_int, default=1)
    sweep.add_argument("--gpus-per-run", type=float, default=0.0)
    sweep.add_argument(
        "--methods", nargs="+", metavar="M", help="train only these methods' runs (a wave)"
    )
    sweep.set_defaults(run=run_sweep)

    plot = commands.add_parser("plot", help="learning curves of run directories (mean +- std)")
    plot.add_argument("run_dirs", nargs="+", metavar="DIR")
    plot.add_argument("--out", required=True, type=output_file("the plot", ".png"), help="PNG file")
    plot.add_argument("--kind", choices=("auto", *CURVE_KINDS), default="auto")
    plot.set_defaults(run=run_plot)

    report = commands.add_parser(
        "report", help="markdown tables and plots of a sweep, or a web report with its sounds"
    )
    report.add_argument("sweep_dir")
    report.add_argument("--out", type=output_file("the report", ".md"), help="markdown file")
    report.add_argument(
        "--html",
        type=output_directory("the web report"),
        help="web report directory (open its index.html)",
    )
    report.add_argument(
        "--sounds",
        nargs="+",
        default=[],
        metavar="DIR",
        help="with --html: a page for each 'noisy-agents sounds' output directory",
    )
    report.add_argument("--metric", choices=("mean", "max"), help="default: the sweep's own")
    report.add_argument(
        "--finished", action="store_true", help="only runs a sweep marked finished (a record)"
    )
    report.set_defaults(run=run_report)

    bench = commands.add_parser(
        "bench", help="one table of env, feature and training speeds and peak memory here"
    )
    bench.add_argument("--methods", nargs="+", metavar="METHOD", help="default: all")
    bench.add_argument(
        "--updates", type=positive_int, default=6, help="per training run (the first 2 untimed)"
    )
    bench.add_argument("--repeats", type=positive_int, default=1, help="rounds of training runs")
    bench.add_argument("--seconds", type=positive_int, default=5, help="per env benchmark")
    bench.add_argument("--device", choices=DEVICES, default="auto")
    bench.add_argument("--torch-threads", type=int, default=0, help="0: one per core")
    bench.add_argument(
        "--precision", choices=PRECISIONS, default="float32", help="of this project's networks"
    )
    bench.add_argument(
        "--out",
        type=output_file("the benchmark table", ".md"),
        help="also write the table (markdown) to this file",
    )
    bench.set_defaults(run=run_bench)

    sounds = commands.add_parser(
        "sounds", help="what an env's sounds mean: event-, action-driven or background, from data"
    )
    sounds.add_argument("envs", nargs="+", metavar="ENV")
    sounds.add_argument(
        "--steps", type=positive_int, default=4096, help="agent steps per env, over all envs"
    )
    sounds.add_argument("--num-envs", type=positive_int, default=8)
    sounds.add_argument("--seed", type=seed_int, default=0)
    sounds.add_argument(
        "--policy", default="random", help="random (default), or a run directory to play"
    )
    sounds.add_argument(
        "--out",
        type=output_directory("the sound analysis"),
        default="sounds",
        help="output directory (default sounds/)",
    )
    sounds.set_defaults(run=run_sounds)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    stop_on_sigterm()
    try:
        return args.run(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return _stopped(args, isinstance(exc, Terminated) or sigterm_received.is_set())
    except Exception:
        # SIGTERM that lands in a library's C code can come out as another error there (the
        # ImportError of a module whose initialisation it cut short).
        if not sigterm_received.is_set():
            raise
        return _stopped(args, terminated=True)


def _stopped(args: argparse.Namespace, terminated: bool) -> int:
    """Say that the command stopped and how to go on, from the command that was stopped (train,
    resume, sweep), or nothing; the shell's exit status for SIGTERM or Ctrl-C."""
    hint = getattr(args, "go_on", None)
    what = "terminated (SIGTERM)" if terminated else "interrupted"
    print(f"{what}: {hint}" if hint else what, file=sys.stderr)
    return 143 if terminated else 130
