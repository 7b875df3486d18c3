"""An output sink (the frame files, the Rerun recording, the USD stage) owned by a child Python
process.

Why a process and not a thread: opening these sinks costs a fixed second or so a run (importing
rerun-sdk and usd-core, building the recording's blueprint) however short the run is, and their
per-frame work (archetype conversion, USD value arrays, .ply records) holds the GIL that the
stepping thread needs to launch kernels. A child interpreter starts importing at the top of the
run, while the scene is being abstracted, and does its per-frame work on another core with its
own GIL. Opening the sinks on the writer threads instead was tried and once deadlocked in the
imports; a separate interpreter shares no import locks.

Protocol: the parent sends pickled ``(method, args, kwargs)`` tuples on the child's stdin, each
behind its length; a thread of the child takes them off the pipe as they come (up to 1 GiB
waiting), so the first frames queue there while the child is still importing, and the child
calls them in order on the one object it built and reports on a private copy of its
stdout (its fd 1 then points at stderr, so whatever a library prints cannot corrupt the
replies): its busy seconds after each call, the first failure's traceback, and ``closed`` once
``close`` has run. After a failure the child runs nothing more. If the parent dies, the child
sees end of file on stdin and exits without finishing its sink: a partial file stays aside, as
a failed run's files do, made readable first where the sink can (``salvage``: the recording is
flushed and closed, so ``.recording.rrd.partial`` holds every frame the child received).

:class:`SinkProcess` forwards every method call it does not define to the child without waiting
for it, so the runner uses it as it would use the sink itself.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
import time
import traceback
from collections import deque
from pathlib import Path
from types import SimpleNamespace

PROTOCOL = pickle.HIGHEST_PROTOCOL


class SinkError(RuntimeError):
    """The child that owns an output sink failed or died; names the sink and carries its traceback."""


def build_sink(target: str, *args, **kwargs):
    """The sink named ``"module:Class"``, built from ``args``: what a child does first, and what the
    runner does itself without background writes."""
    import importlib

    mod, _, cls = target.partition(":")
    return getattr(importlib.import_module(mod), cls)(*args, **kwargs)


def mesh_arrays(mesh):
    """What a sink reads of a trimesh (vertices, faces, vertex normals), in a form that pickles
    without trimesh's caches and that the child can read without importing trimesh."""
    if mesh is None:
        return None
    import numpy as np

    return SimpleNamespace(vertices=np.asarray(mesh.vertices, np.float32), faces=np.asarray(mesh.faces, np.int64),
                           vertex_normals=np.asarray(mesh.vertex_normals, np.float32))


