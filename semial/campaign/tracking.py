"""What a campaign tells the world while it runs: hooks for loggers, and the three that
every run folder gets.

- ``log.txt``: one timestamped line per step (sessions, phases, re-training epochs, the
  mission's scores), appended across resumes; what the terminal showed, kept.
- ``status.json``: the phase the run is in, since when, and an estimate of the time left
  (from the missions done so far), the process id and host that write it and a
  ``heartbeat`` time rewritten every :data:`HEARTBEAT_S` seconds while the run goes on;
  ``semial status``, ``semial sweep --dry-run`` and a sweep's live table read it through
  :func:`read_status`, which says ``stopped`` for a run whose process is gone (or whose
  heartbeat is older than :data:`STALE_AFTER_S`) however it was killed.
- ``tensorboard/``: TensorBoard event files (``tensorboard --logdir runs/study`` compares
  every trial of a sweep): per mission the scores, per-class IoU, the human labelling
  effort and example test images (RGB, truth, prediction, uncertainty); the re-trainings'
  loss, validation and learning-rate curves over the optimizer steps of all missions, with
  the mission of each point; the config as HParams.

Another logger (W&B, MLflow...) subclasses :class:`CampaignCallback` and is passed to
:func:`semial.campaign.run_campaign` as ``callbacks=[...]``. Missions are logged after they
are committed, so a mission cut off and redone on resume is logged once; none of these
files is part of the results (metrics.csv and state.json are). The loggers start once a
resume has read everything back, so a refused resume leaves every file as it was, and a
full disk under them is the one-line :class:`sim3d.files.DiskFullError`.
"""

from __future__ import annotations

import errno
import json
import math
import os
import socket
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from semial.campaign.records import SCALARS
from semial.config_io import flatten
from sim3d.classes import ClassTable
from sim3d.files import disk_full_error, write_atomic

if TYPE_CHECKING:
    from semial.campaign.config import CampaignConfig
    from semial.training.trainer import EpochRecord, TrainResult

__all__ = [
    "HEARTBEAT_S",
    "PHASES",
    "STALE_AFTER_S",
    "CampaignCallback",
    "Callbacks",
    "Examples",
    "LogFile",
    "StatusFile",
    "TensorBoardLog",
    "read_status",
    "status_line",
    "time_left_s",
]

PHASES = ("starting", "flying", "labelling", "training", "re-fusing", "evaluating")
"""The phases of a run, in the order a mission goes through them (``starting``: the world,
the pre-trained model and the baseline before mission 0, or what a resume reads back)."""

HEARTBEAT_S = 30.0
"""Seconds between two heartbeats of a running run's ``status.json``."""

STALE_AFTER_S = 300.0
"""A ``status.json`` whose heartbeat is older than this many seconds belongs to a run that
stopped (ten missed heartbeats: a busy machine delays one, never ten)."""

ENDED = ("finished", "stopped")
"""The phases a run's status ends in."""

STATUS_FILE = "status.json"
LOG_FILE = "log.txt"
TENSORBOARD_DIR = "tensorboard"


@dataclass(frozen=True)
class Examples:
    """Test images shown beside a mission's scores, N of them at the mission camera's size."""

    rgb: np.ndarray
    """(N, H, W, 3) uint8."""
    truth: np.ndarray
    """(N, H, W) uint8 class ids (255: ignore)."""
    prediction: np.ndarray
    """(N, H, W) uint8 class ids, the argmax of the MC-averaged probabilities."""
    uncertainty: np.ndarray
    """(N, H, W) float32 MC-dropout mutual information, nats."""


class CampaignCallback:
    """Hooks a campaign calls as it goes; override the ones a logger needs (all do nothing
    here). Set ``wants_examples`` to be handed example test images at each mission's end
    (they cost one MC inference of two images)."""

    wants_examples = False

    def on_start(self, config: CampaignConfig, classes: ClassTable, first_mission: int) -> None:
        """A session starts (``first_mission`` 0) or resumes at ``first_mission``."""

    def on_message(self, text: str) -> None:
        """A line the campaign shows on the terminal."""

    def on_phase(self, mission: int, phase: str) -> None:
        """Mission ``mission`` enters ``phase`` (one of :data:`PHASES`)."""

    def on_train_epoch(self, mission: int, record: EpochRecord, total_steps: int) -> None:
        """A re-training epoch of ``mission`` ended (loss, validation mIoU, learning rate)."""

    def on_mission_end(self, row: dict, result: TrainResult, examples: Examples | None) -> None:
        """Mission ``row["mission"]`` is committed: its metrics row (the cumulative label
        counts, the scores, ``iou`` per class) and its re-training."""

    def on_end(self, error: BaseException | None) -> None:
        """The session ends: after its last mission, or by ``error`` (an interrupt too)."""


