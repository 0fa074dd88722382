"""Play a run's saved policy: extrinsic returns as JSON, or a video with its sound track."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from noisy_agents.agent.networks import ActorCritic, PolicyActor
from noisy_agents.agent.setup import make_policy
from noisy_agents.envs import make_single_env
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.actors import Actor, UniformActor
from noisy_agents.rewards import reward_class
from noisy_agents.runs import RunDirectory


def load_policy(run: RunDirectory, env_name: str, num_actions: int) -> ActorCritic:
    """The run's latest policy, built as the trainer builds it, to play ``env_name`` (an env of
    ``num_actions`` actions); on the CPU, in eval mode."""
    state = run.load_checkpoint()["policy"]
    trained_actions = len(state["actor.bias"])
    if trained_actions != num_actions:
        raise UserError(
            f"the run in {run.path} acts in {trained_actions} actions, {env_name} has "
            f"{num_actions}: give the run's own env"
        )
    policy = make_policy(run.config(), num_actions)
    try:
        policy.load_state_dict(state)
    except RuntimeError as exc:
        raise UserError(f"the checkpoint's policy does not fit ({exc})") from None
    return policy.eval()


def load_actor(run: RunDirectory, env_name: str, num_actions: int, seed: int) -> Actor:
    """How the run acts in ``env_name`` (an env of ``num_actions`` actions): its saved policy,
    its actions drawn as in training from a generator seeded with ``seed``, or uniform actions
    drawn from ``seed`` for a method that trains no policy (the random-policy reference,
    ``random``: not the untrained network its checkpoint holds)."""
    if not reward_class(run.config().method).trains_policy:
        return UniformActor(num_actions, np.random.default_rng(seed))
    policy = load_policy(run, env_name, num_actions)
    return PolicyActor(policy, torch.Generator().manual_seed(seed))


def single_action(actor: Actor, image: np.ndarray) -> int:
    """``actor``'s action for one env's image observation."""
    return int(actor.act(torch.from_numpy(image)[None]).actions[0])


def evaluate_run(run_dir: str | Path, episodes: int, seed: int, max_steps: int) -> dict[str, Any]:
    """Play ``episodes`` episodes with the saved (stochastic) policy; extrinsic return summary."""
    run = RunDirectory.open(run_dir)
    config = run.config()
    env = make_single_env(config.env, **{**config.env_options, "max_episode_steps": max_steps})
    actor = load_actor(run, config.env, int(env.action_space.n), seed)
    returns, lengths = [], []
    obs, _ = env.reset(seed=seed)
    while len(returns) < episodes:
        obs, _, terminated, truncated, info = env.step(single_action(actor, obs["image"]))
        if terminated or truncated:
            returns.append(float(info["episode"]["r"]))
            lengths.append(int(info["episode"]["l"]))
            obs, _ = env.reset()
    env.close()
    return {
        "run_dir": str(run.path),
        "env": config.env,
        "method": config.method,
        "episodes": episodes,
        "mean_return": float(np.mean(returns)),
        "max_return": float(np.max(returns)),
        "std_return": float(np.std(returns)),
        "mean_length": float(np.mean(lengths)),
        "returns": returns,
    }


def record_run(run_dir: str | Path, out: str | Path, steps: int, seed: int) -> Path:
    """An MP4 of the saved policy playing ``steps`` agent steps, with the game's sound."""
    from noisy_agents.recording import write_video

    run = RunDirectory.open(run_dir)
    config = run.config()
    env = make_single_env(config.env, render_mode="rgb_array", **config.env_options)
    actor = load_actor(run, config.env, int(env.action_space.n), seed)
    obs, _ = env.reset(seed=seed)
    frames, audio = [], []
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(single_action(actor, obs["image"]))
        frames.append(env.render())
        audio.append(obs["sound"])
        if terminated or truncated:
            obs, _ = env.reset()
    sample_rate = int(env.metadata["sound_sample_rate"])
    seconds_per_step = len(audio[0]) / sample_rate
    env.close()
    out = Path(out)
    write_video(out, frames, np.concatenate(audio), sample_rate, fps=1.0 / seconds_per_step)
    return out
