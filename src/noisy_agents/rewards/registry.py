"""Intrinsic rewards by CLI name: ``register`` adds a class, ``make_reward`` builds one.

A method is named by its registered name (``aep``, ``rnd``, ...) or, for a user's own
:class:`IntrinsicReward` subclass that nothing registers, by where it is defined:
``package.module:Class``. Every place that takes a method (``--method``, sweep files, config.json,
``resume``, ``report``, Ray workers) resolves it here, through :func:`reward_class`.
"""

from __future__ import annotations

import difflib
import importlib
import inspect
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import torch

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.protocol import (
    EnvSpec,
    IntrinsicReward,
    NoIntrinsicReward,
    UniformRandomPolicy,
)

RewardClass = TypeVar("RewardClass", bound=type[IntrinsicReward])

REWARDS: dict[str, type[IntrinsicReward]] = {}
#: ``package.module:Class``: a module Python imports, then a class (or ``Outer.Inner``) in it.
IMPORTED_NAME = re.compile(
    r"(?P<module>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*):(?P<qualname>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)"
)


def register(name: str) -> Callable[[RewardClass], RewardClass]:
    """Class decorator: make ``cls`` available as ``--method name``."""

    def add(cls: RewardClass) -> RewardClass:
        if name in REWARDS:
            raise ValueError(f"intrinsic reward '{name}' is registered twice")
        cls.name = name
        REWARDS[name] = cls
        return cls

    return add


register("ppo")(NoIntrinsicReward)
register("random")(UniformRandomPolicy)


def reward_options(name: str) -> dict[str, Any]:
    """The options of method ``name`` with their defaults."""
    return reward_class(name).Options.defaults()


def reward_class(name: str) -> type[IntrinsicReward]:
    """The class of method ``name``: the one registered as ``name``, or, for
    ``package.module:Class``, that class of that module (imported here, with the working
    directory on the import path as ``python -m`` has it, so the console script finds a module
    beside the user too). Raises :class:`UserError` for an unknown name, a module that does not
    import, a missing class, or one that is not a concrete :class:`IntrinsicReward`."""
    if name in REWARDS:
        return REWARDS[name]
    if ":" in name:
        return _imported_reward(name)
    close = difflib.get_close_matches(name, list(REWARDS), n=3)
    hint = (
        f"did you mean {', '.join(close)}?"
        if close
        else f"known: {', '.join(REWARDS)}, or your own as package.module:Class"
    )
    raise UserError(f"unknown method '{name}'; {hint}")


def reward_import_root(name: str) -> str | None:
    """The directory another process needs on its import path to build method ``name``: where
    the top-level package of a ``package.module:Class`` method's module was found here.
    ``None`` for a registered method (importing :mod:`noisy_agents` registers it). Ray workers
    of a sweep get it, since they start in other directories with other paths."""
    if name in REWARDS:
        return None
    reward_class(name)  # imports the module, or raises
    top = sys.modules[name.partition(":")[0].partition(".")[0]]
    if hasattr(top, "__path__"):  # a package (a namespace one has no __file__)
        return os.path.abspath(Path(next(iter(top.__path__))).parent)
    return os.path.abspath(Path(top.__file__).parent) if getattr(top, "__file__", None) else None


def _imported_reward(name: str) -> type[IntrinsicReward]:
    """The class ``package.module:Class`` names, imported, checked, and given ``name`` as its
    method name unless it is registered under one (errors and logs name the method)."""
    match = IMPORTED_NAME.fullmatch(name)
    if match is None:
        raise UserError(
            f"unknown method '{name}': neither a registered method nor package.module:Class "
            "(a module Python can import, then a class in it)"
        )
    module_name, qualname = match["module"], match["qualname"]
    module = _import_module(name, module_name)
    found: Any = module
    for part in qualname.split("."):
        found = getattr(found, part, None)
    if found is None:
        own = sorted(
            key
            for key, value in vars(module).items()
            if isinstance(value, type) and issubclass(value, IntrinsicReward)
            if value.__module__ == module.__name__
        )
        where = f"{module_name} ({getattr(module, '__file__', None) or 'no file'})"
        listed = f"its IntrinsicReward classes: {', '.join(own)}" if own else "it defines none"
        raise UserError(f"method '{name}': {where} has no '{qualname}'; {listed}")
    if not (isinstance(found, type) and issubclass(found, IntrinsicReward)):
        what = "a class" if isinstance(found, type) else f"a {type(found).__name__}"
        raise UserError(
            f"method '{name}': {qualname} is {what}, not a subclass of "
            "noisy_agents.rewards.IntrinsicReward"
        )
    if inspect.isabstract(found):
        missing = ", ".join(sorted(found.__abstractmethods__))
        raise UserError(f"method '{name}': {qualname} does not implement {missing}")
    if "name" not in vars(found):
        found.name = name
    return found


def _import_module(name: str, module_name: str) -> Any:
    """Module ``module_name`` of method ``name``, imported with the working directory on the
    import path; its failure is one :class:`UserError` (the user's code, not ours, failed)."""
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # last: a file here never shadows an installed package
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (module_name + ".").startswith(exc.name + "."):
            raise UserError(
                f"method '{name}': no module '{exc.name}' to import; run from the directory that "
                "holds it, or add that directory to PYTHONPATH"
            ) from None
        raise UserError(f"method '{name}': importing {module_name} failed: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - whatever the user's module raises, in one line
        first_line = (str(exc).splitlines() or [""])[0]
        raise UserError(
            f"method '{name}': importing {module_name} failed: {type(exc).__name__}: {first_line}"
        ) from None


def make_reward(
    name: str, spec: EnvSpec, device: str | torch.device, seed: int = 0, **options: Any
) -> IntrinsicReward:
    """Build method ``name`` on ``device`` (``"cpu"``, ``"cuda:0"`` or a ``torch.device``);
    ``options`` must be among :func:`reward_options` of it."""
    check_reward_options(name, options)
    # Modules read ``device.type`` (autocast, generators), which a string lacks.
    return reward_class(name)(spec, torch.device(device), seed, **options)


def saved_reward_options(name: str, options: dict[str, Any]) -> dict[str, Any]:
    """The options a run saved for method ``name`` as today's version of it takes them
    (:meth:`IntrinsicReward.saved_options`). Unchanged where ``name`` does not resolve in this
    process (a method since removed, a user's module not importable here): reading a run needs
    no method (``report`` reads runs from anywhere); building one (``resume``) still fails on it."""
    try:
        cls = reward_class(name)
    except UserError:
        return options
    return cls.saved_options(options)


def check_reward_options(name: str, options: dict[str, Any]) -> None:
    """Raise :class:`UserError` if ``name`` is unknown, or ``options`` has a key it does not take,
    a value of another type than the option's default (an int where a float is expected is
    fine; floats must be finite) or out of the method's ranges."""
    reward_class(name).Options.parse(name, options)
