"""Helpers shared by the tests."""

from __future__ import annotations

from noisy_agents.rewards import IntrinsicReward


class StatelessReward(IntrinsicReward):
    """A test reward module's base: it learns nothing and saves nothing; subclasses define
    ``compute``."""

    def update(self, batch):
        return {}

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass
