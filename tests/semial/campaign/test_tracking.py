"""The campaign's loggers on hand-made rows (tests/semial/campaign/test_campaign.py checks
them on a smoke campaign): log.txt, status.json and TensorBoard event files read back with
TensorBoard's own reader."""

import json
import math
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from semial.campaign import campaign_preset
from semial.campaign.tracking import (
    PHASES,
    Callbacks,
    CampaignCallback,
    Examples,
    LogFile,
    StatusFile,
    TensorBoardLog,
    read_status,
    status_line,
)
from semial.training.trainer import EpochRecord, TrainResult
from sim3d.classes import ClassTable

CLASSES = ClassTable(("road", "roof", "tree"), ((128, 128, 128), (200, 0, 0), (0, 160, 0)))
CONFIG = campaign_preset("smoke")


def row(mission: int, miou: float, wall_s: float = 60.0) -> dict:
    return {
        "mission": mission,
        "miou": miou,
        "accuracy": 0.8,
        "ece": 0.05,
        "human_images": 10 * (mission + 1),
        "human_pixels": 1000 * (mission + 1),
        "human_seconds": 2400.0 * (mission + 1),
        "human_clicks": 0,
        "pseudo_pixels": 0,
        "wall_time_s": wall_s,
        "train_time_s": wall_s / 2,
        "iou": [0.5, None, 0.25],
    }


def result(losses=(1.5, 1.2, 1.1)) -> TrainResult:
    history = tuple(EpochRecord(e, v, 0.3 + 0.1 * e, 1e-3) for e, v in enumerate(losses))
    return TrainResult(
        best_epoch=len(losses) - 1,
        best_val_miou=0.5,
        epochs_run=len(losses),
        steps=10 * len(losses),
        total_steps=40,
        stopped_early=True,
        weight_decay=0.0,
        lrs=(1e-3,) * 10 * len(losses),
        history=history,
    )


def examples(n: int = 2) -> Examples:
    rng = np.random.default_rng(0)
    return Examples(
        rgb=rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8),
        truth=rng.integers(0, 3, (n, 8, 8), dtype=np.uint8),
        prediction=rng.integers(0, 3, (n, 8, 8), dtype=np.uint8),
        uncertainty=rng.uniform(0, 2.0, (n, 8, 8)).astype(np.float32),
    )


def read_events(logdir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(logdir), size_guidance={"scalars": 0, "images": 0})
    events.Reload()
    return events


def test_tensorboard_event_files_hold_scores_curves_images_and_hparams(tmp_path):
    log = TensorBoardLog(tmp_path)
    log.on_start(CONFIG, CLASSES, 0)
    log.on_mission_end(row(0, 0.4), result(), examples())
    log.on_mission_end(row(1, 0.5), result((1.4, 1.0)), examples())
    log.on_end(None)
    events = read_events(tmp_path / "tensorboard")
    assert [(e.step, e.value) for e in events.Scalars("metrics/miou")] == [
        (0, pytest.approx(0.4)),
        (1, pytest.approx(0.5)),
    ]
    assert [e.value for e in events.Scalars("labels/human_images")] == [10, 20]
    assert [e.value for e in events.Scalars("iou/road")] == [0.5, 0.5]
    assert all(math.isnan(e.value) for e in events.Scalars("iou/roof"))  # absent class
    # one curve per quantity over the steps of all missions: mission 0 trained 3 epochs of
    # 10 steps (steps 10, 20, 30), mission 1 two more (40, 50)
    loss = [(e.step, round(e.value, 3)) for e in events.Scalars("retrain/loss")]
    assert loss == [(10, 1.5), (20, 1.2), (30, 1.1), (40, 1.4), (50, 1.0)]
    assert [(e.step, e.value) for e in events.Scalars("retrain/mission")] == [
        (10, 0), (20, 0), (30, 0), (40, 1), (50, 1)
    ]  # fmt: skip
    val = [(e.step, round(e.value, 3)) for e in events.Scalars("retrain/val_miou")]
    assert val == [(10, 0.3), (20, 0.4), (30, 0.5), (40, 0.3), (50, 0.4)]
    assert [e.value for e in events.Scalars("retrain/lr")] == [pytest.approx(1e-3)] * 5
    assert not [t for t in events.Tags()["scalars"] if "_mission_" in t]  # no tag per mission
    tags = events.Tags()["images"]
    assert sorted(tags) == [f"examples/{k}" for k in ("prediction", "rgb", "truth", "uncertainty")]
    assert [e.step for e in events.Images("examples/truth")] == [0, 1]

    from tensorboard.backend.event_processing.plugin_event_accumulator import (
        EventAccumulator as PluginAccumulator,
    )
    from tensorboard.plugins.hparams import plugin_data_pb2

    plugins = PluginAccumulator(str(tmp_path / "tensorboard"))
    plugins.Reload()
    content = plugins.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/session_start_info"]
    ).session_start_info
    assert start.hparams["planner"].string_value == CONFIG.planner
    assert start.hparams["mission.budget_s"].number_value == CONFIG.mission.budget_s
    experiment = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/experiment"]
    ).experiment
    assert "metrics/miou" in [m.name.tag for m in experiment.metric_infos]


