"""SIGINT and SIGTERM as requests to stop at the next frame boundary.

The first signal sets :attr:`StopRequest.signal_name`; the frame loop reads it after each frame
and ends the run as a finished one would end (every sink closed, the trajectory written, the run
scored, ``interrupted.json``). A second signal of either kind ends the process at once, with the
signal's default action, for a user who will not wait for the frame. Handlers can only be set in
the main thread; elsewhere (a launcher's worker thread) the guard does nothing.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading

HANDLED = (signal.SIGINT, signal.SIGTERM)
EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}  # 128 + the signal's number, as shells report them


class StopRequest:
    """Installed for the duration of a ``with`` block in the main thread."""

    def __init__(self):
        self.signal_name: str | None = None
        self._old: dict = {}

    def __bool__(self) -> bool:
        return self.signal_name is not None

    def _handle(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.signal_name is not None:  # the second one: stop now
            for s in HANDLED:
                signal.signal(s, signal.SIG_DFL)
            logging.getLogger("raf").error(f"{name} again: stopping at once; outputs of the frame in progress are lost")
            signal.raise_signal(signum)
            return
        self.signal_name = name
        # on the console only: app.log gets one line, when the run has stopped (raf.app)
        print(f"raf-sim: {name} received: stopping after the current frame (send it again to stop at once)",
              file=sys.stderr, flush=True)

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for s in HANDLED:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()
