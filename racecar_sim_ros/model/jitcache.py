"""Where numba keeps the model's compiled kernels: one folder per version of their sources.

numba's ``cache=True`` only checks the time and size of the file that defines a function, not of
the files its callees live in: after an edit of ``rhs.py`` alone, ``kernel.py``'s cached
``advance`` (with the old right-hand side inlined) would still load. So the cache folder is
keyed by a hash of every kernel source (and numba's version): any edit compiles afresh, and
stale machine code is never run. Imported by :mod:`.rhs` before any ``@njit`` is applied.

The folder: ``$NUMBA_CACHE_DIR/racecar-<hash>`` when that is set, else
``racecar_sim_ros/model/__pycache__/numba-<hash>`` beside the sources.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

#: every module of the model that defines or inlines compiled code
KERNEL_SOURCES = ("params.py", "rhs.py", "switching.py", "kernel.py", "jitcache.py")
_HERE = Path(__file__).resolve().parent


def kernel_hash() -> str:
    """Hash of the kernel sources and numba's version (16 hex digits)."""
    h = hashlib.sha256(numba.__version__.encode())
    for name in KERNEL_SOURCES:
        h.update(name.encode())
        h.update((_HERE / name).read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    base = os.environ.get("NUMBA_CACHE_DIR")
    if base:
        return Path(base) / f"racecar-{kernel_hash()}"
    return _HERE / "__pycache__" / f"numba-{kernel_hash()}"


CACHE_DIR = cache_dir()
numba.config.CACHE_DIR = str(CACHE_DIR)
