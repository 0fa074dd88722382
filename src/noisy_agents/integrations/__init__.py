"""Our intrinsic rewards in other training loops.

- :mod:`noisy_agents.integrations.sb3`: Stable-Baselines3 (``pip install -e ".[sb3]"``): a
  ``VecEnv`` adapter and a callback for ``PPO`` and ``A2C``.
- :mod:`noisy_agents.integrations.vector`: a Gymnasium vector wrapper that adds a per-step
  intrinsic reward, for loops that do not batch by rollout.
- ``examples/ppo_aep.py``: a single-file CleanRL-style PPO that calls ``compute`` and ``update``
  itself.

Nothing here is imported by ``noisy_agents`` itself: SB3 stays optional.
"""
