"""The published figures of the 2025 paper (Szántó, Ádámkó, Sziki, Appl. Sci. 15, 6889), read
from ``config/reference/published_results.csv`` and its Tables A1/A2 from
``config/reference/tableA1_A2.csv`` (the shipped copies of shared/reference/): the single source
of the numbers that calibration, the optimiser's comparison, the sensitivity comparison and the
reports quote.
"""
from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import INPUTS, PAIR, config_path

#: the shipped Tables A1/A2, relative to config/
TABLE_A1_A2 = "reference/tableA1_A2.csv"
#: names of the published tables that are spelt otherwise in INPUTS
_A1_A2_ALIASES = {"mu_s_and_mu_c": PAIR, "mu_s/mu_c": PAIR}
#: words of the published kept set that stand for several inputs (Section 5)
_KEPT_ALIASES = {"motor winding resistance": ("R_r", "R_s")}


class PublishedError(RacecarError):
    """A published table is missing or malformed (names the file, the row and what is expected)."""


@dataclass(frozen=True)
class PublishedFigures:
    i12_40kmh: float  # optimum ratio for the shortest 0 -> 40 km/h (simulannealbnd, bounds 3..5)
    t_40kmh: float  # s, the time at that optimum
    i12_100m: float  # optimum ratio for the shortest 100 m
    dt_100m_3_and_5: float  # s, time the 100 m optimum gains over i12 = 3.0 and 5.0 ("about 0.3")
    band_pct: tuple[float, float]  # relative speed uncertainty over 1..40 km/h, % ("5 to 9")
    kept_40kmh: tuple[str, ...]  # the inputs kept for the 40 km/h task (Section 5, as written)

    def as_dict(self) -> dict:
        return {"i12_40kmh": self.i12_40kmh, "t_40kmh": self.t_40kmh, "i12_100m": self.i12_100m,
                "dt_100m_3_and_5": self.dt_100m_3_and_5}


_ROWS = {  # field -> start of the quantity text in the CSV
    "i12_40kmh": "optimal i12 for minimum time 0->40", "t_40kmh": "minimum time 0->40",
    "i12_100m": "optimal i12 for minimum 100 m", "dt_100m_3_and_5": "time advantage of the 100 m optimum",
    "band_pct": "relative uncertainty of simulated speed", "kept_40kmh": "kept inputs for the 40 km/h",
}


def _number(text: str, where: str) -> float:
    m = re.search(r"[-+]?\d+(\.\d+)?", text)
    if not m:
        raise PublishedError(f"{where}: value {text!r} has no number")
    return float(m.group(0))


@lru_cache(maxsize=None)
def published_figures() -> PublishedFigures:
    """The figures of published_results.csv (cached)."""
    path = config_path("reference/published_results.csv")
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    found = {}
    for key, start in _ROWS.items():
        hit = [r for r in rows if r["quantity"].startswith(start)]
        if len(hit) != 1:
            raise PublishedError(f"{path}: expected one row starting {start!r}, found {len(hit)}")
        found[key] = hit[0]["value"]
    where = str(path)
    band = [float(x) for x in re.findall(r"\d+(?:\.\d+)?", found["band_pct"])]
    return PublishedFigures(
        i12_40kmh=_number(found["i12_40kmh"], where), t_40kmh=_number(found["t_40kmh"], where),
        i12_100m=_number(found["i12_100m"], where), dt_100m_3_and_5=_number(found["dt_100m_3_and_5"], where),
        band_pct=(band[0], band[-1]), kept_40kmh=tuple(s.strip() for s in found["kept_40kmh"].split(",")))


def published_kept() -> tuple[str, ...]:
    """The paper's kept set for the 40 km/h task as input names ("motor winding resistance" is the
    rotor and stator resistances R_r, R_s)."""
    names: list[str] = []
    for word in published_figures().kept_40kmh:
        names += _KEPT_ALIASES.get(word, (word,))
    bad = [n for n in names if n not in INPUTS]
    if bad:
        raise PublishedError(f"published kept set: unknown input(s) {bad}; known: {', '.join(INPUTS)}")
    return tuple(names)


def default_published_path() -> Path | None:
    """The shipped copy of Tables A1/A2 (config/reference/tableA1_A2.csv), else None."""
    try:
        return config_path(TABLE_A1_A2)
    except FileNotFoundError:
        return None


def load_published(path: str | Path | None = None) -> dict[str, tuple[float, float]]:
    """Published (A1 %, A2 %) per input, in the file's order: A1 the output change for a +5 %
    input change, A2 the allowed input uncertainty for a 2 % output share. ``path``: a CSV like
    shared/reference/tableA1_A2.csv (header and 3 columns); None: the shipped copy."""
    if path is None:
        return {n: (a1, a2) for n, a1, a2 in published_a1_a2()}
    return _read_a1_a2(Path(path))


@lru_cache(maxsize=None)
def published_a1_a2() -> tuple[tuple[str, float, float], ...]:
    """(input, A1 %, A2 %) of the shipped Tables A1/A2 (cached)."""
    p = default_published_path()
    if p is None:
        raise PublishedError(f"published Tables A1/A2: config/{TABLE_A1_A2} not found")
    return tuple((n, a1, a2) for n, (a1, a2) in _read_a1_a2(p).items())


def _read_a1_a2(p: Path) -> dict[str, tuple[float, float]]:
    try:
        text = p.read_text()
    except OSError as e:
        raise PublishedError(f"cannot read published table {p}: {e.strerror}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or len(rows[0]) < 3:
        raise PublishedError(f"{p}: expected a header 'parameter,A1...,A2...' and 3 columns")
    out = {}
    for k, r in enumerate(rows[1:], start=2):
        if not r or not r[0].strip():
            continue
        name = _A1_A2_ALIASES.get(r[0].strip(), r[0].strip())
        if name not in INPUTS:
            raise PublishedError(f"{p}:{k}: unknown input {r[0]!r}; known: {', '.join(INPUTS)}")
        try:
            a1, a2 = float(r[1]), float(r[2])
        except (ValueError, IndexError):
            raise PublishedError(f"{p}:{k}: A1 and A2 must be numbers, got {r[1:3]!r}") from None
        out[name] = (a1, a2)
    return out


def __getattr__(name: str):
    """``PUBLISHED_A1_A2`` and ``PUBLISHED_KEPT``, read from the shipped CSVs on first use."""
    if name == "PUBLISHED_A1_A2":
        return published_a1_a2()
    if name == "PUBLISHED_KEPT":
        return published_kept()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
