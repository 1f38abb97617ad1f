"""Writing an output file: through a temporary file beside it and one atomic rename, never over
one of the running command's inputs or over a file that is not of the output's kind.

:func:`replacing` gives the temporary path to write (same folder, same suffix, so a writer that
infers the format from the name still does); when the block ends the temporary file is renamed
over the output (``os.replace``: readers see the old file or the new one, never a half-written
one), and when it raises the temporary file is removed and a previous output is left as it was.

:func:`reading` names the files a command reads (the command line does it for every existing
file it is given); while it is active, :func:`check_output` refuses an output that is one of
them (the same file, also through a link), so ``import-log x.csv --out x.csv`` cannot replace
the raw log. No ROS imports.
"""
from __future__ import annotations

import contextlib
import contextvars
import os
import secrets
from pathlib import Path
from typing import Iterable, Iterator

from racecar_sim_ros.model.errors import RacecarError

#: the first bytes of an MCAP file (an existing MCAP output may be replaced; any other file may not)
MCAP_MAGIC = b"\x89MCAP0\r\n"

_INPUTS: contextvars.ContextVar[tuple[Path, ...]] = contextvars.ContextVar("racecar_sim_ros_inputs", default=())


class OutputError(RacecarError):
    """An output path that must not be written (an input, a folder, a device, a file of another kind)."""


@contextlib.contextmanager
def reading(paths: Iterable[str | Path]) -> Iterator[None]:
    """While active, the existing files among ``paths`` are inputs that no output may replace."""
    found = tuple(Path(p) for p in paths if p is not None and Path(p).exists())
    token = _INPUTS.set(_INPUTS.get() + found)
    try:
        yield
    finally:
        _INPUTS.reset(token)


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path: str | Path, inputs: Iterable[str | Path] = (), magic: bytes | None = None) -> Path:
    """``path`` as a Path after checking it may be written: not one of ``inputs`` or of the inputs
    of :func:`reading`, not a folder, FIFO or device, and, with ``magic``, not an existing
    non-empty file that does not start with it (a raw log where an MCAP goes). Raises
    :class:`OutputError` naming the path and the reason."""
    p = Path(path)
    for i in (*(Path(x) for x in inputs), *_INPUTS.get()):
        if p.exists() and _same(p, i):
            raise OutputError(f"output {p} is the input {i}: a command never writes over its input; "
                              "choose another output path")
    if p.exists() and not p.is_file():
        kind = "a folder" if p.is_dir() else "not a regular file (a FIFO, socket or device)"
        raise OutputError(f"output {p} is {kind}: allowed a regular file or a new path")
    if magic is not None and p.is_file() and p.stat().st_size > 0:
        with open(p, "rb") as f:
            head = f.read(len(magic))
        if head != magic:
            raise OutputError(f"output {p} exists and is not an MCAP file (a raw log?): it is not replaced; "
                              "remove it or choose another output path")
    return p


def temporary_path(path: Path) -> Path:
    """A new name beside ``path`` with the same suffix (``.run.1234.ab12cd34.part.csv``)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.part{path.suffix}")


@contextlib.contextmanager
def replacing(path: str | Path, inputs: Iterable[str | Path] = (), magic: bytes | None = None) -> Iterator[Path]:
    """Yield a temporary path to write ``path`` to (checked by :func:`check_output`, parent
    folders made); renamed over ``path`` when the block ends, removed when it raises."""
    p = check_output(path, inputs, magic)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(p)
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: str | Path, text: str, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``text`` to ``path`` through :func:`replacing`; returns the path."""
    with replacing(path, inputs) as tmp:
        tmp.write_text(text)
    return Path(path)
