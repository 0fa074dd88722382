"""Experiment tracking beside TensorBoard: Weights & Biases, as CleanRL's ``--track`` does.

``train --track wandb`` logs every scalar the trainer writes to TensorBoard (against
``global_step``), the run's config and provenance, and the clips of TensorBoard's audio tab, to
a W&B run named after the run directory. ``WANDB_MODE=offline`` keeps it on disk
(``<run>/wandb/``, synced later with ``wandb sync``); ``WANDB_PROJECT`` names the project
(default ``noisy-agents``). The W&B run's id is kept in ``<run>/wandb_id``, so a resumed run
logs into the same W&B run. W&B is an extra (``pip install 'noisy-agents[track]'``), never
imported otherwise.
"""

from __future__ import annotations

import importlib.util
import math
import os
import secrets
from pathlib import Path
from typing import Any

import numpy as np

from noisy_agents.errors import UserError

#: What ``--track`` takes.
TRACKERS = ("none", "wandb")
#: The file in a run directory that holds its W&B run id.
WANDB_ID_FILE = "wandb_id"


class WandbTracker:
    """One W&B run for one training run; ``log`` and ``audio`` follow TensorBoard's calls."""

    def __init__(self, run_dir: Path, config: dict[str, Any], provenance: dict[str, Any]) -> None:
        try:
            import wandb
        except ImportError:
            raise UserError(
                "--track wandb needs the wandb package: pip install 'noisy-agents[track]'"
            ) from None
        self.wandb = wandb
        id_file = run_dir / WANDB_ID_FILE
        if not id_file.exists():
            id_file.write_text(secrets.token_hex(8) + "\n")
        self.run = wandb.init(
            project=os.environ.get("WANDB_PROJECT", "noisy-agents"),
            name=run_dir.name,
            id=id_file.read_text().strip(),
            resume="allow",
            dir=str(run_dir),
            config={**config, "provenance": provenance},
        )
        # Scalars are plotted against the agent's steps; a resumed run logs from its checkpoint.
        self.run.define_metric("global_step")
        self.run.define_metric("*", step_metric="global_step")

    def log(self, scalars: dict[str, Any], global_step: int) -> None:
        """The finite numbers of ``scalars`` at ``global_step``."""
        row = {
            key: value
            for key, value in scalars.items()
            if isinstance(value, int | float) and math.isfinite(value)
        }
        self.run.log({**row, "global_step": global_step})

    def audio(self, tag: str, clip: np.ndarray, sample_rate: int, global_step: int) -> None:
        """A float clip in [-1, 1] under ``tag``."""
        audio = self.wandb.Audio(np.asarray(clip, dtype=np.float32), sample_rate=sample_rate)
        self.run.log({tag: audio, "global_step": global_step})

    def close(self) -> None:
        """Finish the W&B run (an offline one is then complete on disk)."""
        self.run.finish()


def check_tracker(kind: str) -> None:
    """Raise :class:`UserError` for a ``--track`` that cannot start here (an unknown name, or
    wandb not installed), before anything is created."""
    if kind not in TRACKERS:
        raise UserError(f"--track must be one of {', '.join(TRACKERS)}, got '{kind}'")
    if kind == "wandb" and importlib.util.find_spec("wandb") is None:
        raise UserError("--track wandb needs the wandb package: pip install 'noisy-agents[track]'")


def make_tracker(
    kind: str, run_dir: Path, config: dict[str, Any], provenance: dict[str, Any]
) -> WandbTracker | None:
    """The tracker ``--track`` names, or ``None`` for ``none``."""
    check_tracker(kind)
    if kind == "none":
        return None
    return WandbTracker(run_dir, config, provenance)
