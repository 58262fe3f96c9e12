"""The user's files: atomic writes, output-folder refusals, folder replacement, the lock."""

import os
import threading
import time

import pytest

from sim3d.errors import UserError
from sim3d.files import (
    FolderInUseError,
    FolderLock,
    OutputError,
    check_output_file,
    check_output_folder,
    drop_temporaries,
    locked,
    new_folder,
    replace_folder,
    write_atomic,
)


@pytest.fixture
def umask_022():
    before = os.umask(0o022)
    yield
    os.umask(before)


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_write_atomic_takes_bytes_text_or_a_writer(tmp_path, umask_022):
    assert write_atomic(tmp_path / "a.bin", b"\x00\x01") == tmp_path / "a.bin"
    write_atomic(tmp_path / "sub" / "deeper" / "b.txt", "grüße")  # parents are created
    write_atomic(tmp_path / "c.bin", lambda f: f.write(b"written by a function"))
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "sub" / "deeper" / "b.txt").read_bytes() == "grüße".encode()
    assert (tmp_path / "c.bin").read_bytes() == b"written by a function"
    # the umask's permissions (mkstemp alone would leave 0600), and no temporary left
    assert {(tmp_path / n).stat().st_mode & 0o777 for n in ("a.bin", "c.bin")} == {0o644}
    assert _names(tmp_path) == ["a.bin", "c.bin", "sub"]


def test_the_umask_is_read_without_changing_it(monkeypatch):
    # A heartbeat thread writes status.json while the run writes its files: the umask must
    # never be 0 for a moment, so it is read, not set and restored (on Linux).
    from sim3d import files

    before = os.umask(0o027)
    try:
        calls = []
        monkeypatch.setattr(files.os, "umask", lambda mask: calls.append(mask) or 0o027)
        assert files._umask() == 0o027
        assert calls == [] or not os.path.exists("/proc/self/status")
    finally:
        monkeypatch.undo()
        os.umask(before)


def test_write_atomic_replaces_whole_or_keeps_the_old_file(tmp_path):
    path = write_atomic(tmp_path / "state.json", "old")
    write_atomic(path, "new")
    assert path.read_text() == "new"

    def half_then_crash(f):
        f.write(b"half of a fi")
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError, match="killed mid-write"):
        write_atomic(path, half_then_crash)
    assert path.read_text() == "new"  # the old content, not half of the new
    assert _names(tmp_path) == ["state.json"]  # the temporary file is removed


def test_output_folder_missing_or_empty_is_fine(tmp_path):
    kw = dict(marker="scene.toml", kind="scene folder", force=False)
    assert check_output_folder(tmp_path / "new", **kw) is False
    assert not (tmp_path / "new").exists()  # checking creates nothing
    (tmp_path / "empty").mkdir()
    assert check_output_folder(tmp_path / "empty", **kw) is False


def test_output_folder_of_the_same_kind_needs_force(tmp_path):
    (tmp_path / "scene").mkdir()
    (tmp_path / "scene" / "scene.toml").write_text("")
    kw = dict(marker="scene.toml", kind="scene folder")
    with pytest.raises(OutputError, match="already holds a scene folder; pass --force"):
        check_output_folder(tmp_path / "scene", force=False, **kw)
    with pytest.raises(OutputError, match="pass --replace to replace it"):
        check_output_folder(tmp_path / "scene", force=False, flag="--replace", **kw)
    assert check_output_folder(tmp_path / "scene", force=True, **kw) is True


def test_the_current_directory_or_one_holding_it_is_never_an_output_folder(tmp_path, monkeypatch):
    # What fuzzing found (2026-12-24): `semial report RUN --out . --force` run inside a
    # report folder replaced the current directory, leaving the shell in a deleted folder.
    report = tmp_path / "report"
    (report / "figures").mkdir(parents=True)
    (report / "report.md").write_text("# old")
    kw = dict(marker="report.md", kind="report folder", force=True)
    for cwd, out in ((report, "."), (report / "figures", ".."), (report, str(report))):
        monkeypatch.chdir(cwd)
        with pytest.raises(OutputError, match="is the current directory or holds it"):
            check_output_folder(out, **kw)
    monkeypatch.chdir(tmp_path)
    assert check_output_folder("report", **kw) is True  # from outside: replaced as asked
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)
    with pytest.raises(OutputError, match="give a folder inside it"):
        check_output_folder(".", **kw)
    assert (report / "report.md").read_text() == "# old"


