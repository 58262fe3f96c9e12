"""Run folders: where a campaign keeps everything, written so that a killed run resumes.

Layout::

    config.toml            the whole config (plain data)
    state.json             completed missions' metrics rows and the baseline (the commit point)
    metrics.csv            one row per completed mission (regenerated from state.json)
    checkpoints/mission_XX.pt, maps/mission_XX.npz, paths/mission_XX.npz,
    labels/mission_XX.npz, frames/mission_XX/*.npz, figures/

A mission counts as done only once ``state.json`` lists it; that file is replaced
atomically after all of the mission's files are written. On resume everything belonging to
later missions (a mission that was cut off) is removed and redone.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np

from semial.campaign.config import CampaignConfig
from semial.config_io import ConfigError, load_toml, write_toml_atomic

__all__ = ["METRICS_COLUMNS", "RunFolder", "RunFolderError"]

METRICS_COLUMNS = (
    "mission",
    "planner",
    "strategy",
    "seed",
    "human_images",
    "human_pixels",
    "pseudo_pixels",
    "train_images",
    "miou",
    "accuracy",
    "ece",
    "flight_time_s",
    "wall_time_s",
)

_PER_MISSION = ("checkpoints", "maps", "paths", "labels")


class RunFolderError(ValueError):
    """A run folder cannot be created or resumed as asked; the message says what to do."""


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class RunFolder:
    """A campaign's folder; see the module docstring."""

    def __init__(self, root: Path, config: CampaignConfig) -> None:
        self.root = root
        self.config = config

    # --- opening --------------------------------------------------------------------------
    @classmethod
    def open(
        cls, root: str | os.PathLike, config: CampaignConfig | None, resume: bool, force: bool
    ) -> RunFolder:
        """Create a new run folder, or resume one (``config`` None: take the stored one).

        Nothing is changed in an existing folder unless ``force`` (start over) or ``resume``.
        """
        root = Path(root)
        if config is not None:
            config.validate()
        is_run = (root / "config.toml").is_file()
        if resume and force:
            raise RunFolderError("--resume and --force contradict each other; pass one")
        if resume:
            if not is_run:
                raise RunFolderError(
                    f"cannot resume {root}: it is not a run folder (no config.toml)"
                )
            stored = CampaignConfig.from_dict(load_toml(root / "config.toml"))
            if config is not None and config.to_dict() != stored.to_dict():
                raise RunFolderError(
                    f"the options differ from the run's config.toml in {root}; resume without "
                    "changing them (or start a new run folder)"
                )
            run = cls(root, stored)
            run._drop_unfinished()
            return run
        if config is None:
            raise ConfigError("a new run needs a config")
        if root.exists() and any(root.iterdir()):
            if not is_run:
                raise RunFolderError(
                    f"{root} exists and is not a semial run folder; choose another --out"
                )
            if not force:
                raise RunFolderError(
                    f"run folder {root} exists; pass --resume to continue it or --force to "
                    "delete it and start over"
                )
            shutil.rmtree(root)
        root.mkdir(parents=True, exist_ok=True)
        write_toml_atomic(root / "config.toml", config.to_dict())
        run = cls(root, config)
        run._write_state({"missions": [], "baseline": None})
        return run

    @staticmethod
    def stored_config(root: str | os.PathLike) -> CampaignConfig:
        """The config of an existing run folder (read only)."""
        root = Path(root)
        if not (root / "config.toml").is_file():
            raise RunFolderError(f"cannot resume {root}: it is not a run folder (no config.toml)")
        return CampaignConfig.from_dict(load_toml(root / "config.toml"))

    # --- state ----------------------------------------------------------------------------
    def state(self) -> dict:
        path = self.root / "state.json"
        return (
            json.loads(path.read_text()) if path.is_file() else {"missions": [], "baseline": None}
        )

    def _write_state(self, state: dict) -> None:
        _write_atomic(self.root / "state.json", json.dumps(state, indent=1))
        buf = io.StringIO()
        writer = csv.DictWriter(buf, METRICS_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in state["missions"]:
            writer.writerow(row)
        _write_atomic(self.root / "metrics.csv", buf.getvalue())

    @property
    def completed(self) -> int:
        return len(self.state()["missions"])

    def save_baseline(self, scores: dict) -> None:
        state = self.state()
        state["baseline"] = scores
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
        for sub in _PER_MISSION:
            for path in (self.root / sub).glob("mission_*"):
                if int(path.name.split("_")[1].split(".")[0]) >= done:
                    path.unlink()
        from semial.campaign.frames import FrameStore

        FrameStore(self.root / "frames").drop_missions_from(done)

    # --- files ----------------------------------------------------------------------------
    def path(self, kind: str, mission: int, suffix: str) -> Path:
        folder = self.root / kind
        folder.mkdir(parents=True, exist_ok=True)
        return folder / f"mission_{mission:02d}{suffix}"

    def save_arrays(self, kind: str, mission: int, **arrays: np.ndarray) -> Path:
        path = self.path(kind, mission, ".npz")
        tmp = path.with_name(f".{path.stem}.tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
        return path

    def load_arrays(self, kind: str, mission: int) -> dict[str, np.ndarray]:
        with np.load(self.path(kind, mission, ".npz")) as data:
            return {k: data[k] for k in data.files}
