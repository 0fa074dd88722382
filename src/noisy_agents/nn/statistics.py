"""Running per-element mean and variance, merged batch by batch (Chan et al. 1979).

Two estimators, because their inputs differ and so do their numbers:

- :class:`RunningMeanStd` normalises frames: rows of any shape (a ``(C, H, W)`` frame has one
  statistic per pixel) on the models' device. Each chunk's moments are taken in float32 (frames
  are big; a float64 copy of a rollout's would be four times a float32 one) and merged in
  float64; it divides by ``sqrt(var + 1e-8)``, as RND's and large-scale curiosity's
  ``RunningMeanStd`` do.
- :class:`RunningStandardizer` standardises feature vectors: ``(batch, dim)`` rows, numpy or
  torch, on the CPU in float64 throughout. It divides by ``max(std, min_std)`` and is the
  identity before its first update, so a feature that never varied (a silent channel) stays
  near zero. The sound features and the intrinsic return's scale use it.

They also save different statistics (``var`` against ``m2``, ``dim`` and ``min_std``), which
checkpoints hold: one class for both would change the numbers and the saved state of every run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

ArrayLike = np.ndarray | torch.Tensor

#: Rows folded into a :class:`RunningMeanStd` at once: bounds the float32 copy's memory.
_CHUNK_ROWS = 512


class RunningMeanStd:
    """Per-element mean and variance of the frames (or any rows) passed to :meth:`update`.

    ``shape`` is one row's (a frame's); the statistics live on ``device`` in float64, starting
    at mean 0 and variance 1. :attr:`mean` and :attr:`var` are public: large-scale curiosity
    divides by one scalar std (the mean of the per-pixel ones) instead of :meth:`standardise`'s.
    """

    def __init__(self, shape: tuple[int, ...], device: torch.device) -> None:
        self.mean = torch.zeros(shape, dtype=torch.float64, device=device)
        self.var = torch.ones(shape, dtype=torch.float64, device=device)
        self.count = 0

    def update(self, x: torch.Tensor) -> None:
        """Fold in the rows of ``x`` ``(n, *shape)``, chunk by chunk to bound memory."""
        for part in x.split(_CHUNK_ROWS):
            part = part.to(self.mean.device, torch.float32)
            n = part.shape[0]
            mean = part.mean(0).double()
            var = part.var(0, unbiased=False).double()
            total = self.count + n
            delta = mean - self.mean
            m2 = self.var * self.count + var * n + delta.square() * (self.count * n / total)
            self.mean = self.mean + delta * (n / total)
            self.var = m2 / total
            self.count = total

    def standardise(self, x: torch.Tensor) -> torch.Tensor:
        """``(x - mean) / sqrt(var + 1e-8)``, float32 (unclipped: callers clip to their range)."""
        std = (self.var + 1e-8).sqrt().float()
        return (x.float() - self.mean.float()) / std

    def state_dict(self) -> dict[str, Any]:
        """``mean``, ``var`` (tensors) and ``count``."""
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s statistics onto this instance's device."""
        self.mean = state["mean"].to(self.mean.device, torch.float64)
        self.var = state["var"].to(self.var.device, torch.float64)
        self.count = int(state["count"])


class RunningStandardizer:
    """Standardise features with a running mean/std fitted on everything passed to ``update``.

    Statistics are kept in float64 torch tensors and merged with the parallel-variance formula, so
    one big ``update`` equals many small ones. ``transform`` (also ``__call__``) returns
    ``(x - mean) / max(std, min_std)`` with the input's type (numpy float32 or torch); before the
    first update it is the identity. ``min_std`` keeps features that never varied in the data
    (a channel always silent) from turning rounding errors into huge values.
    ``state_dict`` holds only tensors and Python numbers (``torch.load(weights_only=True)`` works).
    """

    def __init__(self, dim: int, min_std: float = 1e-2) -> None:
        self.dim = int(dim)
        self.min_std = float(min_std)
        self.count = 0
        self.mean = torch.zeros(self.dim, dtype=torch.float64)
        self._m2 = torch.zeros(self.dim, dtype=torch.float64)

    def _rows(self, x: ArrayLike) -> torch.Tensor:
        rows = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x.detach())
        rows = rows.to(device="cpu", dtype=torch.float64)
        if rows.ndim == 1:
            rows = rows[None]
        if rows.ndim != 2 or rows.shape[1] != self.dim:
            raise ValueError(
                f"expected features shaped (batch, {self.dim}), got {tuple(rows.shape)}"
            )
        return rows

    def update(self, x: ArrayLike) -> None:
        """Merge a batch ``(batch, dim)`` (or one row ``(dim,)``) into the running statistics."""
        rows = self._rows(x)
        n = rows.shape[0]
        if n == 0:
            return
        batch_mean = rows.mean(dim=0)
        batch_m2 = ((rows - batch_mean) ** 2).sum(dim=0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * (n / total)
        self._m2 = self._m2 + batch_m2 + delta**2 * (self.count * n / total)
        self.count = total

    @property
    def var(self) -> torch.Tensor:
        """Population variance of everything seen (zeros before any update)."""
        return self._m2 / max(self.count, 1)

    @property
    def std(self) -> torch.Tensor:
        """Standard deviation ``transform`` divides by: floored at ``min_std``, ones if unfitted."""
        if self.count == 0:
            return torch.ones(self.dim, dtype=torch.float64)
        return self.var.sqrt().clamp_min(self.min_std)

    def transform(self, x: ArrayLike) -> ArrayLike:
        """Standardised ``x``, same shape: numpy in, float32 numpy out; torch in, torch out."""
        rows = self._rows(x)
        out = (rows - self.mean) / self.std
        if np.ndim(x) == 1:
            out = out[0]
        if isinstance(x, torch.Tensor):
            dtype = x.dtype if x.is_floating_point() else torch.float32
            return out.to(device=x.device, dtype=dtype)
        return out.numpy().astype(np.float32)

    __call__ = transform

    def state_dict(self) -> dict[str, Any]:
        """``dim``, ``min_std``, ``count``, ``mean`` and ``m2`` (the sum of squared deviations)."""
        return {
            "dim": self.dim,
            "min_std": self.min_std,
            "count": self.count,
            "mean": self.mean.clone(),
            "m2": self._m2.clone(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s statistics; raises ``ValueError`` for another ``dim``."""
        if int(state["dim"]) != self.dim:
            raise ValueError(
                f"state is for dim {state['dim']}, this standardizer has dim {self.dim}"
            )
        self.min_std = float(state["min_std"])
        self.count = int(state["count"])
        self.mean = torch.as_tensor(state["mean"], dtype=torch.float64).clone()
        self._m2 = torch.as_tensor(state["m2"], dtype=torch.float64).clone()
