"""The work of one request: the limits on what it may ask for, and the caller's cancel (issue 16).

A request over a limit is refused before any simulation with :class:`OptimizationError` naming
the field(s), the value, the limit and how to narrow it (``success=False`` through
:func:`~racecar_sim_ros.analysis.optimize.request.run_request`). The limits are the module
constants below; ``limits: {sprocket_pairs, simulations}`` in config/optimization.yaml overrides
them (:class:`WorkLimits`).

A search also stops when its caller asks: ``cancel`` (a callable returning True, or a
``threading.Event``) is checked before every sub-batch of simulations; the objective sizes the
sub-batches to about :data:`CHECK_SECONDS` of work each, so a set cancel ends the search within
one sub-batch with ``success=False`` and a message starting with "cancelled".
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Union

from racecar_sim_ros.analysis.optimize.task import OptimizationError, Task

#: tooth pairs one sprocket request may evaluate (after the ratio bounds and the chain constraint).
#: Each pair costs at most one simulation (pairs of one ratio share it), 1..20 ms for ratios 3..8
#: on this 2-core machine and up to ~0.4 s for extreme ratios that never reach the target; the
#: default ranges are 259 pairs and a wide design search (z1 8..24 x z2 30..120) 1,547. A request
#: over z1, z2 in 4..400 (157,609 pairs) ran 671 s and blocked the service.
MAX_SPROCKET_PAIRS = 10_000
#: simulated runs one search may plan (an evaluation of speed_at_distance is two runs). The
#: largest default search, annealing over the 8 parameters of the kept set at 3000 evaluations
#: per parameter for speed_at_distance, plans 48,000; more is a typo or a batch job, not a query.
MAX_SIMULATIONS = 50_000
#: seconds of simulation between two checks of the caller's cancel (the objective sizes its
#: sub-batches to this from the time the previous one took; one run cannot be split)
CHECK_SECONDS = 0.1

#: a caller's cancel: a callable returning True to stop, or anything with ``is_set()`` (threading.Event)
Cancel = Union[Callable[[], bool], threading.Event]


def cancel_check(cancel: Cancel | None) -> Callable[[], bool] | None:
    """The zero-argument check of a ``cancel`` argument (None: never cancelled)."""
    if cancel is None:
        return None
    is_set = getattr(cancel, "is_set", None)
    if callable(is_set):
        return is_set
    if callable(cancel):
        return cancel
    raise OptimizationError(f"cancel = {cancel!r}: allowed None, a threading.Event or a callable returning True"
                            " to stop the search")


def runs_per_evaluation(task: Task) -> int:
    """Simulated runs of one objective evaluation: 2 for speed_at_distance (a second, sampled pass)."""
    return 2 if task.kind == "speed_at_distance" else 1


@dataclass(frozen=True)
class WorkLimits:
    """Limits on the work of one request (see the module constants for the defaults and why)."""

    sprocket_pairs: int = MAX_SPROCKET_PAIRS
    simulations: int = MAX_SIMULATIONS

    def __post_init__(self) -> None:
        for name in ("sprocket_pairs", "simulations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise OptimizationError(f"limits.{name} = {v!r}: allowed integer >= 1")

    def check_pairs(self, count: int, described: str, narrow: str) -> None:
        """Refuse a sprocket request of ``count`` pairs (``described``: how they were counted)."""
        if count > self.sprocket_pairs:
            raise OptimizationError(
                f"sprocket: {described}: over the limit of {self.sprocket_pairs:,} pairs per request"
                f" (limits.sprocket_pairs in config/optimization.yaml); {narrow}")

    def check_simulations(self, method: str, evaluations: int, task: Task, described: str, narrow: str) -> None:
        """Refuse a search that plans ``evaluations`` evaluations (``described``: the fields that make them)."""
        runs = runs_per_evaluation(task)
        n = evaluations * runs
        if n > self.simulations:
            what = (f"{described} = {evaluations:,} evaluations" if runs == 1 else
                    f"{described} = {evaluations:,} evaluations x {runs} runs ({task.kind}) = {n:,} simulations")
            raise OptimizationError(
                f"{method}: {what}: over the limit of {self.simulations:,} simulations per request"
                f" (limits.simulations in config/optimization.yaml); {narrow}")

    def evaluations(self, task: Task) -> int:
        """Evaluations the simulation limit allows for ``task`` (the hard cap of open-ended searches)."""
        return max(1, self.simulations // runs_per_evaluation(task))
