"""The event gallery: for each auditory event class, frames that produced it and a spectrogram
(the paper's Figure 2)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import spectrogram  # noqa: E402

from noisy_agents.atomic import replaced_file  # noqa: E402
from noisy_agents.errors import UserError  # noqa: E402
from noisy_agents.runs import RunDirectory  # noqa: E402

FRAMES_PER_EVENT = 4


def draw_event_gallery(run_dir: str | Path) -> Path:
    """Write ``events/gallery.png`` from ``events/examples.npz``; returns its path."""
    run = RunDirectory.open(run_dir)
    examples_path = run.events / "examples.npz"
    if not examples_path.exists():
        raise UserError(
            f"{run.path} has no event examples yet: they appear once an AEP run reaches phase 2 "
            "and writes a checkpoint"
        )
    examples = np.load(examples_path)
    return draw_gallery(
        examples["frames"],
        examples["clips"],
        examples["events"],
        int(examples["sample_rate"]),
        f"Auditory events of {run.config().env}",
        run.events / "gallery.png",
    )


def draw_gallery(
    frames: np.ndarray,
    clips: np.ndarray,
    events: np.ndarray,
    sample_rate: int,
    title: str,
    out: Path,
) -> Path:
    """A row per event class: up to four frames ``(n, 84, 84)`` whose step made a clip of the
    class, and the spectrogram of its first clip ``(n, samples)``; writes ``out``."""
    classes = np.unique(events)
    figure, axes = plt.subplots(
        len(classes),
        FRAMES_PER_EVENT + 1,
        squeeze=False,
        figsize=(2.0 * (FRAMES_PER_EVENT + 1), 2.0 * len(classes)),
    )
    for row, event in enumerate(classes):
        members = np.flatnonzero(events == event)
        for column in range(FRAMES_PER_EVENT):
            axis = axes[row, column]
            axis.axis("off")
            if column < len(members):
                axis.imshow(frames[members[column]], cmap="gray", vmin=0, vmax=255)
        axes[row, 0].set_title(f"event {event}", fontsize=9, loc="left")
        clip = clips[members[0]]
        freqs, times, power = spectrogram(clip, fs=sample_rate, nperseg=256, noverlap=192)
        axis = axes[row, -1]
        axis.pcolormesh(
            times * 1000,
            freqs / 1000,
            10 * np.log10(power + 1e-10),
            shading="auto",
            vmin=-100,
            vmax=0,
        )
        axis.set_xlabel("ms", fontsize=7)
        axis.set_ylabel("kHz", fontsize=7)
        axis.tick_params(labelsize=6)
        axis.set_title(f"peak {np.abs(clip).max():.2f}", fontsize=8)
    figure.suptitle(title, fontsize=11)
    figure.tight_layout(rect=(0, 0, 1, 1 - 0.4 / figure.get_figheight()))
    with replaced_file(out) as partial:
        figure.savefig(partial, dpi=100)
    plt.close(figure)
    return out