class SinkProcess:
    """``SinkProcess("raf.logging.recording:Recorder", path, ...)`` starts a child that builds
    ``Recorder(path, ...)``; ``proxy.splats(name, g)`` then runs ``splats(name, g)`` there.
    ``busy`` is the child's seconds spent in the sink so far (opening it included), as last
    reported. :meth:`close` finishes the sink; :meth:`discard` and :meth:`abandon` drop it.
    ``unimportable`` names modules the child is to treat as not installed (it never needs them,
    and a library would otherwise import them on the side)."""

    def __init__(self, target: str, *args, name: str | None = None, unimportable: tuple[str, ...] = (), **kwargs):
        self._name = name or target
        self.busy = 0.0
        self._error: str | None = None
        self._closed = threading.Event()
        self._finishing = False
        self._sent = 0  # calls sent, and calls the child has answered (busy or error): sync() waits for both to meet
        self._answered = 0
        self._answers = threading.Condition()
        pkg_root = str(Path(__file__).resolve().parents[2])  # so the child imports this same raf
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([pkg_root, *filter(None, [os.environ.get("PYTHONPATH")])]))
        self._proc = subprocess.Popen([sys.executable, "-m", "raf.io.sink_process"], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, env=env)
        self._lock = threading.Lock()  # one message at a time on the pipe
        self._reader = threading.Thread(target=self._read_replies, name=f"raf-sink-{self._name}", daemon=True)
        self._reader.start()
        self._send(("__open__", (target, args, tuple(unimportable)), kwargs))

    def _read_replies(self) -> None:
        out = self._proc.stdout
        while True:
            try:
                kind, value = pickle.load(out)
            except (EOFError, pickle.UnpicklingError, OSError):
                break
            if kind == "busy":
                self.busy = value
            elif kind == "error":
                self._error = value
            elif kind == "closed":
                self.busy = value
                self._closed.set()
            with self._answers:
                self._answered += 1
                self._answers.notify_all()
        if not self._closed.is_set() and self._error is None:
            self._error = f"the process exited with code {self._proc.wait()} before the sink was closed"
        self._closed.set()  # nothing more will come: wake a waiting close
        with self._answers:
            self._answers.notify_all()

    def sync(self, timeout: float = 600.0) -> None:
        """Wait until the child has run every call sent so far (a checkpoint's frames are on disk);
        raise its failure if any."""
        with self._answers:
            self._answers.wait_for(lambda: self._answered >= self._sent or self._closed.is_set()
                                  or self._error is not None, timeout)
        self._raise()
        if self._answered < self._sent:
            raise SinkError(f"output sink {self._name}: {self._sent - self._answered} calls still not done after "
                            f"{timeout:.0f} s")

    def _raise(self) -> None:
        if self._error is not None:
            raise SinkError(f"output sink {self._name} failed in its process:\n{self._error}")

    def _send(self, msg) -> None:
        self._raise()
        data = pickle.dumps(msg, protocol=PROTOCOL)
        with self._lock:
            try:
                self._proc.stdin.write(len(data).to_bytes(8, "little"))
                self._proc.stdin.write(data)
                self._proc.stdin.flush()
                self._sent += 1
            except (BrokenPipeError, OSError):
                self._proc.wait()
                self._closed.wait(5.0)
                self._raise()
                raise SinkError(f"output sink {self._name}: its process exited with code {self._proc.returncode}")

    def __getattr__(self, method: str):
        if method.startswith("_"):
            raise AttributeError(method)

        def call(*args, **kwargs):
            self._send((method, args, kwargs))

        return call

    def finish(self) -> None:
        """Ask the child to close the sink, without waiting: sinks finished one after the other
        then write their last frames and files side by side. :meth:`close` waits."""
        if self._finishing:
            return
        self._finishing = True
        try:
            self._send(("close", (), {}))
        finally:
            try:
                self._proc.stdin.close()  # the child exits at end of file once its queue is done
            except OSError:
                pass

    def close(self, timeout: float = 600.0) -> None:
        """Finish the sink (its own ``close`` in the child), wait for it, and raise its failure if any."""
        try:
            self.finish()
        finally:
            self._end(timeout)
        self._raise()

    def discard(self) -> None:
        """Drop the sink of a run that never started: the child runs the sink's ``discard`` (no
        file is left) and exits."""
        if self._proc.poll() is None:
            try:
                self._send(("__discard__", (), {}))
            except SinkError:
                pass
        self._end(10.0)

    def abandon(self) -> None:
        """Leave the sink of a failed run unfinished: the child exits at end of file, and a
        partial file stays aside as the rest of a failed run's files do. Does nothing after
        :meth:`close`."""
        self._end(10.0)

    def _end(self, timeout: float) -> None:
        """Close the child's stdin (it exits at end of file once its queue is done), wait for it
        within ``timeout``, and kill it past that."""
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        if not self._closed.wait(timeout):
            self._error = self._error or f"it did not finish within {timeout:.0f} s and was killed"
            self._proc.kill()
        self._proc.wait()
        self._reader.join()


