"""raf.benchmark's device names: a CPU figure names the host's CPU model, not Warp's generic "cpu"
(the guide asks every figure to say where it was measured)."""

from pathlib import Path

import pytest

from raf.benchmark import cpu_model, device_label


def test_cpu_label_carries_the_model_name():
    label = device_label("cpu")
    assert label.startswith("CPU (")  # scripts/plot_throughput.py draws rows starting "CPU" dashed
    assert cpu_model() in label and cpu_model() not in ("", "cpu")


@pytest.mark.skipif(not Path("/proc/cpuinfo").exists(), reason="needs Linux's /proc/cpuinfo")
def test_cpu_model_is_the_one_the_kernel_reports():
    names = {ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
             if ln.startswith("model name")}
    if not names:
        pytest.skip("this kernel's /proc/cpuinfo has no model name (e.g. some ARM hosts)")
    assert cpu_model() in names