class Callbacks(CampaignCallback):
    """Several callbacks as one: each hook calls them in order."""

    def __init__(self, callbacks: list[CampaignCallback]) -> None:
        self.callbacks = list(callbacks)

    @property
    def wants_examples(self) -> bool:  # type: ignore[override]
        return any(cb.wants_examples for cb in self.callbacks)

    def on_start(self, config, classes, first_mission) -> None:
        for cb in self.callbacks:
            cb.on_start(config, classes, first_mission)

    def on_message(self, text) -> None:
        for cb in self.callbacks:
            cb.on_message(text)

    def on_phase(self, mission, phase) -> None:
        for cb in self.callbacks:
            cb.on_phase(mission, phase)

    def on_train_epoch(self, mission, record, total_steps) -> None:
        for cb in self.callbacks:
            cb.on_train_epoch(mission, record, total_steps)

    def on_mission_end(self, row, result, examples) -> None:
        for cb in self.callbacks:
            cb.on_mission_end(row, result, examples)

    def on_end(self, error) -> None:
        # Every callback ends (a status file's heartbeat stops) even where one fails; the
        # first failure is raised after.
        failed: Exception | None = None
        for cb in self.callbacks:
            try:
                cb.on_end(error)
            except Exception as err:
                failed = failed or err
        if failed is not None:
            raise failed


def _now() -> str:
    return datetime.now().astimezone().isoformat(timespec="seconds")


class LogFile(CampaignCallback):
    """Appends timestamped lines to ``root/log.txt`` (one per message, phase, epoch and
    mission; line-buffered, so a killed run keeps all but the line being written)."""

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / LOG_FILE
        self.file = None

    def _write(self, text: str) -> None:
        try:
            if self.file is None:
                self.file = open(self.path, "a", buffering=1, encoding="utf-8")  # noqa: SIM115
            self.file.write(f"{_now()}  {text}\n")
        except OSError as err:
            raise _full_or(err, self.path) from err

    def on_start(self, config, classes, first_mission) -> None:
        what = "start" if first_mission == 0 else f"resume at mission {first_mission}"
        self._write(
            f"session: {what} ({config.preset} preset, {config.planner} planner, "
            f"{config.labelling.strategy} labels, seed {config.seed}, "
            f"{config.missions} missions)"
        )

    def on_message(self, text) -> None:
        self._write(text)

    def on_phase(self, mission, phase) -> None:
        self._write(f"mission {mission}: {phase}")

    def on_train_epoch(self, mission, record, total_steps) -> None:
        self._write(
            f"mission {mission}: epoch {record.epoch + 1}, loss {record.train_loss:.4f}, "
            f"val mIoU {record.val_miou:.4f}, lr {record.lr:.2e}"
        )

    def on_end(self, error) -> None:
        if self.file is None:  # never started: nothing to close or add
            return
        try:
            if error is not None:
                self._write(f"session: stopped by {type(error).__name__}: {error}")
            else:
                self._write("session: end")
        finally:
            self.file.close()
            self.file = None


def time_left_s(mission_seconds: list[float], total: int, into_s: float = 0.0) -> float | None:
    """Seconds a run of ``total`` missions has left: the missions to go at the mean wall
    time of those done (``mission_seconds``), less the ``into_s`` seconds the current one
    has run; None before any mission is done."""
    if not mission_seconds:
        return None
    left = total - len(mission_seconds)
    return max(0.0, left * float(np.mean(mission_seconds)) - into_s)


