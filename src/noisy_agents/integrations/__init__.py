"""Our intrinsic rewards in other training loops.

- :mod:`noisy_agents.integrations.sb3`: Stable-Baselines3 (``pip install -e ".[sb3]"``): a
  ``VecEnv`` adapter and a callback for ``PPO`` and ``A2C``.
- :mod:`noisy_agents.integrations.vector`: a Gymnasium vector wrapper that adds a per-step
  intrinsic reward, for loops that do not batch by rollout.
- ``examples/ppo_aep.py``: a single-file CleanRL-style PPO that calls ``compute`` and ``update``
  itself.

The SB3 callback and the wrapper take the trainer's ``extrinsic`` flag with its meaning
(default ``False``: optimise the intrinsic reward alone, as ``noisy-agents train`` without
``--extrinsic``) and mix the rewards with :func:`~noisy_agents.intrinsic.pipeline.combine`.

Nothing here is imported by ``noisy_agents`` itself: SB3 stays optional.
"""

from __future__ import annotations

import warnings


def extrinsic_flag(extrinsic: bool, intrinsic_only: bool | None, owner: str) -> bool:
    """Whether ``owner`` also optimises the extrinsic reward: ``extrinsic``, or ``not
    intrinsic_only`` from the deprecated keyword of the opposite sense these integrations took
    before they took the trainer's flag (it warns, and goes in the next release)."""
    if intrinsic_only is None:
        return extrinsic
    warnings.warn(
        f"{owner}(intrinsic_only=...) is deprecated and goes in the next release: pass "
        f"extrinsic={not intrinsic_only} (the meaning of noisy-agents train's --extrinsic)",
        DeprecationWarning,
        stacklevel=3,
    )
    if extrinsic and intrinsic_only:
        raise ValueError(f"{owner}: extrinsic=True contradicts intrinsic_only=True")
    return not intrinsic_only
