"""Env families: each kind of environment the package makes (Atari games, ViZDoom scenarios, the
Billiard world, any hearing Gymnasium id) says, in one :class:`EnvFamily`, how its names are
recognised, how one env of it is built and which options it takes.

:func:`~noisy_agents.envs.resolve_env_name`, :func:`~noisy_agents.envs.make_single_env`,
:func:`~noisy_agents.envs.resolved_env_options` and the Gymnasium ids
(:mod:`~noisy_agents.envs.registration`) read :data:`ENV_FAMILIES` and nothing else, so a family
of one's own, registered with
:func:`~noisy_agents.envs.registration.register_env_family`, works everywhere a built-in one
does: ``envs.make``, ``--env``, sweep files, config.json and ``gymnasium.make``.
"""

from __future__ import annotations

import functools
import inspect
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from noisy_agents.envs.doom import DOOM_SCENARIOS, make_doom_env, resolve_scenario
from noisy_agents.envs.hearing import hearing
from noisy_agents.errors import UserError

BILLIARD = "Billiard"
#: Options of a Gymnasium id that go to :func:`~noisy_agents.envs.hearing.hearing`, not to
#: ``gym.make``.
HEARING_OPTIONS = ("image_key", "sound_key", "sample_rate", "image_size", "frame_stack")
#: Options that change how a run is watched, not what it trains on.
DISPLAY_OPTIONS = ("render_mode", "render_size")


@dataclass(frozen=True)
class EnvFamily:
    """One family of environments that hear, as
    :func:`~noisy_agents.envs.registration.register_env_family` takes it.

    Families are asked in the order they were registered (the built-ins first: Billiard, Doom,
    Atari, then any Gymnasium id), and the first whose :attr:`resolve` claims a name makes it.
    """

    #: The family's name, the first item of :func:`~noisy_agents.envs.resolve_env_name`'s answer.
    kind: str
    #: A user's name -> the family's own name for it (what :attr:`build` is given), or ``None``
    #: for a name that is not the family's. It may raise :class:`UserError` for a name that is
    #: clearly the family's but wrong (``Doom/Nonexistent``), with the close ones.
    resolve: Callable[[str], str | None]
    #: ``build(resolved_name, **options)`` -> one env whose observation is the standard one
    #: (through :func:`~noisy_agents.envs.hearing.hearing`). A ``TypeError`` (an option it does not
    #: take) becomes one ``bad option for environment`` :class:`UserError`.
    build: Callable[..., gym.Env]
    #: ``resolved_name`` -> every option with its default: options are type-checked against
    #: them and a run's config.json records them all. ``None``: the keyword defaults of
    #: :attr:`build` (:func:`keyword_defaults`).
    option_defaults: Callable[[str], dict[str, Any]] | None = None
    #: Every env of the family by the name a user writes: the close matches offered for a
    #: misspelt name, and the Gymnasium ids ``noisy_agents/<name>-v0`` (``/`` written ``-``).
    names: Callable[[], Iterable[str]] = lambda: ()

    def defaults(self, resolved: str) -> dict[str, Any]:
        """The options of env ``resolved`` with their defaults."""
        if self.option_defaults is None:
            return keyword_defaults(self.build)
        return self.option_defaults(resolved)


#: Every family by kind, in the order :func:`~noisy_agents.envs.resolve_env_name` asks them.
ENV_FAMILIES: dict[str, EnvFamily] = {}


def keyword_defaults(factory: Callable[..., Any]) -> dict[str, Any]:
    """The parameters of ``factory`` that have a default, with it, display options
    (:data:`DISPLAY_OPTIONS`) aside: the options of most families."""
    return {
        key: parameter.default
        for key, parameter in inspect.signature(factory).parameters.items()
        if parameter.default is not inspect.Parameter.empty and key not in DISPLAY_OPTIONS
    }


def canonical(name: str) -> str:
    """``name`` compared as families compare names: lower case, letters and digits only
    (``Ms_Pacman`` and ``mspacman`` are one name)."""
    return re.sub(r"[^a-z0-9]", "", name.lower())


