"""What every training loop does around a reward module, written once.

:class:`IntrinsicRewardPipeline` owns a module, its warm-up, the normaliser of its rewards and
the normaliser's restart when the module's reward changes kind. Our trainer, the SB3 callback
and the vector wrapper all drive one, so a method gives the same raw and normalised rewards
in each (``tests/test_pipeline.py`` checks it):

1. before the loop's step 0, :meth:`~IntrinsicRewardPipeline.warm_up` runs the random-action
   rollouts the module asks for (never charged to the agent's budget, never scored);
2. :meth:`~IntrinsicRewardPipeline.rewards` scores transitions: raw rewards, and the same divided
   by a running std of the per-env discounted intrinsic return (RND's normalisation);
3. :meth:`~IntrinsicRewardPipeline.learn` trains the module on transitions it has scored; when
   that changes the module's reward (AEP's phase switch) the statistics restart, so that the
   new reward is normalised by its own returns only.

Loops with one value head (SB3's, a step-by-step loop's) optimise :func:`combine`'s reward, with
the trainer's ``extrinsic`` flag and meaning; wherever the extrinsic reward is used it is
clipped first (:func:`clip_extrinsic`, as Mnih et al. and our trainer's extrinsic stream).
The integrations save the pipeline as :meth:`~IntrinsicRewardPipeline.state_dict` gives it, and
every loop logs the module's scalars under the trainer's names (:func:`logged_scalars`).
"""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents.envs import env_seeds
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.normalization import IntrinsicRewardNormalizer
from noisy_agents.intrinsic.protocol import IntrinsicReward, Transitions
from noisy_agents.intrinsic.random_rollouts import random_rollout

#: Extrinsic rewards are clipped to [-EXTRINSIC_CLIP, EXTRINSIC_CLIP] wherever they are used.
EXTRINSIC_CLIP = 1.0

#: Per-step rewards, torch or numpy alike.
Rewards = TypeVar("Rewards", torch.Tensor, np.ndarray)


class NonFiniteError(UserError):
    """A loss or reward became NaN/inf."""


def clip_extrinsic(rewards: torch.Tensor | np.ndarray) -> Any:
    """Extrinsic rewards clipped to [-1, 1] (Mnih et al. 2015), torch or numpy."""
    if isinstance(rewards, torch.Tensor):
        return rewards.clamp(-EXTRINSIC_CLIP, EXTRINSIC_CLIP)
    return np.clip(rewards, -EXTRINSIC_CLIP, EXTRINSIC_CLIP)


def combine(
    intrinsic: Rewards,
    extrinsic_rewards: Rewards,
    extrinsic: bool,
    int_coef: float = 1.0,
    bootstraps: Rewards | float = 0.0,
) -> Rewards:
    """The reward a loop with one value head optimises, torch or numpy, element by element.

    ``int_coef`` times the normalised ``intrinsic`` reward; with ``extrinsic`` (the trainer's
    flag and meaning: also optimise the game's reward) plus ``extrinsic_rewards`` clipped by
    :func:`clip_extrinsic` and the ``bootstraps`` a loop adds at time-limit ends (values, not
    rewards: not clipped, as in the trainer's extrinsic stream). Without it (the default of
    ``noisy-agents train``) the intrinsic reward alone: the extrinsic rewards and their
    bootstraps are dropped. Our trainer keeps the two rewards in two value streams instead.
    """
    weighted = int_coef * intrinsic
    if not extrinsic:
        return weighted
    return weighted + clip_extrinsic(extrinsic_rewards) + bootstraps


def logged_scalars(module: IntrinsicReward, losses: dict[str, float]) -> dict[str, float]:
    """What a loop logs of ``module`` after it learned, under the trainer's names (its
    ``metrics.csv`` columns and TensorBoard tags), so that every loop's logs read alike: the
    module's state as :meth:`~noisy_agents.intrinsic.protocol.IntrinsicReward.metrics` names it
    (AEP's ``phase`` and ``n_events``), and ``losses`` (what it learned, as
    :meth:`IntrinsicRewardPipeline.learn` returns them) as ``reward/<name>``."""
    return {**module.metrics(), **{f"reward/{key}": value for key, value in losses.items()}}


