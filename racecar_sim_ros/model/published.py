"""The published figures of the 2025 paper (Szántó, Ádámkó, Sziki, Appl. Sci. 15, 6889), read
from ``config/reference/published_results.csv`` (the shipped copy of shared/reference/): the
single source of the numbers that calibration, the optimiser's comparison and the reports quote.
"""
from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from functools import lru_cache

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import config_path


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
        raise RacecarError(f"{where}: value {text!r} has no number")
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
            raise RacecarError(f"{path}: expected one row starting {start!r}, found {len(hit)}")
        found[key] = hit[0]["value"]
    where = str(path)
    band = [float(x) for x in re.findall(r"\d+(?:\.\d+)?", found["band_pct"])]
    return PublishedFigures(
        i12_40kmh=_number(found["i12_40kmh"], where), t_40kmh=_number(found["t_40kmh"], where),
        i12_100m=_number(found["i12_100m"], where), dt_100m_3_and_5=_number(found["dt_100m_3_and_5"], where),
        band_pct=(band[0], band[-1]), kept_40kmh=tuple(s.strip() for s in found["kept_40kmh"].split(",")))
