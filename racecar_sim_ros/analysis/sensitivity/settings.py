"""Settings of the filtering process: its error, the output y (:class:`OutputSpec`), the output
budget (:class:`Budget`) and the checks of the arguments every method shares."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import INPUTS

#: output kinds and their SI units
OUTPUT_UNITS = {"speed_at_t_star": "m/s", "event_time": "s", "speed_at_distance": "m/s", "energy": "J"}


class SensitivityError(RacecarError):
    """A filtering-process request is invalid (names the field, the value and what is allowed)."""


def is_int(v: Any) -> bool:
    """True for an integer that is not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_number(v: Any) -> bool:
    """True for an int or float that is not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class OutputSpec:
    """Which output y the filtering process analyses.

    * ``speed_at_t_star`` (m/s): speed at the nominal event time t* (the paper's y);
    * ``event_time`` (s): time to complete the event (speed or distance events);
    * ``speed_at_distance`` (m/s): speed when passing ``distance_m`` (default: the event's distance);
    * ``energy`` (J): energy delivered at the supply terminals (E_cons) until the event is complete.
    """

    kind: str = "speed_at_t_star"
    distance_m: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in OUTPUT_UNITS:
            raise SensitivityError(f"output {self.kind!r} unknown; allowed: {', '.join(OUTPUT_UNITS)}")
        if self.distance_m is not None:
            d = self.distance_m
            if not is_number(d) or not (math.isfinite(d) and d > 0):
                raise SensitivityError(f"output distance_m = {d!r} must be a finite number > 0 m")
            if self.kind != "speed_at_distance":
                raise SensitivityError(f"output distance_m is only used with 'speed_at_distance', not {self.kind!r}")

    @property
    def unit(self) -> str:
        return OUTPUT_UNITS[self.kind]

    @classmethod
    def parse(cls, spec: "OutputSpec | str | None") -> "OutputSpec":
        if spec is None:
            return cls()
        if isinstance(spec, OutputSpec):
            return spec
        if isinstance(spec, str):
            return cls(spec)
        raise SensitivityError(f"output must be an OutputSpec or one of {', '.join(OUTPUT_UNITS)}, got {spec!r}")


@dataclass(frozen=True)
class Budget:
    """Total allowed relative output uncertainty and its equal share per input.

    ``b = total / sqrt(n)`` (n = number of screened inputs unless given); ``paper_rounding``
    rounds b to one significant digit, as the paper does (10 % / sqrt(29) = 1.857 % -> 2 %);
    ``per_input`` overrides b. Fractions, not percent (0.10 = 10 %).
    """

    total: float = 0.10
    n: int | None = None
    paper_rounding: bool = False
    per_input: float | None = None

    def __post_init__(self) -> None:
        t = self.total
        if not is_number(t) or not math.isfinite(t) or t <= 0:
            raise SensitivityError(f"budget total = {t!r} must be a finite number > 0 (a fraction: 0.10 = 10 %)")
        if t > 1:
            raise SensitivityError(f"budget total = {t!r} is a fraction and must be <= 1 (0.10 = 10 %, not 10)")
        if self.n is not None and (not is_int(self.n) or self.n < 1):
            raise SensitivityError(f"budget n = {self.n!r} must be an integer >= 1 (number of inputs sharing it)")
        p = self.per_input
        if p is not None and (not is_number(p) or not (math.isfinite(p) and 0 < p <= 1)):
            raise SensitivityError(f"budget per_input = {p!r} must be in (0, 1] (a fraction)")

    def share(self, n_inputs: int) -> float:
        """b, the per-input share (fraction)."""
        if self.per_input is not None:
            return float(self.per_input)
        n = self.n if self.n is not None else n_inputs
        b = self.total / math.sqrt(n)
        if self.paper_rounding:
            b = float(f"{b:.1g}")
        return b


def check_delta(delta: Any) -> float:
    """The relative perturbation delta as a float, 0 < delta < 1."""
    if not is_number(delta) or not math.isfinite(delta) or not 0 < delta < 1:
        raise SensitivityError(f"delta = {delta!r} must be a number with 0 < delta < 1 (relative perturbation, 0.05 = 5 %)")
    return float(delta)


def check_threshold_pct(threshold_pct: Any) -> float:
    """The keep threshold on A1 in %: a finite number >= 0."""
    t = threshold_pct
    if not (is_number(t) and math.isfinite(t) and t >= 0):
        raise SensitivityError(f"threshold_pct = {t!r} must be a finite number >= 0 (%)")
    return float(t)


def check_screen_settings(output: Any, delta: Any, budget_total: Any, threshold_pct: Any) -> None:
    """The settings of a screen a request can get wrong (output, delta, total budget, keep
    threshold in %): SensitivityError naming the first wrong one, before anything runs."""
    OutputSpec.parse(output)
    check_delta(delta)
    Budget(total=budget_total)
    check_threshold_pct(threshold_pct)


def check_seed(seed: Any) -> int:
    """A random seed: an integer >= 0."""
    if not is_int(seed) or seed < 0:
        raise SensitivityError(f"seed = {seed!r} must be an integer >= 0")
    return seed


def check_choice(name: str, value: Any, allowed: dict[str, str] | tuple[str, ...]) -> str:
    """``value`` if it is one of ``allowed`` (a tuple, or a dict of value -> what it means)."""
    if value not in allowed:
        what = ", ".join(f"{a!r} ({allowed[a]})" if isinstance(allowed, dict) and allowed[a] else repr(a)
                         for a in allowed)
        raise SensitivityError(f"{name} = {value!r}; allowed: {what}")
    return value


def check_inputs(inputs: Iterable[str] | None) -> tuple[str, ...]:
    """Input names (default: all :data:`~racecar_sim_ros.model.params.INPUTS`), known and distinct."""
    if inputs is None:
        return INPUTS
    if isinstance(inputs, str):
        inputs = [inputs]
    names = tuple(inputs)
    if not names:
        raise SensitivityError("inputs: empty; give at least one of " + ", ".join(INPUTS))
    bad = [n for n in names if n not in INPUTS]
    if bad:
        raise SensitivityError(f"unknown input(s) {bad}; allowed: {', '.join(INPUTS)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SensitivityError(f"input(s) {dup} given more than once")
    return names
