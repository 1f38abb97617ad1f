"""Our Tables A1/A2 against the published ones (the 2025 paper's Tables A1/A2, read by
:mod:`racecar_sim_ros.model.published`): Spearman rank correlation and overlap of the kept sets.

The default comparison's output is the event time (:data:`DEFAULT_OUTPUT`; docs/table_a1.md: the
published magnitudes are the event time's, the speed at t* is a t*/v times smaller); the other
output's A1 is shown beside it (``other``)."""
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

#: the output of the default comparison with Table A1 (compare-published; docs/table_a1.md)
DEFAULT_OUTPUT = "event_time"
#: column names of the two outputs shown side by side
_SHORT = {"event_time": "time", "speed_at_t_star": "speed"}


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
    a1_other_pct: float = math.nan  # our A1 with the other output (PublishedComparison.other_output)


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
    other_output: str = ""  # the output of a1_other_pct ("" = not screened)
    other_spearman_rho: float = math.nan
    other_kept: list[str] = field(default_factory=list)  # the other screen's kept set

    @property
    def overlap_count(self) -> int:
        return len(self.overlap)

    def text(self) -> str:
        other = f"A1 {_SHORT.get(self.other_output, self.other_output)}" if self.other_output else ""
        lines = [f"output {self.output}" + (f"; beside it ({other}) output {self.other_output}" if other else ""),
                 f"{'input':<11} {'A1 ' + _SHORT.get(self.output, 'ours'):>9} {other:>9} {'A1 publ':>9} {'ratio':>7} "
                 f"{'A2 ours':>10} {'A2 publ':>10} {'rank':>4} {'publ':>4} {'kept':>4} {'publ':>4}"]
        for r in self.rows:
            ratio = r.a1_ours_pct / r.a1_published_pct if r.a1_published_pct else math.nan
            alt = f"{r.a1_other_pct:>9.4g}" if other else " " * 9
            lines.append(f"{r.name:<11} {r.a1_ours_pct:>9.4g} {alt} {r.a1_published_pct:>9.4g} {ratio:>7.3g} "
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
        if other:
            ov = [n for n in self.kept_published if n in self.other_kept]
            lines.append(f"with output {self.other_output}: rho = {self.other_spearman_rho:.3f}; kept set overlap "
                         f"{len(ov)} of {len(self.kept_published)} ({', '.join(ov) or '-'})")
        if self.output != DEFAULT_OUTPUT:
            lines.append(f"note: the published magnitudes are those of the event time (docs/table_a1.md); "
                         f"this is {self.output}")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        return rows_csv(self.rows, ComparisonRow, path)

    def to_json(self, path: str | Path | None = None) -> str:
        return result_json({"rows": [asdict(r) for r in self.rows], "spearman_rho": self.spearman_rho,
                            "spearman_p": self.spearman_p, "kendall_tau": self.kendall_tau,
                            "log_a1_pearson": self.log_a1_pearson, "kept_ours": self.kept_ours,
                            "kept_published": self.kept_published, "overlap": self.overlap,
                            "overlap_count": self.overlap_count, "jaccard": self.jaccard,
                            "top_overlap": self.top_overlap, "output": self.output, "meta": self.meta,
                            "other_output": self.other_output, "other_spearman_rho": self.other_spearman_rho,
                            "other_kept": self.other_kept}, path)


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
                      published_kept: Sequence[str] | None = None, other: "ScreenResult | None" = None
                      ) -> PublishedComparison:
    """Side by side with the published Table A1/A2: Spearman rank correlation and kept-set overlap.

    ``published``: (A1 %, A2 %) per input, a CSV like shared/reference/tableA1_A2.csv, or None
    (the shipped copy); ``published_kept``: the published kept set (default: the paper's, Section 5);
    ``other``: the screen of the other output over the same inputs, shown beside ``result``.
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
    alt = {r.name: r.a1_pct for r in other.rows} if other is not None else {}
    if other is not None and (missing := [n for n in common if n not in alt]):
        raise SensitivityError(f"other screen ({other.output}): inputs {missing} missing; it must screen the same inputs")
    rows = [ComparisonRow(n, ours[n].a1_pct, pub[n][0], ours[n].a2_pct, pub[n][1], rank_o[n], rank_p[n],
                          ours[n].kept, n in pk, alt.get(n, math.nan)) for n in sorted(common, key=lambda n: rank_p[n])]
    ko = list(result.kept)
    ov = [n for n in pk if n in ko]
    union = set(ko) | set(pk)
    top = sorted(common, key=lambda n: rank_o[n])[:len(pk)]
    extra = {}
    if other is not None:
        extra = dict(other_output=other.output, other_kept=list(other.kept),
                     other_spearman_rho=float(stats.spearmanr([alt[n] for n in common], a1p)[0]))
    return PublishedComparison(rows, float(rho), float(p), float(tau), lp, ko, pk, ov,
                               len(ov) / len(union) if union else 1.0, [n for n in top if n in pk], result.output,
                               dict(result.meta), **extra)

