"""Shared helpers of the benchmark scripts (scripts/bench_*.py): timing and device names."""

from __future__ import annotations

import time

import warp as wp


def ms_per_call(step, device: str, seconds: float, warmup: int = 3) -> float:
    """Wall milliseconds per call of ``step()``, synchronised, over at least ``seconds``."""
    for _ in range(warmup):
        step()
    wp.synchronize_device(device)
    reps, t0 = 0, time.perf_counter()
    while True:
        step()
        reps += 1
        if reps % 5 == 0:
            wp.synchronize_device(device)
            if time.perf_counter() - t0 > seconds:
                break
    wp.synchronize_device(device)
    return (time.perf_counter() - t0) / reps * 1e3


def device_label(device: str) -> str:
    d = wp.get_device(device)
    return d.name if d.is_cuda else f"CPU ({d.name}, single-threaded Warp)"