def test_output_folder_of_other_things_is_refused_even_with_force(tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("precious")
    (tmp_path / "notes.txt").write_text("also precious")
    for force in (False, True):
        with pytest.raises(OutputError, match="not a run folder \\(it has no config.toml\\)"):
            check_output_folder(thesis, marker="config.toml", kind="run folder", force=force)
        with pytest.raises(OutputError, match="notes.txt is a file, not a run folder"):
            check_output_folder(
                tmp_path / "notes.txt", marker="config.toml", kind="run folder", force=force
            )
    # a folder named like the marker is not the marker file
    (tmp_path / "odd").mkdir()
    (tmp_path / "odd" / "config.toml").mkdir()
    with pytest.raises(OutputError, match="not a run folder"):
        check_output_folder(tmp_path / "odd", marker="config.toml", kind="run folder", force=True)
    assert issubclass(OutputError, UserError)


def test_output_file_suffix_folder_and_force(tmp_path):
    kw = dict(suffix=".pt", kind="checkpoint")
    check_output_file(tmp_path / "model.pt", force=False, **kw)  # missing: fine
    with pytest.raises(OutputError, match="model.ckpt should end in .pt"):
        check_output_file(tmp_path / "model.ckpt", force=True, **kw)
    (tmp_path / "dir.pt").mkdir()
    with pytest.raises(OutputError, match="dir.pt is a folder"):
        check_output_file(tmp_path / "dir.pt", force=True, **kw)
    (tmp_path / "model.pt").write_bytes(b"x")
    with pytest.raises(OutputError, match="model.pt exists; pass --force"):
        check_output_file(tmp_path / "model.pt", force=False, **kw)
    check_output_file(tmp_path / "model.pt", force=True, **kw)
    assert (tmp_path / "model.pt").read_bytes() == b"x"  # checking changes nothing


def test_new_folder_lies_hidden_beside_the_target(tmp_path, umask_022):
    tmp = new_folder(tmp_path / "out" / "report")
    assert tmp.parent == tmp_path / "out"
    assert tmp.name.startswith(".report.") and tmp.name.endswith(".tmp")
    assert tmp.is_dir() and not any(tmp.iterdir())
    assert tmp.stat().st_mode & 0o777 == 0o755  # mkdtemp alone gives 0700
    assert new_folder(tmp_path / "out" / "report") != tmp


@pytest.mark.parametrize("before", ["missing", "empty", "full"])
def test_replace_folder_moves_the_new_one_in_and_leaves_nothing_else(tmp_path, before):
    target = tmp_path / "scene"
    if before != "missing":
        target.mkdir()
    if before == "full":
        (target / "old.txt").write_text("old")
    tmp = new_folder(target)
    (tmp / "new.txt").write_text("new")
    assert replace_folder(tmp, target) == target
    assert _names(target) == ["new.txt"]
    assert _names(tmp_path) == ["scene"]  # neither the temporary nor the old folder is left


def test_lock_makes_a_second_holder_wait(tmp_path):
    events = []

    def hold(name, pause):
        with locked(tmp_path / "cache" / "entry"):
            events.append(f"{name} in")
            time.sleep(pause)
            events.append(f"{name} out")

    with locked(tmp_path / "cache" / "entry"):
        # flock locks belong to open file descriptions: another thread's open() must wait
        second = threading.Thread(target=hold, args=("second", 0.0))
        second.start()
        time.sleep(0.3)
        events.append("first out")
    second.join(5)
    assert events == ["first out", "second in", "second out"]
    assert (tmp_path / "cache" / "entry.lock").is_file()  # the lock file sits beside the entry
    assert not (tmp_path / "cache" / "entry").exists()  # the entry itself is not created


def test_a_folder_lock_refuses_a_second_holder_and_leaves_nothing(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    with FolderLock(folder, kind="run folder") as lock:
        assert lock.held
        with pytest.raises(FolderInUseError, match=f"{folder} is in use: .* this run folder"):
            FolderLock(folder, kind="run folder").acquire()
    assert not lock.held
    with FolderLock(folder):  # released: the next one takes it
        pass
    assert _names(tmp_path) == ["run"] and _names(folder) == []  # no lock file anywhere


def test_a_waiting_folder_lock_gets_the_folder_once_it_is_free(tmp_path):
    events = []

    def wait_for_it():
        with FolderLock(tmp_path, wait=True):
            events.append("second in")

    with FolderLock(tmp_path):
        second = threading.Thread(target=wait_for_it)
        second.start()
        time.sleep(0.3)
        events.append("first out")
    second.join(5)
    assert events == ["first out", "second in"]


def test_a_dropped_folder_lock_is_released(tmp_path):
    FolderLock(tmp_path).acquire()  # never released by hand: the object's end releases it
    with FolderLock(tmp_path):
        pass


def test_drop_temporaries_deletes_what_killed_writers_left_and_nothing_else(tmp_path):
    folder = tmp_path / "sweep"
    (folder / ".report.6pirgyhg.tmp").mkdir(parents=True)  # new_folder's, mid-report
    (folder / ".report.6pirgyhg.tmp" / "curves_vs_images.png").write_bytes(b"png")
    (folder / ".results.csv.k2j1.tmp").write_text("trial,mission\n")  # write_atomic's
    kept = {
        "results.csv": "trial,mission\n",
        ".ray-session": "pid 1 0.0",
        "report/report.md": "# report\n",
        "frontier-seed0/.state.json.x1.tmp": "{",  # a subfolder's: its owner drops it
        "notes.tmp": "a user's file, not hidden",
    }
    for name, text in kept.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)

    assert drop_temporaries(folder) == [".report.6pirgyhg.tmp", ".results.csv.k2j1.tmp"]
    left = sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
    assert left == sorted(kept)
    assert all((folder / name).read_text() == text for name, text in kept.items())
    assert drop_temporaries(folder) == [] and drop_temporaries(tmp_path / "missing") == []
