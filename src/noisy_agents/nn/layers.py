"""Frames as convolution input, the conv encoder, an ensemble of linear layers in one product, and
the reference codes' activation and initialisations."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TypeVar

import torch
from torch import nn
from typing_extensions import override

ModuleT = TypeVar("ModuleT", bound=nn.Module)


def conv_input(images: torch.Tensor) -> torch.Tensor:
    """Images as floats in channels-last memory; uint8 ones scaled to [0, 1].

    Float images keep their dtype; uint8 ones become torch's default float dtype (float32
    unless a caller, say a float64 test, changed it). oneDNN's CPU convolutions run about 20%
    faster forward-and-backward on channels-last input (``benchmarks/bench_update.py``); the
    values, and so the maths, are the same.
    """
    if images.is_floating_point():
        return images.contiguous(memory_format=torch.channels_last)
    converted = channels_last_float(images, torch.get_default_dtype())
    # A copy: dividing in place is safe.
    return converted.div_(255.0) if images.dtype == torch.uint8 else converted


def channels_last_float(images: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """A copy of integer images ``(N, C, H, W)`` in float ``dtype`` and channels-last memory.

    Transposed first, then converted: the transposing copy then moves one byte per value
    instead of four, for the same values (timed in ``BENCHMARKS.md``, "What was changed").
    """
    return images.contiguous(memory_format=torch.channels_last).to(dtype)


class FloatFrames:
    """uint8 frames ``(N, C, H, W)`` converted once to :func:`conv_input`'s form, for models that
    read them many times (a reward pass, then minibatch epochs of several models). Float frames
    (say, already normalised ones) keep their values; only their memory becomes channels-last.

    Rows are gathered from an ``(N, H, W, C)`` view, whose rows are contiguous, so a minibatch
    comes out channels-last with no second copy (``benchmarks/bench_update.py`` times it against
    converting each minibatch).
    """

    def __init__(self, frames: torch.Tensor, device: torch.device | None = None) -> None:
        self.device = frames.device if device is None else device
        self._rows_last = conv_input(frames.to(self.device)).permute(0, 2, 3, 1)

    def __len__(self) -> int:
        return self._rows_last.shape[0]

    def to(self, dtype: torch.dtype | None) -> FloatFrames:
        """These frames in ``dtype`` (bfloat16 for a mixed-precision model, whose minibatches
        then gather half the bytes and need no cast): one cast, not a second conversion.
        ``None``: these frames, as they are."""
        if dtype is None:
            return self
        converted = FloatFrames.__new__(FloatFrames)
        converted.device = self.device
        converted._rows_last = self._rows_last.to(dtype)
        return converted

    def all(self) -> torch.Tensor:
        """Every frame, ``(N, C, H, W)`` in channels-last memory."""
        return self._rows_last.permute(0, 3, 1, 2)

    def rows(self, index: torch.Tensor) -> torch.Tensor:
        """The frames at ``index``, ``(len(index), C, H, W)`` in channels-last memory."""
        # index_select, not [index]: many times faster for a batch of images.
        return self._rows_last.index_select(0, index.to(self.device)).permute(0, 3, 1, 2)


class ConvEncoder(nn.Module):
    """Three conv layers (``channels``, default 32 8x8/4, 64 4x4/2, 64 3x3/1) and a linear map
    to ``feature_dim``.

    The image encoder of large-scale curiosity (Burda et al. 2018) and of the paper's AEP network.
    Input: uint8 or float images ``(N, C, 84, 84)``; uint8 is scaled to [0, 1].
    """

    def __init__(
        self,
        in_channels: int = 4,
        feature_dim: int = 512,
        activation: type[nn.Module] = nn.ReLU,
        channels: tuple[int, int, int] = (32, 64, 64),
    ) -> None:
        super().__init__()
        self.feature_dim = feature_dim
        first, second, third = channels
        self.net = nn.Sequential(
            nn.Conv2d(in_channels, first, 8, stride=4),
            activation(),
            nn.Conv2d(first, second, 4, stride=2),
            activation(),
            nn.Conv2d(second, third, 3, stride=1),
            activation(),
            nn.Flatten(),
            nn.Linear(third * 7 * 7, feature_dim),
        )

    @override
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net(conv_input(images))


class EnsembleLinear(nn.Module):
    """``ensemble_size`` independent linear layers computed as one batched product.

    Input ``(ensemble_size, N, in_features)``, or ``(N, in_features)`` that every member reads;
    output ``(ensemble_size, N, out_features)``. Member ``m`` computes ``x[m] @ weight[m] +
    bias[m]``: the weights are stored ``(ensemble_size, in_features, out_features)``, the
    product's layout, and each member starts as an ``nn.Linear`` would. One ``baddbmm`` instead
    of one product per member: under bfloat16 autocast one weight cast and one oneDNN primitive
    per layer, on a GPU one kernel (``BENCHMARKS.md``).
    """

    def __init__(self, ensemble_size: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(ensemble_size, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Each member's weights and bias drawn as ``nn.Linear``'s defaults."""
        bound = 1 / math.sqrt(self.in_features)
        for member in range(len(self.weight)):
            # The transposed view has nn.Linear's (out, in) shape, so its fans are Linear's.
            nn.init.kaiming_uniform_(self.weight[member].T, a=math.sqrt(5))
        nn.init.uniform_(self.bias, -bound, bound)

    @override
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        members = x.expand(len(self.weight), *x.shape[-2:])
        return torch.baddbmm(self.bias.unsqueeze(1), members, self.weight)

    @override
    def extra_repr(self) -> str:
        return (
            f"ensemble_size={len(self.weight)}, in_features={self.in_features}, "
            f"out_features={self.out_features}"
        )


class TFLeakyReLU(nn.LeakyReLU):
    """``tf.nn.leaky_relu``, the reference code's activation: slope 0.2, not PyTorch's 0.01."""

    def __init__(self) -> None:
        super().__init__(negative_slope=0.2)


def _weighted_layers(module: nn.Module) -> Iterator[nn.Linear | nn.Conv2d]:
    """The linear and conv layers of ``module``, ``module`` itself included, in creation order."""
    for layer in module.modules():
        if isinstance(layer, (nn.Linear, nn.Conv2d)):
            yield layer


def glorot_init_(module: ModuleT) -> ModuleT:
    """TensorFlow's default initialisation (Glorot-uniform weights, zero biases), in place: the
    large-scale-curiosity code's."""
    for layer in _weighted_layers(module):
        nn.init.xavier_uniform_(layer.weight)
        nn.init.zeros_(layer.bias)
    for layer in module.modules():
        if isinstance(layer, EnsembleLinear):
            for member in range(len(layer.weight)):
                # Glorot's bound is symmetric in the fans: either layout's is nn.Linear's.
                nn.init.xavier_uniform_(layer.weight[member])
            nn.init.zeros_(layer.bias)
    return module


def orthogonal_init_(module: ModuleT, gain: float = math.sqrt(2)) -> ModuleT:
    """Orthogonal weights with ``gain`` and zero biases, in place: the initialisation of
    CleanRL's PPO (the policy) and of RND's code."""
    for layer in _weighted_layers(module):
        nn.init.orthogonal_(layer.weight, gain)
        if layer.bias is not None:
            nn.init.zeros_(layer.bias)
    return module
