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
The viewer itself is Rerun's CLI on a private loopback port behind a small proxy that adds a
Content-Security-Policy: the page loads nothing from outside hosts (no fonts, version check or
telemetry), and the CLI's own analytics are off.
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

from raf.logging.recording import rerun_cli

RECORDING = "recording.rrd"
PARTIAL = ".recording.rrd.partial"  # a killed run's recording, readable up to its last frame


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
        elif (p / PARTIAL).is_file():
            print(f"raf-view: {p}: the run did not finish; showing its partial recording", file=sys.stderr)
            out.append(p / PARTIAL)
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
    if rec.name not in (RECORDING, PARTIAL):
        return rec.name
    run = rec.parent
    if rec.name == PARTIAL:
        return f"{run.name} (did not finish)"
    if (run / "interrupted.json").is_file():
        import json

        i = json.loads((run / "interrupted.json").read_text())
        return f"{run.name} (interrupted by {i.get('signal')} after frame {i.get('step')})"
    return run.name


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


def _free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_web_viewer(internal_port: int, first_recording_url: str) -> subprocess.Popen:
    """Rerun's web viewer, served by the ``rerun`` CLI on 127.0.0.1:``internal_port``, which only
    :func:`viewer_proxy_handler` reaches. (The SDK's ``serve_web_viewer`` listens on every
    interface and has no bind address.) Given a recording URL the viewer can load itself, the
    CLI starts no gRPC server. Its usage analytics are off: the CLI reads them from a config of
    its own, so it runs with a private XDG_CONFIG_HOME."""
    import json
    import tempfile

    conf = Path(tempfile.mkdtemp(prefix="raf-view-"))
    (conf / "rerun").mkdir()
    (conf / "rerun" / "analytics.json").write_text(json.dumps({"analytics_enabled": False}))
    exe = rerun_cli()
    env = dict(os.environ, XDG_CONFIG_HOME=str(conf))
    return subprocess.Popen([exe, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(internal_port),
                             first_recording_url], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def content_policy(host: str, port: int) -> str:
    """The viewer page's Content-Security-Policy: it may load its own files and the recordings
    from raf-view's file server, and nothing else. The web viewer otherwise fetches fonts, a
    version check and usage telemetry from outside hosts; the browser now refuses those requests."""
    rec = f"http://{host}:{port}"
    return ("default-src 'self'; "
            "script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; "
            "img-src 'self' data: blob:; font-src 'self' data:; worker-src 'self' blob:; "
            f"connect-src 'self' {rec}; frame-src 'self'; frame-ancestors {rec} 'self'")


def strip_outside_links(page: str) -> str:
    """The viewer page without its ``<link>`` elements to outside hosts (web fonts, preconnects):
    the policy would refuse them anyway, but the browser would still start the request."""
    import re

    return re.sub(r"<link\b[^>]*\bhref=\"https?://[^\"]*\"[^>]*>", "", page, flags=re.S)


def viewer_proxy_handler(internal_port: int, port: int):
    """Forwards GETs to the viewer's internal server, adding :func:`content_policy`."""
    import urllib.error
    import urllib.request

    class Proxy(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 (http.server's naming)
            host = (self.headers.get("Host") or "localhost").rsplit(":", 1)[0].strip("[]")
            try:
                up = urllib.request.urlopen(f"http://127.0.0.1:{internal_port}{self.path}", timeout=30)
            except urllib.error.HTTPError as exc:
                up = exc
            except OSError:
                self.send_error(502, "the Rerun web viewer is not answering")
                return
            with up:
                html_page = "text/html" in (up.headers.get("Content-Type") or "")
                body = strip_outside_links(up.read().decode()).encode() if html_page else None
                self.send_response(up.status if hasattr(up, "status") else up.code)
                for k, v in up.headers.items():
                    if k.lower() not in ("connection", "transfer-encoding", "content-security-policy") and not (
                            html_page and k.lower() == "content-length"):
                        self.send_header(k, v)
                if body is not None:
                    self.send_header("Content-Length", str(len(body)))
                self.send_header("Content-Security-Policy", content_policy(host, port))
                self.end_headers()
                if body is not None:
                    self.wfile.write(body)
                else:
                    shutil.copyfileobj(up, self.wfile)

        def log_message(self, fmt, *args):
            if os.environ.get("RAF_VIEW_DEBUG"):
                sys.stderr.write("raf-view (viewer): " + fmt % args + "\n")

    return Proxy


def serve_web(recs: list[Path], bind: str, port: int, viewer_port: int, stop_after: float | None = None) -> None:
    for p in (port, viewer_port):
        if not _port_free(bind, p):
            raise SystemExit(f"raf-view: port {p} on {bind} is in use; pick others with --port / --viewer-port")
    import signal

    httpd = ThreadingHTTPServer((bind, port), make_handler(recs, index_page(recs, viewer_port, port)))
    Thread(target=httpd.serve_forever, daemon=True).start()
    internal = _free_loopback_port()
    viewer = start_web_viewer(internal, f"http://127.0.0.1:{port}/rrd/0.rrd")
    proxy = ThreadingHTTPServer((bind, viewer_port), viewer_proxy_handler(internal, port))
    Thread(target=proxy.serve_forever, daemon=True).start()
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))  # stop as on Ctrl-C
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
        while (stop_after is None or time.time() - t0 < stop_after) and viewer.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.terminate()
        viewer.wait(10)
        proxy.shutdown()
        httpd.shutdown()
    if viewer.returncode not in (0, -15, None):
        raise SystemExit(f"raf-view: the Rerun web viewer exited with code {viewer.returncode}")


def open_native(recs: list[Path]) -> int:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform in ("darwin", "win32")):
        print("raf-view: no display here; use --web to serve the recordings to a browser "
              "(and ssh port forwarding for a remote machine)", file=sys.stderr)
        return 2
    exe = rerun_cli()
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
