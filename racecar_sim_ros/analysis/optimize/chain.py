"""Roller-chain geometry (links, centre distance, pitch diameter) and the chain constraint of the
sprocket search (SI: metres)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.analysis.optimize.task import OptimizationError


def chain_links(z1: int, z2: int, pitch: float, centre_distance: float) -> float:
    """Chain length in pitches (links, not rounded) for sprockets z1, z2 at a centre distance.

    Standard formula: L = 2C/p + (z1 + z2)/2 + p (z2 - z1)^2 / (4 pi^2 C).
    """
    C = float(centre_distance)
    p = float(pitch)
    return 2.0 * C / p + 0.5 * (z1 + z2) + p * (z2 - z1) ** 2 / (4.0 * math.pi ** 2 * C)


def centre_distance(z1: int, z2: int, pitch: float, links: float) -> float:
    """Centre distance (m) at which a chain of ``links`` pitches fits z1, z2 (inverse of :func:`chain_links`).

    C = p/4 [ L - (z1+z2)/2 + sqrt( (L - (z1+z2)/2)^2 - 8 ((z2-z1)/(2 pi))^2 ) ]; nan if too short.
    """
    k = links - 0.5 * (z1 + z2)
    disc = k * k - 8.0 * ((z2 - z1) / (2.0 * math.pi)) ** 2
    if k <= 0 or disc < 0:
        return math.nan
    return 0.25 * pitch * (k + math.sqrt(disc))


def pitch_diameter(z: int, pitch: float) -> float:
    """Pitch circle diameter of a roller-chain sprocket (m): p / sin(pi/z)."""
    return pitch / math.sin(math.pi / z)


@dataclass(frozen=True)
class ChainConstraint:
    """Chain / centre-distance constraint of the sprocket search (SI: metres).

    A pair (z1, z2) is feasible if a chain of an allowed whole number of links (``links`` if
    given, e.g. the chain the team owns; otherwise any, even only if ``even_links`` since an odd
    count needs an offset link) fits at a centre distance within [``centre_min``, ``centre_max``]
    (the motor mount's adjustment range), and the sprockets' pitch circles keep ``clearance``
    apart. Feasible pairs are reported with the link count (the shortest that fits) and the
    centre distance.
    """

    pitch: float
    centre_min: float
    centre_max: float
    links: int | None = None
    even_links: bool = True
    clearance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pitch", "centre_min", "centre_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 10:
                raise OptimizationError(f"chain {name} = {v!r} m: allowed (0, 10] m")
        if self.centre_min > self.centre_max:
            raise OptimizationError(f"chain centre distance range [{self.centre_min!r}, {self.centre_max!r}] m is reversed")
        if self.links is not None and (isinstance(self.links, bool) or not isinstance(self.links, (int, np.integer))
                                       or not 4 <= self.links <= 10000):
            raise OptimizationError(f"chain links = {self.links!r}: allowed integer in [4, 10000] (or None = any)")
        if not (isinstance(self.clearance, (int, float)) and math.isfinite(self.clearance) and self.clearance >= 0):
            raise OptimizationError(f"chain clearance = {self.clearance!r} m: allowed >= 0")

    def fit(self, z1: int, z2: int) -> tuple[int, float] | None:
        """(links, centre distance) of the shortest allowed chain that fits, or None."""
        cmin = max(self.centre_min, 0.5 * (pitch_diameter(z1, self.pitch) + pitch_diameter(z2, self.pitch))
                   + self.clearance)
        if cmin > self.centre_max:
            return None
        if self.links is not None:
            cand = [self.links]
        else:
            lo = math.ceil(chain_links(z1, z2, self.pitch, cmin) - 1e-9)
            hi = math.floor(chain_links(z1, z2, self.pitch, self.centre_max) + 1e-9)
            cand = [n for n in range(lo, hi + 1) if not (self.even_links and n % 2)]
        for n in cand:
            c = centre_distance(z1, z2, self.pitch, n)
            if math.isfinite(c) and cmin - 1e-12 <= c <= self.centre_max + 1e-12:
                return n, c
        return None
