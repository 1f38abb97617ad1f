"""Our Tables A1/A2 against the published ones (the 2025 paper's Tables A1/A2, read by
:mod:`racecar_sim_ros.model.published`): Spearman rank correlation and overlap of the kept sets."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from racecar_sim_ros.analysis.sensitivity.results import result_json, rows_csv
from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import INPUTS
from racecar_sim_ros.model.published import load_published, published_kept as paper_kept


@dataclass
class ComparisonRow:
    name: str
    a1_ours_pct: float
    a1_published_pct: float
    a2_ours_pct: float
    a2_published_pct: float
    rank_ours: int
    rank_published: int
    kept_ours: bool
    kept_published: bool


@dataclass
class PublishedComparison:
    """Our Table A1/A2 against the published ones."""

    rows: list[ComparisonRow]  # ordered by the published rank
    spearman_rho: float  # rank correlation of A1 (identical for A2, which is 10 / A1 in both)
    spearman_p: float
    kendall_tau: float
    log_a1_pearson: float  # Pearson correlation of log10 A1 (magnitudes, not only ranks)
    kept_ours: list[str]
    kept_published: list[str]
    overlap: list[str]
    jaccard: float
    top_overlap: list[str]  # our top len(kept_published) inputs that are in the published kept set
    output: str
    meta: dict = field(default_factory=dict)

    @property
    def overlap_count(self) -> int:
        return len(self.overlap)

    def text(self) -> str:
        lines = [f"{'input':<11} {'A1 ours':>9} {'A1 publ':>9} {'ratio':>7} {'A2 ours':>10} {'A2 publ':>10} "
                 f"{'rank':>4} {'publ':>4} {'kept':>4} {'publ':>4}"]
        for r in self.rows:
            ratio = r.a1_ours_pct / r.a1_published_pct if r.a1_published_pct else math.nan
            lines.append(f"{r.name:<11} {r.a1_ours_pct:>9.4g} {r.a1_published_pct:>9.4g} {ratio:>7.3g} "
                         f"{r.a2_ours_pct:>10.5g} {r.a2_published_pct:>10.5g} {r.rank_ours:>4} {r.rank_published:>4} "
                         f"{'yes' if r.kept_ours else '':>4} {'yes' if r.kept_published else '':>4}")
        miss = [n for n in self.kept_published if n not in self.kept_ours]
        extra = [n for n in self.kept_ours if n not in self.kept_published]
        lines += [
            f"Spearman rank correlation of A1 (and A2): rho = {self.spearman_rho:.3f} (p = {self.spearman_p:.2g}); "
            f"Kendall tau = {self.kendall_tau:.3f}; Pearson of log10 A1 = {self.log_a1_pearson:.3f}",
            f"kept set overlap: {self.overlap_count} of {len(self.kept_published)} published kept inputs "
            f"({', '.join(self.overlap)}); Jaccard {self.jaccard:.2f}",
            f"  published only: {', '.join(miss) if miss else '-'}; ours only: {', '.join(extra) if extra else '-'}",
            f"our top {len(self.kept_published)}: {len(self.top_overlap)} of the published kept set"]
        if self.output != "speed_at_t_star":
            lines.append(f"note: the published table is for the speed at t* (40 km/h task); this is {self.output}")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        return rows_csv(self.rows, ComparisonRow, path)

    def to_json(self, path: str | Path | None = None) -> str:
        return result_json({"rows": [asdict(r) for r in self.rows], "spearman_rho": self.spearman_rho,
                            "spearman_p": self.spearman_p, "kendall_tau": self.kendall_tau,
                            "log_a1_pearson": self.log_a1_pearson, "kept_ours": self.kept_ours,
                            "kept_published": self.kept_published, "overlap": self.overlap,
                            "overlap_count": self.overlap_count, "jaccard": self.jaccard,
                            "top_overlap": self.top_overlap, "output": self.output, "meta": self.meta}, path)


def _published(published, kept) -> tuple[dict[str, tuple[float, float]], list[str]]:
    """The published table and kept set of :func:`compare_published` (its defaults read here)."""
    try:
        pub = load_published(published) if published is None or isinstance(published, (str, Path)) else dict(published)
        pk = list(paper_kept() if kept is None else kept)
    except RacecarError as e:  # a missing or malformed published table: the request cannot be met
        raise SensitivityError(str(e)) from None
    bad = [n for n in pk if n not in INPUTS]
    if bad:
        raise SensitivityError(f"published_kept: unknown input(s) {bad}; allowed: {', '.join(INPUTS)}")
    return pub, pk


def compare_published(result: "ScreenResult", published: Mapping[str, tuple[float, float]] | str | Path | None = None,
                      published_kept: Sequence[str] | None = None) -> PublishedComparison:
    """Side by side with the published Table A1/A2: Spearman rank correlation and kept-set overlap.

    ``published``: (A1 %, A2 %) per input, a CSV like shared/reference/tableA1_A2.csv, or None
    (the shipped copy); ``published_kept``: the published kept set (default: the paper's, Section 5).
    """
    from scipy import stats

    pub, pk = _published(published, published_kept)
    ours = {r.name: r for r in result.rows}
    common = [n for n in pub if n in ours]
    if len(common) < 3:
        raise SensitivityError(f"only {len(common)} inputs in common with the published table; need >= 3")
    a1o = np.array([ours[n].a1_pct for n in common])
    a1p = np.array([pub[n][0] for n in common])
    rho, p = stats.spearmanr(a1o, a1p)
    tau = stats.kendalltau(a1o, a1p).statistic
    with np.errstate(divide="ignore"):
        la, lb = np.log10(np.maximum(a1o, 1e-300)), np.log10(np.maximum(a1p, 1e-300))
    lp = float(np.corrcoef(la, lb)[0, 1])
    rank_o = {n: i + 1 for i, n in enumerate(sorted(common, key=lambda n: -ours[n].a1_pct))}
    rank_p = {n: i + 1 for i, n in enumerate(sorted(common, key=lambda n: -pub[n][0]))}
    rows = [ComparisonRow(n, ours[n].a1_pct, pub[n][0], ours[n].a2_pct, pub[n][1], rank_o[n], rank_p[n],
                          ours[n].kept, n in pk) for n in sorted(common, key=lambda n: rank_p[n])]
    ko = list(result.kept)
    ov = [n for n in pk if n in ko]
    union = set(ko) | set(pk)
    top = sorted(common, key=lambda n: rank_o[n])[:len(pk)]
    return PublishedComparison(rows, float(rho), float(p), float(tau), lp, ko, pk, ov,
                               len(ov) / len(union) if union else 1.0, [n for n in top if n in pk], result.output,
                               dict(result.meta))