def require_policy_learning(module: IntrinsicReward, loop: str) -> None:
    """Refuse, in a loop whose policy always acts and learns (SB3, a step-by-step loop), a
    module whose first or only steps must be random actions with no PPO update
    (:attr:`~noisy_agents.intrinsic.protocol.IntrinsicReward.acting_randomly`)."""
    if module.acting_randomly:
        raise ValueError(
            f"'{module.name}' acts at random in the agent's own steps, with no policy update "
            f"(the random-policy reference, or a random phase 1), which {loop} cannot do: "
            f"train it with 'noisy-agents train --method {module.name}'"
        )


class IntrinsicRewardPipeline:
    """A reward module, its warm-up and its normalised rewards, for ``num_envs`` envs.

    Args:
        module: the method's reward module.
        num_envs: envs per step; scored batches are time-major, ``num_envs`` rows a step.
        gamma: discount of the intrinsic returns whose running std normalises the rewards.
    """

    def __init__(self, module: IntrinsicReward, num_envs: int, gamma: float) -> None:
        self.module = module
        self.num_envs = num_envs
        self.gamma = gamma
        self.normalizer = IntrinsicRewardNormalizer(num_envs, gamma)
        #: The kind of reward the normaliser's statistics are of (the module's ``reward_stage``).
        self.reward_stage = module.reward_stage

    def warm_up(
        self,
        envs: VectorEnv,
        rollout_steps: int,
        rng: np.random.Generator,
        env_seed: int | None = None,
    ) -> int:
        """Feed the module random-action rollouts of ``rollout_steps`` steps per env
        (``compute`` then ``update``, as in training) for as long as its
        :attr:`~noisy_agents.intrinsic.protocol.IntrinsicReward.warming_up` asks for them;
        returns the agent steps this took (0 for a module that needs none).

        After a warm-up the envs are reset with the seeds
        :func:`~noisy_agents.envs.make` gave them (``env_seeds(env_seed, num_envs)``), so that
        the scored episodes start where an arm without a warm-up starts them; callers then
        make their loop's own first reset. ``env_seed=None`` leaves the envs wherever the
        warm-up took them.
        """
        steps = 0
        if not self.module.warming_up:
            return steps
        observation, _ = envs.reset()
        while self.module.warming_up:
            batch, observation = random_rollout(envs, rollout_steps, rng, observation)
            self.module.compute(batch)
            self.module.update(batch)
            steps += len(batch)
        if env_seed is not None:
            envs.reset(seed=env_seeds(env_seed, envs.num_envs))
        return steps

    def rewards(self, batch: Transitions) -> tuple[torch.Tensor, torch.Tensor]:
        """The raw and the normalised intrinsic rewards of ``batch``, ``(steps, num_envs)``
        float32 each; updates the normaliser's statistics with them."""
        raw = self.module.compute(batch).reshape(-1, self.num_envs)
        if not torch.isfinite(raw).all():
            raise NonFiniteError(f"non-finite intrinsic reward from method '{self.module.name}'")
        return raw, self.normalizer(raw)

    def learn(self, batch: Transitions) -> dict[str, float]:
        """Train the module on ``batch`` (already scored); its losses. Restarts the statistics
        when this changed the module's reward."""
        losses = self.module.update(batch)
        if not all(np.isfinite(value) for value in losses.values()):
            raise NonFiniteError(f"non-finite reward-module loss from method '{self.module.name}'")
        if self.module.reward_stage != self.reward_stage:
            self.reward_stage = self.module.reward_stage
            self.normalizer = IntrinsicRewardNormalizer(self.num_envs, self.gamma)
        return losses

    def state_dict(self) -> dict[str, Any]:
        """The method's name, the module's and the normaliser's state (tensors, numbers and
        strings only): the one format a loop saves the pipeline in (the SB3 callback's
        ``save``; the trainer's checkpoints hold the module's and the normaliser's state at
        their top level, beside the config that names the method)."""
        return {
            "method": self.module.name,
            "module": self.module.state_dict(),
            "normalizer": self.normalizer.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned. A state of another method is refused; one
        that names none (the trainer's, whose config names it) is taken as this method's."""
        method = state.get("method", self.module.name)
        if method != self.module.name:
            raise ValueError(f"the saved state is of method '{method}', not '{self.module.name}'")
        self.module.load_state_dict(state["module"])
        self.normalizer.load_state_dict(state["normalizer"])
        self.reward_stage = self.module.reward_stage
