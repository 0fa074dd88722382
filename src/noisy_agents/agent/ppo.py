"""Generalised advantage estimation and the clipped PPO update (CleanRL's, with value heads)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from noisy_agents.agent.networks import ActorCritic
from noisy_agents.nn import FloatFrames


@dataclass(frozen=True)
class ValueStream:
    """One reward stream with its own value head: extrinsic (episodic) or intrinsic (not)."""

    head: str
    gamma: float
    episodic: bool
    advantage_coef: float


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_value: torch.Tensor,
    dones: torch.Tensor,
    gamma: float,
    gae_lambda: float,
    episodic: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns of a ``(T, E)`` rollout.

    ``dones[t]`` marks that the episode ended *at* step ``t`` (autoreset SAME_STEP: ``values[t+1]``
    then belongs to the next episode). A non-episodic stream bootstraps across episode ends.
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(steps)):
        following = next_value if t == steps - 1 else values[t + 1]
        not_done = 1.0 - dones[t].float() if episodic else torch.ones_like(following)
        delta = rewards[t] + gamma * following * not_done - values[t]
        last = delta + gamma * gae_lambda * not_done * last
        advantages[t] = last
    return advantages, advantages + values


def stream_advantages(
    streams: tuple[ValueStream, ...],
    rewards: dict[str, torch.Tensor],
    values: dict[str, torch.Tensor],
    next_values: dict[str, torch.Tensor],
    dones: torch.Tensor,
    gae_lambda: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor], dict[str, float]]:
    """GAE of each value stream of a ``(T, E)`` rollout (its ``rewards``, ``values`` and the
    ``next_values`` after it, by head): the advantages weighted by each stream's coefficient
    and summed, the returns of each head, and each head's explained variance."""
    advantages = torch.zeros_like(dones, dtype=torch.float32)
    returns = {}
    fit = {}
    for stream in streams:
        adv, ret = gae(
            rewards[stream.head],
            values[stream.head],
            next_values[stream.head],
            dones,
            stream.gamma,
            gae_lambda,
            stream.episodic,
        )
        advantages += stream.advantage_coef * adv
        returns[stream.head] = ret
        fit[f"explained_variance_{stream.head}"] = explained_variance(values[stream.head], ret)
    return advantages, returns, fit


@dataclass(frozen=True)
class PPOBatch:
    """One flattened rollout as :func:`ppo_update` trains on it, on the policy's device."""

    frames: FloatFrames  #: the observations, converted once (shared with the reward module)
    actions: torch.Tensor  #: int64 ``(N,)``
    old_log_probs: torch.Tensor  #: ``(N,)``, the acting policy's
    advantages: torch.Tensor  #: ``(N,)``, summed over the value streams
    returns: dict[str, torch.Tensor]  #: ``(N,)`` per value head
    old_values: dict[str, torch.Tensor]  #: ``(N,)`` per value head, the acting policy's


@dataclass(frozen=True)
class PPOSettings:
    """PPO's update settings (CleanRL's names), passed as one value to :func:`ppo_update`."""

    clip_coef: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    update_epochs: int
    num_minibatches: int


def ppo_update(
    policy: ActorCritic,
    optimizer: torch.optim.Optimizer,
    settings: PPOSettings,
    batch: PPOBatch,
    generator: torch.Generator,
) -> dict[str, float]:
    """Clipped-surrogate PPO epochs over one flattened batch; returns the last epoch's losses.

    ``generator`` (a CPU one) shuffles the minibatches. Values are clipped as in CleanRL;
    advantages are normalised per minibatch.
    """
    frames, actions, advantages = batch.frames, batch.actions, batch.advantages
    old_log_probs, returns, old_values = batch.old_log_probs, batch.returns, batch.old_values
    batch_size = actions.shape[0]
    minibatch_size = batch_size // settings.num_minibatches
    clip_fractions: list[float] = []
    for _ in range(settings.update_epochs):
        order = torch.randperm(batch_size, generator=generator).to(actions.device)
        for start in range(0, batch_size, minibatch_size):
            index = order[start : start + minibatch_size]
            _, log_probs, entropy, values = policy.act(frames.rows(index), actions[index])
            log_ratio = log_probs - old_log_probs[index]
            ratio = log_ratio.exp()
            with torch.no_grad():
                approx_kl = ((ratio - 1) - log_ratio).mean()
                clip_fractions.append(
                    ((ratio - 1.0).abs() > settings.clip_coef).float().mean().item()
                )

            adv = advantages[index]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            policy_loss = torch.max(
                -adv * ratio, -adv * ratio.clamp(1 - settings.clip_coef, 1 + settings.clip_coef)
            ).mean()

            value_loss = torch.zeros((), device=actions.device)
            for head, value in values.items():
                target, old = returns[head][index], old_values[head][index]
                clipped = old + (value - old).clamp(-settings.clip_coef, settings.clip_coef)
                value_loss = (
                    value_loss
                    + 0.5 * torch.max((value - target) ** 2, (clipped - target) ** 2).mean()
                )

            entropy_mean = entropy.mean()
            loss = policy_loss - settings.ent_coef * entropy_mean + settings.vf_coef * value_loss
            if not torch.isfinite(loss):
                raise FloatingPointError(f"PPO loss is {loss.item()}")
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(policy.parameters(), settings.max_grad_norm)
            optimizer.step()
    return {
        "policy_loss": policy_loss.item(),
        "value_loss": value_loss.item(),
        "entropy": entropy_mean.item(),
        "approx_kl": approx_kl.item(),
        "clip_fraction": sum(clip_fractions) / len(clip_fractions),
    }


def explained_variance(predicted: torch.Tensor, target: torch.Tensor) -> float:
    """``1 - Var(target - predicted) / Var(target)``: 1 is a perfect value head, 0 no better than
    a constant, negative worse (CleanRL's diagnostic, on the rollout's values and returns)."""
    variance = target.var().item()
    if variance == 0:
        return math.nan
    return 1.0 - (target - predicted).var().item() / variance
