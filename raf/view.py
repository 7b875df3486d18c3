"""``raf-view``: open run recordings in the Rerun viewer, natively or in a browser.

    raf-view outputs/gs_drop/<run>                 # native viewer (needs a display)
    raf-view multirun/gs_drop/<time>               # every run of a multirun
    raf-view --web multirun/gs_drop/<time>         # serve them to the Rerun web viewer

With ``--web`` two local HTTP servers start: Rerun's own web viewer (shipped inside the
rerun-sdk wheel, no internet needed) on ``--viewer-port``, and a small file server on
``--port`` that serves the recordings and an index page showing one viewer per run side by
side. Every RAF recording carries the same default blueprint (application id "raf"), so the
runs are laid out identically. Both servers bind to 127.0.0.1 unless ``--bind`` says
otherwise; from another machine, forward both ports over ssh (the command prints the line).
"""

from __future__ import annotations

import argparse
import html
import os
import shutil
import socket
import subprocess
import sys
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from threading import Thread

RECORDING = "recording.rrd"


def find_recordings(paths: list[Path]) -> list[Path]:
    """Run directories (or their recording files) -> recordings; a multirun directory expands
    to the recordings of its job directories, in job order."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_file() and p.suffix == ".rrd":
            out.append(p)
        elif (p / RECORDING).is_file():
            out.append(p / RECORDING)
        elif p.is_dir():
            found = sorted(p.glob(f"*/{RECORDING}"), key=lambda q: _job_key(q.parent.name))
            if not found:
                raise SystemExit(f"raf-view: {p} holds no {RECORDING} (is it a raf-sim run or multirun directory?)")
            out.extend(found)
        else:
            raise SystemExit(f"raf-view: {p} is neither a run directory nor a .rrd file")
    return out


def _job_key(name: str):
    head = name.split("_", 1)[0]
    return (int(head), name) if head.isdigit() else (1 << 30, name)


def _label(rec: Path) -> str:
    return rec.parent.name if rec.name == RECORDING else rec.name


def index_page(recs: list[Path], viewer_port: int, port: int) -> str:
    """One iframe per run; URLs are built in the browser from its own hostname, so the page works
    through an ssh tunnel as well as locally."""
    cells = "\n".join(
        f'<figure><figcaption>{html.escape(_label(r))}</figcaption><iframe data-k="{k}"></iframe></figure>'
        for k, r in enumerate(recs))
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>RAF runs ({len(recs)})</title>
<style>
 body {{ margin: 0; font-family: sans-serif; background: #111; color: #ddd; }}
 header {{ padding: 6px 10px; }} header a {{ color: #8cf; }}
 main {{ display: grid; grid-template-columns: repeat({min(len(recs), 3)}, 1fr); gap: 4px; padding: 4px; }}
 figure {{ margin: 0; }} figcaption {{ padding: 2px 4px; font-size: 13px; }}
 iframe {{ width: 100%; height: {'88vh' if len(recs) <= 3 else '44vh'}; border: 0; }}
</style></head><body>
<header>RAF: {len(recs)} run(s) side by side, same blueprint &mdash; <a id="all" href="#">all runs in one viewer</a></header>
<main>
{cells}
</main>
<script>
 const h = location.hostname;
 const rrd = k => `http://${{h}}:{port}/rrd/${{k}}.rrd`;
 const viewer = ks => `http://${{h}}:{viewer_port}/?persist=0&` + ks.map(k => "url=" + encodeURIComponent(rrd(k))).join("&");
 document.querySelectorAll("iframe").forEach(f => f.src = viewer([Number(f.dataset.k)]));
 document.getElementById("all").href = viewer([...Array({len(recs)}).keys()]);
</script></body></html>
"""


def single_run_url(host: str, viewer_port: int, port: int, k: int) -> str:
    from urllib.parse import quote

    return f"http://{host}:{viewer_port}/?persist=0&url=" + quote(f"http://{host}:{port}/rrd/{k}.rrd", safe="")


