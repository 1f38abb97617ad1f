"""Executors: where the chunks of a big study (Monte Carlo, Sobol, long sweeps) run.

An executor maps a picklable top-level function over a list of tasks and returns the results
in task order, calling ``on_done(i)`` as each task finishes (for progress bars).

* :class:`LocalExecutor` (default). ``processes=0``: the tasks run one after the other in this
  process; each task is a :func:`~racecar_sim_ros.model.sim.simulate_batch` chunk, which already
  runs its rows in parallel on every core (numba threads), so this uses the whole machine
  without any pickling. ``processes=n``: a pool of ``n`` spawned worker processes, each with
  ``cpu_count // n`` numba threads.
* :class:`DaskExecutor`: the tasks go to a Dask ``distributed`` scheduler (given by its address,
  e.g. ``tcp://10.0.0.5:8786``, or an existing ``Client``). The workers must be able to import
  ``racecar_sim_ros``. ``threads_per_task`` sets the numba threads of each task on the worker
  (default: leave the worker's setting).

:func:`get_executor` turns a user setting (None, ``"local"``, ``"processes:2"``, an address, a
``Client`` or an executor) into an executor.
"""
from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from typing import Any, Callable, Sequence
from racecar_sim_ros.model.errors import RacecarError


class ExecutorError(RacecarError):
    """An executor setting is invalid or the executor cannot be reached."""


def _set_threads(n: int | None) -> None:
    if n is None:
        return
    import numba

    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


def _call(fn: Callable, threads: int | None, task: Any) -> Any:
    _set_threads(threads)
    return fn(*task) if isinstance(task, tuple) else fn(task)


class Executor(ABC):
    """Map ``fn`` over ``tasks`` (a tuple task is unpacked into the arguments)."""

    name = "executor"

    @property
    @abstractmethod
    def n_workers(self) -> int:
        """Number of parallel workers (processes or Dask workers); 1 for in-process."""

    @abstractmethod
    def map(self, fn: Callable, tasks: Sequence[Any], on_done: Callable[[int], None] | None = None) -> list:
        """``[fn(*task) for task in tasks]``, in task order."""

    def close(self) -> None:
        """Release what the executor started (pools, clients it created)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> str:
        return self.name


class LocalExecutor(Executor):
    """In-process (``processes=0``, default) or a local pool of spawned processes."""

    def __init__(self, processes: int = 0) -> None:
        if isinstance(processes, bool) or not isinstance(processes, int) or processes < 0:
            raise ExecutorError(f"processes = {processes!r} must be an integer >= 0 (0 = in this process)")
        self.processes = processes
        self._pool = None
        self.name = "local" if processes == 0 else f"local processes x{processes}"

    @property
    def n_workers(self) -> int:
        return max(1, self.processes)

    def _get_pool(self):
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(self.processes, mp_context=mp.get_context("spawn"))
        return self._pool

    def map(self, fn, tasks, on_done=None):
        tasks = list(tasks)
        if self.processes == 0:
            out = []
            for i, t in enumerate(tasks):
                out.append(fn(*t) if isinstance(t, tuple) else fn(t))
                if on_done:
                    on_done(i)
            return out
        from concurrent.futures import as_completed

        threads = max(1, (os.cpu_count() or 1) // self.processes)
        pool = self._get_pool()
        futs = {pool.submit(_call, fn, threads, t): i for i, t in enumerate(tasks)}
        out: list = [None] * len(tasks)
        for f in as_completed(futs):
            i = futs[f]
            out[i] = f.result()
            if on_done:
                on_done(i)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster (scheduler address or an existing Client)."""

    def __init__(self, scheduler: Any, threads_per_task: int | None = None, timeout_s: float = 30.0) -> None:
        try:
            from distributed import Client
        except ImportError as e:  # pragma: no cover - distributed is a pinned requirement
            raise ExecutorError(f"Dask distributed is not installed ({e}); pip install distributed") from None
        if threads_per_task is not None and (not isinstance(threads_per_task, int) or threads_per_task < 1):
            raise ExecutorError(f"threads_per_task = {threads_per_task!r} must be an integer >= 1 or None")
        self.threads_per_task = threads_per_task
        if isinstance(scheduler, Client):
            self.client = scheduler
            self._own = False
        elif isinstance(scheduler, str) and scheduler.strip():
            addr = scheduler.strip()
            try:
                self.client = Client(addr, timeout=timeout_s)
            except (OSError, TimeoutError) as e:
                raise ExecutorError(f"scheduler address {addr!r}: cannot connect to a Dask scheduler ({e})") from None
            self._own = True
        else:
            raise ExecutorError(f"scheduler = {scheduler!r} must be an address like 'tcp://host:8786' or a Client")
        self.name = f"dask {self.client.scheduler.address}"

    @property
    def n_workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def map(self, fn, tasks, on_done=None):
        from distributed import as_completed

        tasks = list(tasks)
        futs = [self.client.submit(_call, fn, self.threads_per_task, t, pure=False) for t in tasks]
        index = {f.key: i for i, f in enumerate(futs)}
        out: list = [None] * len(tasks)
        try:
            for f in as_completed(futs):
                i = index[f.key]
                out[i] = f.result()
                if on_done:
                    on_done(i)
        finally:
            for f in futs:
                f.release()
        return out

    def close(self) -> None:
        if self._own:
            self.client.close()


def get_executor(spec: Any = None) -> Executor:
    """None or ``"local"`` -> in-process; ``"processes"``/``"processes:N"`` -> local pool; an address
    (``tcp://...``, ``host:port``) or a ``distributed.Client`` -> Dask; an :class:`Executor` as is."""
    if spec is None:
        return LocalExecutor()
    if isinstance(spec, Executor):
        return spec
    if isinstance(spec, str):
        s = spec.strip()
        if s in ("", "local"):
            return LocalExecutor()
        if s.startswith("processes"):
            rest = s[len("processes"):].lstrip(":")
            try:
                n = int(rest) if rest else (os.cpu_count() or 1)
            except ValueError:
                raise ExecutorError(f"executor {spec!r}: expected 'processes' or 'processes:N' with N >= 1") from None
            if n < 1:
                raise ExecutorError(f"executor {spec!r}: N must be >= 1")
            return LocalExecutor(n)
        if "://" in s or ":" in s:
            return DaskExecutor(s)
        raise ExecutorError(f"executor {spec!r} not understood; allowed: None, 'local', 'processes[:N]', "
                            "a Dask scheduler address (tcp://host:port) or a distributed.Client")
    try:
        from distributed import Client

        if isinstance(spec, Client):
            return DaskExecutor(spec)
    except ImportError:  # pragma: no cover
        pass
    raise ExecutorError(f"executor {spec!r} not understood; allowed: None, 'local', 'processes[:N]', "
                        "a Dask scheduler address or a distributed.Client")


def split_rows(n: int, chunk_rows: int) -> list[slice]:
    """Slices of ``range(n)`` of at most ``chunk_rows`` rows, as even as possible."""
    if n <= 0:
        return []
    k = max(1, math.ceil(n / max(1, chunk_rows)))
    edges = [round(i * n / k) for i in range(k + 1)]
    return [slice(edges[i], edges[i + 1]) for i in range(k) if edges[i + 1] > edges[i]]
