"""Intrinsic-reward normalisation (as in RND's reference code)."""

from __future__ import annotations

from typing import Any

import torch

from noisy_agents.nn import RunningStandardizer


class IntrinsicRewardNormalizer:
    """Divides intrinsic rewards by a running std of the discounted intrinsic return.

    The discounted return is accumulated along time, separately for each env (a common bug
    accumulates it along envs), and never reset at episode ends: intrinsic returns are
    non-episodic (Burda et al. 2018).
    """

    def __init__(self, num_envs: int, gamma: float) -> None:
        self.gamma = gamma
        self.discounted_return = torch.zeros(num_envs, dtype=torch.float64)
        self.return_stats = RunningStandardizer(1, min_std=1e-8)

    def __call__(self, rewards: torch.Tensor) -> torch.Tensor:
        """Normalise a ``(T, num_envs)`` block of rewards and update the statistics with it."""
        returns = torch.empty_like(rewards, dtype=torch.float64)
        for t in range(rewards.shape[0]):
            self.discounted_return = self.discounted_return * self.gamma + rewards[t].double()
            returns[t] = self.discounted_return
        self.return_stats.update(returns.reshape(-1, 1))
        return (rewards / self.return_stats.std.float()).float()

    def state_dict(self) -> dict[str, Any]:
        """The running statistics, for a checkpoint."""
        return {
            "discounted_return": self.discounted_return,
            "stats": self.return_stats.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved."""
        self.discounted_return = state["discounted_return"]
        self.return_stats.load_state_dict(state["stats"])