def unversioned(name: str) -> str:
    """``ALE/Frostbite-v5`` -> ``Frostbite``: ALE's namespace and any version off."""
    return re.sub(r"^ALE/|-v\d+$", "", name.strip())


# ---------------------------------------------------------------------------------- Billiard
def _resolve_billiard(name: str) -> str | None:
    return BILLIARD if canonical(unversioned(name)) == canonical(BILLIARD) else None


def _make_billiard(_: str, **options: Any) -> gym.Env:
    from noisy_agents.envs.physics import BilliardEnv

    return hearing(BilliardEnv(**options))


def _billiard_defaults(_: str) -> dict[str, Any]:
    from noisy_agents.envs.physics import BilliardEnv

    return keyword_defaults(BilliardEnv)


# -------------------------------------------------------------------------------------- Doom
def _doom_names() -> list[str]:
    return [f"Doom/{scenario}" for scenario in DOOM_SCENARIOS]


# ------------------------------------------------------------------------------------- Atari
@functools.cache
def atari_rom_ids() -> dict[str, str]:
    """Canonical name -> ale-py ROM id, e.g. ``"mspacman" -> "ms_pacman"`` (reads ale-py's list
    of ROMs; loads none)."""
    from ale_py import roms

    return {canonical(rom_id): rom_id for rom_id in roms.get_all_rom_ids()}


def display_name(rom_id: str) -> str:
    """A ROM id as the paper spells the game: ``"ms_pacman"`` -> ``"MsPacman"``."""
    return "".join(part.capitalize() for part in rom_id.split("_"))


def _resolve_atari(name: str) -> str | None:
    return atari_rom_ids().get(canonical(unversioned(name)))


def _make_atari(rom_id: str, **options: Any) -> gym.Env:
    from noisy_agents.envs.atari import make_atari_env

    return make_atari_env(rom_id, **options)


def _atari_defaults(_: str) -> dict[str, Any]:
    from noisy_agents.envs.atari import make_atari_env

    return keyword_defaults(make_atari_env)


def _atari_names() -> list[str]:
    return [display_name(rom_id) for rom_id in atari_rom_ids().values()]


# ------------------------------------------------------------------------- any Gymnasium id
def _resolve_gymnasium(name: str) -> str | None:
    env_id = name.strip()
    # With a module (``module:EnvId``), gym.make imports it, which registers the id.
    return env_id if ":" in env_id or env_id in gym.registry else None


def _make_gymnasium(env_id: str, **options: Any) -> gym.Env:
    hearing_options = {k: v for k, v in options.items() if k in HEARING_OPTIONS}
    make_options = {k: v for k, v in options.items() if k not in HEARING_OPTIONS}
    try:
        env = gym.make(env_id, **make_options)
    except (gym.error.Error, ModuleNotFoundError) as exc:
        raise UserError(f"cannot make Gymnasium env '{env_id}': {exc}") from exc
    return hearing(env, **hearing_options)


def _gymnasium_defaults(env_id: str) -> dict[str, Any]:
    """The hearing options, and the registration's keyword arguments (when the id is
    registered already: a ``module:EnvId`` is not until it is made)."""
    defaults = {
        key: parameter.default
        for key, parameter in inspect.signature(hearing).parameters.items()
        if key in HEARING_OPTIONS
    }
    if ":" not in env_id:
        defaults |= dict(gym.spec(env_id).kwargs)
    return defaults


#: The package's own families, in the order they are asked (their Gymnasium ids are registered
#: by :mod:`~noisy_agents.envs.registration` once the package has imported).
BUILT_IN_FAMILIES = (
    EnvFamily(
        "billiard", _resolve_billiard, _make_billiard, _billiard_defaults, lambda: (BILLIARD,)
    ),
    EnvFamily("doom", resolve_scenario, make_doom_env, names=_doom_names),
    EnvFamily("atari", _resolve_atari, _make_atari, _atari_defaults, _atari_names),
    EnvFamily("gymnasium", _resolve_gymnasium, _make_gymnasium, _gymnasium_defaults),
)
ENV_FAMILIES.update((family.kind, family) for family in BUILT_IN_FAMILIES)
