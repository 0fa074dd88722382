"""Where a training run's numbers go: one sink for ``metrics.csv``, ``episodes.csv``,
TensorBoard (scalars and audio) and ``--track``'s W&B, so the loop logs each thing once."""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import Any

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from noisy_agents.audio.wav import read_wav
from noisy_agents.runs import RunDirectory
from noisy_agents.tracking import WandbTracker, make_tracker

#: Episodes averaged into ``extrinsic_return_mean``.
RETURN_WINDOW = 20
#: Clips of a rollout that go to TensorBoard's audio tab at each periodic checkpoint.
TB_CLIPS = 3
#: Without a progress bar (``progress=False``: logs, batch jobs), a line this often instead.
PROGRESS_LINE_SECONDS = 60.0


class TrainingLog:
    """A run's logs. ``resumed_at``: the ``(update, global_step)`` of the checkpoint a resumed
    run continues from; the rows and scalars logged after it are dropped, since the resumed
    updates log them again."""

    def __init__(self, run: RunDirectory, resumed_at: tuple[int, int] | None = None) -> None:
        self.run = run
        self.recent_returns: deque[float] = deque(maxlen=RETURN_WINDOW)
        self.metrics = run.metrics_log()
        self.episodes = run.episodes_log()
        self.metrics.create()
        self.episodes.create()
        global_step = 0
        if resumed_at is not None:
            update, global_step = resumed_at
            self.metrics.keep_rows(lambda row: int(row["update"]) <= update)
            self.episodes.keep_rows(lambda row: int(row["global_step"]) <= global_step)
        self.writer = SummaryWriter(str(run.tensorboard), purge_step=global_step + 1)
        #: ``--track``'s experiment tracker (W&B), started with training.
        self.tracker: WandbTracker | None = None

    def start_tracking(self, track: str, config: dict[str, Any]) -> None:
        """Start ``--track``'s tracker (none for ``"none"``) with the run's config."""
        self.tracker = make_tracker(track, self.run.path, config, self.run.provenance() or {})

    def episode(self, global_step: int, episode: dict[str, Any]) -> None:
        """An episode that ended at ``global_step``: its row of ``episodes.csv``."""
        self.episodes.append({"global_step": global_step, **episode})
        self.recent_returns.append(episode["extrinsic_return"])

    @property
    def mean_return(self) -> float:
        """The mean extrinsic return of the last :data:`RETURN_WINDOW` episodes (NaN: none)."""
        return float(np.mean(self.recent_returns)) if self.recent_returns else math.nan

    def update(self, row: dict[str, Any], global_step: int) -> None:
        """An update's row of ``metrics.csv``; its finite numbers go to TensorBoard and the
        tracker too, against ``global_step``."""
        self.metrics.append(row)
        scalars = {
            key: value
            for key, value in row.items()
            if key != "update" and isinstance(value, int | float) and math.isfinite(value)
        }
        for key, value in scalars.items():
            self.writer.add_scalar(key, value, global_step)
        if self.tracker is not None:
            self.tracker.log(scalars, global_step)

    def audio(
        self, sounds: torch.Tensor, intrinsic_raw: torch.Tensor, sample_rate: int, global_step: int
    ) -> None:
        """TensorBoard's audio tab: the rollout's :data:`TB_CLIPS` clips of the highest
        intrinsic reward (``heard/``), and the event classes' example clips that the reward
        module has just saved in ``events/clips/`` (``events/``, AEP's family)."""
        clips = sounds.reshape(-1, sounds.shape[-1]).cpu()
        top = intrinsic_raw.reshape(-1).cpu().topk(min(TB_CLIPS, len(clips))).indices
        heard = [
            (f"heard/top_intrinsic_{rank}", clips[index].clamp(-1.0, 1.0), sample_rate)
            for rank, index in enumerate(top.tolist())
        ]
        for path in sorted((self.run.events / "clips").glob("event_*.wav")):
            clip_rate, samples = read_wav(path)
            heard.append((f"events/{path.stem}", torch.from_numpy(samples), clip_rate))
        for tag, clip, rate in heard:
            self.writer.add_audio(tag, clip[None], global_step, rate)
            if self.tracker is not None:
                self.tracker.audio(tag, clip.numpy(), rate, global_step)

    def close(self) -> None:
        """Flush and close TensorBoard and the tracker."""
        if self.tracker is not None:
            self.tracker.close()
            self.tracker = None
        self.writer.close()


class Progress:
    """The run's progress on stderr: a tqdm bar, or with ``bar=False`` a plain line every
    :data:`PROGRESS_LINE_SECONDS` (for logs and batch jobs)."""

    def __init__(self, steps: int, num_updates: int, done_steps: int, bar: bool) -> None:
        self.steps, self.num_updates, self.bar = steps, num_updates, bar
        self._tqdm = tqdm(
            total=steps, initial=done_steps, unit="step", disable=not bar, dynamic_ncols=True
        )
        self._last_line = time.perf_counter()

    def show(
        self,
        update: int,
        global_step: int,
        steps: int,
        sps: float,
        module_metrics: dict[str, float],
        log: TrainingLog,
    ) -> None:
        """Update ``update`` trained ``steps`` more steps, up to ``global_step``."""
        fields = {"sps": f"{sps:.0f}"}
        fields.update({name: f"{value:g}" for name, value in module_metrics.items()})
        fields["return"] = f"{log.mean_return:.1f}" if log.recent_returns else "-"
        self._tqdm.update(steps)
        self._tqdm.set_postfix(fields, refresh=False)
        now = time.perf_counter()
        if not self.bar and now - self._last_line >= PROGRESS_LINE_SECONDS:
            self._last_line = now
            done = f"{global_step:,}/{self.steps:,} steps"
            values = " ".join(f"{name}={value}" for name, value in fields.items())
            print(f"update {update}/{self.num_updates}, {done}: {values}",
                  file=sys.stderr, flush=True)  # fmt: skip

    def close(self) -> None:
        """Close the bar."""
        self._tqdm.close()
