"""Typed options of the intrinsic rewards: one frozen dataclass per method, each field with its
default and a one-line doc, checked when it is built (``--reward-option KEY=VALUE`` goes here)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from typing_extensions import override

from noisy_agents.checks import fits_type, is_number, type_name
from noisy_agents.errors import UserError
from noisy_agents.nn import PRECISIONS


def option(default: Any, help: str) -> Any:
    """A field of a :class:`RewardOptions` dataclass with its doc (``--help-options`` shows it)."""
    return field(default=default, metadata={"help": help})


@dataclass(frozen=True)
class RewardOptions:
    """Base of every method's options; subclasses add fields and extend :meth:`check`."""

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Raise :class:`UserError` for values the method cannot use."""

    def positive(self, *names: str) -> None:
        """Raise :class:`UserError` unless each named option is > 0."""
        for name in names:
            value = getattr(self, name)
            if not value > 0:
                raise UserError(f"{name} must be positive, got {value}")

    def within(self, name: str, low: float, high: float) -> None:
        """``low < value <= high``."""
        value = getattr(self, name)
        if not low < value <= high:
            raise UserError(f"{name} must be in ({low:g}, {high:g}], got {value}")

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """Every option's default, by name."""
        return {f.name: f.default for f in dataclasses.fields(cls)}

    @classmethod
    def docs(cls) -> dict[str, str]:
        """Every option's one-line doc, by name."""
        return {f.name: f.metadata.get("help", "") for f in dataclasses.fields(cls)}

    @classmethod
    def parse(cls, method: str, values: dict[str, Any]) -> RewardOptions:
        """``values`` (overrides of the defaults) checked for names, types and ranges."""
        defaults = cls.defaults()
        unknown = sorted(set(values) - set(defaults))
        if unknown:
            raise UserError(
                f"method '{method}' has no option {', '.join(unknown)}; "
                f"its options are: {', '.join(defaults) or 'none'}"
            )
        for key, value in values.items():
            default = defaults[key]
            if isinstance(default, float) and isinstance(value, float) and not is_number(value):
                raise UserError(f"option {key} of method '{method}' must be finite, got {value}")
            if not fits_type(value, default):
                raise UserError(
                    f"option {key} of method '{method}' takes {type_name(default)} "
                    f"(default {default!r}), got {value!r}"
                )
        return cls(**values)


@dataclass(frozen=True)
class NetworkOptions(RewardOptions):
    """Options of the methods that train networks: what those networks compute in."""

    precision: str = option(
        "float32",
        "float32, or bfloat16: convolutions and matrix products under bfloat16 autocast "
        "(losses, rewards and weights float32); a run's --precision sets it",
    )

    @override
    def check(self) -> None:
        super().check()
        if self.precision not in PRECISIONS:
            raise UserError(
                f"precision must be one of {', '.join(PRECISIONS)}, got '{self.precision}'"
            )
