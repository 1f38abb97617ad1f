"""The one worker of the nodes that compute: long requests run off the executor, queued or superseding.

A node wraps each computation in a :class:`Job` (``work(cancel)`` on a worker thread; ``cancel`` a
threading.Event the work polls at its checkpoints, e.g. after each batch) and hands it to its
:class:`Workers`:

- :meth:`Workers.try_start`: now or refused (a service request: "busy");
- :meth:`Workers.enqueue`: now or queued for the next free worker (an action goal; at most
  ``max_queued`` wait);
- :meth:`Workers.supersede`: cancel every running and queued job, then enqueue this one (the
  newest request wins: filter_node's screens);
- :meth:`Workers.cancel` (a cancelled goal), :meth:`Workers.close` (shutdown: every job cancelled,
  the workers joined for up to ``timeout_s``).

A finished job's ``on_finish(job, answer)`` runs in the thread that finished it (``answer`` is
None for a job cancelled before it started), then its :attr:`Job.future` (an rclpy Future) is
set and the node's executor woken, so a coroutine callback awaiting it (``await job.future``,
``await until(...)``) resumes at once while the executor serves everything else meanwhile.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Callable


def end_goal(goal_handle, success: bool) -> bool:
    """End an action goal as its result says: SUCCEEDED when ``success`` (a job that finished before
    its cancel took effect: the answer stands), else CANCELED when a cancel was requested, else
    ABORTED. True when it was CANCELED (a cancelled goal has no answer)."""
    if success:
        goal_handle.succeed()
        return False
    if goal_handle.is_cancel_requested:
        goal_handle.canceled()
        return True
    goal_handle.abort()
    return False


class until:  # noqa: N801 (used like a function: ``await until(pred)``)
    """Awaitable in an rclpy coroutine callback: ready once ``predicate()`` is true. The executor
    resumes a waiting callback once per wait cycle; whoever makes the predicate true wakes it
    (``executor.wake()``), so the executor thread is free meanwhile and nothing polls in a loop."""

    def __init__(self, predicate):
        self.predicate = predicate

    def __await__(self):
        while not self.predicate():
            yield


class Job:
    """One request's computation: ``work(cancel)`` runs on a worker thread and returns the answer
    (an exception it raises becomes the future's exception). ``clients()`` (optional: how many
    clients could receive the answer, from the ROS graph) is polled by the workers: 0 twice in a
    row, after it was seen above 0 (the graph may show a new client late), cancels the job.
    ``on_finish(job, answer)`` (optional) runs before :attr:`future` is set."""

    def __init__(self, name: str, work: Callable[[threading.Event], object],
                 clients: Callable[[], int] | None = None, on_finish: Callable[["Job", object], None] | None = None):
        from rclpy.task import Future

        self.name = name
        self.work = work
        self.clients = clients
        self.on_finish = on_finish
        self.cancel = threading.Event()
        self.cancel_reason = ""
        self.future = Future()
        self.started: float | None = None  # monotonic time a worker took it
        self._client_seen = False
        self._gone_checks = 0

    def request_cancel(self, reason: str) -> None:
        if not self.cancel.is_set():
            self.cancel_reason = reason
            self.cancel.set()


class Workers:
    """At most ``max_workers`` jobs at once, each on its own daemon thread, at most ``max_queued``
    waiting (FIFO). ``watch_period_s``: how often the jobs' ``clients()`` are polled (None: never)."""

    def __init__(self, node, max_workers: int, max_queued: int = 0, callback_group=None,
                 watch_period_s: float | None = 0.5):
        self.node = node
        self.max_workers = int(max_workers)
        self.max_queued = int(max_queued)
        self._lock = threading.Lock()
        self.running: list[Job] = []
        self.queued: list[Job] = []
        self._threads: list[threading.Thread] = []
        self.closed = False
        self._goals: dict[bytes, Job] = {}  # action goal id -> its job
        if watch_period_s is not None:
            node.create_timer(watch_period_s, self._watch_clients, callback_group=callback_group)

    def busy_message(self) -> str:
        with self._lock:
            n, q = len(self.running), len(self.queued)
        return f"busy: {n} requests running (max_workers = {self.max_workers})" + (f", {q} queued" if q else "")

    def try_start(self, job: Job) -> bool:
        """Start ``job`` on a free worker; False (nothing started) when all are busy or closed."""
        self._check_clients(job)
        with self._lock:
            if self.closed or len(self.running) >= self.max_workers or self.queued:
                return False
            self._start_locked(job)
        return True

    def enqueue(self, job: Job) -> bool:
        """Start ``job`` now or queue it for the next free worker; False when the queue is full or closed."""
        self._check_clients(job)
        with self._lock:
            if self.closed:
                return False
            if len(self.running) < self.max_workers and not self.queued:
                self._start_locked(job)
                return True
            if len(self.queued) >= self.max_queued:
                return False
            self.queued.append(job)
        return True

    def supersede(self, job: Job, reason: str) -> bool:
        """Cancel every running job (it stops at its next check) and drop every queued one
        (answered now), then :meth:`enqueue` ``job``: it starts once the cancelled ones stopped.
        False (nothing cancelled) when closed."""
        with self._lock:
            if self.closed:
                return False
            older = self.running + self.queued
        for old in older:
            self.cancel(old, reason)
        with self._lock:
            if self.closed:
                return False
            if len(self.running) < self.max_workers and not self.queued:
                self._start_locked(job)
            else:
                self.queued.append(job)
        return True

    def cancel(self, job: Job, reason: str) -> None:
        """Cancel a running job (its work stops at its next check) or drop a queued one (answered now)."""
        job.request_cancel(reason)
        with self._lock:
            queued = job in self.queued
            if queued:
                self.queued.remove(job)
        if queued:
            self._finish(job, None)

    def bind_goal(self, goal_handle, job: Job) -> None:
        """``job`` computes ``goal_handle``'s goal: a cancel of the goal cancels it (:meth:`cancel_goal`)."""
        with self._lock:
            self._goals[bytes(goal_handle.goal_id.uuid)] = job

    def release_goal(self, goal_handle) -> None:
        with self._lock:
            self._goals.pop(bytes(goal_handle.goal_id.uuid), None)

    def cancel_goal(self, goal_handle):
        """The action server's ``cancel_callback``: accept, and cancel the goal's job if it has one."""
        from rclpy.action import CancelResponse

        with self._lock:
            job = self._goals.get(bytes(goal_handle.goal_id.uuid))
        if job is not None:
            self.cancel(job, "the client cancelled the goal")
        return CancelResponse.ACCEPT

    def _start_locked(self, job: Job) -> None:
        job.started = time.monotonic()
        self.running.append(job)
        t = threading.Thread(target=self._run, args=(job,), name=f"worker: {job.name}", daemon=True)
        self._threads = [x for x in self._threads if x.is_alive()] + [t]
        t.start()

    def _run(self, job: Job) -> None:
        try:
            answer = job.work(job.cancel)
        except BaseException as e:  # the work answers its own errors; this is a last resort
            answer = e
        with self._lock:
            if job in self.running:
                self.running.remove(job)
        self._finish(job, answer)  # answered before the next one starts: answers come in order
        with self._lock:
            if self.queued and not self.closed and len(self.running) < self.max_workers:
                self._start_locked(self.queued.pop(0))

    def _finish(self, job: Job, answer) -> None:
        if job.on_finish is not None:
            try:
                job.on_finish(job, answer)
            except Exception as e:  # the node is being destroyed: nothing to tell any more
                print(f"{job.name}: answer not delivered: {e}", file=sys.stderr)
        if isinstance(answer, BaseException):
            job.future.set_exception(answer)
        else:
            job.future.set_result(answer)
        executor = self.node.executor
        if executor is not None:
            try:
                executor.wake()  # the awaiting coroutine resumes on the next spin, not after a timeout
            except Exception:  # the executor is shutting down: nobody awaits the answer any more
                pass

    @staticmethod
    def _check_clients(job: Job) -> bool:
        """Poll ``job.clients()``; True when the client is gone (0 twice in a row after it was seen)."""
        if job.clients is None or job.cancel.is_set():
            return False
        try:
            n = job.clients()
        except Exception:  # the node is being destroyed
            return False
        job._client_seen |= n > 0
        job._gone_checks = job._gone_checks + 1 if n == 0 and job._client_seen else 0
        return job._gone_checks >= 2

    def _watch_clients(self) -> None:
        with self._lock:
            jobs = self.running + self.queued
        for job in jobs:
            if self._check_clients(job):
                self.node.get_logger().warn(f"{job.name}: its client is gone; cancelled")
                self.cancel(job, "its client is gone")

    def close(self, timeout_s: float = 1.0) -> bool:
        """Cancel every job (queued ones are answered at once) and wait up to ``timeout_s`` for the
        workers; True when all stopped."""
        with self._lock:
            self.closed = True
            jobs = self.running + self.queued
        for job in jobs:
            self.cancel(job, "the node is shutting down")
        deadline = time.monotonic() + timeout_s
        for t in list(self._threads):
            t.join(max(0.0, deadline - time.monotonic()))
        return not any(t.is_alive() for t in self._threads)