class _Inbox:
    """The child's messages, read off stdin by a thread as they come (raw bytes, not unpickled:
    unpickling may import, and imports stay on the child's main thread). So the parent's writes
    do not block while the child is still importing its sink; ``cap`` bytes waiting bound the
    memory this takes, and past it the pipe (then the parent's writer lane) waits instead."""

    def __init__(self, stream, cap: int):
        self._stream, self._cap = stream, cap
        self._items: deque[bytes | None] = deque()
        self._bytes = 0
        self._cv = threading.Condition()
        threading.Thread(target=self._fill, name="raf-sink-inbox", daemon=True).start()

    def _read(self, n: int) -> bytes | None:
        buf = bytearray()
        while len(buf) < n:
            chunk = self._stream.read(n - len(buf))
            if not chunk:
                return None
            buf += chunk
        return bytes(buf)

    def _fill(self) -> None:
        while True:
            head = self._read(8)
            data = None if head is None else self._read(int.from_bytes(head, "little"))
            with self._cv:
                while data is not None and self._bytes > self._cap:
                    self._cv.wait()
                self._items.append(data)
                self._bytes += len(data or b"")
                self._cv.notify_all()
            if data is None:  # end of file: the parent closed the pipe or is gone
                return

    def get(self) -> bytes | None:
        with self._cv:
            while not self._items:
                self._cv.wait()
            data = self._items.popleft()
            self._bytes -= len(data or b"")
            self._cv.notify_all()
            return data


class _Unimportable:
    """A meta-path finder under which importing the named top-level modules raises
    ModuleNotFoundError, as if they were not installed. (A ``None`` in sys.modules is not enough:
    Cython's import, pyarrow's, returns it instead of raising.)"""

    def __init__(self, names):
        self.names = frozenset(names)

    def find_spec(self, fullname, path=None, target=None):
        if fullname.partition(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {fullname!r} (not used in this sink process)", name=fullname)
        return None


def _serve(cap: int = 1 << 30) -> None:
    """The child: build the sink named by the first message, then run each call in order."""
    import signal

    # Ctrl-C (and a SIGTERM sent to the process group) reaches this child too: the parent handles
    # it (it stops at a frame boundary and closes its sinks, or abandons them and this child ends at
    # end of file), so the child does not die mid-write with a traceback of its own
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if hasattr(os, "nice"):
        # where cores are scarce the simulation goes first and the outputs take what is left (on
        # 2 cores: 0.10-1.0 s less wall time a gs_drop run in 6 of 6 pairs); with cores to spare
        # it changes nothing
        os.nice(10)
    reply = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # what libraries print goes to stderr, never into the replies
    sys.stdout = sys.stderr
    inbox = _Inbox(sys.stdin.buffer.raw, cap)

    def send(kind, value):
        pickle.dump((kind, value), reply, protocol=PROTOCOL)
        reply.flush()

    sink, failed, busy = None, False, 0.0
    while True:
        data = inbox.get()
        if data is None:  # the parent is gone or gave up: leave the sink unfinished, but readable
            if sink is not None and not failed and hasattr(sink, "salvage"):
                try:
                    sink.salvage()
                except BaseException:  # best effort (a full disk): the partial file stays as it is
                    pass
            return
        method, args, kwargs = pickle.loads(data)
        if method == "__discard__":
            if sink is not None:
                sink.discard()
            os._exit(0)
        if failed:
            continue
        t0 = time.perf_counter()
        try:
            if method == "__open__":
                target, targs, unimportable = args
                if unimportable:
                    sys.meta_path.insert(0, _Unimportable(unimportable))
                sink = build_sink(target, *targs, **kwargs)
            else:
                getattr(sink, method)(*args, **kwargs)
        except BaseException:
            failed = True
            send("error", traceback.format_exc())
            continue
        busy += time.perf_counter() - t0
        if method == "close":
            send("closed", busy)
            # the sink has written and renamed its files: skip the interpreter's teardown (Rerun's
            # shutdown alone took 0.14 s), which the parent would otherwise wait for
            os._exit(0)
        send("busy", busy)


if __name__ == "__main__":
    _serve()