def make_handler(recs: list[Path], page: str):
    class Handler(BaseHTTPRequestHandler):
        def _head(self, code: int, ctype: str, length: int):
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(length))
            self.send_header("Access-Control-Allow-Origin", "*")  # the viewer is on another port
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()

        def do_GET(self):  # noqa: N802 (http.server's naming)
            if self.path in ("/", "/index.html"):
                body = page.encode()
                self._head(200, "text/html; charset=utf-8", len(body))
                self.wfile.write(body)
                return
            if self.path.startswith("/rrd/"):
                try:
                    # the viewer picks its loader by extension: recordings are served as /rrd/<k>.rrd
                    rec = recs[int(self.path[5:].split("?")[0].removesuffix(".rrd"))]
                except (ValueError, IndexError):
                    rec = None
                if rec is not None and rec.is_file():
                    size = rec.stat().st_size
                    self._head(200, "application/octet-stream", size)
                    with open(rec, "rb") as fh:
                        shutil.copyfileobj(fh, self.wfile)
                    return
            self._head(404, "text/plain", 9)
            self.wfile.write(b"not found")

        def log_message(self, fmt, *args):  # keep the console for the URLs
            if os.environ.get("RAF_VIEW_DEBUG"):
                sys.stderr.write("raf-view: " + fmt % args + "\n")

    return Handler


def _port_free(bind: str, port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the servers do: TIME_WAIT is no conflict
        try:
            s.bind((bind, port))
            return True
        except OSError:
            return False


def serve_web(recs: list[Path], bind: str, port: int, viewer_port: int, stop_after: float | None = None) -> None:
    import rerun as rr

    for p in (port, viewer_port):
        if not _port_free(bind, p):
            raise SystemExit(f"raf-view: port {p} on {bind} is in use; pick others with --port / --viewer-port")
    httpd = ThreadingHTTPServer((bind, port), make_handler(recs, index_page(recs, viewer_port, port)))
    Thread(target=httpd.serve_forever, daemon=True).start()
    rr.serve_web_viewer(web_port=viewer_port, open_browser=False)
    host = socket.gethostname()
    user = os.environ.get("USER", "you")
    print(f"raf-view: serving {len(recs)} recording(s):")
    for k, r in enumerate(recs):
        print(f"  [{k}] {r}")
    print(f"open   http://localhost:{port}/            (runs side by side)")
    print(f"or     {single_run_url('localhost', viewer_port, port, 0)}   (one run)")
    print(f"remote: ssh -N -L {port}:localhost:{port} -L {viewer_port}:localhost:{viewer_port} {user}@{host}")
    print("        then open the same URLs on your machine. Ctrl-C stops.", flush=True)
    t0 = time.time()
    try:
        while stop_after is None or time.time() - t0 < stop_after:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    httpd.shutdown()


def open_native(recs: list[Path]) -> int:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform in ("darwin", "win32")):
        print("raf-view: no display here; use --web to serve the recordings to a browser "
              "(and ssh port forwarding for a remote machine)", file=sys.stderr)
        return 2
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    return subprocess.call([exe, *map(str, recs)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="raf-view", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="run directories, multirun directories or .rrd files")
    ap.add_argument("--web", action="store_true", help="serve to the Rerun web viewer instead of opening the native one")
    ap.add_argument("--port", type=int, default=9095, help="port of the recordings and the side-by-side page")
    ap.add_argument("--viewer-port", type=int, default=9090, help="port of the Rerun web viewer")
    ap.add_argument("--bind", default="127.0.0.1", help="address to listen on (default: this machine only)")
    ap.add_argument("--stop-after", type=float, default=None, help=argparse.SUPPRESS)  # tests
    args = ap.parse_args(argv)
    recs = find_recordings(args.runs)
    if args.web:
        serve_web(recs, args.bind, args.port, args.viewer_port, args.stop_after)
        return 0
    return open_native(recs)


if __name__ == "__main__":
    sys.exit(main())
