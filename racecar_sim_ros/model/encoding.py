"""The one JSON encoding of the package (reports, service answers, log metadata, results).

Rules, the same everywhere:

* NaN is ``null`` (no value); +inf / -inf are the strings ``"inf"`` / ``"-inf"`` (JSON has no
  infinity, and a limit that is off must not read as "no value");
* numpy scalars and arrays become Python numbers and lists; ``numpy.bool_`` a bool;
* dataclasses become objects of their fields; mappings objects with string keys; tuples lists;
* paths become strings; anything else is written as ``str(x)``.

The output is always strict JSON (``allow_nan=False``): any reader can parse it.
"""
from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from racecar_sim_ros.model import outputs


def jsonable(x: Any) -> Any:
    """``x`` as plain JSON values (dict, list, str, int, float, bool, None) by the rules above."""
    if x is None or isinstance(x, (str, bool)):
        return x
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if math.isfinite(v):
            return v
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(x, np.ndarray):
        return [jsonable(v) for v in x.tolist()]
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, PurePath):
        return str(x)
    return str(x)


def dumps(x: Any, **kw) -> str:
    """``json.dumps`` of :func:`jsonable` (x), strict JSON; keyword arguments as json.dumps."""
    return json.dumps(jsonable(x), allow_nan=False, **kw)


def write_json(path: str | Path, x: Any, indent: int | None = 2) -> Path:
    """Write ``x`` as JSON (the rules above) to ``path``; returns the path."""
    return outputs.write_text(path, dumps(x, indent=indent) + "\n")
