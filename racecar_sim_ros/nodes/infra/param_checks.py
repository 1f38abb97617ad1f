"""One refusal for a parameter outside its descriptor's range, at start-up and at run time.

rclpy checks a descriptor's ``floating_point_range`` / ``integer_range`` before any on-set
callback and refuses with "Parameter X out of range Min: ..., Max: ..., value: ..." (no unit,
and at start-up wrapped in an exception the user never should see). :class:`RangeRefusals`
words that refusal as the suite's one line instead, naming the parameter, the value with its
unit (the ``[unit]`` of the descriptor's description) and the allowed range:

    parameter event.speed_kmh = -5.0 km/h: out of range, allowed 0.1 .. 300.0 km/h

The same line comes from ``ros2 param set``, ``-p``, a params file (``/**`` too) and from every
node that declares the parameter (the car's ``car.*`` in all three nodes). Validation beyond the
range stays in the nodes' on-set callbacks; applying stays in their post-set callbacks.
"""
from __future__ import annotations

import re

from rcl_interfaces.msg import SetParametersResult

_UNIT = re.compile(r"\[([^\[\]]+)\]")


def unit_of(description: str) -> str:
    """The unit a description names in brackets (its first ``[...]`` that is not a range like
    ``[0, 20]``); '' for none or ``[1]``."""
    units = [u.strip() for u in _UNIT.findall(description or "") if "," not in u]
    return "" if not units or units[0] == "1" else units[0]


def range_refusal(name: str, value, descriptor) -> str | None:
    """The one-line refusal of ``value`` for a parameter with ``descriptor``, or None when it is
    inside the descriptor's range (or the descriptor has none, or the value is not a number)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    ranges = list(descriptor.floating_point_range) or list(descriptor.integer_range)
    if not ranges:
        return None
    r = ranges[0]
    lo, hi = r.from_value, r.to_value
    if lo <= value <= hi:  # NaN is outside every range
        return None
    unit = unit_of(descriptor.description)
    u = f" {unit}" if unit else ""
    return f"parameter {name} = {value}{u}: out of range, allowed {lo} .. {hi}{u}"


class RangeRefusals:
    """Mixin for an rclpy Node (before Node in the bases): a value outside a descriptor's range
    is refused with :func:`range_refusal`'s line; everything else as rclpy does it."""

    def _apply_descriptor(self, parameter, descriptor=None, check_read_only=True) -> SetParametersResult:
        d = descriptor if descriptor is not None else (
            self.describe_parameter(parameter.name) if self.has_parameter(parameter.name) else None)
        why = range_refusal(parameter.name, parameter.value, d) if d is not None else None
        if why is not None and not (check_read_only and d.read_only):
            return SetParametersResult(successful=False, reason=why)
        return super()._apply_descriptor(parameter, descriptor, check_read_only)
