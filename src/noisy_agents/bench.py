"""Speed on this machine: environments, sound features, training steps/s per method, peak memory.

``noisy-agents bench`` prints one table of everything; the scripts under ``benchmarks/`` go deeper
into one part each. Every training run happens in its own fresh process, so that its peak memory is
its own and no run inherits another's threads or caches. When ``stable-baselines3`` is installed
(``pip install -e ".[bench]"``) the table also has SB3's PPO on the same game and settings, and
each training rate is given as a ratio to it.
"""

from __future__ import annotations

import os
import platform
import resource
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents import OPENMP_SETTINGS, USER_OPENMP
from noisy_agents.audio import SoundTextures
from noisy_agents.config import TrainConfig
from noisy_agents.envs import available_cores, make
from noisy_agents.envs.atari import ATARI_SAMPLE_RATE
from noisy_agents.rewards import reward_class

#: The policy-update settings shared by our PPO and SB3's in the comparison (the paper's table).
PPO_SETTINGS = dict(
    num_envs=8, rollout_steps=128, num_minibatches=4, update_epochs=4, learning_rate=2.5e-4
)
#: Updates whose rate is not counted: process start-up, first allocations, oneDNN kernel choice.
WARMUP_UPDATES = 2


@dataclass(frozen=True)
class TrainingSpeed:
    """Median steps/s over a run's updates after the warm-up, and the run's peak memory."""

    steps_per_second: float
    peak_memory_mb: float


def vector_env_steps_per_second(envs: VectorEnv, seconds: float) -> float:
    """Agent steps/s (summed over envs) under uniformly random actions."""
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    num_actions = int(envs.single_action_space.n)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        envs.step(rng.integers(0, num_actions, size=envs.num_envs))
        steps += envs.num_envs
    rate = steps / (time.perf_counter() - start)
    envs.close()
    return rate


def env_steps_per_second(
    game: str, num_envs: int, seconds: float, vectorization: str = "sync"
) -> float:
    """Agent steps/s of ``num_envs`` hearing envs of ``game`` under random actions."""
    return vector_env_steps_per_second(
        make(game, num_envs, 0, vectorization=vectorization), seconds
    )


def texture_clips_per_second(batch: int = 256, repeats: int = 5) -> float:
    """Sound-texture statistics of random Atari-length clips, in batches as the trainer does."""
    textures = SoundTextures(ATARI_SAMPLE_RATE)
    clips = np.random.default_rng(0).uniform(-0.5, 0.5, (batch, 2048)).astype(np.float32)
    textures(clips)  # builds and caches the filters
    start = time.perf_counter()
    for _ in range(repeats):
        textures(clips)
    return batch * repeats / (time.perf_counter() - start)


@dataclass(frozen=True)
class BilliardSpeed:
    """Steps/s of one Billiard env, with the resets and collisions seen while measuring."""

    steps_per_second: float  #: wall clock
    cpu_steps_per_second: float  #: per second of this process's CPU time: steadier when shared
    resets: int
    collisions: int


def billiard_speed(steps: int, policy: str = "random", seed: int = 0) -> BilliardSpeed:
    """One Billiard env for ``steps`` agent steps, episodes of 500, under random actions or the
    scripted object visitor (which hits often, so it includes the cost of impact synthesis)."""
    from noisy_agents.envs.physics import BilliardEnv
    from noisy_agents.envs.physics.scripted import ObjectVisitor

    env = BilliardEnv(max_episode_steps=500)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    visitor = ObjectVisitor(env)
    collisions = resets = 0
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        action = visitor.act() if policy == "scripted" else int(rng.integers(9))
        _, _, terminated, truncated, info = env.step(action)
        visitor.observe(info)
        collisions += info["collisions"]
        if terminated or truncated:
            env.reset()
            visitor = ObjectVisitor(env)
            resets += 1
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    env.close()
    return BilliardSpeed(steps / wall, steps / cpu, resets, collisions)


