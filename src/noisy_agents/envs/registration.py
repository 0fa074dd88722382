"""The package's environments under Gymnasium ids, so that ``gymnasium.make`` builds them.

Ids (all in the ``noisy_agents`` namespace, version 0):

- ``noisy_agents/Billiard-v0``: the Billiard world;
- ``noisy_agents/<Game>-v0`` for every Atari game ale-py ships, the game as the paper spells
  it (:func:`~noisy_agents.envs.families.display_name`: ``Frostbite``, ``MsPacman``,
  ``PrivateEye``, ...);
- ``noisy_agents/Doom-<Scenario>-v0`` for every ViZDoom scenario of
  :data:`~noisy_agents.envs.doom.DOOM_SCENARIOS` (``Doom-Basic-v0``, ``Doom-DefendTheCenter-v0``,
  ...). vizdoom is imported only when such an env is made;
- ``noisy_agents/<Name>-v0`` for every name of a family registered with
  :func:`register_env_family` (``/`` in a name becomes ``-``).

Each id makes what :func:`~noisy_agents.envs.make_single_env` makes for that name, and keyword
arguments of ``gymnasium.make`` are its options: ``gymnasium.make("noisy_agents/Frostbite-v0",
sticky_actions=0.0)``. The ids exist once :mod:`noisy_agents.envs` is imported; without an
import, name the module in the id: ``gymnasium.make("noisy_agents.envs:noisy_agents/Billiard-v0")``
(Gymnasium 1.x loads no plugin entry points, so an installed package cannot register itself).
Registering reads ale-py's list of ROM ids and loads no ROM.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from noisy_agents.envs.families import ENV_FAMILIES, EnvFamily

NAMESPACE = "noisy_agents"
VERSION = 0
ENTRY_POINT = "noisy_agents.envs.registration:make_registered"


def make_registered(env_name: str, **options: Any) -> gym.Env:
    """The entry point of every registered id: ``make_single_env(env_name, **options)``."""
    from noisy_agents.envs import make_single_env  # the package imports this module

    return make_single_env(env_name, **options)


def registered_names() -> dict[str, str]:
    """Every registered Gymnasium id, mapped to the name :func:`make_single_env` takes for it:
    each name of every family (:attr:`~noisy_agents.envs.families.EnvFamily.names`)."""
    names = [name for family in ENV_FAMILIES.values() for name in family.names()]
    return {f"{NAMESPACE}/{name.replace('/', '-')}-v{VERSION}": name for name in names}


def register_env_family(family: EnvFamily) -> EnvFamily:
    """Make ``family``'s envs known to ``envs.make``, ``--env``, sweep files and
    ``gymnasium.make`` (as ``noisy_agents/<name>-v0`` for each of its
    :attr:`~noisy_agents.envs.families.EnvFamily.names`); returns it. It is asked after the
    families registered before it, so it cannot take over a name another family makes. A kind
    registered twice raises ``ValueError`` (a programming error, not a user's)."""
    if family.kind in ENV_FAMILIES:
        raise ValueError(f"env family '{family.kind}' is registered twice")
    ENV_FAMILIES[family.kind] = family
    register_envs()
    return family


def register_envs() -> list[str]:
    """Register every id of :func:`registered_names` (ids already registered are kept);
    returns them all."""
    ids = registered_names()
    for env_id, name in ids.items():
        if env_id in gym.registry:
            continue  # a second import (say, a reload) must not warn about overriding
        gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"env_name": name})
    return list(ids)


register_envs()
