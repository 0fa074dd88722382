"""Where and in what the networks compute: the devices and precisions a run may ask for
(``--device``, ``--precision``), and what a precision means for a network's products and
frames."""

from __future__ import annotations

from contextlib import AbstractContextManager

import torch

from noisy_agents.errors import UserError

#: What ``--device`` takes: ``auto`` is CUDA where torch sees a GPU, else the CPU.
DEVICES = ("auto", "cpu", "cuda")


def select_device(name: str) -> torch.device:
    """The torch device of a :data:`DEVICES` name: ``auto`` is CUDA when available; ``cuda``
    without a GPU raises :class:`UserError`."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UserError(
            "--device cuda was asked for but torch sees no CUDA device; use --device cpu"
        )
    return torch.device(name)


#: The dtype a network under :func:`autocast` reads its frames in, by precision (None: torch's
#: default float dtype); frames already in it need no cast in every minibatch.
FRAME_DTYPES: dict[str, torch.dtype | None] = {"float32": None, "bfloat16": torch.bfloat16}
#: What ``--precision`` takes (and the reward modules' ``precision`` option): float32, or
#: bfloat16 under :func:`autocast` (mixed precision).
PRECISIONS = tuple(FRAME_DTYPES)


def autocast(device: torch.device, precision: str) -> AbstractContextManager:
    """Where a network runs in ``precision``: bfloat16 autocast (convolutions and matrix
    products in bfloat16, on AMX tiles or a GPU's tensor cores; weights, gradients and losses
    stay float32), or nothing for float32."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bfloat16")
