"""Reading a measured voltage series from a CSV file (``t [s], u [V]``)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from racecar_sim_ros.measured.validate import VoltageSeriesError


def load_voltage_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a two-column CSV ``t [s], u [V]`` (one header line allowed; extra columns ignored).

    Empty fields and ``nan`` become NaN (so that :func:`validate_series` counts them)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise VoltageSeriesError(f"cannot read voltage file {p}: {e.strerror}") from None
    rows_t, rows_u = [], []
    for k, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [x.strip() for x in s.replace(";", ",").split(",")]
        if len(parts) < 2:
            raise VoltageSeriesError(f"{p}:{k + 1}: expected 2 columns 't [s], u [V]', got {s!r}")
        try:
            tv = float(parts[0]) if parts[0] else math.nan
            uv = float(parts[1]) if parts[1] else math.nan
        except ValueError:
            if not rows_t:  # header
                continue
            raise VoltageSeriesError(f"{p}:{k + 1}: not numbers: {s!r}") from None
        rows_t.append(tv)
        rows_u.append(uv)
    if not rows_t:
        raise VoltageSeriesError(f"{p}: no samples")
    return np.array(rows_t), np.array(rows_u)
