"""Where a :class:`~noisy_agents.config.TrainConfig` meets the reward and env registries.

``config.py`` and ``runs.py`` know no method and no env, so they sit below both. A config is
resolved here: its method's and its env's options checked and filled in, defaults included,
so that a run's ``config.json`` says what ran even after a default changes. Two configs are the
same experiment when their resolved forms agree, and a run directory is created or continued
only under that check.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict
from pathlib import Path

from noisy_agents.config import RUNTIME_KEYS, TrainConfig
from noisy_agents.envs import resolved_env_options
from noisy_agents.errors import UserError
from noisy_agents.rewards import reward_class, saved_reward_options
from noisy_agents.runs import RunDirectory


def resolve_config(config: TrainConfig) -> TrainConfig:
    """``config`` with every option of its method and of its env filled in, defaults included,
    and a saved run's options of an older version of the method mapped to today's
    (:func:`~noisy_agents.rewards.saved_reward_options`). Raises :class:`UserError` for an
    unknown method, env or option. Idempotent; comparisons go through it."""
    Options = reward_class(config.method).Options
    overrides = saved_reward_options(config.method, dict(config.reward_options))
    if "precision" in Options.defaults():
        # The reward module's networks compute in the run's precision, as its policy does.
        overrides["precision"] = config.precision
    options = Options.parse(config.method, overrides)
    # Through JSON, so that tuples compare equal to what a saved config.json reads back.
    filled = json.loads(
        json.dumps(
            {
                "reward_options": asdict(options),
                "env_options": resolved_env_options(config.env, config.env_options),
            }
        )
    )
    return dataclasses.replace(config, **filled)


def config_differences(config: TrainConfig, other: TrainConfig) -> list[str]:
    """Keys, runtime ones aside, whose resolved values differ (``reward_options.max_events``
    for one option): non-empty means another experiment. A run saved with overrides only is
    compared with today's defaults filled in."""
    mine, theirs = resolve_config(config).to_dict(), resolve_config(other).to_dict()
    changed = []
    for key in sorted(mine):
        if key in RUNTIME_KEYS or mine[key] == theirs[key]:
            continue
        if isinstance(mine[key], dict) and isinstance(theirs[key], dict):
            changed += [
                f"{key}.{name}"
                for name in sorted(set(mine[key]) | set(theirs[key]))
                if mine[key].get(name) != theirs[key].get(name)
            ]
        else:
            changed.append(key)
    return changed


def create_run(path: str | Path, config: TrainConfig) -> RunDirectory:
    """A new run directory at ``path`` holding ``config`` resolved (see
    :meth:`RunDirectory.create`): a config that cannot run gets no directory."""
    return RunDirectory.create(path, resolve_config(config))


def continue_run(
    path: str | Path, config: TrainConfig | None = None
) -> tuple[RunDirectory, TrainConfig, bool]:
    """The run at ``path``, its config, and whether it resumes from a checkpoint: the one
    lifecycle of ``train``, ``resume`` and sweeps.

    A directory without a run is created (``config`` is then required); a run that stopped
    before its first checkpoint (a failed start) starts afresh, without its partial logs; any
    other run resumes from its latest checkpoint, with its own config.json, which must be the
    experiment ``config`` asks for (runtime keys aside). A finished run resumes too, to
    nothing: see :meth:`RunDirectory.finished_steps`.
    """
    run = RunDirectory(path)
    if not run.config_path.exists():
        if config is None:
            RunDirectory.open(path)  # raises: says what is missing
        return create_run(path, config), config, False
    run = RunDirectory.open(path)
    saved = run.config()
    if config is not None:
        changed = ", ".join(config_differences(config, saved))
        if changed:
            raise UserError(
                f"{run.path} holds a run with another config (differs in: {changed}); "
                "use another directory, or delete that run"
            )
    if run.failed_start() and run.finished_steps() is None:
        return create_run(path, saved), saved, False
    return run, saved, True
