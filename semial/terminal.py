"""How semial talks to the terminal it runs in, or to the log file a batch scheduler keeps.

- :func:`make_console`: the console of progress bars and log lines. On a terminal it is
  rich's (bars, spinners, lines wrapped to the window); anywhere else (output piped to a
  file, a batch scheduler's log) every log line is one plain line, ``YYYY-MM-DD HH:MM:SS
  text``, never wrapped, with no colour codes and no source location, and the live bars
  and spinners stay silent (:func:`shows_live`).
- :func:`sigterm_as_interrupt`: SIGTERM (``kill``, a batch scheduler's stop) raised as
  :class:`Terminated`, a KeyboardInterrupt, so that a run unwinds as on Ctrl-C and its
  loggers record that it stopped.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

from rich import get_console
from rich.console import Console

__all__ = [
    "PlainLogConsole",
    "Terminated",
    "make_console",
    "shows_live",
    "sigterm_as_interrupt",
]

LOG_TIME_FORMAT = "%Y-%m-%d %H:%M:%S"
"""The time stamp of a plain log line (local time)."""


class PlainLogConsole(Console):
    """A rich console whose :meth:`log` writes one plain line per call where the output is
    not a terminal: the time, then the text as given (no markup read, no wrapping). On a
    terminal (or in Jupyter) it logs as rich does."""

    def log(self, *objects: Any, **kwargs: Any) -> None:
        if self.is_terminal or self.is_jupyter:
            super().log(*objects, _stack_offset=2, **kwargs)
            return
        text = " ".join(str(o) for o in objects)
        self.print(
            f"{time.strftime(LOG_TIME_FORMAT)} {text}",
            markup=False,
            highlight=False,
            emoji=False,
            soft_wrap=True,
        )


def make_console(*, quiet: bool = False, stderr: bool = True) -> Console:
    """The console semial shows progress and log lines on (stderr by default; ``quiet``:
    nothing). Plain, unwrapped lines where the stream is not a terminal
    (:class:`PlainLogConsole`); never the source file and line of a call."""
    return PlainLogConsole(stderr=stderr, quiet=quiet, log_path=False)


def shows_live(console: Console | None = None) -> bool:
    """Whether live displays (progress bars, spinners) draw on ``console`` (default: rich's
    global console, stdout): on a terminal or in Jupyter. Elsewhere a bar leaves only blank
    lines in the log, so it is switched off (``Progress(disable=not shows_live(...))``)."""
    console = console or get_console()
    return console.is_terminal or console.is_jupyter


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, a batch scheduler's stop): unwinds as Ctrl-C does, so a campaign's
    loggers see the run stop (``status.json`` says ``stopped`` instead of its last phase
    forever) and every file written so far stays whole."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside the block, SIGTERM raises :class:`Terminated`, where that is safe to arrange:
    in the main thread, and only where SIGTERM still has its default action (a handler of
    the caller's own, the ``semial`` command's included, is left as it is). The previous
    action is restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