def _peak_memory_mb() -> float:
    """Peak RSS of this process plus that of its largest finished child (an env worker): an
    upper bound on the run's peak, as the two peaks need not coincide. Linux reports KiB."""
    self_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return (self_peak + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024


def _train_and_time(method: str, updates: int, overrides: dict) -> TrainingSpeed:
    from noisy_agents.agent.trainer import Trainer
    from noisy_agents.resolution import create_run

    config = TrainConfig(env="Frostbite", method=method, progress=False, **PPO_SETTINGS)
    for key, value in overrides.items():
        setattr(config, key, value)
    config.steps = config.batch_size * updates
    # One rollout of AEP's phase 1 or of a baseline's random warm-up, so that the timed updates
    # are the ones that train the policy (both last 10,240 steps in real runs).
    options = reward_class(method).Options.defaults()
    for warm_up in ("collect_steps", "init_steps"):
        if warm_up in options:
            config.reward_options = {warm_up: config.batch_size, **config.reward_options}
    with tempfile.TemporaryDirectory() as directory:
        config.run_dir = str(Path(directory) / "run")
        run = create_run(config.run_dir, config)
        Trainer(config, run).train()
        rates = [float(row["sps"]) for row in run.metrics_log().rows()[WARMUP_UPDATES:]]
    return TrainingSpeed(statistics.median(rates), _peak_memory_mb())


def _sb3_train_and_time(updates: int, device: str, torch_threads: int) -> TrainingSpeed:
    import ale_py
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    class RolloutClock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.ticks: list[float] = []

        def _on_rollout_start(self) -> None:
            self.ticks.append(time.perf_counter())

        def _on_training_end(self) -> None:
            self.ticks.append(time.perf_counter())

        def _on_step(self) -> bool:
            return True

    torch.set_num_threads(torch_threads or available_cores())
    gym.register_envs(ale_py)
    envs = VecFrameStack(
        make_atari_env("FrostbiteNoFrameskip-v4", n_envs=PPO_SETTINGS["num_envs"], seed=0),
        n_stack=4,
    )
    steps_per_update = PPO_SETTINGS["num_envs"] * PPO_SETTINGS["rollout_steps"]
    model = PPO(
        "CnnPolicy",
        envs,
        n_steps=PPO_SETTINGS["rollout_steps"],
        batch_size=steps_per_update // PPO_SETTINGS["num_minibatches"],
        n_epochs=PPO_SETTINGS["update_epochs"],
        learning_rate=PPO_SETTINGS["learning_rate"],
        clip_range=0.1,
        ent_coef=0.01,
        vf_coef=0.5,
        device=device,
        seed=0,
        verbose=0,
    )
    clock = RolloutClock()
    model.learn(steps_per_update * updates, callback=clock)
    envs.close()
    durations = np.diff(clock.ticks)[WARMUP_UPDATES:]
    return TrainingSpeed(float(np.median(steps_per_update / durations)), _peak_memory_mb())


def _in_fresh_process(function: Callable[..., TrainingSpeed], *args) -> TrainingSpeed:
    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        return pool.submit(function, *args).result()


def training_speed(method: str, updates: int = 6, **overrides) -> TrainingSpeed:
    """Train ``method`` on Frostbite for ``updates`` rollouts in a fresh process; time it.

    ``overrides`` are :class:`TrainConfig` fields (``device``, ``torch_threads``...). The process
    is spawned, so a script calling this needs the ``if __name__ == "__main__":`` guard.
    """
    return _in_fresh_process(_train_and_time, method, updates, overrides)


def sb3_ppo_speed(updates: int = 6, device: str = "cpu", torch_threads: int = 0) -> TrainingSpeed:
    """Stable-Baselines3's PPO (CnnPolicy) on ``FrostbiteNoFrameskip-v4`` with SB3's Atari
    wrappers and our PPO settings, in a fresh process. Needs the ``[bench]`` extra.

    The process gets the environment an SB3 user has: without the OpenMP settings that
    importing noisy_agents makes (``OPENMP_SETTINGS``).
    """
    ours = {name: os.environ.pop(name, None) for name in OPENMP_SETTINGS}
    os.environ.update({name: value for name, value in USER_OPENMP.items() if value is not None})
    try:
        return _in_fresh_process(_sb3_train_and_time, updates, device, torch_threads)
    finally:
        for name, value in ours.items():
            os.environ.pop(name, None)
            if value is not None:
                os.environ[name] = value


def sb3_available() -> bool:
    """Whether Stable-Baselines3 is installed (the ``[bench]`` extra)."""
    try:
        version("stable-baselines3")
    except PackageNotFoundError:
        return False
    return True


def machine_description(device: str) -> str:
    """One line naming the CPU (and GPU), the cores and the package versions, for the tables."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            cpu = next(line.split(":", 1)[1].strip() for line in cpuinfo if "model name" in line)
    except (OSError, StopIteration):
        pass
    versions = ", ".join(
        f"{package} {version(package)}" for package in ("torch", "ale-py", "gymnasium")
    )
    if sb3_available():
        versions += f", stable-baselines3 {version('stable-baselines3')}"
    gpu = f", {torch.cuda.get_device_name()}" if device == "cuda" else ""
    return (
        f"{cpu}, {available_cores()} cores{gpu}; Python {platform.python_version()}, {versions}; "
        f"device {device}"
    )


def _rounds(runs: list[TrainingSpeed]) -> str:
    if len(runs) == 1:
        return ""
    return " (rounds: " + " / ".join(f"{run.steps_per_second:,.1f}" for run in runs) + ")"


def run_benchmarks(
    methods: Sequence[str],
    updates: int = 6,
    seconds: float = 5.0,
    repeats: int = 1,
    device: str = "cpu",
    torch_threads: int = 0,
    precision: str = "float32",
) -> str:
    """Measure everything and return it as one markdown table (it reads as text too).

    ``precision`` is that of this project's networks (``TrainConfig.precision``); SB3's PPO
    trains in float32, as it always does.

    With ``repeats > 1`` the training runs go round ``repeats`` times, SB3 and ``ppo`` next to
    each other each round, and each rate is the median of its rounds: on a shared machine that
    keeps slow and fast minutes from favouring one trainer.
    """
    rows: list[tuple[str, str, str]] = []
    atari = env_steps_per_second("Frostbite", 8, seconds)
    rows.append(("Atari with sound, Frostbite, 8 envs (sync)", f"{atari:,.0f} steps/s", ""))
    billiard = billiard_speed(steps=int(300 * seconds)).steps_per_second
    rows.append(("Billiard, 1 env, random actions", f"{billiard:,.0f} steps/s", ""))
    clips = texture_clips_per_second()
    clips_row = len(rows)
    rows.append(("Sound textures, batches of 256 clips", f"{clips:,.0f} clips/s", ""))

    names = ["ppo"] + [m for m in methods if m != "ppo"]
    with_sb3 = sb3_available()
    overrides = {"device": device, "torch_threads": torch_threads, "precision": precision}
    rounds: dict[str, list[TrainingSpeed]] = {name: [] for name in names}
    if with_sb3:
        rounds["sb3-ppo"] = []
    for _ in range(repeats):
        if with_sb3:
            rounds["sb3-ppo"].append(sb3_ppo_speed(updates, device, torch_threads))
        for name in names:
            rounds[name].append(training_speed(name, updates, **overrides))
    speed = {
        name: statistics.median(r.steps_per_second for r in runs) for name, runs in rounds.items()
    }
    memory = {name: max(r.peak_memory_mb for r in runs) for name, runs in rounds.items()}

    ppo = speed["ppo"]
    rows[clips_row] = (*rows[clips_row][:2], f"{clips / ppo:,.0f} x ppo training steps/s")
    label = "Training, Frostbite, 8 envs x 128 steps, 4 epochs x 4 minibatches"
    for name in (["sb3-ppo"] if with_sb3 else []) + names:
        ratios = [] if name == "ppo" else [f"{speed[name] / ppo:.2f} x ppo"]
        if with_sb3 and name != "sb3-ppo":
            ratios.append(f"{speed[name] / speed['sb3-ppo']:.2f} x sb3-ppo")
        rows.append(
            (
                f"{label}: {name}",
                f"{speed[name]:,.1f} steps/s{_rounds(rounds[name])}, peak {memory[name]:,.0f} MB",
                ", ".join(ratios),
            )
        )
        label = "Training"
    header = [
        f"Measured {time.strftime('%Y-%m-%d %H:%M')} on {machine_description(device)}. "
        f"Training: median over updates {WARMUP_UPDATES + 1}-{updates} of each run, "
        f"median of {repeats} round(s); this project's networks in {precision}.",
        "",
        "| what | measured | ratio |",
        "|---|---|---|",
    ]
    return "\n".join(header + [f"| {what} | {value} | {ratio} |" for what, value, ratio in rows])
