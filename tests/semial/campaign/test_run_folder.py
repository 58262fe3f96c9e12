"""Run folders: creation, refusals, resume, the commit point and the clean-up on resume."""

import hashlib
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from semial.campaign import RunFolder, RunFolderError, campaign_preset, with_overrides
from semial.campaign.records import METRICS_COLUMNS
from semial.config_io import load_toml
from semial.storage.arrays import DamagedFileError
from semial.storage.frames import FrameStore
from sim3d.files import FolderInUseError

HEADER = ",".join(METRICS_COLUMNS)


def config(**overrides):
    return with_overrides(campaign_preset("smoke"), overrides)


def row(mission, **extra):
    """A metrics row as the campaign commits it (with columns that metrics.csv leaves out)."""
    return {
        "mission": mission,
        "planner": "frontier",
        "strategy": "semi",
        "seed": 0,
        "human_images": 5 * (mission + 1),
        "human_pixels": 1500 * (mission + 1),
        "pseudo_pixels": 300,
        "train_images": 4,
        "train_steps": 40,
        "miou": 0.25 + mission / 10,
        "accuracy": 0.5,
        "ece": 0.125,
        "flight_time_s": 88.5,
        "human_clicks": 0,
        "human_seconds": 60.0 * (mission + 1),
        "validation_images": 2,
        "validation_pixels": 80,
        "validation_seconds": 4.0,
        "pseudo_accuracy": 0.75,
        "wall_time_s": 9.75,
        "train_time_s": 6.5,
        "images": 7,
        "iou": [0.5, None],
        **extra,
    }


def listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture
def run(tmp_path):
    with RunFolder.open(tmp_path / "run", config(threads=1), resume=False, force=False) as run:
        yield run


def test_a_new_run_folder_holds_the_config_and_an_empty_state(tmp_path):
    run = RunFolder.open(tmp_path / "run", config(threads=0), resume=False, force=False)
    cores = len(os.sched_getaffinity(0))
    assert run.config.threads == cores  # 0 is resolved and saved, so a resume uses the same
    stored = load_toml(tmp_path / "run" / "config.toml")
    assert stored["threads"] == cores and stored["preset"] == "smoke"
    assert RunFolder.stored_config(tmp_path / "run") == run.config
    state = json.loads((tmp_path / "run" / "state.json").read_text())
    digest = state.pop("sha256")  # of the rest, so that a flipped digit is found
    assert state == {"missions": [], "baseline": None, "sessions": []}
    assert digest == hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest()
    assert (tmp_path / "run" / "metrics.csv").read_text() == HEADER + "\n"
    assert (tmp_path / "run" / "timings.csv").read_text() == "mission,wall_time_s,train_time_s\n"
    assert run.completed == 0
    assert listing(tmp_path / "run") == ["config.toml", "metrics.csv", "state.json", "timings.csv"]


def test_missions_commit_in_order_into_state_and_tables(run):
    run.commit_mission(row(0))
    with pytest.raises(RunFolderError, match="mission 2 committed out of order"):
        run.commit_mission(row(2))
    with pytest.raises(RunFolderError, match="mission 0 committed out of order"):
        run.commit_mission(row(0))
    run.commit_mission(row(1))
    assert run.completed == 2
    assert (run.root / "metrics.csv").read_text().splitlines() == [
        HEADER,
        "0,frontier,semi,0,5,1500,300,4,40,0.25,0.5,0.125,88.5,0,60.0,2,80,4.0,0.75",
        "1,frontier,semi,0,10,3000,300,4,40,0.35,0.5,0.125,88.5,0,120.0,2,80,4.0,0.75",
    ]
    assert (run.root / "timings.csv").read_text().splitlines() == [
        "mission,wall_time_s,train_time_s",
        "0,9.75,6.5",
        "1,9.75,6.5",
    ]
    # state.json keeps the whole rows (per-class IoU, image counts)
    assert run.state()["missions"][1]["iou"] == [0.5, None]


def test_sessions_baseline_and_plain_state(run):
    run.record_session({"threads": 1, "device": "cpu"})
    run.save_baseline({"miou": 0.125})
    run.commit_mission(row(0))
    run.record_session({"threads": 2, "device": "cpu"})
    run.set_state("warmup_cost", {"images": 2, "pixels": 20})
    state = RunFolder(run.root, run.config).state()  # read back from disk
    assert state["sessions"] == [
        {"first_mission": 0, "threads": 1, "device": "cpu"},
        {"first_mission": 1, "threads": 2, "device": "cpu"},
    ]
    assert state["baseline"] == {"miou": 0.125}
    assert state["warmup_cost"] == {"images": 2, "pixels": 20}
    assert len(state["missions"]) == 1


