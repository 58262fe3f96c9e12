"""Running a sweep's trials on Ray: a local instance by default, an existing cluster when an
address is given.

Ray core tasks, not Ray Tune: a trial is already a resumable run folder (``semial
campaign --resume``), so Tune's trial state, checkpointing and experiment restore would
duplicate what the run folder does, and its search algorithms are not needed for a grid.
One remote function per trial, with the CPUs (= torch threads) and GPUs it declares, keeps
the driver to scheduling, waiting and reporting.

Rules that make a sweep safe to kill and rerun:

* a trial is skipped when its run folder lists all its missions, resumed when it has a
  config.toml, started otherwise; so rerunning the command continues where it stopped
  (the trials it had begun first); a spec that adds variants or grid values to a sweep,
  every earlier trial unchanged, continues its folder too; a sweep whose trial folders
  were run with another config (e.g. by an older preset) is refused before anything runs,
  so that one report never mixes two protocols;
* a killed worker process is retried by Ray (``max_retries``), and the retry resumes from
  the last completed mission; a trial that raises writes ``error.txt`` in its folder and
  the others go on;
* pre-training and scene building run once per distinct key, in a prepare step before
  the trials (``semial.pretrain`` and ``sim3d.recipes`` also lock their cache entries, so
  two processes never build one entry twice);
* each trial holds its run folder's lock (the folder itself, so no lock file is left), so
  a stray worker of an earlier driver can never write into a trial that a new driver
  resumes: the new one waits until the stray one has gone;
* a local Ray instance's session folder (in the system temp directory) is removed when
  the sweep ends; a cluster's (``--address``) is its owner's.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

from rich.console import Console
from rich.live import Live
from rich.table import Table

from semial.campaign.config import CampaignConfig
from semial.campaign.tracking import read_status
from semial.config_io import flatten, to_plain, write_toml_atomic
from semial.sweep.spec import SweepSpec
from semial.terminal import make_console
from sim3d.files import (
    FolderLock,
    OutputError,
    check_output_folder,
    drop_temporaries,
    write_atomic,
)

__all__ = [
    "MARKER",
    "RESULTS",
    "SweepResult",
    "TrialStatus",
    "run_sweep",
    "trial_status",
    "write_results",
]

MARKER = "sweep.toml"
"""The file that makes a folder a sweep folder (the spec as read)."""

MAX_RETRIES = 2
"""Times Ray re-runs a trial whose worker process died (each retry resumes it)."""


@dataclass(frozen=True)
class TrialStatus:
    """Where one trial stands, read from its run folder."""

    name: str
    done: int
    """Completed missions."""
    total: int
    miou: float | None
    """mIoU after the last completed mission."""
    wall_time_s: float
    """Wall time of its completed missions."""
    error: str | None
    """Last line of error.txt, when the trial failed."""
    phase: str | None = None
    """The phase its status.json last named (flying, training...; None: none yet)."""
    eta_s: float | None = None
    """Seconds left by its status.json (None: not known yet)."""
    updated: str | None = None
    """When its status.json was written (a killed trial's stays as it was)."""

    @property
    def finished(self) -> bool:
        return self.done >= self.total


@dataclass(frozen=True)
class SweepResult:
    root: Path
    trials: tuple[TrialStatus, ...]

    @property
    def failed(self) -> list[TrialStatus]:
        return [t for t in self.trials if not t.finished]


def trial_status(folder: Path, name: str, total: int) -> TrialStatus:
    """The status of the trial in ``folder`` (it need not exist yet)."""
    rows: list[dict] = []
    state = folder / "state.json"
    if state.is_file():
        try:
            rows = json.loads(state.read_text()).get("missions", [])
        except ValueError:  # being replaced right now; the next look will see it
            rows = []
    error = None
    if (folder / "error.txt").is_file():
        lines = (folder / "error.txt").read_text().strip().splitlines()
        error = lines[-1] if lines else "failed"
    status = read_status(folder) or {}
    return TrialStatus(
        name=name,
        done=len(rows),
        total=total,
        miou=rows[-1]["miou"] if rows else None,
        wall_time_s=sum(r.get("wall_time_s", 0.0) for r in rows),
        error=error,
        phase=status.get("phase"),
        eta_s=status.get("eta_s"),
        updated=status.get("updated"),
    )


def sweep_status(spec: SweepSpec, out: Path) -> list[TrialStatus]:
    """Where each trial of ``spec`` stands in the sweep folder ``out``, read only: nothing
    is started, created or locked (``semial sweep --dry-run``)."""
    return [trial_status(Path(out) / t.name, t.name, t.config.missions) for t in spec.trials]


def status_lines(statuses: list[TrialStatus]) -> list[str]:
    """One line per trial: name, missions done of total, last mIoU, wall time, and
    whether it would run, resume, or is finished (or failed, with its error); for an
    unfinished one, the phase its status.json last named, when, and the time it estimated
    was left."""
    width = max((len(s.name) for s in statuses), default=5)
    lines = []
    for s in statuses:
        if s.finished:
            state = "finished"
        elif s.error:
            state = f"failed: {s.error}"
        else:
            state = "would resume" if s.done else "would run"
        if not s.finished and s.phase is not None:
            state += f" (last: {s.phase} at {s.updated}{_eta_text(s.eta_s, ', ')})"
        miou = "-" if s.miou is None else f"{s.miou:.3f}"
        lines.append(
            f"{s.name:<{width}}  {s.done}/{s.total} missions  mIoU {miou}  "
            f"{s.wall_time_s / 60:.0f} min  {state}"
        )
    return lines


RESULTS = "results.csv"
"""The sweep folder's table of every trial's missions (:func:`write_results`)."""


def write_results(spec: SweepSpec, out: str | os.PathLike) -> Path:
    """Write ``out/results.csv``: one row per completed mission of every trial, with the
    trial's name, the config keys that differ between the trials (the swept ones, dotted:
    ``mission.budget_s``), then its metrics.csv's columns (per-class IoU included).
    Returns its path."""
    import csv
    import io

    flats = {t.name: flatten(t.config.to_dict()) for t in spec.trials}
    keys = sorted({k for flat in flats.values() for k in flat})

    def shown(value) -> str:
        return value if isinstance(value, str) else json.dumps(value)

    swept = [k for k in keys if len({shown(f.get(k)) for f in flats.values()}) > 1]
    rows: list[dict] = []
    metric_columns: dict[str, None] = {}  # in order of first appearance
    for t in spec.trials:
        path = Path(out) / t.name / "metrics.csv"
        if not path.is_file():
            continue
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                metric_columns.update(dict.fromkeys(row))
                setting = {k: shown(flats[t.name].get(k)) for k in swept}
                rows.append({"trial": t.name, **setting, **row})
    columns = ["trial", *swept, *(c for c in metric_columns if c not in swept)]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    path = Path(out) / RESULTS
    write_atomic(path, buf.getvalue())
    return path


def _eta_text(eta_s: float | None, prefix: str = "") -> str:
    return "" if eta_s is None else f"{prefix}{eta_s / 60:.0f} min left"


def _prepare(config_data: dict, device: str) -> str:
    """Build (or find) the scenes and the pre-trained checkpoint a trial needs on
    ``device``."""
    import torch

    from semial.model.device import resolve_device, resolve_precision
    from sim3d.recipes import resolve_scene

    config = CampaignConfig.from_dict(config_data)
    torch.set_num_threads(config.threads)  # the checkpoint depends on it, as in the trial
    resolve_scene(config.scene)
    m = config.mission
    precision = resolve_precision(config.precision, resolve_device(device))
    path = config.pretrain.checkpoint(
        config.model, m.image_size, m.fov_deg, progress=False, precision=precision
    )
    return str(path)


def _alive(process: tuple[int, float]) -> bool:
    """Whether the process (pid, start time) still runs (not gone, not a zombie, and not a
    later process that reuses its pid)."""
    import psutil

    pid, started = process
    try:
        p = psutil.Process(pid)
        return p.create_time() == started and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def watch_driver(driver: tuple[int, float], poll_s: float = 1.0, exit=os._exit):
    """In a trial's worker on the driver's machine: end the worker (``exit(3)``) as soon as
    the driver (pid, start time) is gone. A killed driver's local Ray instance otherwise
    lets its workers run on, unwatched, for a minute or two, holding their run folders'
    locks so that a rerun waits for them; the trial resumes from its run folder as after
    any kill. Returns the (daemon) watching thread."""
    import threading

    def watch() -> None:
        while _alive(driver):
            time.sleep(poll_s)
        exit(3)

    thread = threading.Thread(target=watch, name="watch-driver", daemon=True)
    thread.start()
    return thread


def _run_trial(
    config_data: dict, folder: str, device: str, driver: tuple[int, float] | None = None
) -> str:
    """Run or resume one trial on ``device``; returns "done" or the error (also written to
    error.txt). ``driver``: the driver's (pid, start time) when it shares this machine
    (a local Ray instance): the worker ends with it (:func:`watch_driver`)."""
    from semial.campaign import run_campaign

    if driver is not None:
        watch_driver(driver)
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    try:
        config = CampaignConfig.from_dict(config_data)
        # A stray worker of an earlier driver may still hold the folder: wait for it, then
        # look again whether the run exists (it may have begun it).
        with FolderLock(root, kind="run folder", wait=True):
            resume = (root / "config.toml").is_file()
        run_campaign(config, root, resume=resume, progress=False, wait=True, device=device)
    except Exception as err:
        if root.is_dir():
            write_atomic(root / "error.txt", traceback.format_exc())
        return f"{type(err).__name__}: {err}"
    (root / "error.txt").unlink(missing_ok=True)
    return "done"


def _table(statuses: list[TrialStatus], started: dict[str, float], state: dict[str, str]):
    table = Table(box=None, pad_edge=False)
    for column in ("trial", "state", "missions", "mIoU", "elapsed", "eta"):
        table.add_column(column)
    now = time.time()
    for s in statuses:
        elapsed = now - started[s.name] if s.name in started else 0.0
        shown = state.get(s.name, "waiting")
        if shown == "running" and s.phase is not None:
            shown = f"{s.phase} (mission {min(s.done, s.total - 1)})"
        table.add_row(
            s.name,
            shown,
            f"{s.done}/{s.total}",
            "" if s.miou is None else f"{s.miou:.3f}",
            f"{elapsed:.0f} s" if elapsed else "",
            _eta_text(s.eta_s) if shown not in ("done", "failed", "waiting") else "",
        )
    return table


def _open_folder(spec: SweepSpec, out: Path, force: bool) -> None:
    """Create the sweep folder, or continue one made by the same spec."""
    marker = out / MARKER
    if marker.is_file():
        from semial.config_io import load_toml

        stored = load_toml(marker)
        if not force:
            if stored != spec.data and not _extends(spec, stored, out):
                raise OutputError(
                    f"{out} holds a sweep of another spec ({marker}); choose another --out, "
                    "or pass --force to delete its trials and start over"
                )
            _check_trial_configs(spec, out)
            if stored != spec.data:  # it adds trials: the folder continues
                write_toml_atomic(marker, spec.data)
            drop_temporaries(out)  # a killed driver's report or results.csv being written
            return
    exists = check_output_folder(out, marker=MARKER, kind="sweep folder", force=force)
    if exists:
        import shutil

        aside = out.with_name(f".{out.name}.old")
        shutil.rmtree(aside, ignore_errors=True)
        os.replace(out, aside)
        shutil.rmtree(aside)
    out.mkdir(parents=True, exist_ok=True)
    write_toml_atomic(marker, spec.data)


def _check_trial_configs(spec: SweepSpec, out: Path) -> None:
    """Refuse a sweep folder holding trials run with another config than ``spec`` gives
    them now (a preset changed since): resuming them would fail and skipping the finished
    ones would put two protocols into one report."""
    from semial.campaign.run_folder import MARKER as RUN_MARKER
    from semial.campaign.run_folder import RunFolder

    changed = [
        t.name
        for t in spec.trials
        if (out / t.name / RUN_MARKER).is_file()
        and not RunFolder.same_run(t.config, RunFolder.stored_config(out / t.name))
    ]
    if changed:
        raise OutputError(
            f"{len(changed)} trial folder(s) in {out} were run with another config than the "
            f"spec gives them now (an older preset?): {', '.join(changed)}; choose another "
            "--out, or pass --force to delete its trials and start over"
        )


def _recorded_precisions(spec: SweepSpec, out: Path) -> dict[str, str]:
    """Trial name -> the precision its run folder resolved and recorded, for the trials of
    ``spec`` that have a run folder in ``out``."""
    from semial.campaign.run_folder import MARKER as RUN_MARKER
    from semial.campaign.run_folder import RunFolder

    return {
        t.name: RunFolder.stored_config(out / t.name).precision
        for t in spec.trials
        if (out / t.name / RUN_MARKER).is_file()
    }


def _check_precisions(spec: SweepSpec, out: Path) -> None:
    """Refuse to start trials whose ``precision = "auto"`` resolves on this machine to
    another precision than the sweep's trials with ``auto`` ran in: it is bfloat16 on a CPU
    with AVX-512 BF16 or AMX and float32 elsewhere, so a sweep resumed on another machine
    would put two arithmetics into one report. A spec that sets the precision per trial (a
    grid over it) is not affected; a trial already begun resumes in its own precision."""
    if not (out / MARKER).is_file():
        return
    recorded = _recorded_precisions(spec, out)
    auto = [t for t in spec.trials if t.config.precision == "auto"]
    ran = {recorded[t.name] for t in auto if t.name in recorded}
    new = [t.name for t in auto if t.name not in recorded]
    if not ran or not new:
        return
    from semial.model.device import resolve_device, resolve_precision

    here = resolve_precision("auto", resolve_device(spec.device))
    if ran != {here}:
        before = ", ".join(sorted(ran))
        raise OutputError(
            f'the trials of {out} ran in {before}, but on this machine precision = "auto" '
            f"resolves to {here} for the {len(new)} trial(s) left ({', '.join(new)}): one "
            f"report would mix two arithmetics. Pin it in the spec, e.g. [set] precision = "
            f'"{sorted(ran)[0]}", and rerun (the sweep continues), or choose another --out'
        )


def _extends(spec: SweepSpec, stored: dict, out: Path) -> bool:
    """Whether ``spec`` keeps every trial of the stored spec with the same config (it adds
    variants or grid values, or pins ``precision = "auto"`` to the one precision every trial
    that has run recorded): then its sweep folder continues, the finished trials count."""
    from semial.config_io import ConfigError
    from semial.sweep.spec import parse_spec

    try:
        before = parse_spec(stored)
    except ConfigError:  # written by another version of semial
        return False
    after = {t.name: t.config for t in spec.trials}
    same_resources = (before.cpus_per_trial, before.gpus_per_trial) == (
        spec.cpus_per_trial,
        spec.gpus_per_trial,
    )
    ran = set(_recorded_precisions(before, out).values())

    def keeps(name: str, config: CampaignConfig) -> bool:
        new = after.get(name)
        if new is not None and config.precision == "auto" and ran == {new.precision}:
            new = replace(new, precision="auto")  # pins what the trials resolved "auto" to
        return new == config

    return same_resources and all(keeps(t.name, t.config) for t in before.trials)


def _start_ray(address: str | None, console: Console):
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"sweeps on Ray need Ray ({err}); pip install 'semial[ray]'") from err

    # Trials inherit where caches and recipes are, and one OpenBLAS thread each.
    env = {k: os.environ[k] for k in ("SEMIAL_CACHE", "SEMIAL_SCENES") if k in os.environ}
    env["OPENBLAS_NUM_THREADS"] = "1"
    options = dict(include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    if address is None:
        cores = len(os.sched_getaffinity(0))
        console.log(f"starting a local Ray instance with {cores} CPUs")
        context = ray.init(num_cpus=cores, **options)
        # The instance is ours: its session folder (logs, sockets) goes when it does.
        session = Path(context.address_info["session_dir"])
    else:
        console.log(f"joining the Ray cluster at {address}")
        ray.init(address=address, **options)
        session = None  # the cluster's own, kept by whoever runs it
    return ray, session


def _stop_ray(ray, session: Path | None) -> None:
    """Shut Ray down; remove the session folder of a local instance (and Ray's
    ``session_latest`` link when it points there)."""
    ray.shutdown()
    if session is None:
        return
    _remove_session(session)


def _remove_session(session: Path) -> None:
    shutil.rmtree(session, ignore_errors=True)
    latest = session.parent / "session_latest"
    if latest.is_symlink() and not latest.exists():
        latest.unlink(missing_ok=True)


SESSION_FILE = ".ray-session"
"""In a sweep folder while its driver runs a local Ray instance: that instance's session
folder, so that the next driver can end what a killed one left; while Ray starts, the
driver's pid and the time (a driver killed inside ``ray.init`` leaves a session folder
named after its pid, ``session_<date>_<pid>``, before it could name the folder)."""

STARTUP_S = 300.0
"""Seconds after the pid note within which a killed driver's Ray instance was created."""


def _ray_temp_dir() -> Path:
    """Where Ray puts its session folders (as Ray chooses it: RAY_TMPDIR, TMPDIR, /tmp)."""
    return Path(os.environ.get("RAY_TMPDIR") or os.environ.get("TMPDIR") or "/tmp") / "ray"


def _end_stale_instance(out: Path) -> None:
    """End the local Ray instance a killed driver of the sweep folder ``out`` left: its
    processes (those whose command line names its session folder: the GCS, raylet, log
    monitor, and their children, the agents and workers), which Ray otherwise lets run for
    a minute or two, and its session folder. Only the instance ``out/.ray-session`` names
    is touched (its session folder; or, for a driver killed while Ray started, the session
    folders named after the pid it noted and made within ``STARTUP_S`` of the note), and
    only by the driver holding the folder's lock (no other driver of it runs)."""
    marker = out / SESSION_FILE
    try:
        text = marker.read_text().strip()
    except OSError:
        return
    if text.startswith("pid "):  # killed while Ray started: its folder bears the pid
        try:
            _, pid, since = text.split()
            pid, since = int(pid), float(since)
        except ValueError:
            pid, since = -1, 0.0
        sessions = [
            p
            for p in _ray_temp_dir().glob(f"session_*_{pid}")
            if since - 1.0 <= p.stat().st_ctime <= since + STARTUP_S
        ]
    else:
        sessions = [Path(text)]
    for session in sessions:
        if session.name.startswith("session_") and session.parent.name == "ray":
            _end_session(session)  # never anything but a session folder of Ray's
    marker.unlink(missing_ok=True)


def _end_session(session: Path) -> None:
    """End the processes whose command line names ``session`` and their children, then
    remove the folder."""
    import psutil

    found: list[psutil.Process] = []
    for proc in psutil.process_iter(["cmdline"]):
        if any(str(session) in arg for arg in proc.info["cmdline"] or ()):
            found.append(proc)
    for proc in list(found):
        try:
            found += proc.children(recursive=True)
        except psutil.NoSuchProcess:
            continue
    for proc in found:
        try:
            proc.kill()
        except psutil.NoSuchProcess:
            continue
    psutil.wait_procs(found, timeout=10)
    _remove_session(session)


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike,
    *,
    address: str | None = None,
    force: bool = False,
    console: Console | None = None,
) -> SweepResult:
    """Run (or continue) every trial of ``spec`` as a run folder ``out/<trial>``; then
    write ``out/report``. Finished trials are skipped; returns every trial's status."""
    console = console or make_console()
    out = Path(out).absolute()
    # One driver per sweep folder: a second one (another terminal) is refused before it
    # changes anything, also with --force; a killed driver's lock died with it.
    lock = FolderLock(out, kind="sweep folder")
    if out.is_dir():
        lock.acquire()
    try:
        if address is None and not force:  # trials run here: "auto" resolves as it does here
            _check_precisions(spec, out)
        _open_folder(spec, out, force)
        if force or not lock.held:  # a new folder (or one --force made anew): lock that one
            lock.release()
            lock.acquire()
        return _run_trials(spec, out, console, address)
    finally:
        lock.release()


