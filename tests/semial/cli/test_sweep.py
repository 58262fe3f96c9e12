"""``semial sweep --dry-run``: where each trial stands, read from the folder, with nothing
started, created or changed."""

import json

from tests.semial.cli.runner import semial_cli

SPEC = """
preset = "smoke"
[grid]
seed = [0, 1, 2]
"""


def _listing(folder):
    return sorted((p.relative_to(folder), p.stat().st_mtime_ns) for p in folder.rglob("*"))


def test_dry_run_lists_every_trial_and_changes_nothing(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "sweep"
    (out / "seed0").mkdir(parents=True)
    rows = [{"mission": m, "miou": 0.1 * (m + 1), "wall_time_s": 60.0} for m in range(2)]
    (out / "seed0" / "state.json").write_text(json.dumps({"missions": rows}))
    (out / "seed1").mkdir()
    (out / "seed1" / "state.json").write_text(json.dumps({"missions": rows[:1]}))
    (out / "seed1" / "error.txt").write_text("Traceback ...\nValueError: it broke\n")
    before = _listing(out)
    result = semial_cli("sweep", spec, "--out", out, "--dry-run")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["seed0", "2/2", "missions", "mIoU", "0.200", "2", "min", "finished"]
    assert lines[1].endswith("failed: ValueError: it broke") and "1/2 missions" in lines[1]
    assert lines[2].startswith("seed2") and lines[2].endswith("would run")
    assert lines[3] == "3 trials, 1 finished; nothing was started"
    assert _listing(out) == before
    missing = tmp_path / "none"
    assert semial_cli("sweep", spec, "--out", missing, "--dry-run").exit_code == 0
    assert not missing.exists()


def test_dry_run_names_the_phase_an_unfinished_trial_last_reported(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "sweep"
    (out / "seed0").mkdir(parents=True)
    rows = [{"mission": 0, "miou": 0.25, "wall_time_s": 600.0}]
    (out / "seed0" / "state.json").write_text(json.dumps({"missions": rows}))
    status = {"phase": "training", "updated": "2026-12-23T22:10:00+00:00", "eta_s": 1800}
    (out / "seed0" / "status.json").write_text(json.dumps(status))
    result = semial_cli("sweep", spec, "--out", out, "--dry-run")
    assert result.exit_code == 0, result.output
    line = result.stdout.splitlines()[0]
    assert line.endswith(
        "1/2 missions  mIoU 0.250  10 min  would resume "
        "(last: training at 2026-12-23T22:10:00+00:00, 30 min left)"
    ), line
