"""filter_node's screens as jobs of the one worker (nodes.infra.worker): what one screen holds
while it runs (progress, the answer) and the work it does on its worker thread.

The model's kernels release the GIL (model/kernel.py, nogil), so the executor thread takes
samples in while a batch runs (measured: the longest stall of a 1 ms loop beside a screen is
~10 ms, the whole screen while the kernels held the GIL); a screen's batches use all cores but
one (numba threads of its worker thread). A cancelled screen (superseded, a cancelled goal,
shutdown) stops after its running batch.
"""
from __future__ import annotations

import math
import os
import threading

from racecar_sim_ros.analysis.sensitivity import Budget, CarModel, screen
from racecar_sim_ros.nodes.infra.worker import Job


class _Cancelled(Exception):
    """Raised from the screen's progress callback once its job is cancelled."""


class ScreenJob(Job):
    """One screen: a request, the start-up report or an automatic rerun; waited on by requests.
    ``kw``: the screen's settings (car, event, output, supply, dt, chunk_rows, delta,
    budget_total, threshold_pct). Its work returns ("done", ScreenResult), ("error", message) or
    ("cancelled", None); a job dropped before it started is answered None."""

    def __init__(self, id: int, kind: str, use_measured: bool, kw: dict, on_finish,
                 voltage_v: float = math.nan, source: str = ""):
        super().__init__(f"screen {id}", self._work, on_finish=on_finish)
        self.id = id
        self.kind = kind  # "request" | "start" | "auto"
        self.use_measured = use_measured
        self.kw = kw
        self.voltage_v = voltage_v  # mean measured voltage it runs with
        self.source = source
        self.runs_done = 0
        self.runs_total = 0
        self.done = False
        self.success = False
        self.message = ""
        self.report = None  # SensitivityReport
        self.superseded_by = 0
        self.version = 0  # +1 at every progress and at the end
        self.cond = threading.Condition()

    def _changed(self, **kw) -> None:
        with self.cond:
            for k, v in kw.items():
                setattr(self, k, v)
            self.version += 1
            self.cond.notify_all()

    def progress(self, done: int, total: int) -> None:
        self._changed(runs_done=done, runs_total=total)

    def finish(self, success: bool, message: str, report=None) -> None:
        self._changed(done=True, success=success, message=message, report=report)

    def wait(self, timeout: float | None = None) -> bool:
        """Block this thread until the job is done (not in a callback: there, ``await until(...)``)."""
        with self.cond:
            return self.cond.wait_for(lambda: self.done, timeout)

    def _work(self, cancel: threading.Event):
        """The screen (worker thread): progress after each batch; stops after the running batch
        once cancelled. A bad request or a series shorter than the run is the answer ("error")."""
        import numba

        numba.set_num_threads(max(1, min(numba.config.NUMBA_NUM_THREADS, (os.cpu_count() or 1) - 1)))  # this thread
        kw = self.kw
        try:
            model = CarModel(kw["car"], event=kw["event"], output=kw["output"], supply=kw["supply"], dt=kw["dt"],
                             chunk_rows=kw["chunk_rows"])
        except Exception as e:
            return "error", f"{e}"
        try:
            total = 1 + 2 * len(model.names)
            done = 0

            def progress(n: int) -> None:
                nonlocal done
                done += n
                self.progress(done, total)
                if cancel.is_set():
                    raise _Cancelled

            progress(0)
            return "done", screen(model, delta=kw["delta"], budget=Budget(total=kw["budget_total"]),
                                  threshold_pct=kw["threshold_pct"], progress=progress)
        except _Cancelled:
            return "cancelled", None
        except Exception as e:
            return "error", f"{e}"
        finally:
            model.close()
