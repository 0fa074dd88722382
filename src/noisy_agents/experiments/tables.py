"""How the reports write numbers into markdown tables: estimates with intervals, p-values."""

from __future__ import annotations

import numpy as np

from noisy_agents.experiments.statistics import Estimate


def cell(estimate: Estimate, digits: int, bold: bool = False) -> str:
    """``value [low, high]`` (the value in bold with ``bold``), or the value alone without an
    interval."""
    value = number(estimate.value, digits)
    value = f"**{value}**" if bold else value
    if not estimate.has_interval:
        return value
    return f"{value} [{number(estimate.low, digits)}, {number(estimate.high, digits)}]"


def interval(estimate: Estimate, digits: int) -> str:
    """``[low, high]``, or a dash without an interval."""
    if not estimate.has_interval:
        return "–"
    return f"[{number(estimate.low, digits)}, {number(estimate.high, digits)}]"


def p_value(value: float) -> str:
    """A p-value to 3 decimals (2 where it is large), or a dash."""
    if not np.isfinite(value):
        return "–"
    return f"{value:.3f}" if value < 0.1 else f"{value:.2f}"


def number(value: float, digits: int) -> str:
    """``value`` to ``digits`` decimals, or a dash for NaN."""
    return f"{value:.{digits}f}" if np.isfinite(value) else "–"