class StatusFile(CampaignCallback):
    """Keeps ``root/status.json`` up to date: phase, mission, the missions done and to do,
    ``eta_s``, the seconds left by the mean wall time of the missions done in this run (None
    before the first one ends), and who writes it: ``pid``, ``host`` and ``heartbeat`` (ISO
    time), which a thread rewrites every ``heartbeat_s`` seconds until the session ends."""

    def __init__(
        self, root: Path, total: int, done_rows: list[dict], heartbeat_s: float = HEARTBEAT_S
    ) -> None:
        self.path = Path(root) / STATUS_FILE
        self.total = total
        self.mission_seconds = [float(r.get("wall_time_s", 0.0)) for r in done_rows]
        self.status: dict = {}
        self.mission_started = time.time()
        self.heartbeat_s = heartbeat_s
        self._lock = threading.Lock()  # the heartbeat thread writes the file too
        self._stop = threading.Event()
        self._beats: threading.Thread | None = None

    def _write(self, **changes) -> None:
        with self._lock:
            into = time.time() - self.mission_started
            eta = time_left_s(self.mission_seconds, self.total, into)
            now = _now()
            self.status.update(changes, updated=now, heartbeat=now, eta_s=eta)
            if self.status["eta_s"] is not None:
                self.status["eta_s"] = round(self.status["eta_s"])
            write_atomic(self.path, json.dumps(self.status, indent=1))

    def _beat(self) -> None:
        """Rewrite the file with a new heartbeat (nothing else changes)."""
        with self._lock:
            if self._stop.is_set():
                return
            self.status["heartbeat"] = _now()
            write_atomic(self.path, json.dumps(self.status, indent=1))

    def _beat_until_stopped(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                self._beat()
            except OSError:  # a full disk: the run's own next write reports it
                pass

    def on_start(self, config, classes, first_mission) -> None:
        self.mission_started = time.time()
        self._write(
            phase="starting",
            mission=first_mission,
            missions_done=first_mission,
            missions_total=self.total,
            since=_now(),
            detail="",
            pid=os.getpid(),
            host=socket.gethostname(),
        )
        if self._beats is None:
            self._beats = threading.Thread(
                target=self._beat_until_stopped, name="status-heartbeat", daemon=True
            )
            self._beats.start()

    def on_phase(self, mission, phase) -> None:
        if phase == "flying":
            self.mission_started = time.time()
        self._write(phase=phase, mission=mission, since=_now(), detail="")

    def on_train_epoch(self, mission, record, total_steps) -> None:
        self._write(detail=f"epoch {record.epoch + 1}, val mIoU {record.val_miou:.3f}")

    def on_mission_end(self, row, result, examples) -> None:
        self.mission_seconds.append(float(row.get("wall_time_s", 0.0)))
        self.mission_started = time.time()
        self._write(missions_done=row["mission"] + 1, miou=row["miou"], detail="")

    def on_end(self, error) -> None:
        if self._beats is not None:
            self._stop.set()
            self._beats.join()
            self._beats = None
        if not self.status:  # never started
            return
        if error is None and self.status.get("missions_done", 0) >= self.total:
            self._write(phase="finished", since=_now(), detail="")
        elif error is not None:
            self._write(phase="stopped", since=_now(), detail=f"{type(error).__name__}: {error}")


def _full_or(err: OSError, path: Path) -> OSError:
    """``err``, or the one-line DiskFullError where it is a full disk."""
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        return disk_full_error(path.parent, path.name)
    return err


def _alive(pid: int) -> bool:
    """Whether process ``pid`` of this machine is running (or exists under another user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def read_status(
    root: Path, *, now: float | None = None, stale_after_s: float = STALE_AFTER_S
) -> dict | None:
    """The last ``status.json`` of the run folder ``root`` (None: none, or being replaced),
    with its ``phase`` ``stopped`` where the run that wrote it has stopped without saying so
    (killed outright, its machine lost): its process is no longer running on this machine,
    or its ``heartbeat`` is more than ``stale_after_s`` seconds before ``now`` (default: the
    time now). ``detail`` then says which, and ``last_phase`` keeps the phase it was in. A
    status.json of a semial before the heartbeat is returned as it is."""
    try:
        status = json.loads((Path(root) / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(status, dict) or status.get("phase") in ENDED:
        return status
    why = None
    pid, host, beat = status.get("pid"), status.get("host"), status.get("heartbeat")
    if isinstance(pid, int) and host == socket.gethostname() and not _alive(pid):
        why = f"its process {pid} is no longer running"
    elif isinstance(beat, str):
        try:
            age = (time.time() if now is None else now) - datetime.fromisoformat(beat).timestamp()
        except ValueError:
            age = None
        if age is not None and age > stale_after_s:
            why = f"no heartbeat since {beat}"
    if why is not None:
        last = status.get("phase")
        status.update(phase="stopped", last_phase=last, detail=f"{why} (last: {last})")
    return status


def status_line(status: dict | None) -> str:
    """One line of a run's status (:func:`read_status`; None: there is none): the phase
    (with the mission, while it runs), missions done of all, the detail (the epoch, or why
    it stopped), the minutes left while it runs and where known, and since when."""
    if status is None:
        return "no status.json yet (not started, or of a semial before it)"
    phase = status.get("phase", "?")
    done, total = status.get("missions_done", 0), status.get("missions_total", "?")
    parts = [phase if phase in ENDED else f"{phase} (mission {status.get('mission', '?')})"]
    parts.append(f"{done}/{total} missions")
    if status.get("detail"):
        parts.append(str(status["detail"]))
    if phase not in ENDED and status.get("eta_s") is not None:
        parts.append(f"{status['eta_s'] / 60:.0f} min left")
    parts.append(f"since {status.get('since', '?')}")
    return ", ".join(parts)


def _hparam(value):
    """A config value as an HParams value (bool, number or string)."""
    if isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value)


class TensorBoardLog(CampaignCallback):
    """TensorBoard event files in ``root/tensorboard``: at step = mission the
    :data:`SCALARS`, ``iou/<class>`` and example images
    (``examples/rgb|truth|prediction|uncertainty``, uncertainty as mutual information /
    ln K); the re-trainings as one curve per quantity, ``retrain/loss`` (nats),
    ``retrain/val_miou`` and ``retrain/lr``, at each epoch's end with the step counted in
    optimizer steps across all missions (mission m's first epoch follows the last epoch of
    m - 1), and ``retrain/mission`` at the same steps, the mission each point belongs to;
    for a new run, the config as HParams with the scores as its metrics. ``done_rows``: the
    rows of the missions a resumed run has done, whose steps its curves continue from."""

    wants_examples = True

    def __init__(self, root: Path, done_rows: list[dict] | tuple = ()) -> None:
        self.logdir = Path(root) / TENSORBOARD_DIR
        self.writer = None
        self.classes: ClassTable | None = None
        self.steps_before = sum(int(r.get("train_steps", 0)) for r in done_rows)
        """Optimizer steps of the re-trainings logged before the next mission's."""

    def on_start(self, config, classes, first_mission) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
            from torch.utils.tensorboard.summary import hparams
        except ImportError as err:
            raise ImportError(
                f"TensorBoard logging needs TensorBoard ({err}); pip install 'semial[tensorboard]'"
            ) from err

        self.classes = classes
        try:
            self.writer = SummaryWriter(str(self.logdir))
            if first_mission == 0:
                metrics = {tag: float("nan") for tag in SCALARS if tag.startswith("metrics/")}
                values = {k: _hparam(v) for k, v in flatten(config.to_dict()).items()}
                for summary in hparams(values, metrics):
                    self.writer.file_writer.add_summary(summary)
        except OSError as err:
            raise _full_or(err, self.logdir / "events") from err

    def on_mission_end(self, row, result, examples) -> None:
        try:
            self._log(row, result, examples)
        except OSError as err:
            raise _full_or(err, self.logdir / "events") from err

    def _log(self, row, result, examples) -> None:
        w, m, classes = self.writer, row["mission"], self.classes
        for tag, key in SCALARS.items():
            if row.get(key) is not None:
                w.add_scalar(tag, float(row[key]), m)
        for name, value in zip(classes.names, row.get("iou") or [], strict=False):
            w.add_scalar(f"iou/{name}", math.nan if value is None else float(value), m)
        per_epoch = result.steps // max(result.epochs_run, 1)  # every epoch has as many
        for record in result.history:
            step = self.steps_before + (record.epoch + 1) * per_epoch
            w.add_scalar("retrain/loss", record.train_loss, step)
            w.add_scalar("retrain/val_miou", record.val_miou, step)
            w.add_scalar("retrain/lr", record.lr, step)
            w.add_scalar("retrain/mission", m, step)
        self.steps_before += result.steps
        if examples is not None:
            w.add_images("examples/rgb", examples.rgb, m, dataformats="NHWC")
            w.add_images("examples/truth", classes.colourise(examples.truth), m, dataformats="NHWC")
            w.add_images(
                "examples/prediction", classes.colourise(examples.prediction), m, dataformats="NHWC"
            )
            most = math.log(max(classes.num_classes, 2))  # the mutual information's upper bound
            scaled = np.clip(examples.uncertainty / most, 0.0, 1.0)
            w.add_images("examples/uncertainty", scaled[..., None], m, dataformats="NHWC")
        w.flush()

    def on_end(self, error) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
