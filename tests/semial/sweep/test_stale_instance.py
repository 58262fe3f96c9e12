"""semial.sweep.runner's clean-up of what a killed driver's local Ray instance left (fast:
no Ray; fake session folders and a stand-in process)."""

import subprocess
import sys
import time

from semial.sweep.runner import SESSION_FILE, _end_stale_instance


def _stand_in(session):
    """A process whose command line names ``session``, as Ray's GCS and raylet do."""
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", str(session)])


def test_a_driver_killed_while_ray_started_is_found_by_its_pid(tmp_path, monkeypatch):
    # Ray names a session folder after the pid that started it, before the driver can
    # write the folder's name down: the note holds that pid, and the time.
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    ray_dir = tmp_path / "ray"
    ours = ray_dir / "session_2026-12-24_02-15-18_415511_4242"
    other = ray_dir / "session_2026-12-24_02-15-19_000001_4243"  # another driver's
    for folder in (ours, other):
        (folder / "logs").mkdir(parents=True)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / SESSION_FILE).write_text(f"pid 4242 {time.time() - 2:.3f}")
    gcs, bystander = _stand_in(ours), _stand_in(other)
    try:
        _end_stale_instance(sweep)
        assert gcs.poll() is not None  # killed (and reaped by psutil's wait)
        assert bystander.poll() is None  # untouched
    finally:
        for proc in (gcs, bystander):
            proc.kill()
            proc.wait()
    assert not ours.exists() and other.exists()
    assert not (sweep / SESSION_FILE).exists()


def test_a_session_folder_older_than_the_note_is_never_touched(tmp_path, monkeypatch):
    # The same pid, but a folder made long before the note (a pid reused since): kept.
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    old = tmp_path / "ray" / "session_2026-12-20_10-00-00_000001_4242"
    old.mkdir(parents=True)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / SESSION_FILE).write_text(f"pid 4242 {time.time() + 3600:.3f}")
    _end_stale_instance(sweep)
    assert old.exists() and not (sweep / SESSION_FILE).exists()


def test_a_named_session_and_a_damaged_note(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    session = tmp_path / "ray" / "session_2026-12-24_02-15-18_415511_99"
    session.mkdir(parents=True)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / SESSION_FILE).write_text(str(session))
    _end_stale_instance(sweep)
    assert not session.exists()
    keep = tmp_path / "precious"  # not a session folder of Ray's: never removed
    keep.mkdir()
    for note in (str(keep), "pid x y", "pid"):
        (sweep / SESSION_FILE).write_text(note)
        _end_stale_instance(sweep)
        assert keep.exists() and not (sweep / SESSION_FILE).exists()
