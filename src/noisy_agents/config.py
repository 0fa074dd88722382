"""Typed training configuration.

Every hyper-parameter a run uses lives in :class:`TrainConfig`, is written to the run's
``config.json``, and is enough to rerun it. The config knows no method and no env: it checks
the values any run can use, and :mod:`noisy_agents.resolution` checks a config against the
reward and env registries and fills in their options' defaults (so this module, and
``runs.py`` with it, sit below the envs and the rewards). Named presets are the sweep files of
``experiments/presets`` (``noisy-agents train --preset NAME``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from noisy_agents.atomic import replaced_file
from noisy_agents.checks import fits_type, is_integer, is_number, type_name
from noisy_agents.errors import UserError
from noisy_agents.nn import DEVICES, PRECISIONS
from noisy_agents.tracking import TRACKERS

#: The largest seed every RNG takes (numpy's and ALE's are 32-bit).
MAX_SEED = 2**32 - 1
#: Config keys that may differ between a checkpoint and the run that resumes it: they change where
#: and how fast a run trains, not what it learns.
RUNTIME_KEYS = (
    "run_dir",
    "progress",
    "torch_threads",
    "device",
    "vectorization",
    "keep_checkpoints",
    "tb_audio",
    "track",
)
#: How a run's envs step (``envs.make``'s ``vectorization``).
VECTORIZATION_MODES = ("sync", "async", "shards")
#: Fields that take one of a few names, and those names (argparse's ``choices`` of their flags).
CHOICES = {
    "vectorization": VECTORIZATION_MODES,
    "device": DEVICES,
    "precision": PRECISIONS,
    "track": TRACKERS,
}
#: Fields that take a positive integer.
POSITIVE_INTS = (
    "steps",
    "num_envs",
    "rollout_steps",
    "num_minibatches",
    "update_epochs",
    "checkpoint_every",
)
#: Float fields: (name, lowest, highest, whether the lowest is excluded).
FLOAT_RANGES = (
    ("learning_rate", 0.0, 1.0, True),
    ("clip_coef", 0.0, math.inf, True),
    ("ent_coef", 0.0, math.inf, False),
    ("vf_coef", 0.0, math.inf, False),
    ("max_grad_norm", 0.0, math.inf, True),
    ("gae_lambda", 0.0, 1.0, False),
    ("gamma", 0.0, 1.0, False),
    ("gamma_ext", 0.0, 1.0, False),
    ("ext_coef", 0.0, math.inf, False),
    ("int_coef", 0.0, math.inf, False),
)


def knob(default: Any, help: str) -> Any:
    """A :class:`TrainConfig` field with its one-line doc, which is also its ``--flag``'s help
    (``default`` may be a factory such as ``dict``)."""
    if callable(default):
        return field(default_factory=default, metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class TrainConfig:
    """One training run: environment, intrinsic reward, PPO hyper-parameters, logging."""

    # What to train.
    env: str = knob(
        "Frostbite",
        "Atari game as the paper writes it (MsPacman), Billiard, Doom/<Scenario> "
        "(Doom/DefendTheCenter), or a hearing Gymnasium id (module:EnvId imports its module)",
    )
    method: str = knob(
        "aep",
        "intrinsic reward (noisy_agents.rewards.REWARDS), ppo, or your own IntrinsicReward as "
        "package.module:Class (its module imported from here or PYTHONPATH)",
    )
    steps: int = knob(30_720, "agent steps over all envs (each is 4 emulator frames)")
    num_envs: int = knob(8, "parallel envs")
    seed: int = knob(0, "seed of every RNG and of the env seeds")
    extrinsic: bool = knob(False, "also optimise the extrinsic reward (two value heads)")
    reward_options: dict[str, Any] = knob(dict, "keyword options of the method")
    env_options: dict[str, Any] = knob(dict, "env options, e.g. sticky_actions, noop_max")
    vectorization: str = knob("shards", "how the envs step (shards: one per core, fastest here)")

    # PPO (the paper's table; the rest as CleanRL's Atari PPO).
    rollout_steps: int = knob(128, "steps per env per rollout")
    num_minibatches: int = knob(4, "minibatches per PPO epoch")
    update_epochs: int = knob(4, "PPO epochs per rollout")
    learning_rate: float = knob(2.5e-4, "Adam step of the policy")
    anneal_lr: bool = knob(False, "decay the learning rate linearly to 0")
    clip_coef: float = knob(0.1, "PPO ratio clip, and value clip")
    ent_coef: float = knob(0.01, "entropy bonus weight")
    vf_coef: float = knob(0.5, "value loss weight")
    max_grad_norm: float = knob(0.5, "gradient norm clip")
    gae_lambda: float = knob(0.95, "GAE lambda")
    gamma: float = knob(0.99, "discount of the intrinsic (non-episodic) returns")
    gamma_ext: float = knob(0.999, "discount of the extrinsic returns (plain PPO too; RND's)")
    ext_coef: float = knob(2.0, "advantage = ext_coef * A_ext + int_coef * A_int")
    int_coef: float = knob(1.0, "weight of the intrinsic advantage")

    # Where and how.
    run_dir: str | None = knob(None, "where results go (runs/<env>-<method>-s<seed>-<time>)")
    checkpoint_every: int = knob(50, "updates between periodic checkpoints (latest.pt: each)")
    keep_checkpoints: int = knob(5, "periodic checkpoints kept, the newest (0: all)")
    device: str = knob("auto", "where the networks run (auto: CUDA where torch sees a GPU)")
    precision: str = knob(
        "float32", "what the networks compute in (bfloat16: mixed, fast with AMX or a GPU)"
    )
    torch_threads: int = knob(0, "torch threads, and env shards (0: one per core)")
    progress: bool = knob(True, "draw a progress bar (without: a line a minute)")
    tb_audio: bool = knob(
        True, "at each periodic checkpoint, clips heard (and AEP's event clips) to TensorBoard"
    )
    track: str = knob("none", "also log to an experiment tracker (wandb: an extra)")

    @property
    def batch_size(self) -> int:
        """Agent steps per rollout: ``rollout_steps x num_envs``."""
        return self.rollout_steps * self.num_envs

    @property
    def num_updates(self) -> int:
        """PPO updates the run trains: whole batches in ``steps``, at least one."""
        return max(1, self.steps // self.batch_size)

    def validate(self) -> None:
        """Raise :class:`UserError` for values no run can use."""
        for name in POSITIVE_INTS:
            value = getattr(self, name)
            if not is_integer(value) or value <= 0:
                raise UserError(
                    f"--{name.replace('_', '-')} must be a positive integer, got {value}"
                )
        if not is_integer(self.seed) or not 0 <= self.seed <= MAX_SEED:
            raise UserError(f"--seed must be an integer in [0, 2**32 - 1], got {self.seed}")
        for name, low, high, low_open in FLOAT_RANGES:
            value = getattr(self, name)
            flag = f"--{name.replace('_', '-')}"
            if not is_number(value):
                finite = "finite " if isinstance(value, float) else ""
                raise UserError(f"{flag} must be a {finite}number, got {value!r}")
            below = value <= low if low_open else value < low
            if below or value > high:
                opening = "(" if low_open else "["
                raise UserError(f"{flag} must be in {opening}{low:g}, {high:g}], got {value}")
        for name, choices in CHOICES.items():
            value = getattr(self, name)
            if value not in choices:
                raise UserError(f"--{name} must be one of {', '.join(choices)}, got {value!r}")
        if not is_integer(self.keep_checkpoints) or self.keep_checkpoints < 0:
            raise UserError(
                f"--keep-checkpoints must be an integer >= 0, got {self.keep_checkpoints}"
            )
        if self.batch_size > self.steps:
            raise UserError(
                f"--steps {self.steps:,} is less than one rollout ({self.rollout_steps} steps x "
                f"{self.num_envs:,} envs = {self.batch_size:,} agent steps): raise --steps or "
                "lower --num-envs or --rollout-steps"
            )
        if self.batch_size % self.num_minibatches:
            raise UserError(
                f"rollout_steps x num_envs ({self.batch_size}) must be divisible by "
                f"num_minibatches ({self.num_minibatches})"
            )
        chosen = self.reward_options.get("precision", self.precision)
        if chosen != self.precision:
            raise UserError(
                f"reward option precision={chosen} differs from --precision {self.precision}: "
                "a run's networks share one precision, set it with --precision"
            )
        check_torch_threads(self.torch_threads)
        if self.run_dir is not None and not str(self.run_dir).strip():
            raise UserError("--run-dir must name a directory, got ''")
        defaults = TrainConfig()
        for spec in dataclasses.fields(self):  # the rest: a sweep file's `tb_audio: null`
            default, value = getattr(defaults, spec.name), getattr(self, spec.name)
            if default is not None and not fits_type(value, default):
                raise UserError(
                    f"--{spec.name.replace('_', '-')} takes {type_name(default)}, got {value!r}"
                )

    def steps_note(self) -> str | None:
        """What runs when ``steps`` is not a whole number of batches (``None`` when it is)."""
        trained = self.num_updates * self.batch_size
        if trained == self.steps:
            return None
        return (
            f"--steps {self.steps:,} is not a multiple of the batch ({self.rollout_steps} steps x "
            f"{self.num_envs} envs = {self.batch_size:,}): the run trains {self.num_updates:,} "
            f"updates, {trained:,} steps"
        )

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """A config from ``values``; unknown keys raise :class:`UserError`."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise UserError(f"unknown config key(s): {', '.join(unknown)}")
        return cls(**values)

    def save(self, path: Path) -> None:
        """Write the config as JSON (what ``load`` reads)."""
        with replaced_file(path) as partial:
            partial.write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        """The config saved at ``path``; a missing or corrupt file raises :class:`UserError`."""
        try:
            values = json.loads(path.read_text())
        except FileNotFoundError:
            raise UserError(f"no config.json in {path.parent}: is it a run directory?") from None
        except json.JSONDecodeError as exc:
            raise UserError(
                f"{path} is not valid JSON ({exc}); the run directory is corrupt"
            ) from None
        if not isinstance(values, dict):
            raise UserError(f"{path} does not hold a config; the run directory is corrupt")
        return cls.from_dict(values)


def check_torch_threads(threads: Any) -> None:
    """Raise :class:`UserError` unless ``threads`` is 0 (one per core) or at most the machine's
    cores (more only oversubscribe them, and a huge number fails to start its threads)."""
    cores = os.cpu_count() or 1
    if not is_integer(threads) or not 0 <= threads <= cores:
        raise UserError(
            f"--torch-threads must be an integer in [0, {cores}] (0: one per core; this machine "
            f"has {cores}), got {threads}"
        )
