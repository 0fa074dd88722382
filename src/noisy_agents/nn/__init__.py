"""Layers and statistics shared by the policy (``agent/``) and the reward modules (``rewards/``).

:mod:`~noisy_agents.nn.compute`: the devices and precisions a run may ask for, and bfloat16
autocast.
:mod:`~noisy_agents.nn.layers`: frames as convolution input, the conv encoder, an ensemble of
linear layers in one product, the reference codes' activation and initialisations.
:mod:`~noisy_agents.nn.statistics`: the two running mean/std estimators, one for frames on the
device and one for feature vectors on the CPU (their docstrings say why there are two).
:mod:`~noisy_agents.nn.training`: the reward modules' training loop, epochs of minibatch steps.
"""

from noisy_agents.nn.compute import DEVICES, FRAME_DTYPES, PRECISIONS, autocast, select_device
from noisy_agents.nn.layers import (
    ConvEncoder,
    EnsembleLinear,
    FloatFrames,
    TFLeakyReLU,
    channels_last_float,
    conv_input,
    glorot_init_,
    orthogonal_init_,
)
from noisy_agents.nn.statistics import RunningMeanStd, RunningStandardizer
from noisy_agents.nn.training import train_minibatches

__all__ = [
    "DEVICES",
    "FRAME_DTYPES",
    "PRECISIONS",
    "ConvEncoder",
    "EnsembleLinear",
    "FloatFrames",
    "RunningMeanStd",
    "RunningStandardizer",
    "TFLeakyReLU",
    "autocast",
    "channels_last_float",
    "conv_input",
    "glorot_init_",
    "orthogonal_init_",
    "select_device",
    "train_minibatches",
]
