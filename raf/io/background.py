"""Frame outputs written by a background thread while the next step is simulated.

With the solvers on a GPU, writing a frame (3DGS .ply and .splat files, USD samples, the Rerun
log) can take longer than computing it. The runner therefore hands each frame's outputs to one
worker thread as a closure over that frame's own host arrays and goes on stepping. The main
thread waits only when the worker is ``depth`` frames behind, which bounds the memory held in
flight. Every file is still written atomically (raf.io.atomic), and frames are written in order
by the single worker. An exception in the worker stops the run at the next ``submit`` or at
``close``, re-raised in the main thread. Rerun's time cursor belongs to the thread that sets it,
so a frame's ``set_step`` and its logs are submitted together.

NumPy, plyfile, usd-core and Rerun release the GIL for their bulk work, and so do Warp's ctypes
launches and synchronisations. That is why the two threads overlap.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable


class BackgroundWriter:
    """Runs submitted tasks in order on one thread. ``busy`` holds the seconds spent per stage
    (the writer's own time, off the critical path); ``waited`` is the main thread's time blocked
    on a full queue or on ``close``."""

    def __init__(self, depth: int = 2, enabled: bool = True):
        self.enabled = enabled
        self.busy: dict[str, float] = {}
        self.waited = 0.0
        self._error: BaseException | None = None
        if enabled:
            self._queue: queue.Queue = queue.Queue(maxsize=depth)
            self._thread = threading.Thread(target=self._work, name="raf-output-writer", daemon=True)
            self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            stage, task = item
            if self._error is None:  # after a failure, drain without writing anything more
                t0 = time.perf_counter()
                try:
                    task()
                except BaseException as exc:  # re-raised in the main thread
                    self._error = exc
                self.busy[stage] = self.busy.get(stage, 0.0) + time.perf_counter() - t0

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def submit(self, stage: str, task: Callable[[], None]) -> None:
        """Run ``task()`` after the tasks submitted before it; ``stage`` names its time."""
        self._raise()
        if not self.enabled:
            t0 = time.perf_counter()
            task()
            self.busy[stage] = self.busy.get(stage, 0.0) + time.perf_counter() - t0
            return
        t0 = time.perf_counter()
        self._queue.put((stage, task))  # blocks while the writer is ``depth`` tasks behind
        self.waited += time.perf_counter() - t0

    def close(self) -> None:
        """Wait for every submitted task; re-raise the first failure."""
        if self.enabled and self._thread.is_alive():
            t0 = time.perf_counter()
            self._queue.put(None)
            self._thread.join()
            self.waited += time.perf_counter() - t0
        self._raise()
