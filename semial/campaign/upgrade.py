"""Configs written by earlier versions of semial, brought up to date once, in place:
``semial upgrade FOLDER`` (a run folder or a sequence folder). A stored config that an
upgrade would change is refused with that command in the message, so no old folder is ever
read as something it did not run; after the upgrade it resumes, reports and shows as before.

What an upgrade changes, each because the run did exactly that:

* the top-level re-training keys of configs before the ``retraining`` section
  (``retrain_steps``, ``retrain`` ...) move into it under their new names;
* ``device`` is dropped: where a run goes is the session's choice (``--device``), recorded
  per session in state.json;
* a config without ``labelling.self_pseudo`` gets ``"sparse"``: ``self`` drew sparse pseudo
  labels before the setting existed (its default is the reference's dense labels now).

The same old names in overrides (``--set``, a sweep file) are refused with their new name.
"""

from __future__ import annotations

import copy
from pathlib import Path

from semial.config_io import ConfigError

__all__ = [
    "LEGACY_RETRAINING_KEYS",
    "check_current",
    "refuse_legacy_overrides",
    "upgrade_config",
]

LEGACY_RETRAINING_KEYS = {
    "retrain": "start",
    "retrain_steps": "steps",
    "retrain_schedule": "schedule",
    "validate_every": "validate_every",
    "patience": "patience",
    "class_weighting": "class_weighting",
    "retrain_frozen_blocks": "frozen_blocks",
}
"""Top-level keys of configs before the ``retraining`` section and their names in it."""


def upgrade_config(data: dict) -> tuple[dict, list[str]]:
    """A stored campaign config (plain data) brought up to date, and what changed, one
    line each (none: it is current). A key given both the old way and the new is an
    error."""
    out = copy.deepcopy(data)
    changes = []
    if "device" in out:
        changes.append(f"device = {out.pop('device')!r} dropped (the session's choice now)")
    labelling = out.setdefault("labelling", {})
    if isinstance(labelling, dict) and "self_pseudo" not in labelling:
        labelling["self_pseudo"] = "sparse"
        changes.append('labelling.self_pseudo = "sparse" (what self drew then)')
    moved = [old for old in LEGACY_RETRAINING_KEYS if old in out]
    if moved:
        retraining = out.setdefault("retraining", {})
        for old in moved:
            new = LEGACY_RETRAINING_KEYS[old]
            if new in retraining:
                raise ConfigError(f"{old}: given also as retraining.{new}; keep one")
            retraining[new] = out.pop(old)
            changes.append(f"{old} -> retraining.{new}")
    return out, changes


def check_current(data: dict, path: Path, folder: Path) -> None:
    """Refuse the stored config ``data`` of ``path`` when an upgrade would change it."""
    try:
        _, changes = upgrade_config(data)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    if changes:
        raise ConfigError(
            f"{path} was written by an earlier semial ({'; '.join(changes)}); run "
            f"`semial upgrade {folder}` once, and it reads as before"
        )


def refuse_legacy_overrides(overrides: dict) -> None:
    """Overrides (``--set``, a sweep file) that use an old name are refused with the new."""
    for old, new in LEGACY_RETRAINING_KEYS.items():
        if old in overrides:
            raise ConfigError(f"{old}: an earlier semial's name; it is retraining.{new} now")
    if "device" in overrides:
        raise ConfigError(
            "device: where a run goes is not a config key but the session's choice: pass "
            "--device (semial campaign, semial sweep; a sweep file's top-level device = ...) "
            "or run_campaign(device=...)"
        )