def test_a_resumed_run_adds_no_second_hparams_session(tmp_path):
    done = []
    for first in (0, 1):
        log = TensorBoardLog(tmp_path, done)
        log.on_start(CONFIG, CLASSES, first)
        log.on_mission_end(row(first, 0.4 + first / 10), result(), None)
        log.on_end(None)
        done.append({**row(first, 0.4), "train_steps": 30})
    events = read_events(tmp_path / "tensorboard")  # two event files, one per session
    assert [e.step for e in events.Scalars("metrics/miou")] == [0, 1]
    assert events.Tags()["images"] == []  # no examples handed over
    # the resumed session's curve goes on from the steps of the missions done before
    assert [e.step for e in events.Scalars("retrain/loss")] == [10, 20, 30, 40, 50, 60]


def test_log_file_has_a_timestamped_line_per_step_across_sessions(tmp_path):
    for first in (0, 1):
        log = LogFile(tmp_path)
        log.on_start(CONFIG, CLASSES, first)
        for phase in PHASES[1:]:
            log.on_phase(first, phase)
        log.on_train_epoch(first, EpochRecord(0, 1.25, 0.5, 1e-3), 40)
        log.on_message("a message")
        log.on_end(None if first else KeyboardInterrupt("stopped"))
    lines = (tmp_path / "log.txt").read_text().splitlines()
    texts = [line.split("  ", 1)[1] for line in lines]
    assert texts[0].startswith("session: start (smoke preset")
    assert texts[1:6] == [f"mission 0: {p}" for p in PHASES[1:]]
    assert texts[6] == "mission 0: epoch 1, loss 1.2500, val mIoU 0.5000, lr 1.00e-03"
    assert texts[7:9] == ["a message", "session: stopped by KeyboardInterrupt: stopped"]
    assert texts[9].startswith("session: resume at mission 1 (smoke preset")
    assert texts[10] == "mission 1: flying"
    assert texts[-1] == "session: end"
    assert all(line[:4].isdigit() for line in lines)  # each starts with its ISO time


def test_status_file_names_the_phase_and_estimates_the_time_left(tmp_path, monkeypatch):
    import semial.campaign.tracking as tracking

    now = [1000.0]
    monkeypatch.setattr(tracking.time, "time", lambda: now[0])
    status = StatusFile(tmp_path, total=4, done_rows=[row(0, 0.4, wall_s=600.0)])
    status.on_start(CONFIG, CLASSES, 1)
    assert read_status(tmp_path)["phase"] == "starting"
    status.on_phase(1, "flying")
    now[0] += 120.0
    status.on_phase(1, "training")
    status.on_train_epoch(1, EpochRecord(2, 1.0, 0.512, 1e-3), 40)
    s = read_status(tmp_path)
    # 3 missions left at 600 s each, 120 s into the first of them.
    assert (s["phase"], s["mission"], s["missions_done"], s["eta_s"]) == ("training", 1, 1, 1680)
    assert s["detail"] == "epoch 3, val mIoU 0.512"
    now[0] += 480.0
    status.on_mission_end(row(1, 0.5, wall_s=800.0), result(), None)
    assert read_status(tmp_path)["eta_s"] == 2 * 700  # the mean of 600 and 800 s
    status.on_end(RuntimeError("disk full"))
    s = read_status(tmp_path)
    assert (s["phase"], s["detail"]) == ("stopped", "RuntimeError: disk full")


def test_status_file_of_a_finished_run_and_before_any_mission(tmp_path):
    status = StatusFile(tmp_path, total=1, done_rows=[])
    status.on_start(CONFIG, CLASSES, 0)
    assert read_status(tmp_path)["eta_s"] is None  # nothing to estimate from yet
    status.on_mission_end(row(0, 0.4), result(), None)
    status.on_end(None)
    assert read_status(tmp_path)["phase"] == "finished"
    assert read_status(tmp_path / "nowhere") is None
    (tmp_path / "status.json").write_text("{cut")  # being replaced: no status, no error
    assert read_status(tmp_path) is None


def test_callbacks_call_each_hook_in_order_and_ask_for_examples_if_one_does():
    calls = []

    class Recorder(CampaignCallback):
        def __init__(self, name):
            self.name = name

        def on_phase(self, mission, phase):
            calls.append((self.name, mission, phase))

    both = Callbacks([Recorder("a"), Recorder("b")])
    both.on_phase(3, "flying")
    both.on_message("ignored by both")
    assert calls == [("a", 3, "flying"), ("b", 3, "flying")]
    assert not both.wants_examples
    assert Callbacks([Recorder("a"), TensorBoardLog(".")]).wants_examples


