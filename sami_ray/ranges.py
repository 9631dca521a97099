"""One range check for every bounded number: config fields and task features use the same rule and words.

NaN and +-inf are never inside a range (``nan < low`` is false, so a plain comparison would let NaN pass).
"""

from __future__ import annotations

import math


def describe_range(low: float | None, high: float | None, low_open: bool = False) -> str:
    """``0.0 < x <= 1.0``-style text of an interval (inclusive unless ``low_open``)."""
    parts = []
    if low is not None:
        parts.append(f"{low} < x" if low_open else f"{low} <= x")
    if high is not None:
        parts.append(f"x <= {high}" if low is None else f"<= {high}")
    return " ".join(parts) if parts else "any finite number"


def range_violation(
    value: float, low: float | None = None, high: float | None = None, low_open: bool = False
) -> str | None:
    """Why ``value`` is outside the interval, as the tail of a one-line message, or None when inside."""
    if not math.isfinite(value):
        return "is not a finite number"
    too_low = low is not None and (value <= low if low_open else value < low)
    if too_low or (high is not None and value > high):
        return f"is out of range: allowed {describe_range(low, high, low_open)}"
    return None
