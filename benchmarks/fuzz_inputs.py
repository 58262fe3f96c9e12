"""Fuzz every input a user gives semial, counted at scale: 0 tracebacks, 0 files lost.

Eight targets, each a hypothesis test (derandomised, no database, no deadline) whose body
never fails: it runs the product code on one generated input and counts the outcome as

* ``accepted``: the product code returned (for the command line: the input got past every
  check and reached the stubbed entry point of the real work, see below);
* ``refused``: a :class:`sim3d.errors.UserError` (or a click usage error, exit code 2 at
  the command line); a refusal whose message spans several lines is counted apart;
* ``traceback``: any other exception, a crash of the process, or no result after the
  per-example time limit. The first inputs of each kind (exception type + the innermost
  product frame) are kept and printed.

Targets (``--only NAME`` runs one):

``set``          ``--set KEY=VALUE`` lists: ``parse_sets``, ``with_overrides`` on a preset,
                 the scene and device checks of ``run_campaign``, the config.toml round trip.
``config-toml``  a valid config.toml, mutated (values, keys, lines, bytes), loaded as
                 ``--config`` overrides or as a run folder's stored config.
``sweep-toml``   a small sweep spec, mutated in structure and as text, read as the sweep
                 command reads it (``--device`` included) or by ``load_spec``; never run.
``recipe``       scene recipes of ``scenes/`` and scene names, mutated: ``load_recipe``,
                 ``check_scene``; towns of at most 250 x 250 px are also built and saved
                 (in a child process).
``pointcloud``   LAS/LAZ files of ``../shared/data`` (and small cuts of them, LAS 1.2 and
                 1.4), cut, with header fields and bytes changed, and odd ``--gsd``,
                 ``--bounds``, orthophotos: ``PointCloudConfig`` + the CLI's ``_save``.
``geotiff``      ``swisstopo-lausanne/ref-img.tif`` and crops of it (strips, tiles, deflate,
                 planar, BigTIFF, ModelTransformation, PixelIsPoint, PNG, .npy), mutated:
                 ``read_raster``; ``RastersConfig`` with a DSM and labels + ``_save``.
``potsdam``      small Potsdam layouts (tiles with and without georeference, DSM, nDSM),
                 with damaged, missing and odd files: ``parse_tiles``, ``PotsdamConfig``.
``cli``          argv of every command (from the command tree), real option names with
                 fuzzed values (each example makes at most two of them odd), run through
                 ``semial.cli.main`` in click's CliRunner, as a terminal would (typer's
                 CliRunner skips ``main``, which turns a user error into exit code 2).

Importer examples pick at most two faults (damaged bytes, an odd option...) so that most
of them get deep into the import; about half are accepted.

The three importer targets and recipe builds run each example in a forked child with a
memory limit (``--memory-gb`` above the parent's size) and a time limit, so that a crash or
an endless allocation is counted instead of ending the run. The command line runs in this
process with the entry points of real work replaced by a stub that raises ``Accepted``
(campaign missions, pre-training, sweep trials, towns over 400 x 400 px, rendering,
imports, the live viewer; a report's figures are skipped): no example starts real work,
and every ``--out`` lies in a temporary folder or in a decoy folder of user files.
``$SEMIAL_CACHE`` and the working folder are temporary folders too. Before and after the
run, every file read from ``../shared/data``, the recipes, sweep specs, seeds, the Potsdam
layout and the decoy folder are hashed: a file missing or changed counts as lost. Exit
code 1 when any traceback or lost file; 77 (nothing run) on a clone without the files of
``../shared/data`` the importer seeds are cut from (:data:`SHARED_SEEDS`).

Not part of ``make test``. Run from the repository root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/fuzz_inputs.py \\
        [--examples 10000] [--only TARGET] [--json out.json] [--keep DIR]

The default split of ``--examples`` gives the importer targets smaller shares: a LAS/LAZ
example reads and rasterises a point cloud in a child process (~0.3 s, against ~0.01 s for
a ``--set`` list); 10,000 examples take about 10 minutes on one core. ``--refusals N``
prints the commonest refusals per target and the CLI's outcomes per command (to see how
deep the examples get); ``--keep DIR`` keeps the input files of each kind of traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import hashlib
import json
import math
import os
import pickle
import re
import resource
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import tomllib
import traceback
import typing
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC
from pathlib import Path
from typing import Any

# One BLAS thread, as the CLI sets it; before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import click  # noqa: E402
import numpy as np  # noqa: E402
import tomli_w  # noqa: E402
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("SEMIAL_SHARED_DATA", REPO.parent / "shared" / "data"))
BRIGHTON = SHARED / "odm-brighton" / "brighton_small.laz"
AHN3 = SHARED / "ahn3-delft" / "ahn3_cropped_2.laz"
LAUSANNE = SHARED / "swisstopo-lausanne" / "lidar.laz"
LAUSANNE_RGB = SHARED / "swisstopo-lausanne" / "ref-img.tif"
SHARED_SEEDS = (BRIGHTON, AHN3, LAUSANNE, LAUSANNE_RGB)
"""The files of ``../shared/data`` the seeds of the importer targets are cut from."""
NO_DATA_EXIT = 77
"""Exit code when they are absent (a clone without ``../shared/data``): nothing was run."""
PRODUCT = (str(REPO / "semial") + os.sep, str(REPO / "sim3d") + os.sep)

DEFAULT_SHARES = {
    "set": 0.18,
    "config-toml": 0.14,
    "sweep-toml": 0.12,
    "recipe": 0.10,
    "pointcloud": 0.05,
    "geotiff": 0.12,
    "potsdam": 0.09,
    "cli": 0.20,
}
"""Share of ``--examples`` per target; the importers are the slow ones (a child process and
a file read per example), so they get less."""

TIME_LIMIT_S = 60.0
"""An example that uses this much CPU time counts as a traceback (a hang). CPU time, not
wall time: a shared core must not turn a slow example into a hang."""
WALL_FACTOR = 10
"""A child with no result after this many times the limit in wall time is killed too (it
waits on something that never comes)."""
KEEP_PER_KIND = 3
"""Inputs kept (and printed) per kind of traceback."""


# --- outcomes ---------------------------------------------------------------------------------
class Accepted(BaseException):
    """Raised by the stubs of real work: the input passed every check before it.

    A BaseException, so that no ``except Exception`` in the product can swallow it."""


class Hang(BaseException):
    """Raised by the in-process time limit."""


@dataclass
class Outcome:
    kind: str
    """accepted, refused or traceback."""
    error: str = ""
    """Exception type (or Hang, Crash)."""
    where: str = ""
    """Innermost product frame (file:line (function)) of a traceback."""
    origin: str = ""
    """Innermost frame of all (a library's) of a traceback."""
    message: str = ""
    multiline: bool = False
    seconds: float = 0.0


def _frame_text(frame: traceback.FrameSummary) -> str:
    path = Path(frame.filename)
    with contextlib.suppress(ValueError):
        path = path.relative_to(REPO)
    return f"{path}:{frame.lineno} ({frame.name})"


def traceback_outcome(err: BaseException, tb: Any = None) -> Outcome:
    frames = traceback.extract_tb(tb or err.__traceback__)
    # Our own frames (this file, click's runner) say nothing about the bug.
    frames = [f for f in frames if not f.filename.endswith("fuzz_inputs.py")]
    product = [f for f in frames if f.filename.startswith(PRODUCT)]
    where = _frame_text(product[-1]) if product else "(no product frame)"
    origin = _frame_text(frames[-1]) if frames else ""
    try:
        message = str(err)[:500]
    except Exception as inner:  # an exception that cannot even say what it is
        message = f"(str() failed: {inner!r})"
    return Outcome("traceback", type(err).__name__, where, origin, message)


def _click_errors() -> tuple[type[Exception], ...]:
    """click's usage errors: typer raises those of its own copy of click."""
    import typer

    own = [c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"]
    return (click.ClickException, *own)


CLICK_ERRORS = _click_errors()


def classify(fn: Callable[[], object]) -> Outcome:
    """Run ``fn`` and sort its ending into accepted / refused / traceback."""
    from sim3d.errors import UserError

    start = time.perf_counter()
    try:
        fn()
        out = Outcome("accepted")
    except Accepted:
        out = Outcome("accepted")
    except (UserError, *CLICK_ERRORS) as err:
        text = err.format_message() if isinstance(err, CLICK_ERRORS) else str(err)
        out = Outcome("refused", type(err).__name__, message=text[:500])
        out.multiline = "\n" in text.strip()
    except KeyboardInterrupt:
        raise
    except BaseException as err:  # any other ending is the bug we count
        out = traceback_outcome(err)
    out.seconds = time.perf_counter() - start
    return out


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise Hang in this process after ``seconds`` of CPU time (checked between
    bytecodes)."""

    def _alarm(signum: int, frame: Any) -> None:
        raise Hang(f"no result after {seconds:.0f} s of CPU time")

    old = signal.signal(signal.SIGPROF, _alarm)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)


def in_process(fn: Callable[[], object], seconds: float = TIME_LIMIT_S) -> Outcome:
    with time_limit(seconds):
        return classify(fn)


MEMORY_BYTES = 4 << 30
"""Address space a child may add to the parent's (``--memory-gb``)."""


def _vm_size() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


def isolated(fn: Callable[[], object], seconds: float = TIME_LIMIT_S) -> Outcome:
    """Run ``fn`` in a forked child (memory and time limited); a crash is an outcome too."""
    sys.stdout.flush()
    sys.stderr.flush()
    read, write = os.pipe()
    start = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # the child: never returns into hypothesis
        try:
            os.close(read)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            _, hard = resource.getrlimit(resource.RLIMIT_AS)
            resource.setrlimit(resource.RLIMIT_AS, (_vm_size() + MEMORY_BYTES, hard))
            _, hard = resource.getrlimit(resource.RLIMIT_CPU)
            used = sum(os.times()[:2])
            resource.setrlimit(resource.RLIMIT_CPU, (math.ceil(used + seconds), hard))
            out = classify(fn)
            with os.fdopen(write, "wb") as pipe:
                pipe.write(pickle.dumps(dataclasses.asdict(out)))
        finally:
            os._exit(0)
    os.close(write)
    chunks: list[bytes] = []
    killed = False
    try:
        while True:
            left = start + WALL_FACTOR * seconds - time.perf_counter()
            if left <= 0:
                os.kill(pid, signal.SIGKILL)
                killed = True
                break
            ready, _, _ = select.select([read], [], [], left)
            if ready:
                chunk = os.read(read, 1 << 16)
                if not chunk:
                    break
                chunks.append(chunk)
    except BaseException:  # interrupted: no child outlives the run
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise
    finally:
        os.close(read)
    _, status = os.waitpid(pid, 0)
    elapsed = time.perf_counter() - start
    if killed:
        wall = WALL_FACTOR * seconds
        return Outcome("traceback", "Hang", message=f"killed after {wall:.0f} s", seconds=elapsed)
    if os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGXCPU:
        message = f"no result after {seconds:.0f} s of CPU time"
        return Outcome("traceback", "Hang", message=message, seconds=elapsed)
    if chunks:
        out = Outcome(**pickle.loads(b"".join(chunks)))
        return out
    if os.WIFSIGNALED(status):
        name = signal.Signals(os.WTERMSIG(status)).name
        return Outcome("traceback", f"Crash({name})", message="the process died", seconds=elapsed)
    return Outcome("traceback", "Crash", message=f"wait status {status}", seconds=elapsed)


# --- counting ---------------------------------------------------------------------------------
@dataclass
class Tally:
    tried: int = 0
    accepted: int = 0
    refused: int = 0
    multiline: int = 0
    tracebacks: int = 0
    seconds: float = 0.0
    slowest_s: float = 0.0


@dataclass
class Kind:
    target: str
    error: str
    where: str
    origin: str
    message: str
    count: int = 0
    inputs: list[str] = field(default_factory=list)


TALLIES: dict[str, Tally] = {}
REFUSALS: dict[str, Counter[str]] = {}
"""Per target: refusal messages, numbers and paths blanked, for ``--refusals``."""
KINDS: dict[tuple[str, str, str], Kind] = {}
MULTILINE: list[dict] = []
HARNESS_ERRORS: list[str] = []
BY_COMMAND: dict[str, Counter[str]] = {}
"""CLI outcomes per command."""
KEEP_DIR: Path | None = None
PROGRESS = {"every": 250}
STOP = {"asked": False}
"""Set by Ctrl-C or SIGTERM; the run stops after the example under way (an exception
raised by the signal itself could land in a fork handler, which swallows it)."""


def _ask_stop(signum: int, frame: Any) -> None:
    STOP["asked"] = True


def _short(text: str, n: int = 400) -> str:
    return text if len(text) <= n else text[:n] + f"... ({len(text)} chars)"


def record(target: str, out: Outcome, desc: str, files: tuple[Path, ...] = ()) -> None:
    t = TALLIES.setdefault(target, Tally())
    t.tried += 1
    t.seconds += out.seconds
    t.slowest_s = max(t.slowest_s, out.seconds)
    if out.kind == "accepted":
        t.accepted += 1
    elif out.kind == "refused":
        t.refused += 1
        shape = re.sub(r"/\S*|\d+(\.\d+)?|'[^']*'", "_", out.message.split("\n")[0])[:90]
        REFUSALS.setdefault(target, Counter())[shape] += 1
        if out.multiline:
            t.multiline += 1
            if len(MULTILINE) < 20:
                MULTILINE.append({"target": target, "message": out.message, "input": _short(desc)})
    else:
        t.tracebacks += 1
        key = (target, out.error, out.where)
        kind = KINDS.setdefault(key, Kind(target, out.error, out.where, out.origin, out.message))
        kind.count += 1
        if len(kind.inputs) < KEEP_PER_KIND:
            kind.inputs.append(_short(desc, 600))
            if KEEP_DIR is not None and files:
                number = list(KINDS).index(key) + 1  # the kind's place in the report
                dest = KEEP_DIR / f"kind{number:02d}-{target}-{len(kind.inputs)}"
                dest.mkdir(parents=True, exist_ok=True)
                (dest / "input.txt").write_text(desc)
                for f in files:
                    if f.is_file():
                        shutil.copy(f, dest / f.name)
    if STOP["asked"]:
        raise KeyboardInterrupt
    if PROGRESS["every"] and t.tried % PROGRESS["every"] == 0:
        print(
            f"  {target}: {t.tried} examples, {t.tracebacks} tracebacks, {t.seconds:.0f} s",
            file=sys.stderr,
            flush=True,
        )


def guarded(target: str, body: Callable[..., None]) -> Callable[..., None]:
    """The hypothesis body: a failure of this harness is reported, never raised."""

    def run(**kwargs: Any) -> None:
        try:
            body(**kwargs)
        except (Accepted, Hang) as err:  # escaped the product call: the harness's fault
            HARNESS_ERRORS.append(f"{target}: {type(err).__name__} outside the product call")
        except Exception:
            HARNESS_ERRORS.append(f"{target}: {traceback.format_exc(limit=-3)}")

    return run


# --- values -----------------------------------------------------------------------------------
SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.0, -1.0, 1e-12]
WORDS = ["frontier", "coverage", "coverage_rotating", "optimisation", "sampling", "local"]
WORDS += ["semi", "full", "self", "clicks", "cpu", "cuda", "cuda:0", "cuda:99", "auto", "gpu"]
WORDS += ["smoke", "quick", "study", "paper", "default", "source", "smoke-source", "target"]
WORDS += ["winter", "pretrained", "finetune", "plateau", "one_cycle", "bfloat16", "float32"]
WORDS += ["class", "uncertainty", "counts", "dsm", "ndsm", ".", "..", "/", "~", "", " ", "-"]
KEY_TEXT = st.text(
    st.characters(categories=("L", "N"), include_characters="_- ."), min_size=0, max_size=10
)
LONG_TEXT = st.text(
    st.characters(codec="ascii", exclude_characters="/"), min_size=256, max_size=300
)
"""Longer than a file name may be (255 bytes)."""
SCALAR = st.one_of(
    st.integers(-5, 500),
    st.integers(-(2**70), 2**70),
    st.floats(-10.0, 500.0),
    st.sampled_from(SPECIAL_FLOATS),
    st.floats(),
    st.booleans(),
    st.sampled_from(WORDS),
    st.text(max_size=20),
    LONG_TEXT,
    st.datetimes(timezones=st.none() | st.just(UTC)),
    st.dates(),
    st.times(),
)
VALUE = st.recursive(
    SCALAR,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(KEY_TEXT, inner, max_size=3),
    max_leaves=6,
)


def weighted(*branches: tuple[int, st.SearchStrategy]) -> st.SearchStrategy:
    """One of the strategies, picked with the given weights (``st.one_of`` merges repeated
    branches, so repeating one does not weigh it)."""
    pool = [s for w, s in branches for _ in range(w)]
    return st.sampled_from(range(len(pool))).flatmap(lambda i: pool[i])


def toml_text(v: Any) -> str:
    """A TOML inline value, as a user would type it after ``--set KEY=``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_text(x)}" for k, x in v.items()) + "}"
    return v.isoformat()  # datetime, date, time


def near(v: Any) -> st.SearchStrategy:
    """A value of the same kind as ``v``, in or around its plausible range."""
    if isinstance(v, bool):
        return st.booleans()
    if isinstance(v, int):
        return st.integers(-1, 2 * v + 2) | st.sampled_from([0, -1, 2**31, 2**63, 2**64, 2**70])
    if isinstance(v, float):
        return st.floats(-1.0, 2 * v + 2) | st.sampled_from(SPECIAL_FLOATS)
    if isinstance(v, str):
        return st.sampled_from([v, *WORDS]) | st.text(max_size=20) | LONG_TEXT
    if isinstance(v, list) and v:
        return st.lists(near(v[0]), min_size=max(0, len(v) - 1), max_size=len(v) + 1)
    return VALUE


def _nested_dataclass(tp: Any) -> type | None:
    for t in (tp, *typing.get_args(tp)):
        if dataclasses.is_dataclass(t):
            return t  # type: ignore[return-value]
    return None


def config_keys(cls: type, prefix: str = "") -> list[str]:
    """Every dotted key of dataclass ``cls``, nested ones too."""
    keys = []
    for name, hint in typing.get_type_hints(cls).items():
        keys.append(prefix + name)
        sub = _nested_dataclass(hint)
        if sub is not None:
            keys += config_keys(sub, f"{prefix}{name}.")
    return keys


def leaves(data: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict) and v:
            out |= leaves(v, f"{prefix}{k}.")
        else:
            out[prefix + k] = v
    return out


def misspell(key: str, at: int, how: str) -> str:
    """A typo of ``key``: what a user gets wrong."""
    i = at % max(len(key), 1)
    if how == "drop":
        return key[:i] + key[i + 1 :]
    if how == "double":
        return key[:i] + key[i : i + 1] * 2 + key[i + 1 :]
    if how == "swap" and len(key) > 1:
        j = min(i + 1, len(key) - 1)
        return key[:i] + key[j] + key[i] + key[j + 1 :]
    if how == "upper":
        return key.upper()
    if how == "space":
        return key[:i] + " " + key[i:]
    if how == "dash":
        return key.replace("_", "-")
    if how == "dot":
        return key + "."
    return "." + key


# --- byte mutations ---------------------------------------------------------------------------
EXTREME_INTS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 16, 127, 128, 255, 256, 1000, 32767, 32768, 65535]
EXTREME_INTS += [65536, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**63 - 1, 2**63, 2**64 - 1]
EXTREME_FLOATS = [*SPECIAL_FLOATS, 1e-300, 1e300, 1e-3, 1e3, 1e6, -1e6, 1e10, 0.5]
OP_NAMES = ["cut", "flip", "flip", "set", "insert", "delete", "zero", "dup", "field", "field"]
BYTE_OP = st.tuples(
    st.sampled_from(OP_NAMES),
    st.integers(0, 10_000),  # region or field, modulo how many there are
    st.floats(0.0, 1.0),  # where in the region
    st.integers(0, 255),  # byte value or bit
    st.integers(1, 300),  # length
    st.sampled_from(EXTREME_INTS) | st.integers(0, 2**64 - 1),
    st.sampled_from(EXTREME_FLOATS) | st.floats(),
)
BYTE_OPS = st.lists(BYTE_OP, min_size=1, max_size=4)


@dataclass(frozen=True)
class Seed:
    """A file to mutate: its bytes, the byte ranges worth hitting, its typed header fields."""

    name: str
    data: bytes
    regions: tuple[tuple[int, int], ...]
    fields: tuple[tuple[int, str, str], ...] = ()
    """(offset, struct format, name)."""


def mutate(seed: Seed, ops: list[tuple]) -> tuple[bytes, list[str]]:
    """Apply ``ops`` to the seed's bytes; returns the bytes and what was done."""
    buf = bytearray(seed.data)
    done = []
    for op, index, frac, byte, length, big, real in ops:
        if op == "field" and seed.fields:
            offset, fmt, name = seed.fields[index % len(seed.fields)]
            size = struct.calcsize(fmt)
            if offset + size > len(buf):
                continue
            if fmt.endswith("d"):
                struct.pack_into(fmt, buf, offset, real)
                done.append(f"{name}={real!r}")
            else:
                value = big & ((1 << (8 * size)) - 1)
                struct.pack_into(fmt.replace("q", "Q"), buf, offset, value)
                done.append(f"{name}={value}")
            continue
        lo, hi = seed.regions[index % len(seed.regions)]
        hi = min(hi, len(buf))
        lo = min(lo, hi)
        pos = lo + int(frac * max(hi - lo - 1, 0))
        if op == "cut":
            del buf[pos:]
            done.append(f"cut at {pos}")
        elif op in ("flip", "field") and pos < len(buf):
            buf[pos] ^= 1 << (byte % 8)
            done.append(f"flip bit {byte % 8} at {pos}")
        elif op == "set" and pos < len(buf):
            buf[pos] = byte
            done.append(f"byte {pos}={byte}")
        elif op == "insert":
            buf[pos:pos] = bytes([byte]) * length
            done.append(f"insert {length} x {byte} at {pos}")
        elif op == "delete":
            del buf[pos : pos + length]
            done.append(f"delete {length} at {pos}")
        elif op == "zero":
            n = len(buf[pos : pos + length])
            buf[pos : pos + length] = bytes(n)
            done.append(f"zero {n} at {pos}")
        elif op == "dup":
            buf[pos:pos] = buf[pos : pos + length]
            done.append(f"duplicate {length} at {pos}")
    return bytes(buf), done


LAS_FIELDS = (
    (4, "<H", "file_source_id"),
    (6, "<H", "global_encoding"),
    (24, "<B", "version_major"),
    (25, "<B", "version_minor"),
    (94, "<H", "header_size"),
    (96, "<I", "offset_to_point_data"),
    (100, "<I", "num_vlrs"),
    (104, "<B", "point_format"),
    (105, "<H", "point_record_length"),
    (107, "<I", "legacy_point_count"),
    (111, "<I", "points_by_return_1"),
    (131, "<d", "x_scale"),
    (139, "<d", "y_scale"),
    (147, "<d", "z_scale"),
    (155, "<d", "x_offset"),
    (163, "<d", "y_offset"),
    (171, "<d", "z_offset"),
    (179, "<d", "max_x"),
    (187, "<d", "min_x"),
    (195, "<d", "max_y"),
    (203, "<d", "min_y"),
    (211, "<d", "max_z"),
    (219, "<d", "min_z"),
)
LAS14_FIELDS = ((247, "<Q", "evlr_start"), (255, "<I", "num_evlrs"), (259, "<Q", "point_count"))


def las_seed(name: str, data: bytes) -> Seed:
    """Regions: header, VLRs, first points, end (LAZ chunk table); fields: the header's,
    the LAZ chunk table offset and the laszip VLR's."""
    header_size = struct.unpack_from("<H", data, 94)[0]
    points = struct.unpack_from("<I", data, 96)[0]
    fields = list(LAS_FIELDS)
    if header_size >= 375:
        fields += LAS14_FIELDS
    fields.append((points, "<q", "laz_chunk_table_offset"))
    at = data.find(b"laszip encoded", header_size, points)
    if at >= 0:
        vlr = at - 2  # the VLR header starts with 2 reserved bytes
        body = vlr + 54
        fields += [
            (vlr + 20, "<H", "laszip_vlr_length"),
            (body, "<H", "laszip_compressor"),
            (body + 2, "<H", "laszip_coder"),
            (body + 12, "<I", "laszip_chunk_size"),
            (body + 32, "<H", "laszip_num_items"),
            (body + 34, "<H", "laszip_item0_type"),
            (body + 36, "<H", "laszip_item0_size"),
        ]
    regions = ((0, header_size), (header_size, points), (points, points + 4096))
    regions += ((max(len(data) - 2048, 0), len(data)), (0, len(data)))
    return Seed(name, data, regions, tuple(fields))


def tiff_seed(name: str, path: Path) -> Seed:
    """Regions: header, IFD, tag values outside it, image data; fields: every IFD entry."""
    import tifffile

    data = path.read_bytes()
    with tifffile.TiffFile(path) as tif:
        big = tif.is_bigtiff
        page = tif.pages[0]
        ifd = page.offset
        tags = list(page.tags.values())
        offsets = [int(o) for o in page.dataoffsets]
    entry, count_fmt, head = (20, "<Q", 8) if big else (12, "<I", 2)
    start = ifd + head
    ifd_end = start + entry * len(tags) + (8 if big else 4)
    fields = [(2, "<H", "magic"), (8 if big else 4, "<Q" if big else "<I", "ifd_offset")]
    for i, tag in enumerate(tags):
        at = start + entry * i
        size = struct.calcsize(count_fmt)
        fields += [
            (at, "<H", f"tag{i}.code({tag.code})"),
            (at + 2, "<H", f"tag{tag.code}.type"),
            (at + 4, count_fmt, f"tag{tag.code}.count"),
            (at + 4 + size, count_fmt, f"tag{tag.code}.value"),
        ]
    external = [t.valueoffset for t in tags if not ifd <= t.valueoffset < ifd_end]
    regions = [(0, 16), (ifd, ifd_end)]
    if external:
        regions.append((min(external), max(external) + 64))
    if offsets:
        regions.append((min(offsets), len(data)))
    regions.append((0, len(data)))
    return Seed(name, data, tuple(regions), tuple(fields))


def plain_seed(name: str, data: bytes, header: int = 128) -> Seed:
    return Seed(name, data, ((0, header), (header, len(data)), (0, len(data))))


# --- the sandbox ------------------------------------------------------------------------------
@dataclass
class Env:
    root: Path
    cwd: Path
    decoy: Path
    scene: Path
    run: Path
    """A run folder stopped before its first mission."""
    run_done: Path
    """A run folder with one finished mission (its metrics only)."""
    potsdam: Path
    recipe: Path
    las: dict[str, Seed] = field(default_factory=dict)
    rasters: dict[str, Seed] = field(default_factory=dict)
    watched: list[Path] = field(default_factory=list)


def _tiny_scene(folder: Path) -> None:
    from sim3d.classes import IGNORE
    from sim3d.scene import Scene

    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[..., 0] = np.arange(30, dtype=np.uint8)[None]
    dsm = np.zeros((20, 30), np.float32)
    dsm[5:10, 5:10] = 12.0
    labels = np.zeros((20, 30), np.uint8)
    labels[5:10, 5:10] = 1
    labels[0, 0] = IGNORE
    Scene(rgb, dsm, labels, 0.5, name="tiny").save(folder)


def _las_subsets(folder: Path) -> None:
    """Small windows of the shared clouds (fast to rasterise), as LAS and LAZ, and one
    converted to LAS 1.4 point format 7."""
    import laspy

    windows = {
        "brighton": (BRIGHTON, None, 5.0),
        "ahn3": (AHN3, None, 12.0),
        "lausanne": (LAUSANNE, (2690200.0, 1234100.0), 12.0),
    }
    for name, (src, centre, half) in windows.items():
        las = laspy.read(src)
        x, y = np.asarray(las.x), np.asarray(las.y)
        cx, cy = centre or (float(np.median(x)), float(np.median(y)))
        keep = (np.abs(x - cx) < half) & (np.abs(y - cy) < half)
        sub = laspy.LasData(header=copy.deepcopy(las.header), points=las.points[keep].copy())
        sub.update_header()
        for ext in ("las", "laz"):
            sub.write(folder / f"{name}-cut.{ext}")
        if name == "brighton":
            v14 = laspy.convert(sub, point_format_id=7, file_version="1.4")
            v14.write(folder / "brighton-cut-14.las")


GEO_KEYS = (1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 2056)
"""A GeoKeyDirectory: projected, PixelIsArea, EPSG:2056 (Lausanne's CRS)."""


def _geotags(x0: float, y0: float, gsd: float, point: bool = False) -> list[tuple]:
    keys = list(GEO_KEYS)
    if point:
        keys[11] = 2  # GTRasterTypeGeoKey = PixelIsPoint
    return [
        (33550, "d", 3, (gsd, gsd, 0.0), False),
        (33922, "d", 6, (0.0, 0.0, 0.0, x0, y0, 0.0), False),
        (34735, "H", len(keys), tuple(keys), False),
    ]


def _raster_seeds(folder: Path) -> dict[str, Path]:
    """ref-img.tif itself and crops of it in the TIFF layouts an importer meets."""
    import cv2
    import tifffile

    src = LAUSANNE_RGB
    img = tifffile.imread(src)
    crop = np.ascontiguousarray(img[100:148, 200:264])  # 48 x 64 px
    x0, y0, gsd = 2690000.0 + 200 * 0.5, 1234200.0 - 100 * 0.5, 0.5
    geo = _geotags(x0, y0, gsd)
    out = {"ref-img.tif": src}

    def tif(name: str, data: np.ndarray, tags: list[tuple], **kw: Any) -> None:
        tifffile.imwrite(folder / name, data, extratags=tags, **kw)
        out[name] = folder / name

    tif("crop.tif", crop, geo)
    tif("crop-deflate.tif", crop, geo, compression="zlib")
    tif("crop-tiled.tif", crop, geo, tile=(16, 16))
    tif("crop-planar.tif", crop, geo, planarconfig="separate", photometric="rgb")
    tif("crop-big.tif", crop, geo, bigtiff=True)
    tif("crop-point.tif", crop, _geotags(x0, y0, gsd, point=True))
    matrix = (gsd, 0.0, 0.0, x0, 0.0, -gsd, 0.0, y0, 0, 0, 0, 0, 0, 0, 0, 1.0)
    tif("crop-transform.tif", crop, [(34264, "d", 16, matrix, False)])
    rng = np.random.default_rng(0)
    dsm = (400.0 + rng.normal(0, 2, crop.shape[:2])).astype(np.float32)
    dsm[5:20, 10:30] += 15.0
    dsm[0, 0] = -9999.0
    nodata = [(42113, "s", 0, "-9999", False)]
    tif("dsm.tif", dsm, geo + nodata)
    tif("dsm-half.tif", dsm[::2, ::2].copy(), _geotags(x0, y0, 2 * gsd))
    labels = np.zeros(crop.shape[:2], np.uint8)
    labels[5:20, 10:30] = 1
    labels[30:, :] = 2
    labels[0, :] = 255
    tif("labels.tif", labels, geo)
    cv2.imwrite(str(folder / "crop.png"), cv2.cvtColor(crop, cv2.COLOR_RGB2BGR))
    out["crop.png"] = folder / "crop.png"
    np.save(folder / "dsm.npy", dsm)
    out["dsm.npy"] = folder / "dsm.npy"
    return out


SMALL_SPEC = {
    "preset": "smoke",
    "cpus_per_trial": 1,
    "set": {"missions": 1},
    "grid": {"planner": ["coverage", "frontier"], "seed": [0, 1]},
}


def setup(root: Path) -> Env:
    """Seeds, a decoy user folder, a tiny scene, a started run folder, a Potsdam layout."""
    import cv2

    cv2.setNumThreads(1)  # no thread pool in this process that forked children would lack

    os.environ["SEMIAL_CACHE"] = str(root / "cache")
    cwd = root / "cwd"
    cwd.mkdir()
    decoy = root / "decoy"
    (decoy / "sub").mkdir(parents=True)
    (decoy / "notes.txt").write_text("the user's notes\n")
    (decoy / "data.csv").write_text("a,b\n1,2\n")
    (decoy / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    (decoy / "sub" / "keep.md").write_text("# keep me\n")
    (decoy / "params.toml").write_text("missions = 3\n[mission]\nbudget_s = 60\n")
    seeds = root / "seeds"
    seeds.mkdir()
    scene = root / "scene"
    _tiny_scene(scene)
    recipe = root / "tiny.toml"
    recipe.write_text('[town]\nsize_m = 100\ngsd = 1.0\nseed = 1\nstyle = "target"\n')
    env = Env(
        root, cwd, decoy, scene, root / "run", root / "run-done", root / "potsdam-layout", recipe
    )
    _started_run(env.run)
    _started_run(env.run_done, finished=True)
    # Damaged copies are made from these: the CLI may resume or replace the originals.
    shutil.copytree(scene, root / "pristine-scene")
    shutil.copytree(env.run_done, root / "pristine-run", ignore=shutil.ignore_patterns("*.lock"))

    las_files = {p.name: p for p in sorted((SHARED).glob("*/*.laz"))}
    # Decoded in a child: lazrs's thread pool, once started here, would hang every fork.
    made = isolated(lambda: _las_subsets(seeds), seconds=600)
    if made.kind != "accepted":
        raise RuntimeError(f"could not cut the LAS/LAZ seeds: {made.error}: {made.message}")
    las_files |= {p.name: p for p in sorted(seeds.glob("*-cut*.la[sz]"))}
    env.las = {name: las_seed(name, p.read_bytes()) for name, p in las_files.items()}
    for name, p in _raster_seeds(seeds).items():
        if p.suffix == ".tif":
            env.rasters[name] = tiff_seed(name, p)
        else:
            env.rasters[name] = plain_seed(name, p.read_bytes())
    env.watched = sorted(p for p in SHARED.rglob("*") if p.is_file())
    env.watched += sorted((REPO / "scenes").glob("*.toml")) + sorted((REPO / "sweeps").glob("*"))
    env.watched += sorted(p for p in decoy.rglob("*") if p.is_file())
    write_potsdam_layout(env.potsdam, [PotsdamTile((2, 10)), PotsdamTile((2, 11))], seed=0)
    # The inputs the command line reads in place: an import must never change them.
    env.watched += sorted(p for p in env.potsdam.rglob("*") if p.is_file())
    env.watched += sorted(p for p in seeds.rglob("*") if p.is_file())
    return env


MISSION_ROW = {
    "mission": 0, "planner": "frontier", "strategy": "semi", "seed": 0, "human_images": 3,
    "human_pixels": 1200, "pseudo_pixels": 5000, "train_images": 10, "train_steps": 40,
    "miou": 0.5, "accuracy": 0.8, "ece": 0.05, "flight_time_s": 85.0, "human_clicks": 0,
    "human_seconds": 2880.0, "wall_time_s": 10.0, "train_time_s": 5.0,
}  # fmt: skip
"""The metrics of a finished mission, for a run folder that ``semial report`` can read."""


def _started_run(folder: Path, finished: bool = False) -> None:
    """A run folder as a campaign leaves it when stopped before its first mission (or,
    ``finished``, after one, with its metrics but none of its maps and checkpoints)."""
    from semial.campaign import campaign_preset
    from semial.campaign.run_folder import RunFolder

    with RunFolder.open(folder, campaign_preset("smoke"), resume=False, force=False) as run:
        if finished:
            run.commit_mission(MISSION_ROW)


def digests(paths: list[Path]) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for p in paths:
        try:
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        except OSError:
            out[str(p)] = None
    return out


# --- product steps shared by targets ----------------------------------------------------------
def after_config(cfg: Any) -> None:
    """What ``run_campaign`` and ``RunFolder.open`` check and do with a config before any
    work: the scenes exist, the (``auto``) device, threads and precision resolve, and
    config.toml reads back as the same config."""
    from semial.campaign import CampaignConfig
    from semial.campaign.config import resolve_threads
    from semial.model.device import resolve_device, resolve_precision
    from sim3d.recipes import check_scene

    for spec in (cfg.scene, cfg.pretrain.scene, cfg.evaluation.scene):
        if spec is not None:
            check_scene(spec)
    device = resolve_device("auto")
    cfg = dataclasses.replace(
        cfg,
        threads=resolve_threads(cfg.threads),
        precision=resolve_precision(cfg.precision, device),
    )
    back = CampaignConfig.from_dict(tomllib.loads(tomli_w.dumps(cfg.to_dict())))
    if back.to_dict() != cfg.to_dict():
        raise AssertionError("config.toml does not read back as the same config")


def text_ops_strategy() -> st.SearchStrategy:
    """Line-level edits of a TOML text (the kind a hand edit makes) and byte edits."""
    line_op = st.tuples(
        st.sampled_from(["value", "raw", "drop", "dup", "key", "comment", "header"]),
        st.integers(0, 500),
        VALUE.map(toml_text),
        st.text(max_size=12),
    )
    byte_op = BYTE_OP.map(lambda op: ("bytes", op))
    return st.lists(weighted((3, line_op), (1, byte_op)), max_size=4)


def apply_text_ops(text: str, ops: list[tuple]) -> tuple[bytes, list[str]]:
    lines = text.splitlines()
    done = []
    data: bytes | None = None
    for op in ops:
        if op[0] == "bytes":
            raw = data if data is not None else "\n".join(lines).encode()
            seed = plain_seed("text", raw, header=min(len(raw), 200))
            data, what = mutate(seed, [op[1]])
            done += what
            continue
        kind, at, value, word = op
        if data is not None or not lines:
            continue  # line edits only before byte edits
        i = at % len(lines)
        line = lines[i]
        key, sep, _ = line.partition("=")
        if kind == "value" and sep:
            lines[i] = f"{key}= {value}"
        elif kind == "raw" and sep:
            lines[i] = f"{key}= {word}"
        elif kind == "drop":
            del lines[i]
        elif kind == "dup":
            lines.insert(i, line)
        elif kind == "key" and sep:
            lines[i] = f"{json.dumps(word)} ={line.partition('=')[2]}"
        elif kind == "comment":
            lines[i] = "# " + line
        elif kind == "header":
            lines.insert(i, f"[{json.dumps(word) if word else ''}]")
        else:
            continue
        done.append(f"{kind} line {i}: {lines[i] if i < len(lines) else ''!r}"[:120])
    if data is None:
        data = ("\n".join(lines) + "\n").encode()
    return data, done


# --- target: --set ----------------------------------------------------------------------------
def sane_near(v: Any) -> st.SearchStrategy:
    """A value a user would likely give for a setting of value ``v`` (mostly allowed)."""
    if isinstance(v, bool):
        return st.booleans()
    if isinstance(v, int):
        return st.sampled_from(sorted({v, v + 1, max(v - 1, 0), 2 * v}))
    if isinstance(v, float):
        return st.sampled_from([v, v * 1.5, v * 0.5])
    return st.just(v)


def set_items(plausible_only: bool = False) -> st.SearchStrategy:
    """``KEY=VALUE`` items: real keys with near values, typos, odd keys, odd text; with
    ``plausible_only`` real keys with values a user would likely give."""
    from semial.campaign import CampaignConfig, campaign_preset
    from semial.planning import PLANNERS

    smoke = sorted(leaves(campaign_preset("smoke").to_dict()).items())
    if plausible_only:
        sane = st.sampled_from(smoke).flatmap(
            lambda kv: st.tuples(st.just(kv[0]), sane_near(kv[1]))
        )
        return sane.map(lambda kv: f"{kv[0]}={toml_text(kv[1])}")

    real = sorted(
        set(config_keys(CampaignConfig))
        | {k for cls in PLANNERS.values() for k in config_keys(cls, "planner_options.")}
    )
    real_key = st.sampled_from(real)
    typo = st.builds(
        misspell,
        real_key,
        st.integers(0, 40),
        st.sampled_from(["drop", "double", "swap", "upper", "space", "dash", "dot", "lead"]),
    )
    key = weighted(
        (2, real_key), (1, typo), (1, KEY_TEXT), (1, st.tuples(real_key, KEY_TEXT).map(".".join))
    )
    plausible = st.sampled_from(smoke).flatmap(lambda kv: st.tuples(st.just(kv[0]), near(kv[1])))
    scene = st.tuples(
        st.sampled_from(["scene", "pretrain.scene", "evaluation.scene"]),
        near("smoke") | st.sampled_from(["/", "..", "~", "/etc", "a\x00b", "scenes/smoke.toml"]),
    )
    return weighted(
        (3, plausible.map(lambda kv: f"{kv[0]}={toml_text(kv[1])}")),
        (1, scene.map(lambda kv: f"{kv[0]}={toml_text(kv[1])}")),
        (2, st.tuples(key, VALUE).map(lambda kv: f"{kv[0]}={toml_text(kv[1])}")),
        (1, st.tuples(key, st.text(max_size=30)).map(lambda kv: f"{kv[0]}={kv[1]}")),
        (1, st.text(max_size=20)),  # maybe no "=" at all
    )


def target_set(env: Env) -> tuple[dict, Callable[..., None]]:
    from semial.campaign import campaign_preset, with_overrides
    from semial.campaign.config import merge_overrides
    from semial.cli.common import parse_sets

    def body(preset: Any, sane: list[str], odd: list[str], n_odd: int, at: int) -> None:
        items = list(sane)
        for item in odd[:n_odd]:  # odd items among the sane ones
            items.insert(at % (len(items) + 1), item)

        def run() -> None:
            overrides = merge_overrides({}, parse_sets(items))
            cfg = with_overrides(campaign_preset(preset or "quick"), overrides)
            after_config(cfg)

        record("set", in_process(run), f"preset={preset!r} --set {items!r}")

    presets = ["smoke", "quick", "study", "paper"]
    preset = weighted((8, st.sampled_from(presets)), (1, st.none()), (1, KEY_TEXT))
    strategies = {
        "preset": preset,
        "sane": st.lists(set_items(plausible_only=True), max_size=4),
        "odd": st.lists(set_items(), max_size=2),
        "n_odd": st.integers(0, 2),
        "at": st.integers(0, 5),
    }
    return strategies, body


# --- target: config.toml ----------------------------------------------------------------------
def target_config(env: Env) -> tuple[dict, Callable[..., None]]:
    from semial.campaign import campaign_preset, with_overrides
    from semial.campaign.run_folder import RunFolder
    from semial.config_io import load_toml

    base = campaign_preset("smoke").to_dict()
    keys = sorted(leaves(base))
    edit = st.tuples(
        st.sampled_from(["set", "set", "drop", "add", "table"]),
        st.sampled_from(keys),
        VALUE,
        KEY_TEXT,
    ).flatmap(
        lambda e: st.tuples(
            st.just(e[0]), st.just(e[1]), near(leaves(base)[e[1]]) | st.just(e[2]), st.just(e[3])
        )
    )
    folder = env.root / "config-toml"
    folder.mkdir()

    def body(mode: str, preset: str, faults: set, edits: list[tuple], ops: list[tuple]) -> None:
        data = copy.deepcopy(base)
        edits = edits if "edits" in faults else []
        ops = ops if "text" in faults else []
        for kind, dotted, value, word in edits:
            *parents, last = dotted.split(".")
            node = data
            for p in parents:
                node = node.setdefault(p, {}) if isinstance(node.get(p), dict) else node
            if kind == "set":
                node[last] = value
            elif kind == "drop":
                node.pop(last, None)
            elif kind == "add":
                node[word or "x"] = value
            else:
                node[last] = {word or "x": value}
        try:
            text = tomli_w.dumps(data)
        except (TypeError, ValueError):
            text = tomli_w.dumps(base)
        raw, done = apply_text_ops(text, ops)
        run_dir = folder / "run"
        run_dir.mkdir(exist_ok=True)
        path = run_dir / "config.toml"
        path.write_bytes(raw)

        def run() -> None:
            if mode == "config":
                after_config(with_overrides(campaign_preset(preset), load_toml(path)))
            else:
                after_config(RunFolder.stored_config(run_dir))

        desc = f"mode={mode} preset={preset} edits={edits!r} text-ops={done!r}"
        record("config-toml", in_process(run), desc, (path,))

    strategies = {
        "mode": st.sampled_from(["config", "stored"]),
        "preset": st.sampled_from(["smoke", "quick", "study", "paper"]),
        "faults": st.sets(st.sampled_from(["edits", "text"])),
        "edits": st.lists(edit, min_size=1, max_size=3),
        "ops": text_ops_strategy(),
    }
    return strategies, body


# --- target: sweep spec -----------------------------------------------------------------------
def target_sweep(env: Env) -> tuple[dict, Callable[..., None]]:
    from semial.campaign import CampaignConfig
    from semial.config_io import load_toml
    from semial.sweep import load_spec, parse_spec

    cfg_keys = sorted(config_keys(CampaignConfig))
    top = ["preset", "cpus_per_trial", "gpus_per_trial", "set", "grid", "variants"]
    cfg_key = st.sampled_from(cfg_keys) | KEY_TEXT
    grid_values = st.one_of(
        st.lists(SCALAR, max_size=3),
        st.lists(st.sampled_from(WORDS), min_size=1, max_size=3, unique=True),
        st.lists(st.integers(0, 3), min_size=1, max_size=3),
        SCALAR,
        st.dictionaries(KEY_TEXT, st.lists(SCALAR, max_size=2), max_size=2),
    )
    name = st.one_of(
        st.sampled_from(["a", "b", "lawnmower", "x.y", "-x", ".hidden", "../up", "a/b", ""]),
        KEY_TEXT,
        SCALAR,
    )
    variant = st.one_of(
        st.dictionaries(cfg_key, SCALAR, max_size=2).flatmap(
            lambda d: st.one_of(st.just(d), name.map(lambda n: {**d, "name": n}))
        ),
        SCALAR,
    )
    edit = st.one_of(
        st.tuples(st.just("drop"), st.sampled_from(top)),
        st.tuples(st.just("rename"), st.sampled_from(top), KEY_TEXT),
        st.tuples(st.just("top"), st.sampled_from(top) | KEY_TEXT, VALUE),
        st.tuples(st.just("set"), cfg_key, VALUE),
        st.tuples(st.just("grid"), cfg_key, grid_values),
        st.tuples(st.just("ungrid"), st.sampled_from(["planner", "seed"])),
        st.tuples(st.just("variants"), st.lists(variant, max_size=3)),
        st.tuples(st.just("cpus"), st.sampled_from([0, -1, 1.5, True, "2", 2**70, 1, 4])),
        st.tuples(st.just("gpus"), st.sampled_from([*SPECIAL_FLOATS, 65, 0.5, "1", True])),
    )
    folder = env.root / "sweep-toml"
    folder.mkdir()

    def apply(data: dict, e: tuple) -> None:
        kind = e[0]
        if kind == "drop":
            data.pop(e[1], None)
        elif kind == "rename" and e[1] in data:
            data[e[2]] = data.pop(e[1])
        elif kind == "top":
            data[e[1]] = e[2]
        elif kind in ("set", "grid"):
            table = data.setdefault(kind, {})
            if isinstance(table, dict):
                table[e[1]] = e[2]
        elif kind == "ungrid" and isinstance(data.get("grid"), dict):
            data["grid"].pop(e[1], None)
        elif kind == "variants":
            data["variants"] = e[1]
        elif kind == "cpus":
            data["cpus_per_trial"] = e[1]
        elif kind == "gpus":
            data["gpus_per_trial"] = e[1]

    def body(
        mode: str, faults: set, edits: list[tuple], ops: list[tuple], device: str | None
    ) -> None:
        edits = edits if "edits" in faults else []
        ops = ops if "text" in faults else []
        data = copy.deepcopy(SMALL_SPEC)
        for e in edits:
            apply(data, e)
        path = folder / "spec.toml"
        desc = f"mode={mode} device={device!r} edits={edits!r}"
        if mode == "data":

            def run() -> None:
                parse_spec(data)

        else:
            try:
                text = tomli_w.dumps(data)
            except (TypeError, ValueError):
                text = tomli_w.dumps(SMALL_SPEC)
            raw, done = apply_text_ops(text, ops)
            path.write_bytes(raw)
            desc += f" text-ops={done!r}"

            def run() -> None:
                if mode == "load_spec":
                    load_spec(path)
                    return
                spec = load_toml(path)  # as ``semial sweep`` reads it
                if device is not None:
                    spec["device"] = device
                parse_spec(spec, f"sweep spec {path}")

        record("sweep-toml", in_process(run), desc, (path,) if mode != "data" else ())

    strategies = {
        "mode": st.sampled_from(["data", "cli", "cli", "load_spec"]),
        "faults": st.sets(st.sampled_from(["edits", "text"])),
        "edits": st.lists(edit, min_size=1, max_size=4),
        "ops": text_ops_strategy(),
        "device": st.none() | st.sampled_from(["cpu", "auto", "cuda", "tpu", ""]),
    }
    return strategies, body


# --- target: recipes --------------------------------------------------------------------------
TOWN_KEYS = ["size_m", "gsd", "seed", "style", "district_mix", "construction_sites"]
TOWN_KEYS += ["terrain_amplitude_m", "name"]


def target_recipe(env: Env) -> tuple[dict, Callable[..., None]]:
    from sim3d.recipes import build_recipe, check_scene, load_recipe

    recipes = {p.name: p.read_text() for p in sorted((REPO / "scenes").glob("*.toml"))}
    town_value = st.one_of(
        st.sampled_from([100, 120, 1000, 99, 1001, 0.05, 0.04, 1.0, 1.01, 0, -1, 2**70]),
        st.sampled_from([[0.35, 0.4, 0.1, 0.15], [0, 0, 0, 0], [1, 0, 0, 0], [1e308] * 4]),
        st.sampled_from([[-1, 1, 1, 1], [1, 2, 3], ["a", "b", "c", "d"], [[1], 2, 3, 4]]),
        st.sampled_from(["source", "target", "winter", "summer"]),
        st.integers(0, 5),
        VALUE,
    )
    edit = st.one_of(
        st.tuples(st.just("town"), st.sampled_from(TOWN_KEYS) | KEY_TEXT, town_value),
        st.tuples(st.just("untown"), st.sampled_from(TOWN_KEYS), st.none()),
        st.tuples(st.just("townvalue"), st.none(), VALUE),
        st.tuples(st.just("droptown"), st.none(), st.none()),
        st.tuples(st.just("top"), st.sampled_from(["name", "description"]) | KEY_TEXT, VALUE),
    )
    names = st.sampled_from(["r.toml", "a b.toml", "été.toml", "x.TOML", "r.toml.bak", "noext"])
    names = names | st.just("n" * 245 + ".toml")  # near the 255-byte limit
    spec_text = st.one_of(
        st.sampled_from(sorted(p.removesuffix(".toml") for p in recipes)),
        st.sampled_from(WORDS),
        st.sampled_from(["a\x00b", "scenes/smoke.toml", "../scenes/smoke", "/etc", "/etc/passwd"]),
        KEY_TEXT,
        LONG_TEXT,
        st.text(max_size=20),
    )
    folder = env.root / "recipes"
    folder.mkdir()

    def body(
        faults: set[str],
        base: str,
        small: dict,
        edits: list[tuple],
        ops: list[tuple],
        name: str,
        spec: str | None,
        build: bool,
    ) -> None:
        if spec is not None:  # a recipe name or path as a user types it
            record("recipe", in_process(lambda: check_scene(spec)), f"check_scene({spec!r})")
            return
        data = tomllib.loads(recipes[base])
        if build:  # a town small enough to build in a second
            data["town"].update(small)
        name = name if "name" in faults else "r.toml"
        for kind, key, value in edits if "edits" in faults else []:
            town = data.get("town")
            if kind == "town" and isinstance(town, dict):
                town[key] = value
            elif kind == "untown" and isinstance(town, dict):
                town.pop(key, None)
            elif kind == "townvalue":
                data["town"] = value
            elif kind == "droptown":
                data.pop("town", None)
            elif kind == "top":
                data[key] = value
        try:
            text = tomli_w.dumps(data)
        except (TypeError, ValueError):
            text = recipes[base]
        raw, done = apply_text_ops(text, ops if "text" in faults else [])
        for old in folder.iterdir():
            old.unlink()
        path = folder / name
        path.write_bytes(raw)
        out = env.root / "recipe-scene"
        shutil.rmtree(out, ignore_errors=True)

        def run() -> None:
            recipe = load_recipe(str(path))  # as a config names it: a string
            check_scene(str(path))
            town = recipe["town"]
            size, gsd = town.get("size_m", 300.0), town.get("gsd", 0.15)
            numbers = all(isinstance(v, int | float) for v in (size, gsd))
            if build and numbers and gsd > 0 and size / gsd <= 250:  # a second or less
                build_recipe(recipe).save(out)

        desc = f"{base} town={data.get('town')!r} text-ops={done!r} file={name!r} build={build}"
        outcome = isolated(run) if build else in_process(run)
        record("recipe", outcome, desc, (path,))

    small = st.fixed_dictionaries(
        {"size_m": st.sampled_from([100, 120, 150.0]), "gsd": st.sampled_from([0.6, 0.8, 1.0])}
    )
    strategies = {
        "faults": st.sets(st.sampled_from(["edits", "edits", "text", "name"]), max_size=2),
        "base": st.sampled_from(sorted(recipes)),
        "small": small,
        "edits": st.lists(edit, min_size=1, max_size=3),
        "ops": text_ops_strategy(),
        "name": names,
        "spec": weighted((4, st.none()), (1, spec_text)),
        "build": st.booleans(),
    }
    return strategies, body


# --- target: LAS/LAZ --------------------------------------------------------------------------
OPTION_FLOAT = st.sampled_from(SPECIAL_FLOATS) | st.floats()


POINTCLOUD_FAULTS = ("bytes", "bytes", "bytes", "suffix", "gsd", "bounds", "rgb", "options")
"""What a LAS/LAZ example may get wrong; each picks none, one or two (bytes most often)."""


def target_pointcloud(env: Env) -> tuple[dict, Callable[..., None]]:
    from semial.cli.scene_import import _save
    from sim3d.importers import PointCloudConfig

    cuts = sorted(n for n in env.las if "-cut" in n)
    full = sorted(n for n in env.las if "-cut" not in n)
    # Whole files are slow to read and rasterise (~0.5 s): one file in thirteen.
    source = weighted((12, st.sampled_from(cuts)), (1, st.sampled_from(full)))
    one = st.tuples(source, BYTE_OPS, st.sampled_from(["swap", "txt", "upper", "none"]))
    sane_gsd = st.sampled_from([None, 1.0, 2.0, 5.0, 0.5]) | st.floats(0.5, 10.0)
    odd_gsd = st.sampled_from([0.0, -1.0, math.nan, math.inf, 1e308, 5e-324, 1e-3, 0.01])
    odd_bounds = st.one_of(
        st.tuples(*[OPTION_FLOAT] * 4),
        st.tuples(*[st.floats(-50.0, 50.0)] * 4),  # relative to the cloud's centre
    )
    rgb = st.sampled_from(["ref-img.tif", "crop.tif", "crop.png", "dsm.npy", "missing"])
    options = st.fixed_dictionaries(
        {},
        optional={
            "fill_radius_px": st.sampled_from([0, 1, 5, -1, 10**6, 2**70]),
            "style": st.sampled_from(["source", "target", "winter", "summer", ""]),
            "seed": st.sampled_from([0, 1, -1, 2**64, 2**70]) | st.integers(),
            "name": st.sampled_from(["pc", "", "a/b", "..", "n" * 300]) | st.text(max_size=10),
        },
    )
    folder = env.root / "pointcloud"
    folder.mkdir()

    def body(
        faults: set[str],
        files: list[tuple],
        gsd: tuple,
        bounds: tuple,
        rgb: tuple,
        options: dict,
    ) -> None:
        shutil.rmtree(folder)
        folder.mkdir()
        paths, desc = [], []
        for i, (name, ops, suffix) in enumerate(files if "bytes" in faults else files[:1]):
            seed = env.las[name]
            data, done = mutate(seed, ops) if "bytes" in faults else (seed.data, [])
            ext = Path(name).suffix
            if "suffix" in faults:
                ext = {"swap": ".laz" if ext == ".las" else ".las", "txt": ".txt"}.get(suffix, "")
                ext = ext.upper() if suffix == "upper" else ext
            path = folder / f"cloud{i}{ext}"
            path.write_bytes(data)
            paths.append(path)
            desc.append(f"{name} as {path.name}: {done}")
        ortho = None
        if "rgb" in faults:
            name, ops = rgb
            ortho = folder / f"ortho{Path(name).suffix}"
            if name != "missing":
                data, done = mutate(env.rasters[name], ops) if ops else (None, [])
                ortho.write_bytes(data if data is not None else env.rasters[name].data)
                desc.append(f"rgb {name}: {done}")
        cell = gsd[1] if "gsd" in faults else gsd[0]
        box = bounds if "bounds" in faults else None
        if box is not None and all(abs(b) <= 50 for b in box if math.isfinite(b)):
            # Small numbers are relative to the first cloud's centre: boxes that cut it.
            max_x, min_x, max_y, min_y = struct.unpack_from("<4d", env.las[files[0][0]].data, 179)
            cx, cy = (max_x + min_x) / 2, (max_y + min_y) / 2
            box = (cx + box[0], cy + box[1], cx + box[2], cy + box[3])
        given = options if "options" in faults else {}
        out = folder / "scene"

        def run() -> None:  # as ``semial scene import pointcloud`` does
            cfg = PointCloudConfig(paths=tuple(paths), gsd=cell, rgb=ortho, bounds=box, **given)
            _save(cfg.build(), out, force=False)

        text = (
            f"faults={sorted(faults)} files={desc!r} gsd={cell!r} bounds={box!r} "
            f"rgb={ortho.name if ortho else None!r} options={given!r}"
        )
        record("pointcloud", isolated(run), text, (*paths, *([ortho] if ortho else [])))

    strategies = {
        "faults": st.sets(st.sampled_from(POINTCLOUD_FAULTS), max_size=2),
        "files": st.lists(one, min_size=1, max_size=2),
        "gsd": st.tuples(sane_gsd, odd_gsd),
        "bounds": odd_bounds,
        "rgb": st.tuples(rgb, st.lists(BYTE_OP, max_size=2)),
        "options": options,
    }
    return strategies, body


# --- target: GeoTIFF and rasters --------------------------------------------------------------
def target_geotiff(env: Env) -> tuple[dict, Callable[..., None]]:
    from semial.cli.scene_import import _save
    from sim3d.importers import RastersConfig, read_raster

    names = sorted(env.rasters)
    rgb_names = [n for n in names if not n.startswith(("dsm", "labels"))]
    dsm_names = [n for n in names if n.startswith("dsm")] + ["crop.tif"]
    folder = env.root / "geotiff"
    folder.mkdir()

    def write(name: str, ops: list[tuple], suffix: str, stem: str) -> tuple[Path, list[str]]:
        seed = env.rasters[name]
        data, done = mutate(seed, ops) if ops else (seed.data, [])
        ext = Path(name).suffix if suffix == "keep" else suffix
        path = folder / f"{stem}{ext}"
        path.write_bytes(data)
        return path, done

    def body(
        mode: str,
        faults: set[str],
        rgb: tuple,
        dsm: tuple,
        labels: tuple | None,
        gsd: float | None,
        nodata: float | None,
    ) -> None:
        shutil.rmtree(folder)
        folder.mkdir()
        if mode == "read":
            rgb_path, rgb_done = write(*rgb, "rgb")
            desc = f"read_raster {rgb[0]} as {rgb_path.name}: {rgb_done}"
            record("geotiff", isolated(lambda: read_raster(rgb_path)), desc, (rgb_path,))
            return
        # An import: the faults this example picked, the rest as a user would give them.
        name, ops, suffix = rgb
        if "rgb" not in faults:
            name, ops, suffix = name if name.startswith("crop") else "crop.tif", [], "keep"
        rgb_path, rgb_done = write(name, ops, suffix, "rgb")
        dsm_path, dsm_done = write(dsm[0], dsm[1] if "dsm" in faults else [], "keep", "dsm")
        files = [rgb_path, dsm_path]
        desc = f"faults={sorted(faults)} rasters rgb {name}: {rgb_done} dsm {dsm[0]}: {dsm_done}"
        labels_path = None
        if labels is not None:
            label, ops, suffix = labels if "labels" in faults else ("labels.tif", [], "keep")
            labels_path, done = write(label, ops, suffix, "labels")
            files.append(labels_path)
            desc += f" labels {label}: {done}"
        gsd = gsd if "gsd" in faults else None
        given = {"dsm_nodata": nodata} if "nodata" in faults else {}
        desc += f" gsd={gsd!r} options={given!r}"
        out = folder / "scene"

        def run() -> None:  # as ``semial scene import rasters`` does
            cfg = RastersConfig(rgb=rgb_path, dsm=dsm_path, labels=labels_path, gsd=gsd, **given)
            _save(cfg.build(), out, force=False)

        record("geotiff", isolated(run), desc, tuple(files))

    suffix = st.sampled_from(["keep"] * 8 + [".png", ".npy", ".TIF", ".jpg"])
    ops = st.lists(BYTE_OP, min_size=1, max_size=4)
    faults = ("rgb", "rgb", "dsm", "dsm", "labels", "gsd", "nodata")
    strategies = {
        "mode": st.sampled_from(["read", "read", "rasters"]),
        "faults": st.sets(st.sampled_from(faults), max_size=2),
        "rgb": st.tuples(st.sampled_from(rgb_names), BYTE_OPS, suffix),
        "dsm": st.tuples(st.sampled_from(dsm_names), ops),
        "labels": st.none() | st.tuples(st.sampled_from(["labels.tif", "crop.tif"]), ops, suffix),
        "gsd": st.sampled_from([0.5, 1.0, 0.0, -1.0, math.nan, math.inf, 1e-9, 1e300]),
        "nodata": st.sampled_from([-9999.0, 0.0, math.nan, math.inf, -math.inf, 400.0]),
    }
    return strategies, body


# --- target: Potsdam layout -------------------------------------------------------------------
@dataclass(frozen=True)
class PotsdamTile:
    rc: tuple[int, int]
    h: int = 8
    w: int = 10
    bands: int = 3
    rgb_dtype: str = "uint8"
    labels: str = "table"
    dsm: str = "float32"
    ndsm: str = "jpg"
    geo: tuple[float, float, float] | None = None
    """(gsd, x0, y0) GeoTIFF tags of the RGB tile, or None."""


def write_potsdam_layout(root: Path, tiles: list[PotsdamTile], seed: int) -> list[Path]:
    """The benchmark's folders and file names (see ``sim3d.importers.potsdam``)."""
    import cv2
    import tifffile

    from sim3d.classes import POTSDAM

    rng = np.random.default_rng(seed)
    dirs = ["2_Ortho_RGB", "5_Labels_all", "1_DSM", "1_DSM_normalisation"]
    for sub in dirs:
        (root / sub).mkdir(parents=True, exist_ok=True)
    colours = np.asarray(POTSDAM.colours, np.uint8)
    written = []
    for t in tiles:
        r, c = t.rc
        shape = (t.h, t.w)
        rgb = rng.integers(0, 256, (*shape, t.bands)).astype(t.rgb_dtype)
        tags = [] if t.geo is None else _geotags(t.geo[1], t.geo[2], t.geo[0])[:2]
        rgb_path = root / dirs[0] / f"top_potsdam_{r}_{c}_RGB.tif"
        tifffile.imwrite(rgb_path, rgb[..., 0] if t.bands == 1 else rgb, extratags=tags)
        ids = rng.integers(0, len(colours), shape)
        if t.labels == "table":
            lab = colours[ids]
            lab[0, 0] = 0  # boundary
        elif t.labels == "noise":
            lab = rng.integers(0, 256, (*shape, 3)).astype(np.uint8)
        elif t.labels == "ids":
            lab = ids.astype(np.uint8)
        elif t.labels == "rgba":
            lab = np.concatenate([colours[ids], np.full((*shape, 1), 255, np.uint8)], axis=-1)
        else:  # other-size
            lab = colours[rng.integers(0, len(colours), (t.h + 1, t.w))]
        lab_path = root / dirs[1] / f"top_potsdam_{r}_{c}_label.tif"
        tifffile.imwrite(lab_path, lab)
        written += [rgb_path, lab_path]
        if t.dsm != "missing":
            dsm = (30.0 + rng.normal(0, 2, shape)).astype(np.float32)
            if t.dsm == "float64-nan":
                dsm = dsm.astype(np.float64)
                dsm[0, :] = np.nan
            elif t.dsm == "uint8":
                dsm = dsm.astype(np.uint8)
            elif t.dsm == "inf":
                dsm[0, 0] = np.inf
            elif t.dsm == "other-size":
                dsm = np.resize(dsm, (t.h * 2, t.w * 2))
            path = root / dirs[2] / f"dsm_potsdam_{r:02d}_{c:02d}.tif"
            tifffile.imwrite(path, dsm)
            written.append(path)
        if t.ndsm != "none":
            nshape = (t.h * 2, t.w + 1) if t.ndsm == "other-size" else shape
            grey = rng.integers(0, 256, nshape).astype(np.uint8)
            if t.ndsm == "colour":
                grey = np.stack([grey] * 3, axis=-1)
            path = root / dirs[3] / f"dsm_potsdam_{r:02d}_{c:02d}_normalized_lastools.jpg"
            cv2.imwrite(str(path), grey)
            written.append(path)
    return written


POTSDAM_FAULTS = ("size", "bands", "dtype", "labels", "dsm", "ndsm", "geo", "files", "text")
POTSDAM_FAULTS += ("options",)
"""What a Potsdam example may get wrong; each example picks none, one or two of them."""


def target_potsdam(env: Env) -> tuple[dict, Callable[..., None]]:
    from semial.cli.scene_import import _save
    from sim3d.importers import PotsdamConfig, parse_tiles

    odd_geo = st.tuples(
        st.sampled_from([0.05, 0.05, 0.1, 0.0, -0.05, math.nan, math.inf, 1e-300]),
        st.sampled_from([0.0, 0.25, 0.5, 1e6, -1e6, 1e300, math.nan, math.inf, 0.013]),
        st.sampled_from([0.0, 0.4, 1e6, 1e300, -math.inf, math.nan, 0.017]),
    )
    odd = st.fixed_dictionaries(  # a tile's faults, used where the example picks them
        {
            "size": st.tuples(st.integers(1, 2), st.integers(1, 40)),
            "bands": st.sampled_from([1, 2, 4, 5]),
            "dtype": st.sampled_from(["uint16", "float32", "float64", "int8", "bool"]),
            "labels": st.sampled_from(["noise", "ids", "rgba", "other-size"]),
            "dsm": st.sampled_from(["float64-nan", "uint8", "inf", "other-size", "missing"]),
            "ndsm": st.sampled_from(["none", "other-size", "colour"]),
            "geo": odd_geo,
        }
    )
    tile = st.tuples(
        st.tuples(st.integers(2, 4), st.integers(10, 12)), st.sampled_from([None, "grid"]), odd
    )
    file_op = st.tuples(
        st.sampled_from(["bytes", "bytes", "bytes", "delete", "empty", "folder", "swap"]),
        st.integers(0, 100),
        st.integers(0, 100),
        BYTE_OPS,
    )
    sane_options = st.fixed_dictionaries(
        {},
        optional={
            "heights": st.sampled_from(["auto", "dsm", "ndsm"]),
            "ndsm_scale_m": st.sampled_from([0.1, 0.2]),
            "downscale": st.sampled_from([1, 2]),
            "colour_tolerance": st.sampled_from([0, 5]),
        },
    )
    odd_options = st.fixed_dictionaries(
        {},
        optional={
            "heights": st.sampled_from(["DSM", "", "nDSM", " dsm"]),
            "ndsm_scale_m": st.sampled_from([0.0, -0.1, math.nan, math.inf, 1e308, 5e-324]),
            "downscale": st.sampled_from([0, -1, 3, 7, 100, 2**70]),
            "labels_dir": st.sampled_from(["2_Ortho_RGB", "..", "", "/", "x", "1_DSM"]),
            "colour_tolerance": st.sampled_from([1, 10, 255, 256, -1, 2**40]),
            "gsd": st.sampled_from([0.0, -1.0, math.nan, 1e-300, 1e300]),
            "name": st.sampled_from(["", "a/b", "..", "n" * 300]),
        },
    )
    odd_text = st.one_of(
        st.sampled_from(["2_10,2_10", "", ",", "2-10", "2_10,", " 2_10 , 2_11 ", "02_010"]),
        st.sampled_from(["99_99", "2_99999999999999999999", "2_10;2_11", "٢_١٠", "2_1O"]),
        st.text(max_size=12),
    )
    folder = env.root / "potsdam"

    def body(
        faults: set[str],
        size: tuple[int, int],
        tiles: list[tuple],
        ops: list[tuple],
        text: str,
        sane: dict,
        options: dict,
        seed: int,
    ) -> None:
        shutil.rmtree(folder, ignore_errors=True)
        unique = {rc: rest for rc, *rest in tiles}
        chosen = []
        for (r, c), (geo, bad) in unique.items():
            t = PotsdamTile((r, c), *size)  # tiles without georeference share one size
            if "size" in faults:
                t = dataclasses.replace(t, h=bad["size"][0], w=bad["size"][1])
            if "bands" in faults:
                t = dataclasses.replace(t, bands=bad["bands"])
            if "dtype" in faults:
                t = dataclasses.replace(t, rgb_dtype=bad["dtype"])
            for key in ("labels", "dsm", "ndsm"):
                if key in faults:
                    t = dataclasses.replace(t, **{key: bad[key]})
            if "geo" in faults:
                geo = bad["geo"]
            elif geo == "grid":  # adjacent tiles, as the benchmark's are
                geo = (0.05, 1000.0 + c * t.w * 0.05, 2000.0 - r * t.h * 0.05)
            chosen.append(dataclasses.replace(t, geo=geo))
        written = write_potsdam_layout(folder, chosen, seed)
        done = []
        for kind, i, j, byte_ops in ops if "files" in faults else []:
            path = written[i % len(written)]
            if not path.is_file():
                continue
            if kind == "bytes":
                seed_file = plain_seed(path.name, path.read_bytes(), header=256)
                if path.suffix == ".tif":
                    with contextlib.suppress(Exception):
                        seed_file = tiff_seed(path.name, path)
                data, what = mutate(seed_file, byte_ops)
                path.write_bytes(data)
            elif kind == "delete":
                path.unlink()
                what = ["deleted"]
            elif kind == "empty":
                path.write_bytes(b"")
                what = ["emptied"]
            elif kind == "folder":
                path.unlink()
                path.mkdir()
                what = ["replaced by a folder"]
            else:
                other = written[j % len(written)]
                if other.is_file() and other != path:  # a file replaced by itself: as it was
                    shutil.copy(other, path)
                what = [f"replaced by {other.name}"]
            done.append(f"{path.relative_to(folder)}: {what}")
        tiles_arg = text if "text" in faults else ",".join(f"{r}_{c}" for r, c in unique)
        given = {**sane, **options} if "options" in faults else sane
        if given.get("heights") == "dsm" and any(t.dsm == "missing" for t in chosen):
            given = {**given, "heights": "ndsm"}  # a sane choice of a sane user
        out = env.root / "potsdam-scene"
        shutil.rmtree(out, ignore_errors=True)

        def run() -> None:  # as ``semial scene import potsdam`` does
            cfg = PotsdamConfig(folder=folder, tiles=parse_tiles(tiles_arg), **given)
            _save(cfg.build(), out, force=False)

        desc = (
            f"faults={sorted(faults)} tiles={chosen!r} --tiles {tiles_arg!r} options={given!r} "
            f"files={done!r}"
        )
        record("potsdam", isolated(run), desc, tuple(p for p in written if p.is_file()))

    strategies = {
        "faults": st.sets(st.sampled_from(POTSDAM_FAULTS), max_size=2),
        "size": st.tuples(st.integers(4, 12), st.integers(4, 14)),
        "tiles": st.lists(tile, min_size=1, max_size=3),
        "ops": st.lists(file_op, min_size=1, max_size=2),
        "text": odd_text,
        "sane": sane_options,
        "options": odd_options,
        "seed": st.integers(0, 2**16),
    }
    return strategies, body


# --- target: the command line -----------------------------------------------------------------
@dataclass(frozen=True)
class FileArg:
    """A file the example writes before it runs (a --config, a sweep spec...)."""

    name: str
    data: bytes

    def path(self, folder: Path) -> str:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / self.name
        path.write_bytes(self.data)
        return str(path)


@dataclass(frozen=True)
class NewPath:
    """A path in the sandbox that no example used before."""

    suffix: str


@dataclass(frozen=True)
class CopyArg:
    """A copy of the tiny scene or the started run folder with one file damaged."""

    source: str
    file: int
    ops: tuple


def _town(original: Callable[..., Any], town: Any, *args: Any, **kwargs: Any) -> Any:
    if town.size_m / town.gsd <= 400:  # 400 x 400 px: a tenth of a second
        return original(town, *args, **kwargs)
    raise Accepted("TownConfig.build")


def _figure(
    original: Callable[..., Any], agg: Any, key: str, path: Path, *a: Any, **k: Any
) -> Path:
    return path  # a matplotlib figure takes ~0.3 s; the report's tables are made for real


STUBS: tuple[tuple[str, str, Callable[..., Any] | None], ...] = (
    ("semial.campaign.campaign", "_run", None),
    ("semial.sweep.runner", "_run_trials", None),
    ("semial.campaign.world", "held_out_images", None),
    ("semial.pretrain:PretrainConfig", "checkpoint", None),
    ("sim3d.town:TownConfig", "build", _town),
    ("sim3d.render:Renderer", "render", None),
    ("sim3d.importers:PotsdamConfig", "build", None),
    ("sim3d.importers:RastersConfig", "build", None),
    ("sim3d.importers:PointCloudConfig", "build", None),
    ("semial.viz", "LiveMission", None),
    ("semial.analysis.report", "_curves", _figure),
    ("semial.analysis.report", "_paths_figure", lambda original, run, path: None),
)
"""Where real work starts (a mission, pre-training, a Ray trial, a sequence's test sets, a
build, a render, a live viewer): while the CLI target runs, each is replaced by a stub that
raises Accepted, or that stands in for it (the given function, called with the original
first): small towns are built for real (``viz`` and ``scene build town`` go on past them), a
report's figures are not drawn. Imports are stubbed: decoding LAZ here would start a thread
pool that the forked children of the importer targets lack."""


@contextlib.contextmanager
def stubbed() -> Iterator[None]:
    import importlib

    saved = []
    for where, attr, stand_in in STUBS:
        module, _, cls = where.partition(":")
        owner = importlib.import_module(module)
        if cls:
            owner = getattr(owner, cls)
        original = owner.__dict__[attr] if cls else getattr(owner, attr)
        saved.append((owner, attr, original))

        def stub(
            *args: Any,
            _name: str = f"{where}.{attr}",
            _stand_in: Callable[..., Any] | None = stand_in,
            _original: Callable[..., Any] = original,
            **kwargs: Any,
        ) -> Any:
            if _stand_in is not None:
                return _stand_in(_original, *args, **kwargs)
            raise Accepted(_name)

        setattr(owner, attr, stub)
    try:
        yield
    finally:
        for owner, attr, original in saved:
            setattr(owner, attr, original)


class _EntryPoint:
    """What click's CliRunner needs of a command: it runs ``semial.cli.main`` (which turns
    a user error into one ``error:`` line and exit code 2, as in a terminal)."""

    name = "semial"

    def main(self, args: list[str], prog_name: str, **_: Any) -> None:
        import semial.cli

        argv, sys.argv = sys.argv, [prog_name, *args]
        try:
            semial.cli.main()
        finally:
            sys.argv = argv


def cli_commands() -> dict[str, Any]:
    """'scene import potsdam' -> its command object (typer's own copy of click's)."""
    import typer.main

    from semial.cli import app

    out: dict[str, Any] = {}

    def walk(cmd: Any, path: list[str]) -> None:
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
        else:
            out[" ".join(path)] = cmd

    walk(typer.main.get_command(app), [])
    return out


def param_type(p: Any) -> Any:
    """int, float, str, Path... of a typer parameter (``X | None`` and ``list[X]`` -> X)."""
    tp = getattr(getattr(p, "type_descriptor", None), "annotation", None)
    while typing.get_args(tp):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    return tp


def target_cli(env: Env) -> tuple[dict, Callable[..., None]]:
    from click.testing import CliRunner

    from semial.labelling.strategies import STRATEGIES
    from semial.planning import PLANNERS

    commands = cli_commands()
    sandbox = env.root / "cli"
    seeds = env.root / "seeds"

    def paths(*items: Path | str) -> st.SearchStrategy:
        return st.sampled_from([str(p) for p in items])

    def copies(source: str, damaged: bool) -> st.SearchStrategy:
        ops = st.lists(BYTE_OP, min_size=1, max_size=3) if damaged else st.just([])
        return st.builds(CopyArg, st.just(source), st.integers(0, 20), ops.map(tuple))

    odd_out = paths(
        env.decoy, env.decoy / "notes.txt", env.decoy / "sub", env.scene, env.run, env.recipe
    ) | st.sampled_from([".", "", "..", "a" * 300, "caf\udce9", "-x", "été/" * 3])
    odd_inputs = paths(env.decoy, env.decoy / "notes.txt", env.scene, env.run, env.potsdam)
    odd_inputs |= st.sampled_from(["missing", "/", "/etc", "", "caf\udce9"])
    odd_int = st.sampled_from(["-1", str(2**63), str(2**70), "", "abc", "1.5", "1e3", " 3"])
    odd_int |= st.integers(-(2**40), 2**40).map(str)
    odd_float = st.sampled_from(["nan", "inf", "-inf", "1e308", "1e309", "0", "-0", "", "x"])
    odd_float |= st.sampled_from(["1,5", "-1", "5e-324"]) | st.floats().map(repr)
    words = st.sampled_from(WORDS) | st.text(st.characters(exclude_characters="\x00"), max_size=12)
    number_list = st.lists(odd_float | st.floats(-100, 100).map(repr), max_size=6).map(",".join)
    las_cuts = [seeds / n for n in env.las if "-cut" in n]
    tifs = [seeds / n for n in env.rasters if n not in ("ref-img.tif",)]
    lausanne = next(s for n, s in env.las.items() if n == "lausanne-cut.laz")
    lx1, lx0, ly1, ly0 = struct.unpack_from("<4d", lausanne.data, 179)  # max x, min x, ...
    sane_bounds = st.tuples(
        st.floats(lx0 - 5, lx1), st.floats(ly0 - 5, ly1), st.floats(1, 30), st.floats(1, 30)
    ).map(lambda b: f"{b[0]},{b[1]},{b[0] + b[2]},{b[1] + b[3]}")
    plausible_sets = st.lists(set_items(plausible_only=True), max_size=3)
    sane_ints = {
        "seed": (0, 10), "missions": (1, 3), "threads": (0, 2), "image_size": (32, 128),
        "crop_size": (32, 64), "num_train": (4, 16), "epochs": (1, 3), "gap_images": (1, 4),
        "width": (16, 64), "height": (16, 64), "downscale": (1, 2), "colour_tolerance": (0, 5),
        "fill_radius": (0, 3),
    }  # fmt: skip
    sane_floats = {
        "fov": (30.0, 120.0), "budget": (10.0, 300.0), "size": (100.0, 300.0),
        "ndsm_scale": (0.05, 0.2), "dsm_nodata": (-9999.0, -9999.0),
    }  # fmt: skip
    sane_words = {
        "planner": sorted(PLANNERS.names()), "strategy": list(STRATEGIES.names()),
        "device": ["cpu"],
        "mode": ["class", "uncertainty", "counts"], "style": ["source", "target", "winter"],
        "heights": ["auto", "dsm", "ndsm"], "name": ["x", "my scene"],
        "labels_dir": ["5_Labels_all"], "address": ["auto", "127.0.0.1:6379"],
    }  # fmt: skip

    def values(cmd: str, p: Any) -> tuple[st.SearchStrategy, st.SearchStrategy]:
        """(sane, odd) values of option or argument ``p`` of ``cmd``."""
        name = p.name or ""
        if name == "out" and cmd == "pretrain":
            odd = paths(env.decoy / "notes.txt", env.decoy / "m.pt", sandbox / "dir.pt")
            return st.builds(NewPath, st.just(".pt")), odd | st.sampled_from(["m.PT", ".pt", ""])
        if name == "out":
            sane = weighted(
                (4, st.builds(NewPath, st.just(""))), (1, paths(sandbox / "out" / "a", "runs/x"))
            )
            if cmd == "campaign":  # a run folder to --resume (or to --force)
                sane |= copies("run", damaged=False)
                odd_out_ = odd_out | copies("run", damaged=True)
                return sane, odd_out_
            return sane, odd_out
        if name == "html":
            odd = paths(env.decoy / "v.html", env.decoy / "notes.txt", sandbox, "v.htm")
            return st.builds(NewPath, st.just(".html")), odd
        if name == "preset":
            sane = ["cpu", "paper"] if cmd == "pretrain" else ["smoke", "quick", "study", "paper"]
            return st.sampled_from(sane), words
        if name == "scene":
            sane = paths("smoke", "default", "smoke-source", env.recipe, env.scene)
            return sane, words | odd_inputs
        if name == "config":
            sane = plausible_sets.map(lambda items: FileArg("c.toml", "\n".join(items).encode()))
            odd = st.lists(set_items(), min_size=1, max_size=3).map(
                lambda items: FileArg("c.toml", "\n".join(items).encode())
            )
            odd |= st.binary(max_size=40).map(lambda b: FileArg("c.toml", b))
            return sane, odd | paths(env.decoy / "params.toml", env.decoy, "missing.toml")
        if name == "spec":
            sane = st.just(FileArg("spec.toml", tomli_w.dumps(SMALL_SPEC).encode()))
            odd = text_ops_strategy().map(
                lambda ops: FileArg("spec.toml", apply_text_ops(tomli_w.dumps(SMALL_SPEC), ops)[0])
            )
            return sane, odd | odd_inputs
        if name == "set_":
            return set_items(plausible_only=True), set_items()
        if name == "folder":
            if cmd == "scene import potsdam":
                return paths(env.potsdam), odd_inputs
            return paths(env.scene) | copies("scene", False), odd_inputs | copies("scene", True)
        if name == "files":
            return paths(*las_cuts), odd_inputs | paths(*tifs)
        if name in ("rgb", "dsm", "labels"):
            sane = {
                "rgb": ["ref-img.tif", "crop.tif", "crop-tiled.tif", "crop.png"],
                "dsm": ["dsm.tif", "dsm.npy", "dsm-half.tif"],
                "labels": ["labels.tif"],
            }[name]
            if cmd == "scene import pointcloud":
                sane = ["ref-img.tif", "crop.tif"]
            return paths(*(env.root / "seeds" / n for n in sane)), odd_inputs | paths(*tifs)
        if name in ("run", "runs"):
            sane = paths(env.run_done, env.run) | copies("run", False)
            return sane, odd_inputs | copies("run", True)
        if name == "pose":
            sane = st.lists(st.floats(0, 15).map(repr), min_size=2, max_size=2).map(
                lambda xy: ",".join([*xy, "20"])
            )
            return sane, number_list | words
        if name == "bounds":
            return sane_bounds, number_list | words
        if name == "tiles":
            return st.sampled_from(["2_10", "2_10,2_11", "2_11"]), words | st.sampled_from(
                ["2_10,2_10", "9_9", "2_10,", "2-10"]
            )
        kind = param_type(p)
        if kind is int:
            lo, hi = sane_ints.get(name, (0, 5))
            return st.integers(lo, hi).map(str), odd_int
        if kind is float:
            lo, hi = sane_floats.get(name, (0.5, 2.0))
            return st.floats(lo, hi).map(repr), odd_float
        return st.sampled_from(sane_words.get(name, ["x"])), words

    def groups(cmd: str) -> list[tuple[st.SearchStrategy, st.SearchStrategy]]:
        """(sane, odd) argv pieces of every parameter of ``cmd``."""
        out = []
        for p in commands[cmd].params:
            kind = type(p).__name__
            if "Option" in kind and p.is_flag:
                flags = st.sampled_from([[], [], *([o] for o in (*p.opts, *p.secondary_opts))])
                out.append((flags, flags))
                continue
            sane, odd = values(cmd, p)
            if "Argument" in kind:
                if p.nargs == -1:
                    out.append(
                        (st.lists(sane, min_size=1, max_size=2), st.lists(odd | sane, max_size=2))
                    )
                else:
                    out.append((sane.map(lambda v: [v]), odd.map(lambda v: [v]) | st.just([])))
                continue
            opt = p.opts[0]
            if p.multiple:
                many = st.lists(sane, max_size=3), st.lists(odd | sane, min_size=1, max_size=3)
                out.append(
                    tuple(s.map(lambda vs, o=opt: [x for v in vs for x in (o, v)]) for s in many)
                )
                continue
            sane_g = sane.map(lambda v, o=opt: [o, v])
            odd_g = odd.map(lambda v, o=opt: [o, v]) | st.just([opt] if not p.required else [])
            if not p.required:
                sane_g = sane_g | st.just([])
            out.append((sane_g, odd_g))
        return out

    def argv(cmd: str) -> st.SearchStrategy:
        pieces = groups(cmd)
        picks = st.tuples(*[st.tuples(s, o) for s, o in pieces])
        odd = st.sets(st.integers(0, len(pieces) - 1), max_size=2)
        extra = st.sampled_from([[]] * 12 + [["--help"], ["--bogus"], ["x"], ["--out"], ["--"]])
        top = st.sampled_from([[]] * 8 + [["--debug"], ["--debug"], ["--version"]])

        def join(t: tuple) -> st.SearchStrategy:
            which, drawn, ex, tp = t
            chosen = [o if i in which else s for i, (s, o) in enumerate(drawn)]
            return st.permutations(chosen).map(
                lambda gs: (cmd, [*tp, *cmd.split(), *(x for g in gs for x in g), *ex])
            )

        return st.tuples(odd, picks, extra, top).flatmap(join)

    runner = CliRunner()
    counter = iter(range(10**9))

    def materialise(token: Any, i: int) -> tuple[str, str]:
        """The argv string of a token, and what was done to make it."""
        if isinstance(token, FileArg):
            text = _short(token.data.decode(errors="replace"), 200)
            return token.path(sandbox / "files" / str(i)), f"{token.name}: {text!r}"
        if isinstance(token, NewPath):
            return str(sandbox / "new" / f"{next(counter)}{token.suffix}"), ""
        if isinstance(token, CopyArg):
            src = env.root / f"pristine-{token.source}"
            dest = sandbox / "copies" / f"{token.source}{i}"
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(src, dest, ignore=shutil.ignore_patterns("*.lock"))
            files = sorted(p for p in dest.rglob("*") if p.is_file())
            done: list[str] = []
            if files and token.ops:
                target = files[token.file % len(files)]
                seed = plain_seed(target.name, target.read_bytes())
                data, done = mutate(seed, list(token.ops))
                target.write_bytes(data)
                return str(dest), f"copy of the {token.source} with {target.name}: {done}"
            return str(dest), f"copy of the {token.source}"
        return str(token), ""

    def body(args: tuple[str, list[Any]]) -> None:
        cmd, args = args
        shutil.rmtree(sandbox / "files", ignore_errors=True)
        shutil.rmtree(sandbox / "copies", ignore_errors=True)
        made = [materialise(t, i) for i, t in enumerate(args)]
        argv_ = [a for a, _ in made]
        desc = "semial " + " ".join(repr(a) if " " in a or not a else a for a in argv_)
        desc += "".join(f" [{what}]" for _, what in made if what)
        start = time.perf_counter()
        try:
            with time_limit(TIME_LIMIT_S):
                result = runner.invoke(_EntryPoint(), argv_, catch_exceptions=True)
            out = cli_outcome(result)
        except Accepted:
            out = Outcome("accepted")
        except Hang as err:
            out = traceback_outcome(err)
        out.seconds = time.perf_counter() - start
        record("cli", out, desc)
        BY_COMMAND.setdefault(cmd, Counter())[out.kind] += 1

    strategies = {"args": st.sampled_from(sorted(commands)).flatmap(argv)}
    return strategies, body


def cli_outcome(result: Any) -> Outcome:
    """Sort a CliRunner result: exit 0 accepted, exit 2 refused, anything else a traceback."""
    from sim3d.errors import UserError

    exc = result.exception
    if isinstance(exc, UserError):  # --debug shows a user error's traceback: still a refusal
        text = str(exc)
        return Outcome("refused", type(exc).__name__, message=text[:500], multiline="\n" in text)
    if exc is None or isinstance(exc, SystemExit):
        code = result.exit_code
        if code == 0:
            return Outcome("accepted")
        if code == 130:  # semial.cli.main's answer to Ctrl-C (or our SIGTERM): stop the run
            raise KeyboardInterrupt
        stderr = result.stderr.strip()
        if code == 2:
            lines = [line for line in stderr.splitlines() if line.strip()]
            out = Outcome("refused", "exit 2", message=_short(stderr, 500))
            # semial's own refusals are one "error:" line; click's usage errors have their box.
            out.multiline = stderr.startswith("error:") and len(lines) > 1
            return out
        return Outcome("traceback", f"SystemExit({code})", message=_short(stderr or result.stdout))
    return traceback_outcome(exc, result.exc_info[2] if result.exc_info else None)


# --- the run ----------------------------------------------------------------------------------
TARGETS: dict[str, Callable[[Env], tuple[dict, Callable[..., None]]]] = {
    "set": target_set,
    "config-toml": target_config,
    "sweep-toml": target_sweep,
    "recipe": target_recipe,
    "pointcloud": target_pointcloud,
    "geotiff": target_geotiff,
    "potsdam": target_potsdam,
    "cli": target_cli,
}


def split(total: int, only: str | None) -> dict[str, int]:
    if only:
        return {only: total}
    counts = {name: int(total * share) for name, share in DEFAULT_SHARES.items()}
    counts["set"] += total - sum(counts.values())  # the rounding remainder
    return counts


def run_target(name: str, env: Env, examples: int) -> None:
    strategies, body = TARGETS[name](env)
    test = settings(
        max_examples=examples,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.explicit, Phase.generate],
        print_blob=False,
    )(given(**strategies)(guarded(name, body)))
    with contextlib.ExitStack() as stack:
        if name == "cli":
            stack.enter_context(stubbed())
        test()


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
        )
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def summary_table() -> list[str]:
    head = ("target", "tried", "accepted", "refused", "multi-line", "tracebacks", "s", "slowest s")
    rows = [head]
    total = Tally()
    for name, t in TALLIES.items():
        rows.append(
            (name, t.tried, t.accepted, t.refused, t.multiline, t.tracebacks)
            + (f"{t.seconds:.0f}", f"{t.slowest_s:.1f}")
        )
        for f in ("tried", "accepted", "refused", "multiline", "tracebacks", "seconds"):
            setattr(total, f, getattr(total, f) + getattr(t, f))
        total.slowest_s = max(total.slowest_s, t.slowest_s)
    rows.append(
        ("total", total.tried, total.accepted, total.refused, total.multiline, total.tracebacks)
        + (f"{total.seconds:.0f}", f"{total.slowest_s:.1f}")
    )
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(head))]
    lines = []
    for j, r in enumerate(rows):
        cells = [
            str(c).ljust(w) if i == 0 else str(c).rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append("  ".join(cells))
        if j == 0 or j == len(rows) - 2:
            lines.append("  ".join("-" * w for w in widths))
    return lines


def main(argv: list[str] | None = None) -> int:
    global KEEP_DIR, MEMORY_BYTES
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--examples", type=int, default=10_000, help="examples in all")
    parser.add_argument("--only", choices=sorted(TARGETS), help="run one target")
    parser.add_argument("--json", type=Path, help="write the summary here too")
    parser.add_argument("--keep", type=Path, help="copy the inputs of tracebacks here")
    parser.add_argument("--memory-gb", type=float, default=4.0, help="a child's extra memory")
    parser.add_argument("--progress", type=int, default=250, help="print every N examples")
    parser.add_argument("--refusals", type=int, default=0, help="print the N commonest refusals")
    args = parser.parse_args(argv)
    missing = [str(p) for p in SHARED_SEEDS if not p.is_file()]
    if missing:  # the seeds of the importer targets are cut from them before any target
        print(
            f"real data sets absent ({', '.join(missing)}); put ../shared/data next to the "
            "repository or set SEMIAL_SHARED_DATA",
            file=sys.stderr,
        )
        return NO_DATA_EXIT
    KEEP_DIR = args.keep.absolute() if args.keep else None
    MEMORY_BYTES = int(args.memory_gb * (1 << 30))
    PROGRESS["every"] = args.progress
    counts = split(args.examples, args.only)
    commit = git_commit()
    print(
        f"semial {commit}: {args.examples} examples: "
        + ", ".join(f"{k} {v}" for k, v in counts.items())
    )
    start = time.perf_counter()
    home = Path.cwd()
    with tempfile.TemporaryDirectory(prefix="semial-fuzz-") as tmp:
        env = setup(Path(tmp))
        before = digests(env.watched)
        os.chdir(env.cwd)  # a relative --out (or a default one) lands in the sandbox
        # A stopped run (Ctrl-C, a timeout's SIGTERM) still checks the files and reports.
        interrupted = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _ask_stop)
        try:
            for name, n in counts.items():
                t0 = time.perf_counter()
                run_target(name, env, n)
                tried = TALLIES.get(name, Tally()).tried
                print(f"  {name}: {tried} examples in {time.perf_counter() - t0:.0f} s", flush=True)
        except KeyboardInterrupt:
            interrupted = True
            print("  interrupted: the summary covers the examples run so far", flush=True)
        finally:
            os.chdir(home)
        after = digests(env.watched)
    lost = [p for p, h in before.items() if h is None or after.get(p) != h]
    elapsed = time.perf_counter() - start

    print()
    print("\n".join(summary_table()))
    print(f"files lost: {len(lost)} (of {len(before)} watched)")
    for p in lost:
        print(f"  lost or changed: {p}")
    print(f"commit {commit}, {elapsed:.0f} s")
    kinds = list(KINDS.values())
    if kinds:
        print(f"\ntracebacks: {len(kinds)} kinds")
        for number, k in enumerate(kinds, 1):
            print(
                f"- kind{number:02d} [{k.target}] {k.error} x{k.count} at {k.where} "
                f"(raised in {k.origin})"
            )
            print(f"    message: {_short(k.message, 300)}")
            for text in k.inputs:
                print(f"    input: {text}")
    if MULTILINE:
        print(f"\nmulti-line refusals (first {len(MULTILINE)}):")
        for m in MULTILINE:
            print(f"- [{m['target']}] {m['message']!r}\n    input: {m['input']}")
    if args.refusals:
        print("\ncommonest refusals (numbers, paths and quoted text blanked):")
        for target, counter in REFUSALS.items():
            print(f"- {target}:")
            for shape, n in counter.most_common(args.refusals):
                print(f"    {n:5d}  {shape}")
    if args.refusals and BY_COMMAND:
        print("\ncli outcomes per command:")
        for cmd, counter in sorted(BY_COMMAND.items()):
            print(f"    {cmd:<24} " + ", ".join(f"{k} {n}" for k, n in sorted(counter.items())))
    if HARNESS_ERRORS:
        print(f"\nharness errors (bugs of this script, not counted): {len(HARNESS_ERRORS)}")
        for text in HARNESS_ERRORS[:5]:
            print(f"  {text}")
    if args.json:
        summary = {
            "commit": commit,
            "examples": args.examples,
            "split": counts,
            "seconds": round(elapsed, 1),
            "targets": {k: dataclasses.asdict(v) for k, v in TALLIES.items()},
            "files_watched": len(before),
            "files_lost": lost,
            "tracebacks": [dataclasses.asdict(k) for k in kinds],
            "multiline_refusals": MULTILINE,
            "harness_errors": HARNESS_ERRORS,
            "interrupted": interrupted,
        }
        args.json.write_text(json.dumps(summary, indent=1))
    failed = sum(t.tracebacks for t in TALLIES.values()) > 0 or bool(lost)
    return 1 if failed else 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
