"""Run folders: where a campaign keeps everything, written so that a killed run resumes.

Layout::

    config.toml            the whole config (plain data; ``threads`` resolved to a number,
                           ``precision`` to float32 or bfloat16, every scene folder, recipe
                           file, weights and replay file as an absolute path)
    state.json             completed missions' rows, the baseline, the sessions (the commit
                           point; it holds a SHA-256 of its content, checked on every read)
    metrics.csv            one row per completed mission (regenerated from state.json); only
                           columns that the config and seed decide, so that two runs of one
                           config with one thread count give byte-identical files; the
                           per-class IoU as ``iou_<class>`` once state.json names the classes
    timings.csv            wall time per completed mission (differs from run to run)
    checkpoints/mission_XX.pt, maps/mission_XX.npz, paths/mission_XX.npz,
    labels/mission_XX.npz, frames/mission_XX/*.npz, report/
    clicks/mission_XX.npz  strategy ``clicks``: the segments answered after each mission
                           (:class:`semial.labelling.clicks.Answers`)
    history/mission_XX.csv the mission's re-training per epoch: epoch, train_loss (nats),
                           val_miou, lr (:data:`HISTORY_COLUMNS`)
    prior.npz              ``knowledge.prior = "overview"``: the planners' prior over unknown
                           space, made before mission 0 (:mod:`semial.campaign.knowledge`)

The paths are made absolute when the run folder is created
(:func:`semial.campaign.config.absolute_paths`; recipe names such as ``smoke`` stay names),
so that a run resumes, reports and shows from any folder and after it is moved; where a
named scene or file is gone, :meth:`RunFolder.check_paths` says which and what to do. A run
folder of an earlier semial may hold relative paths: they are read against the working
folder, as that semial did.

A mission counts as done only once ``state.json`` lists it; that file is replaced
atomically after all of the mission's files are written. On resume everything belonging to
later missions (a mission that was cut off) is removed and redone. Every start and resume
is recorded in ``state.json["sessions"]`` (threads, device, library versions, the mission
it started at), so a resumed run that changed device says so.

One process at a time writes a run folder: :meth:`RunFolder.open` takes the folder's lock
(:class:`sim3d.files.FolderLock`) before it changes anything and holds it until
:meth:`RunFolder.close`; a second ``--resume`` of a folder in use is refused with a clear
message (a sweep's trial waits instead), and the lock of a killed process is released by
the kernel, so it never blocks a later resume.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from semial.campaign.config import PATH_KEYS, CampaignConfig, absolute_paths, resolve_threads
from semial.campaign.records import METRICS_COLUMNS
from semial.campaign.upgrade import check_current, upgrade_config
from semial.config_io import ConfigError, flatten, load_toml, write_toml_atomic
from semial.model.device import resolve_device, resolve_precision
from semial.storage.arrays import read_arrays
from sim3d.errors import UserError
from sim3d.files import (
    FolderLock,
    OutputError,
    check_output_folder,
    drop_temporaries,
    write_atomic,
)

__all__ = [
    "HISTORY_COLUMNS",
    "TIMING_COLUMNS",
    "RunFolder",
    "RunFolderError",
]

TIMING_COLUMNS = ("mission", "wall_time_s", "train_time_s")
"""Columns of timings.csv."""

HISTORY_COLUMNS = ("epoch", "train_loss", "val_miou", "lr")
"""Columns of history/mission_XX.csv (:class:`semial.training.trainer.EpochRecord`)."""

_PER_MISSION = ("checkpoints", "maps", "paths", "labels", "clicks", "history")
MARKER = "config.toml"
"""The file that makes a folder a run folder."""


class RunFolderError(UserError, ValueError):
    """A run folder cannot be created or resumed as asked; the message says what to do."""


def _digest(state: dict) -> str:
    """SHA-256 (hex) of a state dict's canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest()


def _exists(path: Path) -> bool:
    """``path.exists()``, False where the file system cannot even look it up."""
    try:
        return path.exists()
    except OSError:
        return False


