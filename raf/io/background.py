"""Frame outputs handed to background threads while the next step is simulated.

With the solvers on a GPU, writing a frame (3DGS .ply and .splat files, USD samples, the Rerun
log) can take longer than computing it. The runner therefore hands each frame's outputs to
worker threads as closures over that frame's own host arrays and goes on stepping. Each stage
(``export`` files, ``usd`` samples, ``logging`` to Rerun) has its own worker, so the sinks
overlap with each other as well as with stepping, and the frame rate is bound by the slowest
sink rather than by their sum. Within a stage, tasks run in the order submitted: frames are
written in order. The main thread waits only when a stage is ``depth`` frames behind, which
bounds the memory held in flight. An exception in a worker stops the run at the next ``submit``
or at ``close``, re-raised in the main thread, and every worker then drains its queue without
running anything more.

In a run the sinks themselves live in child processes (raf/io/sink_process.py), so a worker's
task is to pickle the frame and write it to its sink's pipe: that copy is all the GIL it holds,
and a pipe that is full makes the worker wait, never the stepping thread, until ``depth`` frames
are queued.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable


class BackgroundWriter:
    """Runs submitted tasks on one thread per stage, in order within a stage. ``busy`` holds the
    seconds spent per stage (the workers' own time, off the critical path); ``waited`` is the main
    thread's time blocked on a full queue or on ``close``."""

    def __init__(self, depth: int = 2, enabled: bool = True):
        self.enabled = enabled
        self.depth = depth
        self.busy: dict[str, float] = {}
        self.waited = 0.0
        self._error: BaseException | None = None
        self._lanes: dict[str, tuple[queue.Queue, threading.Thread]] = {}

    def _work(self, stage: str, q: queue.Queue) -> None:
        while True:
            task = q.get()
            if task is None:
                return
            if self._error is None:  # after any failure, drain without writing anything more
                t0 = time.perf_counter()
                try:
                    task()
                except BaseException as exc:  # re-raised in the main thread
                    if self._error is None:
                        self._error = exc
                self.busy[stage] = self.busy.get(stage, 0.0) + time.perf_counter() - t0

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def submit(self, stage: str, task: Callable[[], None]) -> None:
        """Run ``task()`` after the tasks of ``stage`` submitted before it; ``stage`` names its time
        and its worker."""
        self._raise()
        if not self.enabled:
            t0 = time.perf_counter()
            task()
            self.busy[stage] = self.busy.get(stage, 0.0) + time.perf_counter() - t0
            return
        lane = self._lanes.get(stage)
        if lane is None:
            q: queue.Queue = queue.Queue(maxsize=self.depth)
            th = threading.Thread(target=self._work, args=(stage, q), name=f"raf-writer-{stage}", daemon=True)
            th.start()
            lane = self._lanes[stage] = (q, th)
        t0 = time.perf_counter()
        lane[0].put(task)  # blocks while this stage's worker is ``depth`` tasks behind
        self.waited += time.perf_counter() - t0

    def close(self) -> None:
        """Wait for every submitted task; re-raise the first failure."""
        t0 = time.perf_counter()
        for q, th in self._lanes.values():
            if th.is_alive():
                q.put(None)
        for _, th in self._lanes.values():
            th.join()
        self._lanes.clear()
        self.waited += time.perf_counter() - t0
        self._raise()
