"""How the result classes write themselves: rows as CSV (floats with 10 significant digits) and
results as JSON (the one encoding of :mod:`racecar_sim_ros.model.encoding`, indent 1)."""
from __future__ import annotations

import csv
import io
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any, Iterable, Sequence

from racecar_sim_ros.model import outputs
from racecar_sim_ros.model.encoding import dumps


def _text(s: str, path: str | Path | None) -> str:
    if path is not None:
        outputs.write_text(path, s)
    return s


def table_csv(header: Sequence[str], rows: Iterable[Sequence[Any]], path: str | Path | None = None,
              digits: int = 10) -> str:
    """CSV of ``rows`` under ``header``; floats with ``digits`` significant digits, the rest as is.
    Written to ``path`` when given; returns the text."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(header))
    for r in rows:
        w.writerow([f"{v:.{digits}g}" if isinstance(v, float) else v for v in r])
    return _text(buf.getvalue(), path)


def rows_csv(rows: Iterable[Any], row_type: type, path: str | Path | None = None) -> str:
    """Dataclass rows as CSV (header: the field names of ``row_type``)."""
    names = [f.name for f in fields(row_type)]
    values = []
    for r in rows:
        d = asdict(r)
        values.append([d[k] for k in names])
    return table_csv(names, values, path)


def result_json(d: Any, path: str | Path | None = None) -> str:
    """JSON text of ``d`` (NaN -> null, +-inf -> "inf"/"-inf"), written to ``path`` when given."""
    return _text(dumps(d, indent=1), path)


def field_dict(obj: Any, names: Iterable[str]) -> dict:
    """{name: obj.name} for the given attribute names."""
    return {k: getattr(obj, k) for k in names}


def unit_tag(unit: str) -> str:
    """A unit as a CSV column-name part: "m/s" -> "m_per_s"."""
    return unit.replace("/", "_per_").replace("*", "").replace("^", "")


class RankedResult:
    """Writing of a result with per-input columns (``names``) shown in rank order (the global
    screens): subclasses give ``RANK_BY`` (the attribute that ranks, largest first),
    ``JSON_FIELDS`` and the columns of the text table and the CSV."""

    names: list[str]
    RANK_BY: str = ""
    JSON_FIELDS: tuple[str, ...] = ()

    @property
    def ranking(self) -> list[str]:
        key = getattr(self, self.RANK_BY)
        return [self.names[j] for j in sorted(range(len(self.names)), key=lambda j: (-key[j], j))]

    def text_columns(self) -> list[tuple[str, Sequence[float], str]]:
        """(title, values, format as "width.precision type") per column of :meth:`table`."""
        raise NotImplementedError

    def csv_columns(self) -> dict[str, Sequence[float]]:
        """CSV column name -> values per input."""
        raise NotImplementedError

    def json_extra(self) -> dict:
        """Derived values written to JSON next to ``JSON_FIELDS``."""
        return {"ranking": self.ranking}

    def table_lines(self) -> list[str]:
        cols = self.text_columns()
        lines = [f"{'input':<11}" + "".join(f" {t:>{f.split('.')[0]}}" for t, _, f in cols)]
        for n in self.ranking:
            j = self.names.index(n)
            lines.append(f"{n:<11}" + "".join(f" {v[j]:>{f}}" for _, v, f in cols))
        return lines

    def table(self) -> str:
        return "\n".join(self.table_lines())

    def to_csv(self, path: str | Path | None = None) -> str:
        cols = self.csv_columns()
        rows = []
        for n in self.ranking:
            j = self.names.index(n)
            rows.append([n] + [float(c[j]) for c in cols.values()])
        return table_csv(["name", *cols], rows, path)

    def to_json(self, path: str | Path | None = None) -> str:
        return result_json({**field_dict(self, self.JSON_FIELDS), **self.json_extra()}, path)