def _csv(columns: tuple[str, ...], rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    return buf.getvalue()


def _metrics_csv(state: dict) -> str:
    """metrics.csv of ``state``: :data:`METRICS_COLUMNS`, then ``iou_<class>`` per class
    named in ``state["class_names"]`` (empty where a class is absent from the test set)."""
    names = state.get("class_names", [])
    columns = METRICS_COLUMNS + tuple(f"iou_{name}" for name in names)
    rows = [
        {**row, **{f"iou_{name}": v for name, v in zip(names, row.get("iou") or [], strict=False)}}
        for row in state["missions"]
    ]
    return _csv(columns, rows)


class RunFolder:
    """A campaign's folder; see the module docstring. One made by :meth:`open` holds the
    folder's lock until :meth:`close` (or the end of a ``with`` block); one made directly
    only reads."""

    def __init__(self, root: Path, config: CampaignConfig, lock: FolderLock | None = None):
        self.root = root
        self.config = config
        self._lock = lock

    def close(self) -> None:
        """Release the folder's lock (a no-op for a folder opened to read)."""
        if self._lock is not None:
            self._lock.release()

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- opening --------------------------------------------------------------------------
    @classmethod
    def open(
        cls,
        root: str | os.PathLike,
        config: CampaignConfig | None,
        resume: bool,
        force: bool,
        *,
        wait: bool = False,
        device: torch.device | None = None,
    ) -> RunFolder:
        """Create a new run folder, or resume one (``config`` None: take the stored one).

        Nothing is changed in an existing folder unless ``force`` (start over; only a run
        folder is ever replaced) or ``resume``. A new run's ``threads`` 0 is resolved to
        this machine's cores and its ``precision`` ``auto`` to what ``device`` (default:
        ``auto``) computes natively, both saved; a resumed run keeps the stored ones.

        The returned folder holds its lock (close it when done). A folder that another live
        process holds is refused (:class:`sim3d.files.FolderInUseError`) before anything is
        changed, or, with ``wait``, waited for."""
        root = Path(root)
        if resume and force:
            raise RunFolderError("--resume and --force contradict each other; pass one")
        if resume:
            stored = cls.stored_config(root)
            if config is not None:
                if not cls.same_run(config, stored):
                    raise RunFolderError(
                        f"the options differ from the run's config.toml in {root}; resume "
                        "without changing them (or start a new run folder)"
                    )
            run = cls(root, stored, cls._lock_of(root, wait))
            try:
                run.state()  # a damaged state.json is reported before anything is removed
                run._drop_unfinished()
            except BaseException:
                run.close()
                raise
            return run
        if config is None:
            raise ConfigError("a new run needs a config")
        exists = cls._check_new(root, force)
        config = replace(
            absolute_paths(config),
            threads=resolve_threads(config.threads),
            precision=resolve_precision(config.precision, device or resolve_device("auto")),
        )
        if exists:
            # Renamed aside first, so that the old run is gone as a whole or not at all;
            # never while another process is writing it.
            with cls._lock_of(root, wait):
                aside = root.with_name(f".{root.name}.old")
                shutil.rmtree(aside, ignore_errors=True)
                os.replace(root, aside)
                shutil.rmtree(aside)
        root.mkdir(parents=True, exist_ok=True)
        lock = cls._lock_of(root, wait)
        try:
            cls._check_new(root, force=False)  # another process may have begun it meanwhile
            write_toml_atomic(root / MARKER, config.to_dict())
            run = cls(root, config, lock)
            run._write_state({"missions": [], "baseline": None, "sessions": []})
        except BaseException:
            lock.release()
            raise
        return run

    @staticmethod
    def _lock_of(root: Path, wait: bool) -> FolderLock:
        return FolderLock(root, kind="run folder", wait=wait).acquire()

    @staticmethod
    def _check_new(root: Path, force: bool) -> bool:
        """Whether ``root`` holds a run that ``force`` replaces; refuses anything else."""
        try:
            return check_output_folder(root, marker=MARKER, kind="semial run folder", force=force)
        except OutputError as err:
            if (root / MARKER).is_file():
                raise RunFolderError(
                    f"run folder {root} exists; pass --resume to continue it or --force to "
                    "delete it and start over"
                ) from None
            raise RunFolderError(str(err)) from None

    @staticmethod
    def same_run(config: CampaignConfig, stored: CampaignConfig) -> bool:
        """Whether resuming a run stored with ``stored`` under ``config`` continues it: the
        same config, where ``threads`` 0 and ``precision`` ``auto`` match the values the run
        resolved them to when it started, and a relative path matches the absolute one the
        run keeps where both name one file (relative ones of an older run are taken against
        the working folder, as that run reads them)."""
        config, stored = absolute_paths(config), absolute_paths(stored)
        if config.threads == 0:
            config = replace(config, threads=stored.threads)
        if config.precision == "auto":
            config = replace(config, precision=stored.precision)
        return config.to_dict() == stored.to_dict()

    @staticmethod
    def stored_config(root: str | os.PathLike) -> CampaignConfig:
        """The config of an existing run folder (read only)."""
        root = Path(root)
        if not (root / MARKER).is_file():
            raise RunFolderError(f"cannot resume {root}: it is not a run folder (no config.toml)")
        try:
            data = load_toml(root / MARKER)
            config = CampaignConfig.from_dict(upgrade_config(data)[0])
        except ConfigError as err:
            raise RunFolderError(
                f"{root / MARKER} does not hold a valid config ({err}); restore it, or start "
                "a new run folder"
            ) from None
        try:
            check_current(data, root / MARKER, root)  # valid once upgraded, but not current
        except ConfigError as err:
            raise RunFolderError(str(err)) from None
        return config

    @staticmethod
    def upgrade(root: str | os.PathLike) -> list[str]:
        """Bring the ``config.toml`` of the run folder ``root``, written by an earlier
        semial, up to date in place (:mod:`semial.campaign.upgrade`); returns what changed,
        one line each (none: it was current). The upgraded config is read back as a
        campaign config before it replaces the old one, atomically."""
        path = Path(root) / MARKER
        if not path.is_file():
            raise RunFolderError(f"{root} is not a run folder (no {MARKER})")
        try:
            data, changes = upgrade_config(load_toml(path))
            if changes:
                CampaignConfig.from_dict(data)
        except ConfigError as err:
            raise RunFolderError(f"{path}: cannot upgrade it ({err})") from None
        if changes:
            write_toml_atomic(path, data)
        return changes

    @staticmethod
    def check_paths(
        root: str | os.PathLike, config: CampaignConfig, keys: tuple[str, ...] = PATH_KEYS
    ) -> None:
        """Refuse, in one line, a stored ``config`` of the run folder ``root`` whose
        :data:`~semial.campaign.config.PATH_KEYS` ``keys`` name a scene or file that is not
        there, saying which and how to mend it (before any expensive work)."""
        from sim3d.recipes import check_scene
        from sim3d.scene import SceneError

        where = Path(root) / MARKER
        flat = flatten(config.to_dict())
        for key in keys:
            spec = flat.get(key)
            if spec is None:
                continue
            path = Path(spec)
            if key.endswith("scene"):
                try:
                    check_scene(spec)
                    continue
                except SceneError:
                    named = path.is_absolute() or path.parent != Path(".") or path.suffix
                    if not named or _exists(path):
                        raise  # a recipe name (its message lists them), or a damaged scene
            elif _exists(path.expanduser()):
                continue
            if path.is_absolute():
                raise RunFolderError(
                    f"{where}: {key} {spec} is not there; put it back at that path, or set "
                    f"{key} in {where} to where it is now"
                )
            raise RunFolderError(
                f"{where}: {key} {spec!r} is relative to the folder this run was started in "
                f"and is not in {Path.cwd()}; run from that folder, or set {key} in {where} "
                "to its absolute path"
            )

    # --- state ----------------------------------------------------------------------------
    def state(self) -> dict:
        path = self.root / "state.json"
        if not path.is_file():
            return {"missions": [], "baseline": None, "sessions": []}
        try:
            state = json.loads(path.read_text())
            if not isinstance(state.get("missions"), list):
                raise ValueError("no list of missions")
            stored = state.pop("sha256", None)
            if stored is not None and stored != _digest(state):
                raise ValueError("its content does not match the checksum written with it")
        except (ValueError, UnicodeDecodeError, AttributeError) as err:
            raise RunFolderError(
                f"{path} is damaged ({err}); the run cannot resume from it. Start over with "
                "--force, or restore the file"
            ) from None
        state.setdefault("sessions", [])
        return state

    def _write_state(self, state: dict) -> None:
        # The checksum turns a flipped digit (a bad disk) into an error, not a wrong metric.
        text = json.dumps({**state, "sha256": _digest(state)}, indent=1)
        write_atomic(self.root / "state.json", text)
        write_atomic(self.root / "metrics.csv", _metrics_csv(state))
        write_atomic(self.root / "timings.csv", _csv(TIMING_COLUMNS, state["missions"]))

    @property
    def completed(self) -> int:
        return len(self.state()["missions"])

    def record_session(self, environment: dict) -> None:
        """Note a start or resume: ``environment`` (threads, device, versions...) and the
        mission it starts at."""
        state = self.state()
        state["sessions"].append({"first_mission": len(state["missions"]), **environment})
        self._write_state(state)

    def save_baseline(self, scores: dict) -> None:
        state = self.state()
        state["baseline"] = scores
        self._write_state(state)

    def set_state(self, key: str, value: object) -> None:
        """Store plain data ``value`` under ``key`` in state.json."""
        state = self.state()
        state[key] = value
        self._write_state(state)

    def commit_mission(self, row: dict) -> None:
        """Mark mission ``row["mission"]`` done (after its files are all written)."""
        state = self.state()
        if row["mission"] != len(state["missions"]):
            raise RunFolderError(f"mission {row['mission']} committed out of order")
        state["missions"].append(row)
        self._write_state(state)

    def _drop_unfinished(self) -> None:
        done = self.completed
        drop_temporaries(self.root)  # a cut-off write of state.json, the tables or a report
        for sub in _PER_MISSION:
            folder = self.root / sub
            for path in folder.glob("mission_*"):
                if int(path.name.split("_")[1].split(".")[0]) >= done:
                    path.unlink()
            drop_temporaries(folder)  # left by a write that was cut off
        from semial.storage.frames import FrameStore

        FrameStore(self.root / "frames").drop_missions_from(done)

    # --- files ----------------------------------------------------------------------------
    def path(self, kind: str, mission: int, suffix: str) -> Path:
        """Where mission ``mission``'s file of ``kind`` goes (its folder is made)."""
        path = self.file_path(self.root, kind, mission, suffix)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    @staticmethod
    def file_path(root: str | os.PathLike, kind: str, mission: int, suffix: str) -> Path:
        """Mission ``mission``'s file of ``kind`` (``checkpoints``, ``maps``, ``labels``,
        ``training``...) in the run folder ``root``: the one place these names are made."""
        return Path(root) / kind / f"mission_{mission:02d}{suffix}"

    @property
    def warmup_path(self) -> Path:
        """The ``self`` strategy's warmed-up model, every re-training's start."""
        return self.root / "checkpoints" / "warmup.pt"

    @property
    def training_progress_path(self) -> Path:
        """The re-training in progress's state (``semial.training.progress``): a run cut
        off in a re-training goes on from it, not from the re-training's first step."""
        return self.root / "checkpoints" / "training_progress.pt"

    def evaluation_progress_path(self, index: int) -> Path:
        """Evaluation re-training ``index``'s state in progress (as
        :attr:`training_progress_path` is the campaign's own re-training's)."""
        return self.root / "checkpoints" / f"evaluation_progress_{index}.pt"

    @property
    def prior_path(self) -> Path:
        """The planners' overview prior (``knowledge.prior = "overview"``), made before
        mission 0."""
        return self.root / "prior.npz"

    @staticmethod
    def checkpoint_path(root: str | os.PathLike, mission: int) -> Path:
        """The model after mission ``mission`` of the run in ``root`` (read only)."""
        return RunFolder.file_path(root, "checkpoints", mission, ".pt")

    def save_arrays(self, kind: str, mission: int, **arrays: np.ndarray) -> Path:
        path = self.path(kind, mission, ".npz")
        return write_atomic(path, lambda f: np.savez_compressed(f, **arrays))

    def save_history(self, mission: int, records: list[dict]) -> Path:
        """Mission ``mission``'s re-training curve: one row of :data:`HISTORY_COLUMNS` per
        epoch."""
        return write_atomic(self.path("history", mission, ".csv"), _csv(HISTORY_COLUMNS, records))

    def load_arrays(self, kind: str, mission: int) -> dict[str, np.ndarray]:
        return read_arrays(self.path(kind, mission, ".npz"))

    def save_labels(self, mission: int, labels: dict[str, np.ndarray]) -> Path:
        """The human labels of mission ``mission`` by frame key ("mission_XX/NNNN"); npz
        names cannot hold "/", so the file stores them with "|"."""
        return self.save_arrays(
            "labels", mission, **{k.replace("/", "|"): v for k, v in labels.items()}
        )

    def load_labels(self, mission: int) -> dict[str, np.ndarray]:
        """The human labels :meth:`save_labels` wrote, by frame key."""
        return {k.replace("|", "/"): v for k, v in self.load_arrays("labels", mission).items()}
