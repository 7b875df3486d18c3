"""Shared helpers of the benchmark scripts (scripts/bench_*.py): timing and device names."""

from __future__ import annotations

import time

import warp as wp

from raf.provenance import cpu_model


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
    """The card's name, or for the CPU its model: every benchmark figure names where it ran."""
    d = wp.get_device(device)
    return d.name if d.is_cuda else f"CPU ({cpu_model()}, single-threaded Warp)"


# Peak DRAM bandwidth of the cards the benchmarks have run on (bytes/s, NVIDIA's data sheets:
# H100 SXM5 80 GB HBM3 3.35 TB/s, H100 PCIe 2.0 TB/s, H200 4.8 TB/s); matched on the device name.
PEAK_BANDWIDTH = {"H100 80GB HBM3": 3.35e12, "H100 PCIe": 2.0e12, "H200": 4.8e12}


def peak_bandwidth(device: str) -> float | None:
    d = wp.get_device(device)
    if not d.is_cuda:
        return None
    return next((bw for key, bw in PEAK_BANDWIDTH.items() if key in d.name), None)


def bandwidth_fraction(device: str, bytes_moved: float, ms: float) -> str:
    """``bytes_moved`` per call of ``ms`` milliseconds as a fraction of the card's peak DRAM
    bandwidth ("n/a" on CPU or an unlisted card)."""
    bw = peak_bandwidth(device)
    return "n/a" if bw is None else f"{bytes_moved / (ms * 1e-3) / bw:.1%}"


def device_memory_used(device: str) -> int | None:
    """Bytes Warp's memory pool holds on a CUDA device now (None on CPU or without a pool)."""
    d = wp.get_device(device)
    if not d.is_cuda or not wp.is_mempool_enabled(d):
        return None
    wp.synchronize_device(d)
    return int(wp.get_mempool_used_mem_current(d))