def _run_trials(spec: SweepSpec, out: Path, console: Console, address: str | None) -> SweepResult:
    folders = {t.name: out / t.name for t in spec.trials}
    totals = {t.name: t.config.missions for t in spec.trials}

    def statuses() -> list[TrialStatus]:
        return [trial_status(folders[t.name], t.name, totals[t.name]) for t in spec.trials]

    # Trials a stopped sweep had begun resume first, then the rest in spec order.
    todo = [t for t, s in zip(spec.trials, statuses(), strict=True) if not s.finished]
    todo.sort(key=lambda t: not (folders[t.name] / "config.toml").is_file())
    if todo:
        _run_on_ray(spec, out, todo, folders, statuses, address, console)
    final = statuses()
    _summary(final, console)
    done = [folders[s.name] for s in final if s.done > 0]
    if done and (todo or not (out / RESULTS).is_file()):
        console.log(f"results: {write_results(spec, out)}")
    if done and (todo or not (out / "report" / "report.md").is_file()):
        from semial.analysis.report import write_report

        write_report(done, out / "report", force=True)
        console.log(f"report: {out / 'report' / 'report.md'}")
    return SweepResult(out, tuple(final))


def _run_on_ray(spec, out, todo, folders, statuses, address, console) -> None:
    if address is None:
        _end_stale_instance(out)
        write_atomic(out / SESSION_FILE, f"pid {os.getpid()} {time.time():.3f}")
    ray, session = _start_ray(address, console)
    if session is not None:
        write_atomic(out / SESSION_FILE, str(session))
    try:
        resources = dict(num_cpus=spec.cpus_per_trial, num_gpus=spec.gpus_per_trial)
        prepare = ray.remote(max_retries=MAX_RETRIES)(_prepare).options(**resources)
        trial = ray.remote(max_retries=MAX_RETRIES, retry_exceptions=False)(_run_trial)
        trial = trial.options(**resources)
        # Pre-training and scenes once per distinct key, before the trials need them.
        keys: dict[str, dict] = {}
        for t in todo:
            m = t.config.mission
            parts = [t.config.model, to_plain(t.config.pretrain), m.image_size, m.fov_deg]
            parts += [t.config.scene, t.config.threads, t.config.precision]
            key = json.dumps(parts, sort_keys=True)
            keys.setdefault(key, t.config.to_dict())
        console.log(f"preparing {len(keys)} distinct scene and pre-training set(s)")
        for ref in [prepare.remote(data, spec.device) for data in keys.values()]:
            try:
                ray.get(ref)
            except Exception as err:  # the trials needing it fail with their own error
                console.log(f"preparing failed: {err}")
        started: dict[str, float] = {}
        state = {t.name: "waiting" for t in todo}
        driver = None
        if session is not None:  # a local instance: its workers share this machine
            import psutil

            driver = (os.getpid(), psutil.Process().create_time())
        refs = {
            trial.remote(t.config.to_dict(), str(folders[t.name]), spec.device, driver): t.name
            for t in todo
        }
        pending = list(refs)

        def table():
            for name in state:
                if state[name] == "waiting" and (folders[name] / "state.json").is_file():
                    started[name], state[name] = time.time(), "running"
            return _table(statuses(), started, state)

        with Live(table(), console=console, refresh_per_second=1) as live:
            while pending:
                ready, pending = ray.wait(pending, timeout=1.0)
                for ref in ready:
                    name = refs[ref]
                    try:
                        outcome = ray.get(ref)
                    except Exception as err:  # the worker died more often than retried
                        outcome = f"worker lost: {err}"
                    state[name] = "done" if outcome == "done" else "failed"
                live.update(table())
    finally:
        _stop_ray(ray, session)
        (out / SESSION_FILE).unlink(missing_ok=True)


def _summary(final: list[TrialStatus], console: Console) -> None:
    table = Table(title="sweep", box=None, pad_edge=False)
    for column in ("trial", "missions", "final mIoU", "wall time", "error"):
        table.add_column(column)
    for s in final:
        table.add_row(
            s.name,
            f"{s.done}/{s.total}",
            "" if s.miou is None else f"{s.miou:.3f}",
            f"{s.wall_time_s / 60:.1f} min",
            "" if s.finished else (s.error or "unfinished"),
        )
    console.print(table)
