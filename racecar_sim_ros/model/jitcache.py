"""numba's on-disk cache of the model's kernels, invalidated when ANY kernel source changes.

numba's ``cache=True`` only checks the time and size of the file that defines a function, not of
the files its callees live in: after an edit of ``rhs.py`` alone, ``kernel.py``'s cached
``advance`` (with the old right-hand side inlined) would still load. So at import (before any
``@njit`` of the model is applied) the hash of every kernel source and numba's version is
compared with the one stored beside the cache; when it differs, the model's cache files are
removed and the kernels compile afresh. Stale machine code is never run.

The cache stays numba's own, in ``racecar_sim_ros/model/__pycache__`` (or under
``NUMBA_CACHE_DIR`` when that is set): one folder whatever path the package was imported by (the
source tree, or the symlinked install the nodes run from), so what ``scripts/setup.sh`` compiled
is what every process loads.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

#: every module of the model that defines or inlines compiled code
KERNEL_SOURCES = ("params.py", "body.py", "rhs.py", "switching.py", "balance.py", "kernel.py", "lanes.py",
                  "lapkernel.py", "lapdrive.py", "laplanes.py", "borrow.py", "atomic.py", "jitcache.py")
_HERE = Path(__file__).resolve().parent
_MODULES = tuple(n[:-3] for n in KERNEL_SOURCES)


def kernel_hash() -> str:
    """Hash of the kernel sources and numba's version (16 hex digits)."""
    h = hashlib.sha256(numba.__version__.encode())
    for name in KERNEL_SOURCES:
        h.update(name.encode())
        h.update((_HERE / name).read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder numba keeps the model's cache files in: its in-tree default, or NUMBA_CACHE_DIR
    (where numba's locator adds a ``model_<hash of the import path>`` subfolder per import path)."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    return Path(base) if base else _HERE / "__pycache__"


def _cache_folders(folder: Path) -> list[Path]:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return [d for d in folder.glob(f"{_HERE.name}_*") if d.is_dir()]
    return [folder]


def _invalidate_if_changed() -> None:
    folder = cache_dir()
    stamp = folder / "racecar_kernels.hash"
    want = kernel_hash()
    try:
        if stamp.read_text() == want:
            return
    except OSError:
        pass
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for d in _cache_folders(folder):
            for f in d.iterdir():
                if f.suffix in (".nbi", ".nbc") and f.name.split(".", 1)[0] in _MODULES:
                    f.unlink(missing_ok=True)
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}")
        tmp.write_text(want)
        os.replace(tmp, stamp)
    except OSError:  # a read-only install: numba then compiles in memory, which is still correct
        pass


CACHE_DIR = cache_dir()
_invalidate_if_changed()
