"""raf-view --web end to end: a tiny run's recording, served to Rerun's web viewer, rendered in
headless Chromium with software rendering (there is no GPU), must show the scene.

Needs Debian's chromium and chromium-driver (.ci/run installs them). The screenshots are kept
under test-artifacts/ for a person to look at.
"""

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM, DRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float = 30.0) -> bytes:
    t0 = time.time()
    while True:
        try:
            return urllib.request.urlopen(url, timeout=2).read()
        except OSError:
            if time.time() - t0 > timeout:
                raise
            time.sleep(0.3)


def listeners(root_pid: int) -> list[tuple[str, int]]:
    """(address, port) of every listening TCP socket of ``root_pid`` and its descendants (/proc)."""
    import ipaddress

    procs = {root_pid}
    for _ in range(3):  # children, grandchildren
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) in procs:
                procs.add(int(stat.parent.name))
    inodes = set()
    for pid in procs:
        for fd in Path(f"/proc/{pid}/fd").glob("*"):
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] != "0A" or f[9] not in inodes:  # 0A: LISTEN
                continue
            addr_hex, port_hex = f[1].split(":")
            raw = bytes.fromhex(addr_hex)
            # /proc prints the address as 32-bit words in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            out.append((str(ipaddress.ip_address(raw)), int(port_hex, 16)))
    return out


def requested_hosts(driver) -> set[str]:
    """Hosts of every request the page made (Chromium's performance log)."""
    import json
    from urllib.parse import urlparse

    hosts = set()
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            url = msg["params"]["request"]["url"]
            if url.startswith(("http:", "https:", "ws:", "wss:")):
                hosts.add(urlparse(url).hostname)
    return hosts


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    o = webdriver.ChromeOptions()
    o.set_capability("goog:loggingPrefs", {"performance": "ALL"})  # every request, for requested_hosts
    o.binary_location = CHROMIUM
    for a in ["--headless=new", "--no-sandbox", "--window-size=1280,800",
              "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",  # software WebGL
              "--disable-background-networking", "--disable-component-update", "--disable-sync",  # closed network
              "--no-first-run", "--disable-quic", "--disable-dev-shm-usage"]:
        o.add_argument(a)
    return webdriver.Chrome(service=Service(DRIVER), options=o)


def view_region(png: Path) -> np.ndarray:
    """Grey values of the 3D view: the left 70 % below the top bar and above the time panel."""
    from PIL import Image

    im = np.asarray(Image.open(png).convert("L"), np.float64)
    h, w = im.shape
    return im[int(0.1 * h): int(0.9 * h), : int(0.7 * w)]


@pytest.mark.slow
def test_raf_view_web_shows_the_recording(tmp_path):
    if not (Path(CHROMIUM).exists() and Path(DRIVER).exists()):
        pytest.skip("Debian chromium/chromium-driver not installed (.ci/run installs them)")
    bindir = Path(sys.executable).parent
    run = tmp_path / "run"
    subprocess.run([str(bindir / "raf-sim"), "accuracy=draft", "scene.duration=0.1", f"hydra.run.dir={run}"],
                   cwd=ROOT, check=True, capture_output=True, timeout=600)
    port, vport = free_port(), free_port()
    server = subprocess.Popen([str(bindir / "raf-view"), "--web", str(run), "--port", str(port), "--viewer-port", str(vport),
                               "--stop-after", "240"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              env=dict(os.environ, RAF_VIEW_DEBUG="1"))
    ARTIFACTS.mkdir(exist_ok=True)
    d = None
    try:
        page = wait_http(f"http://127.0.0.1:{port}/").decode()
        assert page.count("<iframe") == 1 and "side by side" in page
        assert len(wait_http(f"http://127.0.0.1:{port}/rrd/0.rrd")) == (run / "recording.rrd").stat().st_size
        wait_http(f"http://127.0.0.1:{vport}/")
        # every server raf-view starts listens on the loopback address only, none on 0.0.0.0 or ::
        socks = listeners(server.pid)
        assert {p for _, p in socks} >= {port, vport}, socks
        assert all(a == "127.0.0.1" for a, _ in socks), socks
        from raf.view import single_run_url

        d = browser()
        # the empty viewer (welcome screen) is the background to beat
        d.get(f"http://localhost:{vport}/?persist=0")
        time.sleep(8)
        empty_png = ARTIFACTS / "raf_view_empty.png"
        d.save_screenshot(str(empty_png))
        empty = view_region(empty_png)
        d.get(single_run_url("localhost", vport, port, 0))
        shot = ARTIFACTS / "raf_view_web.png"
        loaded = None
        for _ in range(30):  # wasm start-up and software rendering take a while
            time.sleep(2)
            d.save_screenshot(str(shot))
            loaded = view_region(shot)
            if loaded.std() > 1.5 * empty.std() and np.abs(loaded - empty).mean() > 20:
                break
        # the 3D view holds the table, plate and donut: far more structure than the welcome
        # screen (measured here: std ~28 empty vs ~65 with the scene) and a different image
        assert loaded.std() > 1.5 * empty.std(), (loaded.std(), empty.std())
        assert np.abs(loaded - empty).mean() > 20
        # the served viewer made no request to any host but the local servers
        hosts = requested_hosts(d)
        assert hosts and hosts <= {"localhost", "127.0.0.1"}, hosts
    finally:
        if d is not None:
            d.quit()
        server.terminate()
        out = server.communicate(timeout=10)[0]
    assert "ssh -N -L" in out and f"localhost:{port}" in out  # it prints the URL and the tunnel line
    assert "GET /rrd/0.rrd" in out  # the browser's viewer fetched the recording from raf-view
