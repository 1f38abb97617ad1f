"""The study: every structure calibrated on the fitted figures, the others predicted, ranked.

:func:`run_study` maps :func:`study_task` (one structure: fit, then every figure) over the
structures on an executor (:mod:`racecar_sim_ros.analysis.executor`: in this process, local
processes or Dask) and ranks the rows by prediction error: the RMS of the normalised residuals
(model - paper) / tolerance of the scored predicted figures. A structure whose fit or whose
figures fail is a row with its reason. :class:`StudyResult` writes CSV, Markdown and JSON;
:func:`comparison_table` is docs/model_study.md's comparison of one row with the paper.
"""
from __future__ import annotations

import dataclasses
import math
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from racecar_sim_ros.analysis.executor import Executor, LocalExecutor, get_executor
from racecar_sim_ros.analysis.model_study.figures import (FigureSettings, evaluate, figure_specs, residuals, rms,
                                                          spec)
from racecar_sim_ros.analysis.model_study.fit import FitSettings, fit_structure
from racecar_sim_ros.analysis.model_study.structures import Structure, StudyError
from racecar_sim_ros.analysis.sensitivity.results import result_json, table_csv
from racecar_sim_ros.model.params import Car


@dataclass
class StudyRow:
    """One structure: what it is, its fit and every figure."""

    name: str
    description: str
    n_free: int
    values: dict[str, float]  # fitted (or the car's) free parameters, SI
    fixed: dict[str, float]
    fit_message: str
    fit_converged: bool
    failed: bool
    reason: str  # why it failed ("" when not)
    evaluations: int
    wall_time_s: float
    figures: dict[str, float] = field(default_factory=dict)  # key -> model value
    kept: list[str] = field(default_factory=list)  # the screen's kept set (A1 >= threshold)
    top: list[str] = field(default_factory=list)  # our top 8 inputs by A1 (what "kept" counts against the paper's)
    fitted_error: float = math.nan  # normalised RMS of the fitted figures
    predicted_error: float = math.inf  # normalised RMS of the scored predicted figures
    rank: int = 0

    def within(self, key: str) -> bool | None:
        """The model's figure is within the tolerance of the paper's (None: the paper gives no value)."""
        f = spec(key)
        if not (math.isfinite(f.published) and math.isfinite(f.tolerance)):
            return None
        return bool(abs(residuals(self.figures, [key])[0]) <= 1.0)


def study_task(car: Car, structure: Structure, fit_keys: Sequence[str], predict_keys: Sequence[str],
               fs: FigureSettings, st: FitSettings, progress: Callable | None = None) -> StudyRow:
    """One structure: fit its free parameters on ``fit_keys``, then every figure. Never raises
    for a failing structure: the row carries the reason."""
    t0 = time.perf_counter()
    row = StudyRow(structure.name, structure.describe(), structure.n_free, {}, dict(structure.fixed), "", False,
                   True, "", 0, 0.0)
    try:
        fit = fit_structure(car, structure, fit_keys, fs, st, progress)
        row.values, row.fit_message, row.fit_converged, row.evaluations = fit.values, fit.message, fit.converged, fit.evaluations
        if fit.failed:
            row.reason = fit.message
        else:
            fitted = dataclasses.replace(car, params=structure.car_params(car.params, fit.values))
            ev = evaluate(fitted, [*fit_keys, *predict_keys], fs)
            row.figures, row.kept, row.top = ev.values, ev.kept, ev.top
            row.fitted_error = rms(residuals(ev.values, fit_keys))
            scored = [k for k in predict_keys if spec(k).scored]
            row.predicted_error = rms(residuals(ev.values, scored))
            row.failed = False
    except Exception as e:  # noqa: BLE001 - a structure's failure is its row, whatever it is
        last = traceback.extract_tb(e.__traceback__)[-1]
        row.reason = f"{type(e).__name__}: {e} ({Path(last.filename).name}:{last.lineno})"
    row.wall_time_s = time.perf_counter() - t0
    return row


