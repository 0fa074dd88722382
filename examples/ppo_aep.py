"""PPO with an intrinsic reward from noisy-agents, in one file, in the style of CleanRL's
``ppo_atari.py``: every hyper-parameter is a field of ``Args`` (and a flag), the loop reads top
to bottom.

    python examples/ppo_aep.py --env Frostbite --method aep --total-timesteps 30720

Intrinsic reward only (the paper's Figure 3 setting): the agent never sees the game's score.
The reward module comes from ``noisy_agents.rewards.make_reward``, inside the
``IntrinsicRewardPipeline`` our trainer uses: before step 0 it runs the module's random-action
warm-up (a baseline's statistics; never charged to the budget); once per rollout it scores the
steps a ``TransitionRecorder`` kept (raw and normalised rewards) and trains the module on them.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

from noisy_agents.envs import env_seeds, make
from noisy_agents.intrinsic.pipeline import IntrinsicRewardPipeline, require_policy_learning
from noisy_agents.intrinsic.recorder import TransitionRecorder, concatenate
from noisy_agents.rewards import EnvSpec, make_reward


@dataclass
class Args:
    env: str = "Frostbite"  # an Atari game as the paper writes it, or Billiard
    method: str = "aep"  # a registry name but ppo, random or aep-random-collection
    seed: int = 0
    total_timesteps: int = 30_720
    num_envs: int = 8
    num_steps: int = 128  # rollout length per env
    learning_rate: float = 2.5e-4
    gamma: float = 0.99  # intrinsic returns are non-episodic (Burda et al.)
    gae_lambda: float = 0.95
    num_minibatches: int = 4
    update_epochs: int = 4
    clip_coef: float = 0.1
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    torch_threads: int = 0  # 0: torch's default


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field in dataclasses.fields(Args):
        flag = "--" + field.name.replace("_", "-")
        parser.add_argument(flag, type=type(field.default), default=field.default)
    return Args(**vars(parser.parse_args()))


def layer_init(layer: nn.Module, std: float = np.sqrt(2), bias: float = 0.0) -> nn.Module:
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


class Agent(nn.Module):
    def __init__(self, num_actions: int) -> None:
        super().__init__()
        self.network = nn.Sequential(
            layer_init(nn.Conv2d(4, 32, 8, stride=4)),
            nn.ReLU(),
            layer_init(nn.Conv2d(32, 64, 4, stride=2)),
            nn.ReLU(),
            layer_init(nn.Conv2d(64, 64, 3, stride=1)),
            nn.ReLU(),
            nn.Flatten(),
            layer_init(nn.Linear(64 * 7 * 7, 512)),
            nn.ReLU(),
        )
        self.actor = layer_init(nn.Linear(512, num_actions), std=0.01)
        self.critic = layer_init(nn.Linear(512, 1), std=1)

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(self.network(x / 255.0))

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        hidden = self.network(x / 255.0)
        probs = Categorical(logits=self.actor(hidden))
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action), probs.entropy(), self.critic(hidden)


def main(args: Args) -> dict[str, float]:
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    envs = make(args.env, num_envs=args.num_envs, seed=args.seed)
    spec = EnvSpec.of(envs)  # image shape, actions, samples per clip, sample rate
    module = make_reward(args.method, spec, torch.device("cpu"), args.seed)
    require_policy_learning(module, "this example")
    intrinsic = IntrinsicRewardPipeline(module, args.num_envs, args.gamma)
    agent = Agent(spec.num_actions)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    T, E = args.num_steps, args.num_envs
    obs = torch.zeros((T, E, 4, 84, 84), dtype=torch.uint8)
    actions = torch.zeros((T, E), dtype=torch.long)
    logprobs, values = torch.zeros((T, E)), torch.zeros((T, E))

    if intrinsic.warm_up(envs, T, rng):  # a baseline's statistics, before step 0
        envs.reset(seed=env_seeds(args.seed, E))  # the scored episodes start afresh
    observation, _ = envs.reset()
    recorder = TransitionRecorder()  # the steps as the reward module takes them
    recorder.start(observation)
    next_obs = torch.from_numpy(observation["image"])
    episode_returns: list[float] = []
    start, global_step = time.time(), 0
    num_updates = args.total_timesteps // (T * E)
    for update in range(1, num_updates + 1):
        steps = []
        for t in range(T):
            global_step += E
            obs[t] = next_obs
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs.float())
            actions[t], logprobs[t], values[t] = action, logprob, value.flatten()
            observation, _, terminated, truncated, info = envs.step(action.numpy())
            steps.append(recorder.record(action.numpy(), observation, terminated, truncated, info))
            next_obs = torch.from_numpy(observation["image"])
            for e in np.flatnonzero(terminated | truncated):
                episode_returns.append(float(info["final_info"]["episode"]["r"][e]))

        # The intrinsic rewards of the rollout (raw, and normalised), then the module learns.
        batch = concatenate(steps)
        raw, rewards = intrinsic.rewards(batch)
        module_logs = intrinsic.learn(batch)
        phase = module.metrics().get("phase", 0.0)

        # Non-episodic GAE: intrinsic returns run across episode ends.
        with torch.no_grad():
            next_value = agent.get_value(next_obs.float()).flatten()
            advantages = torch.zeros_like(rewards)
            last = torch.zeros(E)
            for t in reversed(range(T)):
                following = next_value if t == T - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * following - values[t]
                last = delta + args.gamma * args.gae_lambda * last
                advantages[t] = last
            returns = advantages + values

        b_obs = obs.reshape(-1, 4, 84, 84).float()
        b_actions, b_logprobs = actions.reshape(-1), logprobs.reshape(-1)
        b_advantages, b_returns, b_values = (x.reshape(-1) for x in (advantages, returns, values))
        batch_size = T * E
        minibatch_size = batch_size // args.num_minibatches
        for _ in range(args.update_epochs):
            order = torch.randperm(batch_size)
            for begin in range(0, batch_size, minibatch_size):
                mb = order[begin : begin + minibatch_size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                    b_obs[mb], b_actions[mb]
                )
                ratio = (newlogprob - b_logprobs[mb]).exp()
                mb_adv = b_advantages[mb]
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
                ).mean()
                newvalue = newvalue.flatten()
                clipped = b_values[mb] + (newvalue - b_values[mb]).clamp(
                    -args.clip_coef, args.clip_coef
                )
                v_loss = (
                    0.5
                    * torch.max(
                        (newvalue - b_returns[mb]) ** 2, (clipped - b_returns[mb]) ** 2
                    ).mean()
                )
                loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

        recent = np.mean(episode_returns[-20:]) if episode_returns else float("nan")
        print(
            f"update {update}/{num_updates}  step {global_step}  "
            f"sps {global_step / (time.time() - start):.0f}  "
            f"intrinsic {raw.mean().item():.4f}  phase {phase:.0f}  "
            f"extrinsic return (last 20) {recent:.1f}  {module_logs}",
            flush=True,
        )
    envs.close()
    return {"global_step": global_step, "episodes": len(episode_returns), "phase": phase}


if __name__ == "__main__":
    main(parse_args())