def test_an_existing_run_is_left_alone_without_resume_or_force(run):
    run.commit_mission(row(0))
    before = listing(run.root)
    with pytest.raises(RunFolderError, match="exists; pass --resume to continue it or --force"):
        RunFolder.open(run.root, config(threads=1), resume=False, force=False)
    with pytest.raises(RunFolderError, match="--resume and --force contradict"):
        RunFolder.open(run.root, None, resume=True, force=True)
    assert listing(run.root) == before and run.completed == 1


def test_force_replaces_a_run_folder_as_a_whole(run, tmp_path):
    run.commit_mission(row(0))
    run.save_arrays("maps", 0, x=np.zeros(3))
    run.close()
    new = RunFolder.open(run.root, config(threads=1, seed=4), resume=False, force=True)
    assert new.completed == 0 and new.config.seed == 4
    assert listing(run.root) == ["config.toml", "metrics.csv", "state.json", "timings.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # nothing renamed aside


def test_folders_that_are_not_runs_are_never_touched(tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("precious")
    for force in (False, True):
        with pytest.raises(RunFolderError, match="not a semial run folder"):
            RunFolder.open(thesis, config(), resume=False, force=force)
    with pytest.raises(RunFolderError, match=f"cannot resume {thesis}: it is not a run folder"):
        RunFolder.open(thesis, None, resume=True, force=False)
    assert listing(thesis) == ["chapter1.tex"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunFolderError, match="is a file, not a semial run folder"):
        RunFolder.open(tmp_path / "file", config(), resume=False, force=True)
    assert (tmp_path / "file").read_text() == "x"


def test_resume_takes_the_stored_config_and_refuses_changed_options(run):
    run.commit_mission(row(0))
    run.close()
    with RunFolder.open(run.root, None, resume=True, force=False) as resumed:
        assert resumed.config == run.config
    # threads 0 ("whatever this machine has") means: keep the stored count
    with RunFolder.open(run.root, config(threads=0), resume=True, force=False) as same:
        assert same.config.threads == 1
    with pytest.raises(RunFolderError, match="the options differ from the run's config.toml"):
        RunFolder.open(run.root, config(threads=1, seed=3), resume=True, force=False)
    with pytest.raises(RunFolderError, match="the options differ"):
        RunFolder.open(run.root, config(threads=2), resume=True, force=False)
    assert run.completed == 1


@pytest.mark.parametrize(
    ("text", "reason"),
    [("{", "Expecting"), ('{"missions": 3}', "no list of missions"), ("[]", "")],
)
def test_a_damaged_state_is_named_and_nothing_is_removed(run, text, reason):
    run.save_arrays("maps", 4, x=np.zeros(3))  # would be dropped by a resume
    (run.root / "state.json").write_text(text)
    run.close()
    before = listing(run.root)
    with pytest.raises(RunFolderError, match=f"{run.root / 'state.json'} is damaged \\({reason}"):
        RunFolder.open(run.root, None, resume=True, force=False)
    assert listing(run.root) == before


def test_a_damaged_config_is_named(run):
    path = run.root / "config.toml"
    for text in ("threads = [", 'colour = "red"', "seed = -1"):
        path.write_text(text)
        with pytest.raises(RunFolderError, match=f"{path} does not hold a valid config"):
            RunFolder.open(run.root, None, resume=True, force=False)


def test_resume_drops_what_a_cut_off_mission_left(run):
    run.commit_mission(row(0))
    store = FrameStore(run.root / "frames")
    frame = (np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32)) + (
        np.zeros((2, 2), np.uint8),
        np.zeros((2, 2), np.uint8),
        np.eye(4),
    )
    for m in (0, 1):  # mission 0 is committed, mission 1 was killed after writing these
        for kind in ("checkpoints", "maps", "paths", "labels"):
            run.save_arrays(kind, m, x=np.full(2, m))
        run.save_history(m, [{"epoch": 0, "train_loss": 1.0, "val_miou": 0.5, "lr": 1e-3}])
        store.add(m, "waypoint", *frame)
    (run.root / "checkpoints" / "warmup.pt").write_bytes(b"the self strategy's warm-up")
    (run.root / "maps" / ".mission_01.npz.k2j.tmp").write_bytes(b"half a map")
    (run.root / "frames" / "mission_00" / ".0001.npz.x7.tmp").write_bytes(b"half a frame")
    (run.root / ".state.json.q1w.tmp").write_text('{"missions": [')  # killed mid-commit
    (run.root / ".report.a1b.tmp").mkdir()  # `semial demo` killed writing the run's report
    (run.root / ".report.a1b.tmp" / "curves_vs_images.png").write_bytes(b"half a png")
    run.close()

    resumed = RunFolder.open(run.root, None, resume=True, force=False)
    assert resumed.completed == 1
    assert listing(run.root) == [
        "checkpoints",
        "checkpoints/mission_00.npz",
        "checkpoints/warmup.pt",
        "config.toml",
        "frames",
        "frames/mission_00",
        "frames/mission_00/0000.npz",
        "history",
        "history/mission_00.csv",
        "labels",
        "labels/mission_00.npz",
        "maps",
        "maps/mission_00.npz",
        "metrics.csv",
        "paths",
        "paths/mission_00.npz",
        "state.json",
        "timings.csv",
    ]
    np.testing.assert_array_equal(resumed.load_arrays("maps", 0)["x"], [0, 0])


def test_the_training_history_is_one_csv_row_per_epoch(run):
    records = [
        {"epoch": 0, "train_loss": 1.25, "val_miou": float("nan"), "lr": 0.001},
        {"epoch": 1, "train_loss": 0.75, "val_miou": 0.5, "lr": 0.0001},
    ]
    path = run.save_history(2, records)
    assert path == run.root / "history" / "mission_02.csv"
    assert path.read_text().splitlines() == [
        "epoch,train_loss,val_miou,lr",
        "0,1.25,nan,0.001",
        "1,0.75,0.5,0.0001",
    ]


def test_damaged_arrays_are_named(run):
    path = run.save_arrays("paths", 0, path=np.zeros((2, 3)))
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(DamagedFileError, match=f"{path} is damaged.*--force"):
        run.load_arrays("paths", 0)


# --- one writer at a time ---------------------------------------------------------------
_HOLDER = """
import sys, time
from semial.campaign import RunFolder
run = RunFolder.open(sys.argv[1], None, resume=True, force=False)
print("holding", flush=True)
time.sleep(float(sys.argv[2]))
run.commit_mission({"mission": 1, "miou": 0.5})
print("done", flush=True)
"""


def _hold(root, seconds: float) -> subprocess.Popen:
    """A real second process that resumes ``root`` and holds it for ``seconds``."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(root), str(seconds)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "holding"
    return proc


def test_a_folder_in_use_is_refused_before_anything_changes(run):
    run.commit_mission(row(0))
    run.save_arrays("maps", 3, x=np.zeros(3))  # a resume would drop it
    before = listing(run.root)
    for resume, force in ((True, False), (False, True)):
        with pytest.raises(FolderInUseError, match=f"{run.root} is in use: another process"):
            RunFolder.open(run.root, config(threads=1), resume=resume, force=force)
    assert listing(run.root) == before and run.completed == 1
    run.close()  # now free: a resume takes it
    with RunFolder.open(run.root, None, resume=True, force=False) as resumed:
        assert resumed.completed == 1


def test_a_second_process_is_refused_and_a_killed_ones_lock_is_taken_over(run):
    run.commit_mission(row(0))
    run.close()
    holder = _hold(run.root, 60)
    try:
        with pytest.raises(FolderInUseError, match="in use"):
            RunFolder.open(run.root, None, resume=True, force=False)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    # the kernel dropped the dead holder's lock: nothing to clean up, and nothing left behind
    with RunFolder.open(run.root, None, resume=True, force=False) as resumed:
        assert resumed.completed == 1
    assert not [p for p in run.root.parent.iterdir() if p.name != "run"]


def test_waiting_opens_the_folder_once_its_holder_has_finished(run):
    run.commit_mission(row(0))
    run.close()
    holder = _hold(run.root, 1.0)
    with RunFolder.open(run.root, None, resume=True, force=False, wait=True) as resumed:
        # the holder's commit landed before this process could look: nothing interleaved
        assert holder.stdout.readline().strip() == "done"
        assert resumed.completed == 2
    assert holder.wait() == 0


def test_two_new_runs_of_one_folder_cannot_both_begin(tmp_path):
    with RunFolder.open(tmp_path / "run", config(threads=1), resume=False, force=False):
        with pytest.raises(RunFolderError, match="exists; pass --resume"):
            RunFolder.open(tmp_path / "run", config(threads=1), resume=False, force=False)


def test_precision_auto_is_resolved_once_and_kept_on_resume(tmp_path, monkeypatch):
    import semial.model.device as device

    monkeypatch.setattr(device, "_cpu_flags", lambda: {"avx512f", "avx512_bf16"})
    auto = with_overrides(config(threads=1), {"precision": "auto"})
    with RunFolder.open(tmp_path / "run", auto, resume=False, force=False) as run:
        assert run.config.precision == "bfloat16"
    assert 'precision = "bfloat16"' in (tmp_path / "run" / "config.toml").read_text()
    # resumed on a machine without bf16 instructions: the run keeps the arithmetic it began in
    monkeypatch.setattr(device, "_cpu_flags", lambda: {"avx2"})
    with RunFolder.open(tmp_path / "run", auto, resume=True, force=False) as resumed:
        assert resumed.config.precision == "bfloat16"
    fp32 = with_overrides(config(threads=1), {"precision": "float32"})
    with pytest.raises(RunFolderError, match="the options differ"):
        RunFolder.open(tmp_path / "run", fp32, resume=True, force=False)
    with RunFolder.open(tmp_path / "new", auto, resume=False, force=False) as new:
        assert new.config.precision == "float32"


@pytest.fixture
def scene_folder(tmp_path):
    """A scene folder at tmp_path/start/scenes_out/synth; returns the folder runs start in."""
    from tests.fixtures import make_scene

    start = tmp_path / "start"
    make_scene(h=300, w=300).save(start / "scenes_out" / "synth")
    return start


def test_a_run_folder_keeps_its_paths_absolute_and_names_as_names(scene_folder, monkeypatch):
    monkeypatch.chdir(scene_folder)
    given = config(scene="scenes_out/synth", threads=1, pretrain={"weights": "~/m.pt"})
    given = with_overrides(given, {"retraining": {"replay": "buffers/b.npz"}})
    with RunFolder.open("runs/a", given, resume=False, force=False) as run:
        assert run.config.scene == str(scene_folder / "scenes_out" / "synth")
        assert run.config.pretrain.scene == "smoke-source"  # a recipe name stays
        assert run.config.pretrain.weights == os.path.expanduser("~/m.pt")
        assert run.config.retraining.replay == str(scene_folder / "buffers" / "b.npz")
    stored = load_toml(scene_folder / "runs" / "a" / "config.toml")
    assert stored["scene"] == str(scene_folder / "scenes_out" / "synth")
    # The options as given (relative) still resume it from where it started ...
    assert RunFolder.same_run(given, RunFolder.stored_config("runs/a"))
    # ... and from anywhere the folder reads as the same run, its scene there.
    monkeypatch.chdir(scene_folder.parent)
    moved = scene_folder.parent / "moved"
    os.replace(scene_folder / "runs" / "a", moved)
    assert RunFolder.stored_config(moved) == run.config
    RunFolder.check_paths(moved, run.config, ("scene", "evaluation.scene", "pretrain.scene"))


def test_a_scene_that_is_gone_is_one_line_naming_it_and_the_mend(scene_folder, monkeypatch):
    import shutil

    monkeypatch.chdir(scene_folder)
    with RunFolder.open("run", config(scene="scenes_out/synth"), False, False) as run:
        pass
    shutil.move(scene_folder / "scenes_out", scene_folder / "scenes_new")
    synth, where = scene_folder / "scenes_out" / "synth", os.path.join("run", "config.toml")
    with pytest.raises(RunFolderError) as err:
        RunFolder.check_paths("run", run.config)
    assert str(err.value) == (
        f"{where}: scene {synth} is not there; put it back at that path, or set scene in "
        f"{where} to where it is now"
    )
    with pytest.raises(RunFolderError, match=r"pretrain.weights /nowhere/m.pt is not there"):
        gone = with_overrides(run.config, {"pretrain": {"weights": "/nowhere/m.pt"}})
        RunFolder.check_paths("run", gone, ("pretrain.weights",))


def test_an_old_run_with_relative_paths_reads_them_from_the_working_folder(
    scene_folder, monkeypatch
):
    from semial.config_io import write_toml_atomic

    monkeypatch.chdir(scene_folder)
    with RunFolder.open("run", config(scene="scenes_out/synth"), False, False) as run:
        pass
    old = load_toml(scene_folder / "run" / "config.toml")
    old["scene"] = "scenes_out/synth"  # as an earlier semial kept it
    write_toml_atomic(scene_folder / "run" / "config.toml", old)
    stored = RunFolder.stored_config("run")
    assert stored.scene == "scenes_out/synth"  # the stored file is never rewritten on read
    RunFolder.check_paths("run", stored)  # from the folder it started in, as before
    assert RunFolder.same_run(run.config, stored)  # the absolute path names the same folder
    monkeypatch.chdir(scene_folder.parent)
    with pytest.raises(RunFolderError, match=r"scene 'scenes_out/synth' is relative to the "):
        RunFolder.check_paths(scene_folder / "run", stored)


def test_every_committed_run_folder_still_reads():
    # docs/results holds run folders of earlier semials (recipe names, absolute paths of
    # machines they ran on): each reads as a config and a state, as the reports need.
    from pathlib import Path

    results = Path(__file__).resolve().parents[3] / "docs" / "results"
    folders = sorted(p.parent for p in results.rglob("config.toml"))
    assert folders
    for folder in folders:
        config = RunFolder.stored_config(folder)
        assert RunFolder(folder, config).state()["missions"]