def test_status_json_is_plain_json(tmp_path):
    status = StatusFile(tmp_path, total=2, done_rows=[])
    status.on_start(CONFIG, CLASSES, 0)
    data = json.loads((tmp_path / "status.json").read_text())
    assert set(data) == {
        "phase", "mission", "missions_done", "missions_total", "since", "detail", "updated",
        "eta_s", "pid", "host", "heartbeat",
    }  # fmt: skip
    assert data["pid"] == os.getpid() and data["host"] == socket.gethostname()
    status.on_end(None)


def test_the_heartbeat_goes_on_between_phases_and_stops_with_the_session(tmp_path, monkeypatch):
    import semial.campaign.tracking as tracking

    beats = iter(range(10_000))
    monkeypatch.setattr(tracking, "_now", lambda: f"2026-01-01T00:00:00.{next(beats):06d}")
    status = StatusFile(tmp_path, total=2, done_rows=[], heartbeat_s=0.01)
    status.on_start(CONFIG, CLASSES, 0)
    status.on_phase(0, "training")
    first = read_status(tmp_path, now=0.0)
    deadline = time.time() + 10
    while read_status(tmp_path, now=0.0)["heartbeat"] == first["heartbeat"]:
        assert time.time() < deadline, "no heartbeat within 10 s"
        time.sleep(0.01)
    beaten = read_status(tmp_path, now=0.0)
    assert {k: v for k, v in beaten.items() if k != "heartbeat"} == {
        k: v for k, v in first.items() if k != "heartbeat"
    }  # only the heartbeat moves
    status.on_end(KeyboardInterrupt("stop"))
    assert status._beats is None  # the thread has ended
    ended = (tmp_path / "status.json").read_text()
    time.sleep(0.1)
    assert (tmp_path / "status.json").read_text() == ended  # nothing writes it any more
    assert json.loads(ended)["phase"] == "stopped"


def _status(folder, **fields):
    data = {"phase": "training", "mission": 1, "missions_done": 1, "missions_total": 4}
    data.update(since="2026-01-01T10:00:00+00:00", detail="epoch 3, val mIoU 0.512", eta_s=600)
    (folder / "status.json").write_text(json.dumps({**data, **fields}))


def test_a_run_whose_process_is_gone_or_heartbeat_is_old_reads_as_stopped(tmp_path):
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], text=True,
                          capture_output=True, check=True)  # fmt: skip
    dead = int(gone.stdout)
    here = socket.gethostname()
    beat = "2026-01-01T10:00:00+00:00"
    at = 1767261600.0  # that heartbeat, in seconds since the epoch
    _status(tmp_path, pid=dead, host=here, heartbeat=beat)
    s = read_status(tmp_path, now=at)
    assert (s["phase"], s["last_phase"]) == ("stopped", "training")
    assert s["detail"] == f"its process {dead} is no longer running (last: training)"
    # a process on another machine: judged by its heartbeat alone
    _status(tmp_path, pid=dead, host="elsewhere", heartbeat=beat)
    assert read_status(tmp_path, now=at + 299)["phase"] == "training"
    s = read_status(tmp_path, now=at + 301)
    assert s["phase"] == "stopped" and s["detail"] == f"no heartbeat since {beat} (last: training)"
    # this process, alive, with a recent heartbeat: as written
    _status(tmp_path, pid=os.getpid(), host=here, heartbeat=beat)
    assert read_status(tmp_path, now=at + 10)["phase"] == "training"
    # a status.json of a semial before the heartbeat, and an ended run, stay as they are
    _status(tmp_path)
    assert read_status(tmp_path)["phase"] == "training"
    _status(tmp_path, phase="finished", pid=dead, host=here, heartbeat=beat)
    assert read_status(tmp_path)["phase"] == "finished"


def test_a_status_reads_as_one_line():
    status = {"phase": "training", "mission": 1, "missions_done": 1, "missions_total": 4}
    status.update(since="2026-01-01T10:00:00+00:00", detail="epoch 3, val mIoU 0.512", eta_s=600)
    assert status_line(status) == (
        "training (mission 1), 1/4 missions, epoch 3, val mIoU 0.512, 10 min left, since "
        "2026-01-01T10:00:00+00:00"
    )
    stopped = dict(status, phase="stopped", detail="no heartbeat since X (last: training)")
    assert status_line(stopped) == (
        "stopped, 1/4 missions, no heartbeat since X (last: training), since "
        "2026-01-01T10:00:00+00:00"
    )
    assert status_line(None).startswith("no status.json yet")


def test_loggers_that_never_started_write_nothing_at_the_end(tmp_path):
    # A resume refused before the loggers start (a damaged file) leaves no file behind.
    for logger in (LogFile(tmp_path), StatusFile(tmp_path, 2, []), TensorBoardLog(tmp_path)):
        logger.on_end(RuntimeError("refused"))
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_under_the_log_is_the_one_line_error(tmp_path, monkeypatch):
    import builtins
    import errno

    from sim3d.files import DiskFullError

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    log = LogFile(tmp_path)
    monkeypatch.setattr(builtins, "open", full)
    with pytest.raises(DiskFullError, match=f"no space left on the file system of {tmp_path}"):
        log.on_message("a line")
