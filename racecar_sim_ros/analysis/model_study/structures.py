"""Which model structures a study compares: every combination of the chosen model options'
choices (:mod:`racecar_sim_ros.model.structure`), or a YAML list of them.

A :class:`Structure` is one choice per model option (the options not chosen stay at their first
choice, today's model), the free parameters Table 1 does not give (the base ones, R_batt and
I_max, plus those each choice adds), optionally narrowed: a structure file may give a free
parameter other ``bounds`` or ``fixed`` values (fixed ones are not fitted).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

from racecar_sim_ros.model import structure as model_structure
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import CarParams, ParameterError, read_car_yaml

TODAY = "today"  # the name of the structure with every option at its first choice


class StudyError(RacecarError):
    """A model-study setting is invalid (names the field, the value and what is allowed)."""


@dataclass(frozen=True)
class Structure:
    """One model structure: a choice per option and its free parameters (after narrowing)."""

    name: str
    choices: tuple[tuple[str, str], ...]  # (option key, choice name) for every option
    free: tuple[Any, ...]  # FreeParam: the fitted ones
    fixed: tuple[tuple[str, float], ...] = ()  # free parameters held at a value (SI)
    doc: str = ""

    @property
    def choice_map(self) -> dict[str, str]:
        return dict(self.choices)

    @property
    def n_free(self) -> int:
        return len(self.free)

    def describe(self) -> str:
        """The non-default choices ("brush=current curve, tyre=slip curve") or "today's model"."""
        default = default_choices()
        diff = [f"{k}={v}" for k, v in self.choices if default.get(k) != v]
        return ", ".join(diff) if diff else "today's model"

    def car_params(self, params: CarParams, values: Mapping[str, float] | None = None) -> CarParams:
        """``params`` with this structure's flags, the fixed values and ``values`` of the free ones."""
        free = {**dict(self.fixed), **dict(values or {})}
        return model_structure.with_structure(params, self.choice_map, free)

    def current_values(self, params: CarParams) -> dict[str, float]:
        """The free parameters' values in ``params`` (their default where ``params`` has none)."""
        return {f.name: float(getattr(params, f.name, f.default)) for f in self.free}


def options() -> tuple[Any, ...]:
    return tuple(model_structure.OPTIONS)


def default_choices() -> dict[str, str]:
    return {o.key: o.choices[0].name for o in options()}


def _option(key: str) -> Any:
    for o in options():
        if o.key == key:
            return o
    allowed = ", ".join(o.key for o in options()) or "none (model/structure.py defines no options yet)"
    raise StudyError(f"model option {key!r} is unknown; allowed: {allowed}")


def _choice_name(key: str, value: Any) -> str:
    """A choice of option ``key`` by name (YAML true/false mean "on"/"off")."""
    if isinstance(value, bool):
        value = "on" if value else "off"
    names = [c.name for c in _option(key).choices]
    if not isinstance(value, str) or value.strip() not in names:
        raise StudyError(f"model option {key}: choice {value!r} is unknown; allowed: {', '.join(names)}")
    return value.strip()


def _name_of(choices: Mapping[str, str]) -> str:
    default = default_choices()
    diff = [f"{k}={v}" for k, v in choices.items() if default.get(k) != v]
    return "; ".join(diff) if diff else TODAY


def make_structure(choices: Mapping[str, Any] | None = None, name: str | None = None,
                   bounds: Mapping[str, Sequence[float]] | None = None,
                   fixed: Mapping[str, float] | None = None) -> Structure:
    """The structure of ``choices`` (option key -> choice name; others at their first choice),
    its free parameters narrowed by ``bounds`` (name -> (lo, hi)) and ``fixed`` (name -> value)."""
    full = default_choices()
    for k, v in (choices or {}).items():
        full[k] = _choice_name(k, v)
    free = tuple(model_structure.free_params(full))
    names = [f.name for f in free]
    fixed = {k: float(v) for k, v in (fixed or {}).items()}
    for what, given in (("bounds", bounds or {}), ("fixed", fixed)):
        bad = [k for k in given if k not in names]
        if bad:
            raise StudyError(f"structure {name or _name_of(full)}: {what}: {bad} are not free parameters of it; "
                             f"free: {', '.join(names)}")
    narrowed = []
    for f in free:
        if f.name in fixed:
            if not math.isfinite(fixed[f.name]):
                raise StudyError(f"structure {name or _name_of(full)}: fixed {f.name} = {fixed[f.name]!r} must be finite")
            continue
        if f.name in (bounds or {}):
            lo, hi = _bounds(bounds[f.name], f.name)
            f = replace(f, lo=lo, hi=hi, default=min(max(f.default, lo), hi))
        narrowed.append(f)
    return Structure(name or _name_of(full), tuple(full.items()), tuple(narrowed), tuple(fixed.items()))


def _bounds(b: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in b)
    except (TypeError, ValueError):
        raise StudyError(f"bounds of {name}: {b!r} must be two numbers [lo, hi]") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise StudyError(f"bounds of {name}: [{lo!r}, {hi!r}] must be finite with lo < hi")
    return lo, hi


def enumerate_structures(keys: Sequence[str] | None = None) -> list[Structure]:
    """Every combination of the choices of the options ``keys`` (None: every option; []: today only)."""
    keys = [o.key for o in options()] if keys is None else list(keys)
    for k in keys:
        _option(k)
    if len(set(keys)) != len(keys):
        raise StudyError(f"--options: {keys} names an option twice")
    combos = itertools.product(*[[c.name for c in _option(k).choices] for k in keys])
    return [make_structure(dict(zip(keys, combo))) for combo in combos]


def parse_options(text: str | None) -> list[str] | None:
    """``--options brush,saturation`` as keys (None or "all": every option; "none": today only)."""
    if text is None or text.strip() in ("", "all"):
        return None
    if text.strip() == "none":
        return []
    return [s.strip() for s in text.split(",") if s.strip()]


def car_structure(params: CarParams, name: str = "car") -> Structure:
    """The structure ``params`` is built with (its flags), every free parameter free."""
    s = make_structure(model_structure.structure_of(params))
    return replace(s, name=name)


def structures_from_file(path: str | Path) -> list[Structure]:
    """Structures of a YAML file: ``structures: [{name, <option key>: <choice>, ..., bounds: {P: [lo, hi]},
    fixed: {P: value}}]`` (options not named stay at their first choice)."""
    p = Path(path)
    try:
        data = read_car_yaml(p)
    except ParameterError as e:
        raise StudyError(str(e)) from None
    if not isinstance(data, Mapping) or not isinstance(data.get("structures"), list) or not data["structures"]:
        raise StudyError(f"{p}: expected a mapping with a non-empty list 'structures'")
    out, seen = [], set()
    for k, d in enumerate(data["structures"]):
        where = f"{p}: structures[{k}]"
        if not isinstance(d, Mapping):
            raise StudyError(f"{where}: must be a mapping of option key -> choice")
        choices = {key: v for key, v in d.items() if key not in ("name", "bounds", "fixed")}
        try:
            s = make_structure(choices, name=str(d["name"]) if "name" in d else None,
                               bounds=d.get("bounds"), fixed=d.get("fixed"))
        except StudyError as err:
            raise StudyError(f"{where}: {err}") from None
        if s.name in seen:
            raise StudyError(f"{where}: structure name {s.name!r} given twice")
        seen.add(s.name)
        out.append(s)
    return out
