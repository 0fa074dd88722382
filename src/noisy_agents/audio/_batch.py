"""Input checks shared by the sound features: one way to turn user arrays into a clip batch."""

from __future__ import annotations

import numpy as np
import torch

ArrayLike = np.ndarray | torch.Tensor


def as_clip_batch(clips: ArrayLike, device: torch.device | None = None) -> torch.Tensor:
    """``(batch, n_samples)`` float32 tensor on ``device`` (default: the CPU) from a numpy array
    or torch tensor of clips."""
    device = torch.device("cpu") if device is None else device
    if isinstance(clips, torch.Tensor):
        batch = clips.detach().to(device=device, dtype=torch.float32)
    else:
        batch = torch.from_numpy(np.ascontiguousarray(clips, dtype=np.float32)).to(device)
    if batch.ndim != 2 or batch.shape[1] < 2:
        raise ValueError(
            f"sound features expect clips shaped (batch, n_samples >= 2), got {tuple(batch.shape)}"
        )
    return batch