@dataclass
class StudyResult:
    rows: list[StudyRow]  # ranked: best prediction first, failed last
    fit_keys: tuple[str, ...]
    predict_keys: tuple[str, ...]
    meta: dict = field(default_factory=dict)

    @property
    def best(self) -> StudyRow | None:
        ok = [r for r in self.rows if not r.failed]
        return ok[0] if ok else None

    def row(self, name: str) -> StudyRow:
        for r in self.rows:
            if r.name == name:
                return r
        raise StudyError(f"structure {name!r} is not in this study; structures: {', '.join(r.name for r in self.rows)}")

    def role(self, key: str) -> str:
        return "fitted" if key in self.fit_keys else "predicted"

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(k for k in (f.key for f in figure_specs()) if k in self.fit_keys or k in self.predict_keys)

    def to_csv(self, path: str | Path | None = None) -> str:
        head = ["rank", "structure", "description", "n_free", "free_values", "fitted_error", "predicted_error"]
        for k in self.keys:
            head += [f"{k}_{self.role(k)}", f"{k}_paper"]
        head += ["kept_set", "top8", "status", "evaluations", "wall_time_s"]
        rows = []
        for r in self.rows:
            vals = "; ".join(f"{k}={v:.6g}" for k, v in {**r.values, **r.fixed}.items())
            line = [r.rank, r.name, r.description, r.n_free, vals, r.fitted_error, r.predicted_error]
            for k in self.keys:
                line += [float(r.figures.get(k, math.nan)), spec(k).published]
            line += [" ".join(r.kept), " ".join(r.top), r.reason or r.fit_message, r.evaluations, r.wall_time_s]
            rows.append(line)
        return table_csv(head, rows, path, digits=6)

    def to_markdown(self) -> str:
        keys = self.keys
        head = ["rank", "structure", "free", "fit error", "prediction error"] + [
            f"{k}{'*' if k in self.fit_keys else ''}" for k in keys]
        paper = ["", "**paper**", "", "", ""] + [_fmt(spec(k).published, k) for k in keys]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), "| " + " | ".join(paper) + " |"]
        for r in self.rows:
            cells = [str(r.rank), r.name, str(r.n_free), _fmt(r.fitted_error), _fmt(r.predicted_error)]
            cells += ["failed" if r.failed else _fmt(r.figures.get(k, math.nan), k) + (" ✗" if r.within(k) is False else "")
                      for k in keys]
            lines.append("| " + " | ".join(cells) + " |")
        legend = [f"- `{k}`{' (fitted)' if k in self.fit_keys else ''}: {spec(k).label}"
                  f" [{spec(k).unit}], tolerance {_fmt(spec(k).tolerance)}" + ("" if spec(k).scored else ", not scored")
                  for k in keys]
        notes = [f"- {r.name}: {r.reason}" for r in self.rows if r.failed]
        return "\n".join(["# Model-structure study", "", f"Fitted on {', '.join(self.fit_keys) or 'nothing'} (*); "
                          "errors are RMS of (model - paper) / tolerance; ✗ = outside the tolerance; a structure "
                          "with fit error > 1 misses its fitted figures and ranks after those that meet them.", "",
                          *lines, "", *legend, *(["", "Failed:", *notes] if notes else []), ""])

    def to_dict(self) -> dict:
        return {"fit_keys": list(self.fit_keys), "predict_keys": list(self.predict_keys), "meta": self.meta,
                "figures": [dataclasses.asdict(f) for f in figure_specs() if f.key in self.keys],
                "rows": [dataclasses.asdict(r) for r in self.rows]}

    def to_json(self, path: str | Path | None = None) -> str:
        return result_json(self.to_dict(), path)


COUNTS = ("kept", "kept_thr", "kept_extra", "rank_U_brush", "kept_t", "kept_thr_t")  # figures that are whole numbers


def _fmt(x: float, key: str = "") -> str:
    if not isinstance(x, (int, float)) or math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf"
    if key in COUNTS:
        return f"{x:.0f}"
    return f"{x:.3g}" if abs(x) >= 100 else f"{x:.3f}"


def rank_rows(rows: list[StudyRow]) -> list[StudyRow]:
    """Best prediction first; a structure whose fit misses its fitted figures (fit error > 1) ranks
    after every one that meets them (it is no candidate, however it predicts), a failed one last."""
    def key(r: StudyRow):
        e = r.predicted_error
        missed = math.isfinite(r.fitted_error) and r.fitted_error > 1.0
        return (r.failed, missed, e if math.isfinite(e) else math.inf,
                r.fitted_error if math.isfinite(r.fitted_error) else 0.0, r.n_free, r.name)
    rows = sorted(rows, key=key)
    for i, r in enumerate(rows, start=1):
        r.rank = i
    return rows


def run_study(car: Car, structures: Sequence[Structure], fit_keys: Sequence[str] = ("opt40", "t40"),
              predict_keys: Sequence[str] | None = None, *, figure_settings: FigureSettings | None = None,
              fit_settings: FitSettings | None = None, executor: Any = None,
              on_done: Callable[[int, str], None] | None = None,
              on_eval: Callable[[str, int, float], None] | None = None) -> StudyResult:
    """Fit every structure on ``fit_keys`` and predict ``predict_keys`` (default: every other figure).

    ``executor``: see :func:`~racecar_sim_ros.analysis.executor.get_executor`. ``on_done(i, name)``
    as each structure finishes; ``on_eval(structure, evaluations, cost)`` after each evaluation of
    a fit (only when the structures run in this process)."""
    if not structures:
        raise StudyError("no structures to study")
    names = [s.name for s in structures]
    if len(set(names)) != len(names):
        raise StudyError(f"structure names must be unique, got {names}")
    fit_keys = tuple(fit_keys)
    predict_keys = tuple(k for k in (f.key for f in figure_specs()) if k not in fit_keys) \
        if predict_keys is None else tuple(k for k in predict_keys if k not in fit_keys)
    for k in (*fit_keys, *predict_keys):
        spec(k)
    fs, st = figure_settings or FigureSettings(), fit_settings or FitSettings()
    t0 = time.perf_counter()
    ex: Executor = get_executor(executor)
    in_process = isinstance(ex, LocalExecutor) and ex.processes == 0
    tasks = []
    for s in structures:
        cb = None
        if in_process and on_eval is not None:
            cb = (lambda name: (lambda n, vals, c: on_eval(name, n, c)))(s.name)
        tasks.append((car, s, fit_keys, predict_keys, fs, st, cb))
    try:
        rows = ex.map(study_task, tasks, on_done=(lambda i: on_done(i, names[i])) if on_done else None)
    finally:
        if ex is not executor:
            ex.close()
    meta = {"car": car.name, "executor": ex.describe(), "structures": len(structures),
            "wall_time_s": time.perf_counter() - t0, "figure_settings": dataclasses.asdict(fs),
            "fit_settings": dataclasses.asdict(st)}
    return StudyResult(rank_rows(list(rows)), fit_keys, predict_keys, meta)
