"""Stopping a run cleanly on SIGINT or SIGTERM, where asked for (the command line asks).

Inside `stop_on_signals` the first SIGINT or SIGTERM only records a request: the host loops
(`host_loop.run_training` after each chunk, the sweep after each record) call `check_stop`, which
raises `Interrupted` once what they hold is saved, so a rerun of the same command resumes from
there. A second signal ends the process at once (``os._exit``, status 128 + signal number),
keeping whatever was saved last. Outside `stop_on_signals` nothing changes: importing x8jax or
calling `run_training` from a notebook installs no handler and `check_stop` never raises.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested: list = []  # the signal numbers received inside `stop_on_signals`


class Interrupted(Exception):
    """A run stopped on ``signum``; ``kept`` lists what was saved, one line each, as the
    loops it passed through add to it."""

    def __init__(self, signum: int, kept: str):
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum
        self.kept = [kept]

    @property
    def exit_status(self) -> int:
        """The shell's status for a process ended by the signal: 130 (SIGINT), 143 (SIGTERM)."""
        return 128 + self.signum


def _on_signal(signum, frame) -> None:
    del frame
    if _requested:
        os.write(2, f"\n{signal.Signals(signum).name} again: exiting at once; what was saved "
                    f"last is kept\n".encode())
        os._exit(128 + signum)
    _requested.append(signum)
    os.write(2, f"\n{signal.Signals(signum).name}: stopping after the current chunk or "
                f"record (send it again to exit at once)\n".encode())


@contextlib.contextmanager
def stop_on_signals():
    """SIGINT and SIGTERM request a stop (`check_stop`) while inside; the previous handlers
    are restored on the way out. Only the main thread can install handlers: elsewhere this
    changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _on_signal) for s in SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _requested.clear()


def check_stop(kept: str) -> None:
    """Raise `Interrupted` if a stop was requested; ``kept`` says what is saved so far."""
    if _requested:
        raise Interrupted(_requested[0], kept)
