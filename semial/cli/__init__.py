"""The ``semial`` command line: one entry point, sub-commands per task.

Heavy libraries are imported inside the commands, so ``semial --help`` stays fast. Errors
in the user's input or files (:class:`sim3d.errors.UserError`) are printed as one line with
exit code 2 (``--debug`` shows their traceback too); any other exception is a bug and keeps
its traceback.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from typing import Annotated

import typer

from semial.cli import cache as cache_cmds
from semial.cli import demo as demo_cmds
from semial.cli import learn as learn_cmds
from semial.cli import scene as scene_cmds
from semial.cli import sequence as sequence_cmds
from semial.cli import sweep as sweep_cmds
from semial.terminal import Terminated
from sim3d.errors import UserError

__all__ = ["app", "main"]

app = typer.Typer(
    name="semial",
    help="Semi-supervised active learning of robot vision with informative path planning.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _print_version(value: bool) -> None:
    if value:
        from semial.provenance import semial_version

        typer.echo(f"semial {semial_version() or 'unknown (not installed; pip install -e .)'}")
        raise typer.Exit()


app.add_typer(scene_cmds.app, name="scene")
app.command("demo")(demo_cmds.demo)
app.command("pretrain")(learn_cmds.pretrain)
app.command("campaign")(learn_cmds.campaign)
app.command("report")(learn_cmds.report)
app.command("list")(learn_cmds.list_)
app.command("viz")(learn_cmds.viz)
app.command("upgrade")(learn_cmds.upgrade)
app.command("status")(learn_cmds.status)
app.command("cache")(cache_cmds.cache)
app.command("sweep")(sweep_cmds.sweep)
app.command("sequence")(sequence_cmds.sequence)

_DEBUG = {"on": False}


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    debug: Annotated[
        bool, typer.Option("--debug", help="Show the traceback of input errors too.")
    ] = False,
) -> None:
    _DEBUG["on"] = debug


_TERMINATED = {"on": False}


def _terminate(signum: int, frame: object) -> None:
    _TERMINATED["on"] = True
    raise Terminated()


def main() -> None:
    # Spinning OpenBLAS threads halve ray-casting speed; set before numpy is imported.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    signal.signal(signal.SIGTERM, _terminate)
    # A path that is not valid UTF-8 (a Linux file name may be any bytes) is echoed as
    # escapes on a strict-UTF-8 terminal, as stderr does already, not a UnicodeEncodeError.
    if hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(errors="backslashreplace")
    try:
        app()
    except SystemExit:
        if _TERMINATED["on"]:  # typer ends a KeyboardInterrupt with exit code 130 itself
            typer.secho("terminated; a campaign resumes with --resume", fg="yellow", err=True)
            sys.exit(143)
        raise
    except UserError as err:
        if _DEBUG["on"]:
            raise
        typer.secho(f"error: {err}", fg="red", err=True)
        sys.exit(2)
    except OSError as err:
        if err.errno == errno.ENAMETOOLONG and not _DEBUG["on"]:
            # A path the file system cannot hold: the user's argument, never our bug.
            name = str(err.filename or "")
            short = name if len(name) <= 80 else f"{name[:40]}...{name[-20:]}"
            typer.secho(
                f"error: the path {short!r} ({len(name)} characters) is too long for the file "
                "system; choose a shorter one",
                fg="red",
                err=True,
            )
            sys.exit(2)
        if err.errno not in (errno.ENOSPC, errno.EDQUOT) or _DEBUG["on"]:
            raise
        # A full disk outside semial's own writes (a library's file, a folder): still the
        # user's to fix, and never half a file kept by write_atomic.
        where = f" ({err.filename})" if err.filename else ""
        typer.secho(
            f"error: no space left on the device{where}; free some space and run the command "
            "again (a campaign continues with --resume)",
            fg="red",
            err=True,
        )
        sys.exit(2)
    except KeyboardInterrupt as err:
        what = "terminated" if isinstance(err, Terminated) else "interrupted"
        typer.secho(f"{what}; a campaign resumes with --resume", fg="yellow", err=True)
        sys.exit(143 if isinstance(err, Terminated) else 130)
