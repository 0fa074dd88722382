"""Environments that hear: :func:`make` builds vectorised Atari games, ViZDoom scenarios, the
Billiard world, or any registered Gymnasium env whose observation holds an image and a sound.

Every environment observes ``{"image": uint8 (4, 84, 84), "sound": float32 (n_samples,)}``, where
``sound`` is all the audio the last agent step produced, in [-1, 1]; the vector env stacks them
along a leading ``num_envs`` axis. ``envs.metadata["sound_sample_rate"]`` gives the audio rate.
All of them reach that observation through :func:`noisy_agents.envs.hearing.hearing`. Each kind
of env is an :class:`~noisy_agents.envs.families.EnvFamily`; :func:`register_env_family` (from
:mod:`~noisy_agents.envs.registration`) adds one of one's own.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv, VectorEnv

from noisy_agents.checks import fits_type, type_name
from noisy_agents.config import VECTORIZATION_MODES
from noisy_agents.envs.counters import EpisodeCounters
from noisy_agents.envs.doom import DOOM_SCENARIOS
from noisy_agents.envs.families import (
    BILLIARD,
    DISPLAY_OPTIONS,
    ENV_FAMILIES,
    HEARING_OPTIONS,
    EnvFamily,
    canonical,
    keyword_defaults,
    unversioned,
)
from noisy_agents.envs.replay import ReplayableEpisodes
from noisy_agents.envs.sharded import ShardedVectorEnv
from noisy_agents.errors import UserError

#: The 20 games of the paper's supplement table, then its 5 hard-exploration games.
PAPER_GAMES: tuple[str, ...] = (
    "Amidar",
    "Carnival",
    "NameThisGame",
    "Frostbite",
    "FishingDerby",
    "MsPacman",
    "AirRaid",
    "Assault",
    "Jamesbond",
    "ChopperCommand",
    "StarGunner",
    "Tutankham",
    "WizardOfWor",
    "Gopher",
    "DemonAttack",
    "Asteroids",
    "Freeway",
    "TimePilot",
    "BattleZone",
    "CrazyClimber",
    "Venture",
    "Solaris",
    "PrivateEye",
    "Pitfall",
    "Gravitar",
)
#: ``make``'s default: no processes. Training defaults to ``"shards"`` (see ``envs/sharded.py``).
DEFAULT_VECTORIZATION = "sync"


def resolve_env_name(name: str) -> tuple[str, str]:
    """Map a user's name to ``(kind, name)``: ``("atari", rom_id)``, ``("doom", scenario)``,
    ``("billiard", "Billiard")``, ``("gymnasium", env_id)``, or a registered family's kind and
    its own name.

    Accepts the paper's spelling (``MsPacman``), ale-py ROM ids (``ms_pacman``), ALE's Gymnasium
    ids (``ALE/MsPacman-v5``), ``Doom/<Scenario>`` (:data:`DOOM_SCENARIOS`), and any other
    registered Gymnasium id, also as ``module:EnvId`` (the module is imported to register it).
    The package's own Gymnasium ids (``noisy_agents/Frostbite-v0``,
    :mod:`~noisy_agents.envs.registration`) name the env they make. Raises :class:`UserError`
    with close matches for an unknown name. The families of :data:`ENV_FAMILIES` are asked in
    order; the first that claims the name gives ``kind``, its :attr:`~EnvFamily.kind`.
    """
    # A package id names its env: made as a foreign Gymnasium env, it would be wrapped twice.
    name = _registration.registered_names().get(name.strip(), name)
    for family in ENV_FAMILIES.values():
        resolved = family.resolve(name)
        if resolved is not None:
            return family.kind, resolved
    names = [known for family in ENV_FAMILIES.values() for known in family.names()]
    by_canonical = {canonical(known): known for known in names}
    wanted = canonical(unversioned(name))
    close = difflib.get_close_matches(wanted, list(by_canonical), n=3, cutoff=0.6)
    suggestion = ", ".join(by_canonical[c] for c in close) or ", ".join(
        PAPER_GAMES[:5] + (BILLIARD,)
    )
    raise UserError(f"unknown environment '{name}'; did you mean {suggestion}?")


def make_single_env(name: str, **options: Any) -> gym.Env:
    """One (unvectorised) environment with episode statistics of the extrinsic reward in ``info``
    (and the per-episode totals of the counts its ``metadata["episode_counters"]`` names), that
    can replay its recent history (:class:`~noisy_agents.envs.replay.ReplayableEpisodes`, for
    an exact resume).

    ``options`` go to the family's :attr:`~EnvFamily.build`:
    :func:`noisy_agents.envs.atari.make_atari_env`, :func:`noisy_agents.envs.doom.make_doom_env`
    or the Billiard world. For a Gymnasium id, ``image_key``, ``sound_key``, ``sample_rate``,
    ``image_size`` and ``frame_stack`` go to :func:`~noisy_agents.envs.hearing.hearing` and the
    rest to ``gym.make``.
    """
    kind, resolved = resolve_env_name(name)
    try:
        env = ENV_FAMILIES[kind].build(resolved, **options)
    except TypeError as exc:
        raise UserError(f"bad option for environment '{name}': {exc}") from exc
    counted = env.metadata.get("episode_counters", ())
    if counted:
        env = EpisodeCounters(env, counted)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    if isinstance(env.action_space, gym.spaces.Discrete):
        env = ReplayableEpisodes(env)
    return env


def resolved_env_options(name: str, options: dict[str, Any]) -> dict[str, Any]:
    """``options`` with every default of ``name``'s env filled in (display options aside);
    a :class:`UserError` for an option whose value is not of its default's type.

    The defaults are the family's (:meth:`EnvFamily.defaults`); for a Gymnasium id, the hearing
    options and the registration's keyword arguments.
    """
    kind, resolved = resolve_env_name(name)
    defaults = ENV_FAMILIES[kind].defaults(resolved)
    for key, value in options.items():
        default = defaults.get(key)
        if default is not None and not fits_type(value, default):
            raise UserError(
                f"env option {key} of '{name}' takes {type_name(default)} (default "
                f"{default!r}), got {value!r}"
            )
    return {**defaults, **options}


def make(
    name: str,
    num_envs: int = 1,
    seed: int = 0,
    *,
    vectorization: str = DEFAULT_VECTORIZATION,
    num_shards: int | None = None,
    **options: Any,
) -> VectorEnv:
    """A Gymnasium vector env of ``num_envs`` copies of ``name`` that hear.

    Args:
        name: an Atari game as the paper writes it (``Frostbite``), an ale-py ROM id, ALE's
            Gymnasium id (``ALE/Frostbite-v5``), ``Doom/<Scenario>``, ``Billiard``, a
            registered Gymnasium id that hears (see :mod:`noisy_agents.envs.hearing`), or a name
            of a family registered with :func:`register_env_family`.
        num_envs: number of parallel environments.
        seed: the run's seed; environment ``i`` gets ``env_seeds(seed, num_envs)[i]`` on the first
            reset.
        vectorization: ``"sync"`` (one process), ``"async"`` (one subprocess per env) or
            ``"shards"`` (``num_shards`` groups stepped at once, one in this process).
        num_shards: for ``"shards"``; default one per available core, at most ``num_envs``.
        **options: per-environment options, e.g. ``sticky_actions=0.0`` or ``noop_max=0``; for
            a Gymnasium id, ``image_key``/``sound_key``/``sample_rate`` name its observation.

    Autoreset uses ``AutoresetMode.SAME_STEP``: the step that ends an episode returns the first
    observation of the next one, and the true last observation is in ``info["final_obs"]``, so
    every step is a real transition. The returned env has already been reset with ``seed``; call
    ``reset()`` (without a seed) for the first observation.
    """
    if num_envs < 1:
        raise UserError(f"num_envs must be a positive integer, got {num_envs}")
    if vectorization not in VECTORIZATION_MODES:
        raise UserError(
            f"unknown vectorization '{vectorization}'; use one of {', '.join(VECTORIZATION_MODES)}"
        )
    resolve_env_name(name)  # fail here, in this process, not in a subprocess
    factories: list[Callable[[], gym.Env]] = [
        lambda: make_single_env(name, **options) for _ in range(num_envs)
    ]
    if num_shards is not None and num_shards < 1:
        raise UserError(f"num_shards must be a positive integer, got {num_shards}")
    if vectorization == "async":
        envs: VectorEnv = AsyncVectorEnv(factories, autoreset_mode=AutoresetMode.SAME_STEP)
    elif vectorization == "shards":
        shards = min(num_shards or available_cores(), num_envs)
        envs = ShardedVectorEnv(factories, shards, autoreset_mode=AutoresetMode.SAME_STEP)
    else:
        envs = SyncVectorEnv(factories, autoreset_mode=AutoresetMode.SAME_STEP)
    envs.reset(seed=env_seeds(seed, num_envs))
    envs.action_space.seed(seed)
    return envs


def env_seeds(seed: int, num_envs: int, generation: int = 0) -> list[int]:
    """Seeds of ``num_envs`` envs for run seed ``seed``, independent across run seeds.

    ``seed + i`` would give runs 0 and 1 seven of their eight env seeds in common (no-op starts,
    sticky-action streams); numpy's ``SeedSequence`` spawns unrelated ones. ``generation``
    draws another independent set for the same run (a resumed run's fresh episodes).
    """
    children = np.random.SeedSequence(seed, spawn_key=(generation,)).spawn(num_envs)
    return [int(child.generate_state(1)[0]) for child in children]


def available_cores() -> int:
    """Cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


__all__ = [
    "BILLIARD",
    "DISPLAY_OPTIONS",
    "DOOM_SCENARIOS",
    "ENV_FAMILIES",
    "HEARING_OPTIONS",
    "PAPER_GAMES",
    "VECTORIZATION_MODES",
    "EnvFamily",
    "available_cores",
    "env_seeds",
    "keyword_defaults",
    "make",
    "make_single_env",
    "register_env_family",
    "resolve_env_name",
    "resolved_env_options",
]

# Last: registering makes the ids with make_single_env.
from noisy_agents.envs import registration as _registration  # noqa: E402
from noisy_agents.envs.registration import register_env_family  # noqa: E402
