"""The console and SIGTERM: plain unwrapped log lines where output is no terminal, rich's
where it is; SIGTERM as an interrupt only where nobody else handles it."""

import io
import os
import re
import signal

import pytest

from semial.terminal import PlainLogConsole, Terminated, make_console, sigterm_as_interrupt

LONG = "mission 0: epoch 3, loss 0.1234, val mIoU 0.4567 [not markup] " + "x" * 150


def test_log_lines_to_a_file_are_plain_one_line_each_and_unwrapped(capsys):
    console = make_console()  # stderr, which pytest replaced by a file: no terminal
    assert not console.is_terminal
    console.log(LONG)
    console.log("short")
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2
    stamp = r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d "
    assert re.fullmatch(stamp + re.escape(LONG), lines[0])  # 210 characters, not wrapped at 80
    assert re.fullmatch(stamp + "short", lines[1])  # no padding, no source file and line
    assert "\x1b" not in lines[0]


def test_a_terminal_gets_rich_log_lines_without_the_source_location():
    out = io.StringIO()
    console = PlainLogConsole(file=out, force_terminal=True, width=80, log_path=False)
    console.log(LONG)
    lines = out.getvalue().splitlines()
    assert len(lines) > 1  # wrapped to the window, as rich does
    assert "test_terminal.py" not in out.getvalue()


def test_make_console_quiet_writes_nothing(capsys):
    make_console(quiet=True).log("nothing")
    assert capsys.readouterr().err == ""


def test_sigterm_raises_terminated_inside_the_block_and_is_restored_after():
    # (the semial command, run by other tests in this process, leaves its own handler)
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        with pytest.raises(Terminated), sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert issubclass(Terminated, KeyboardInterrupt)  # unwinds as Ctrl-C does


def test_a_handler_of_the_callers_own_is_left_as_it_is():
    seen = []

    def own(signum, frame):
        seen.append(signum)

    previous = signal.signal(signal.SIGTERM, own)
    try:
        with sigterm_as_interrupt():
            assert signal.getsignal(signal.SIGTERM) is own
            os.kill(os.getpid(), signal.SIGTERM)
        assert seen == [signal.SIGTERM] and signal.getsignal(signal.SIGTERM) is own
    finally:
        signal.signal(signal.SIGTERM, previous)
