"""Seconds spent per stage of a run (abstraction, each solver, recoupling, export, ...)."""

from __future__ import annotations

import time

import warp as wp


class StageTimer:
    """Seconds spent per stage. On a CUDA device a stage is timed by two CUDA events on the
    device's stream, read after the step's synchronise: Warp's launches return before the
    kernels ran, so host clocks would charge a stage with its launch cost and the next
    synchronising stage with its kernels. Between the events is the stream's time for the
    stage, including its idle gaps while the host prepared the launches."""

    def __init__(self, device=None):
        self._totals: dict = {}
        self.cuda = device is not None and wp.get_device(device).is_cuda
        self.device = device
        self._pending: list = []  # (stage, start event, end event) not read yet
        self._free: list = []  # read events, reused

    def add(self, stage: str, seconds: float) -> None:
        self._totals[stage] = self._totals.get(stage, 0.0) + seconds

    def _event(self):
        return self._free.pop() if self._free else wp.Event(self.device, enable_timing=True)

    def flush(self) -> None:
        """Add the stages whose events were recorded (waits for the last of them)."""
        for stage, e0, e1 in self._pending:
            self.add(stage, wp.get_event_elapsed_time(e0, e1) * 1e-3)
            self._free += [e0, e1]
        self._pending.clear()

    @property
    def totals(self) -> dict:
        self.flush()
        return self._totals

    class _Ctx:
        def __init__(self, timer, stage):
            self.timer, self.stage = timer, stage

        def __enter__(self):
            if self.timer.cuda:
                self.e0 = wp.get_stream(self.timer.device).record_event(self.timer._event())
            else:
                self.t0 = time.perf_counter()

        def __exit__(self, *exc):
            t = self.timer
            if t.cuda:
                t._pending.append((self.stage, self.e0, wp.get_stream(t.device).record_event(t._event())))
            else:
                t.add(self.stage, time.perf_counter() - self.t0)

    def __call__(self, stage: str):
        return StageTimer._Ctx(self, stage)
