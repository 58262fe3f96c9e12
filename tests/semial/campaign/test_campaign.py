"""End-to-end campaign tests on the smoke preset (a tiny scene, model and budget)."""

import csv
import functools
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

from semial.campaign import (
    CampaignCallback,
    RunFolderError,
    campaign_preset,
    run_campaign,
    with_overrides,
)
from semial.config_io import ConfigError
from semial.storage.arrays import DamagedFileError

pytestmark = pytest.mark.slow  # end-to-end campaigns: the full tier

PLANNER = "frontier"


def smoke(**overrides):
    return with_overrides(campaign_preset("smoke"), {"planner": PLANNER, **overrides})


def read_rows(run):
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


class Recorder(CampaignCallback):
    """What a campaign hands a logger of its own."""

    def __init__(self):
        self.calls = []

    def on_start(self, config, classes, first_mission):
        self.calls.append(("start", first_mission))

    def on_phase(self, mission, phase):
        self.calls.append(("phase", mission, phase))

    def on_train_epoch(self, mission, record, total_steps):
        self.calls.append(("epoch", mission, record.epoch, total_steps))

    def on_mission_end(self, row, result, examples):
        self.calls.append(("end", row["mission"], row["miou"], result.epochs_run, examples))

    def on_end(self, error):
        self.calls.append(("stop", error))


SMOKE_CALLS = Recorder()
"""The hooks the module's smoke run called (test_a_run_tells_its_loggers_every_step)."""


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    # One torch thread here and in the subprocesses below (the config's ``threads``): float
    # sums depend on the thread count, and the resume test compares this run with a
    # killed-and-resumed one.
    out = tmp_path_factory.mktemp("runs") / "smoke"
    threads = torch.get_num_threads()
    result = run_campaign(smoke(threads=1), out, progress=False, callbacks=[SMOKE_CALLS])
    assert torch.get_num_threads() == threads  # the run's count is restored afterwards
    return out, result


def read_events(logdir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(logdir), size_guidance={"scalars": 0, "images": 0})
    events.Reload()
    return events


def test_a_run_tells_its_loggers_every_step(smoke_run):
    from semial.campaign.tracking import PHASES, read_status

    out, result = smoke_run
    calls = SMOKE_CALLS.calls
    assert calls[0] == ("start", 0) and calls[-1] == ("stop", None)
    for m in (0, 1):
        assert [c[2] for c in calls if c[:2] == ("phase", m)] == list(PHASES[1:])
        end = next(c for c in calls if c[:2] == ("end", m))
        assert end[2] == result.rows[m]["miou"]
        epochs = [c for c in calls if c[:2] == ("epoch", m)]
        assert [c[2] for c in epochs] == list(range(end[3]))  # every epoch, in order
        assert all(c[3] == 40 for c in epochs)  # the smoke preset's step budget
        assert end[4] is not None and end[4].prediction.shape == end[4].truth.shape
    # TensorBoard holds what metrics.csv holds; log.txt every phase; status.json the end.
    rows = read_rows(out)
    events = read_events(out / "tensorboard")
    assert [round(e.value, 5) for e in events.Scalars("metrics/miou")] == [
        float(r["miou"]) for r in rows
    ]
    names = json.loads((out / "state.json").read_text())["class_names"]
    assert {f"iou/{n}" for n in names} <= set(events.Tags()["scalars"])
    # history/mission_XX.csv: the re-training curves TensorBoard shows, one after the other
    # over the optimizer steps of both missions, each point with its mission
    mission_of = {e.step: int(e.value) for e in events.Scalars("retrain/mission")}
    loss = events.Scalars("retrain/loss")
    assert [e.step for e in loss] == sorted(mission_of)
    assert loss[-1].step == sum(int(r["train_steps"]) for r in rows)
    for m in (0, 1):
        with open(out / "history" / f"mission_{m:02d}.csv", newline="") as f:
            history = list(csv.DictReader(f))
        curve = [round(e.value, 4) for e in loss if mission_of[e.step] == m]
        assert [round(float(r["train_loss"]), 4) for r in history] == curve
    log = (out / "log.txt").read_text()
    assert "session: start" in log and "mission 1: re-fusing" in log
    assert log.rstrip().endswith("session: end")
    status = read_status(out)
    assert (status["phase"], status["missions_done"], status["eta_s"]) == ("finished", 2, 0)


def test_a_failing_logger_never_hides_what_stopped_the_run(tmp_path):
    class Broken(CampaignCallback):
        def on_phase(self, mission, phase):
            raise ValueError(f"stopped while {phase}")

        def on_end(self, error):
            raise RuntimeError("the logger's own failure")

    from semial.campaign.tracking import read_status

    with pytest.raises(ValueError, match="stopped while flying"):
        run_campaign(smoke(threads=1), tmp_path / "run", progress=False, callbacks=[Broken()])
    # The loggers before it were told: status.json and log.txt say what stopped the run.
    assert read_status(tmp_path / "run")["detail"] == "ValueError: stopped while flying"
    assert "session: stopped by ValueError" in (tmp_path / "run" / "log.txt").read_text()


def test_metrics_csv_holds_the_per_class_iou_of_state_json(smoke_run):
    out, _ = smoke_run
    state = json.loads((out / "state.json").read_text())
    for row, stored in zip(read_rows(out), state["missions"], strict=True):
        for name, value in zip(state["class_names"], stored["iou"], strict=True):
            assert row[f"iou_{name}"] == ("" if value is None else str(value))


def test_smoke_campaign_writes_two_plausible_rows(smoke_run):
    out, result = smoke_run
    rows = read_rows(out)
    assert [int(r["mission"]) for r in rows] == [0, 1]
    budget = campaign_preset("smoke").mission.budget_s
    for r in rows:
        assert 0.0 <= float(r["miou"]) <= 1.0
        assert 0.0 <= float(r["accuracy"]) <= 1.0
        assert 0.0 <= float(r["ece"]) <= 1.0
        assert 0 < float(r["flight_time_s"]) <= budget
        assert int(r["human_images"]) > 0 and int(r["human_pixels"]) > 0
        assert r["planner"] == PLANNER and r["strategy"] == "semi"
    # Label cost only grows; sparse labels stay sparse (alpha pixels per image at most).
    assert int(rows[1]["human_images"]) > int(rows[0]["human_images"])
    alpha = campaign_preset("smoke").labelling.human_alpha
    assert int(rows[1]["human_pixels"]) <= alpha * int(rows[1]["human_images"])
    for name in (
        "config.toml",
        "state.json",
        "checkpoints/mission_01.pt",
        "maps/mission_01.npz",
        "paths/mission_01.npz",
        "labels/mission_01.npz",
    ):
        assert (out / name).is_file(), name
    assert len(list((out / "frames" / "mission_00").glob("*.npz"))) >= 2


def test_existing_run_is_not_overwritten_without_force(smoke_run):
    out, _ = smoke_run
    before = _listing(out)
    with pytest.raises(RunFolderError, match="--resume .* --force"):
        run_campaign(smoke(), out, progress=False)
    assert _listing(out) == before


def test_metrics_hold_only_what_the_config_decides(smoke_run):
    out, result = smoke_run
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "wall_time_s" not in header and "train_steps" in header
    timings = (out / "timings.csv").read_text().splitlines()
    assert timings[0] == "mission,wall_time_s,train_time_s" and len(timings) == 3
    for row in result.rows:
        # At most the step budget, in whole validation intervals.
        assert 0 < row["train_steps"] <= 40 and row["train_steps"] % 10 == 0


def test_the_overview_prior_steers_mission_0_and_is_read_back_on_resume(smoke_run, tmp_path):
    import numpy as np

    plain, _ = smoke_run
    out = tmp_path / "informed"
    result = run_campaign(smoke(threads=1, knowledge={"prior": "overview"}), out, progress=False)
    with np.load(out / "prior.npz") as prior:
        grid, cell = prior["grid"], float(prior["cell_m"])
    assert grid.ndim == 2 and np.all(np.isfinite(grid)) and grid.max() > grid.min() >= 0
    assert cell > 0
    with np.load(plain / "paths/mission_00.npz") as a, np.load(out / "paths/mission_00.npz") as b:
        assert not np.array_equal(a["waypoints"], b["waypoints"])  # the prior reached the planner
    resumed = run_campaign(None, out, resume=True, progress=False)
    assert resumed.rows == result.rows
    (out / "prior.npz").write_bytes(b"cut")
    before = _listing(out)
    with pytest.raises(DamagedFileError, match="prior.npz is damaged"):
        run_campaign(None, out, resume=True, progress=False)
    assert _listing(out) == before  # named before anything is written


MISSION_0_MOMENTS = (  # (a file of mission 0 on disk, then up to this many seconds more)
    ("frames/mission_00/0001.npz", 0.5),  # flying
    ("labels/mission_00.npz", 3.0),  # training (about 6 s)
    ("checkpoints/mission_00.pt", 0.3),  # re-fusing, saving the map
)


def _kill_when(proc, ready, delay_s: float = 0.0) -> None:
    """SIGKILL ``proc`` ``delay_s`` after ``ready()`` first holds."""
    deadline = time.time() + 600
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"the run ended before it could be killed: {proc.stderr.read()}")
        if time.time() > deadline:
            pytest.fail("the run never reached the moment to kill it")
        time.sleep(0.02)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_a_terminated_run_says_it_stopped_and_resumes(smoke_run, tmp_path):
    """SIGTERM (a batch scheduler's stop) in the first mission: exit 143, status.json says
    "stopped" (not its last phase forever), and a resume ends as the uninterrupted run."""
    out_ref, _ = smoke_run
    out = tmp_path / "terminated"
    cmd = [sys.executable, "-m", "semial", "campaign", "--preset", "smoke", "--planner"]
    cmd += [PLANNER, "--out", str(out), "--threads", "1", "--quiet"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 600
    while not any((out / "frames" / "mission_00").glob("*.npz")):
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read()
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait() == 143
    assert b"terminated" in proc.stderr.read()
    status = json.loads((out / "status.json").read_text())
    assert status["phase"] == "stopped" and "Terminated" in status["detail"]
    subprocess.run([*cmd, "--resume"], env=env, check=True, capture_output=True)
    assert (out / "metrics.csv").read_bytes() == (out_ref / "metrics.csv").read_bytes()


def test_resume_after_sigkills_gives_the_same_metrics(smoke_run, tmp_path):
    """Killed at a (seeded) random moment of the first mission, resumed, killed again in
    the second mission, resumed to the end by two processes at once (one is refused): the
    uninterrupted run's metrics.csv, byte for byte. (benchmarks/kill_campaign.py does this
    at 20 random moments.)"""
    out_ref, _ = smoke_run
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "semial",
        "campaign",
        "--preset",
        "smoke",
        "--planner",
        PLANNER,
        "--out",
        str(out),
        "--threads",
        "1",
        "--quiet",
    ]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    state = out / "state.json"

    def missions() -> int:
        return len(json.loads(state.read_text())["missions"]) if state.is_file() else -1

    def start(*extra):
        return subprocess.Popen(
            [*cmd, *extra], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )

    rng = random.Random(13)
    moment, most_s = rng.choice(MISSION_0_MOMENTS)
    _kill_when(start(), lambda: (out / moment).is_file(), rng.uniform(0.0, most_s))
    assert missions() == 0 and read_rows(out) == []  # killed inside the first mission
    assert any((out / "frames" / "mission_00").glob("*.npz"))  # it left files to drop

    # Kill in the middle of the second mission, once its first frames are on disk.
    second = start("--resume")
    _kill_when(
        second, lambda: missions() == 1 and any((out / "frames" / "mission_01").glob("*.npz"))
    )
    assert len(read_rows(out)) == 1  # the finished mission survived the kill

    # Two resumes at once (two terminals): one runs, the other is refused in one line.
    twins = [start("--resume") for _ in range(2)]
    codes = [proc.wait() for proc in twins]
    errors = [proc.stderr.read().decode() for proc in twins]
    assert sorted(codes) == [0, 2], errors
    refused = errors[codes.index(2)].strip().splitlines()
    assert len(refused) == 1 and f"{out} is in use" in refused[0], refused
    assert (out / "metrics.csv").read_bytes() == (out_ref / "metrics.csv").read_bytes()
    assert len(list((out / "frames" / "mission_01").glob("*.npz"))) == len(
        list((out_ref / "frames" / "mission_01").glob("*.npz"))
    )
    sessions = json.loads(state.read_text())["sessions"]
    assert [(s["first_mission"], s["threads"]) for s in sessions] == [(0, 1), (0, 1), (1, 1)]
    assert [s["device"] for s in sessions] == ["cpu"] * 3  # auto without CUDA
    assert "threads = 1" in (out / "config.toml").read_text()
    # Each mission is logged once, after its commit, however often it was begun.
    assert [e.step for e in read_events(out / "tensorboard").Scalars("metrics/miou")] == [0, 1]
    log = (out / "log.txt").read_text()
    assert log.count("session: start") == 2 and log.count("session: resume at mission 1") == 1


class CutInTraining(CampaignCallback):
    """Stands for the process dying in mission 1's re-training, after its second epoch."""

    class Cut(Exception):
        pass

    def on_train_epoch(self, mission, record, total_steps):
        if mission == 1 and record.epoch == 2:
            raise self.Cut


def test_a_run_cut_off_in_re_training_goes_on_from_its_progress(smoke_run, tmp_path, monkeypatch):
    """The re-training's progress file (written after every epoch here) takes a resumed run
    on from the cut-off epoch, not from the first step, to the uninterrupted run's
    metrics.csv, byte for byte; the file is gone once the mission is done."""
    import semial.campaign.campaign as campaign_module
    from semial.training import train

    out_ref, _ = smoke_run
    out = tmp_path / "cut"
    monkeypatch.setattr(campaign_module, "train", functools.partial(train, save_every_s=0))
    with pytest.raises(CutInTraining.Cut):
        run_campaign(smoke(threads=1), out, progress=False, callbacks=[CutInTraining()])
    progress = out / "checkpoints" / "training_progress.pt"
    assert progress.is_file() and len(read_rows(out)) == 1
    resumed = Recorder()
    run_campaign(None, out, resume=True, progress=False, callbacks=[resumed])
    assert (out / "metrics.csv").read_bytes() == (out_ref / "metrics.csv").read_bytes()
    assert not progress.exists()
    epochs = [c[2] for c in resumed.calls if c[0] == "epoch" and c[1] == 1]
    assert epochs[0] == 2  # the re-training went on from the cut, not from epoch 0
    log = (out / "log.txt").read_text()
    assert "mission 1: re-training went on from step 20" in log


def test_evaluation_retrainings_score_the_data_and_leave_the_campaign_as_it_was(
    smoke_run, tmp_path
):
    """Two evaluation re-trainings at the last mission: the row's eval_miou is the mean of
    the campaign's own test mIoU and theirs, and everything the campaign itself does
    (metrics.csv, the maps, the checkpoints) is byte for byte the run without them."""
    import numpy as np

    out_ref, _ = smoke_run
    out = tmp_path / "evaluated"
    config = smoke(threads=1, evaluation={"retrainings": 2, "retrain_missions": "last"})
    run_campaign(config, out, progress=False)
    assert (out / "metrics.csv").read_bytes() == (out_ref / "metrics.csv").read_bytes()
    for folder in ("maps", "checkpoints"):
        names = sorted(p.name for p in (out / folder).iterdir())
        assert names == sorted(p.name for p in (out_ref / folder).iterdir())
        if folder == "maps":
            for name in names:
                assert (out / folder / name).read_bytes() == (out_ref / folder / name).read_bytes()
    rows = json.loads((out / "state.json").read_text())["missions"]
    first, last = rows
    assert first["eval_mious"] is None and first["eval_miou"] is None
    assert first["eval_train_time_s"] == 0.0
    mious = last["eval_mious"]
    assert len(mious) == 2 and all(0 < v <= 1 for v in mious) and mious[0] != mious[1]
    assert last["eval_miou"] == pytest.approx(np.mean([last["miou"], *mious]), abs=1e-5)
    assert last["eval_train_time_s"] > 0
    assert not list((out / "checkpoints").glob("evaluation_progress_*"))


def test_evaluation_retrainings_need_the_pretrained_start():
    with pytest.raises(ConfigError, match="evaluation re-trainings start from the pre-trained"):
        smoke(evaluation={"retrainings": 1}, retraining={"start": "finetune"})


def test_a_self_run_cut_off_in_its_warm_up_goes_on_from_its_progress(tmp_path, monkeypatch):
    """The ``self`` strategy's warm-up training before mission 0 keeps its progress as a
    re-training does: cut after its second epoch and resumed, the run ends as the
    uninterrupted one."""
    import semial.campaign.campaign as campaign_module
    from semial.training import train

    config = smoke(threads=1, missions=1, labelling={"strategy": "self"})
    reference = tmp_path / "whole"
    run_campaign(config, reference, progress=False, tensorboard=False)
    seen = []

    def cut_in_warm_up(*args, on_epoch=None, **kwargs):
        if on_epoch is not None:  # a mission's re-training: as it is
            return train(*args, on_epoch=on_epoch, save_every_s=0, **kwargs)

        def cut(record, total):
            seen.append(record.epoch)
            if record.epoch == 2 and seen.count(2) == 1:  # once: the resume goes on
                raise CutInTraining.Cut

        return train(*args, on_epoch=cut, save_every_s=0, **kwargs)

    out = tmp_path / "cut"
    monkeypatch.setattr(campaign_module, "train", cut_in_warm_up)
    with pytest.raises(CutInTraining.Cut):
        run_campaign(config, out, progress=False, tensorboard=False)
    assert (out / "checkpoints" / "training_progress.pt").is_file()
    assert not (out / "checkpoints" / "warmup.pt").exists()
    assert seen == [0, 1, 2]
    run_campaign(None, out, resume=True, progress=False, tensorboard=False)
    assert seen[3] == 2  # the warm-up went on from its third epoch, where it was cut
    assert (out / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"planner": "zigzag"}, "planner: unknown planner 'zigzag'"),
        ({"labelling": {"strategy": "lazy"}}, "labelling.strategy: unknown strategy 'lazy'"),
        ({"mission": {"budget_s": 0}}, "mission.budget_s: input should be greater than 0"),
        ({"mission": {"budget_s": 1e308}}, "mission.budget_s: input should be less than or"),
        ({"mission": {"budgett_s": 10}}, r"unknown key\(s\) budgett_s .* budget_s"),
        ({"mission": {"starts": [[0.5]]}}, r"mission.starts: too few values"),
        ({"mission": {"starts": []}}, r"mission: starts: give at least one start"),
        ({"seed": True}, "seed: input should be a valid integer, got True"),
        ({"seed": 10**20}, "seed: input should be less than or equal to 4294967295"),
        ({"labelling": {"human_beta": 2.0}}, "labelling.human_beta: input should be less than"),
        (
            {"retraining": {"steps": 0}},
            "retraining.steps: input should be greater than or equal to 1",
        ),
        (
            {"retraining": {"validate_every": 50}},
            "retraining: validate_every: 50 steps exceed steps 40",
        ),
        ({"evaluation": {"test_fraction": 1.5}}, "evaluation.test_fraction: input should be less"),
        ({"mission": {"altitude_m": 80.0}}, "mission.altitude_m: 80.0 m lies outside the flight"),
        ({"planner_options": {"altitudes_m": "abc"}}, "planner_options.altitudes_m: input should"),
        ({"planner_options": {"name": "x"}}, r"unknown key\(s\) name in planner_options"),
        ({"device": "cpu"}, "device: where a run goes is not a config key but the session"),
    ],
)
def test_bad_configs_are_refused_when_built(overrides, match):
    with pytest.raises(ConfigError, match=match):
        with_overrides(campaign_preset("smoke"), overrides)


def _listing(folder):
    return sorted((p.relative_to(folder), p.stat().st_size) for p in folder.rglob("*"))


def test_runs_that_may_not_start_lose_nothing(smoke_run, tmp_path):
    from sim3d.scene import SceneError

    out, _ = smoke_run
    before = _listing(out)
    with pytest.raises(RunFolderError, match="options differ"):
        run_campaign(smoke(seed=5), out, resume=True, progress=False)
    with pytest.raises(SceneError, match="no scene recipe 'nowhere'"):
        run_campaign(smoke(scene="nowhere"), out, force=True, progress=False)
    with pytest.raises(RunFolderError, match="contradict"):
        run_campaign(smoke(), out, resume=True, force=True, progress=False)
    assert _listing(out) == before

    if not torch.cuda.is_available():
        from semial.model.device import DeviceError

        with pytest.raises(DeviceError, match="cuda"):
            run_campaign(smoke(), tmp_path / "gpu", progress=False, device="cuda")
        assert not (tmp_path / "gpu").exists()
        with pytest.raises(DeviceError, match="cuda"):  # a resume on a missing GPU too
            run_campaign(None, out, resume=True, device="cuda", progress=False)
        assert _listing(out) == before

    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("precious")
    with pytest.raises(RunFolderError, match="not a semial run folder"):
        run_campaign(smoke(), thesis, force=True, progress=False)
    assert (thesis / "chapter1.tex").read_text() == "precious"
    assert [p.name for p in thesis.iterdir()] == ["chapter1.tex"]
    with pytest.raises(SceneError, match="no scene recipe"):
        run_campaign(smoke(scene="nowhere"), tmp_path / "new", progress=False)
    assert not (tmp_path / "new").exists()


def test_viz_exports_the_run_and_streams_a_mission(smoke_run, tmp_path):
    import numpy as np

    from semial.campaign.mission import MissionLog
    from semial.mapping import load_map
    from semial.viz import LiveMission, export_run_html
    from tests.fixtures import decode_commands

    out, _ = smoke_run
    html = export_run_html(out, tmp_path / "run.html")
    assert 1e5 < html.stat().st_size < 20e6
    paths = {path for _, path in decode_commands(html.read_text())}
    assert {"/sim3d/missions/mission_00", "/sim3d/missions/mission_01", "/sim3d/map"} <= paths

    live = LiveMission(smoke(), update_map_every=1)
    try:
        assert live.url.startswith("http://127.0.0.1:")
        with np.load(out / "paths" / "mission_00.npz") as data:
            log = MissionLog(waypoints=list(data["waypoints"]), path=[data["path"]])
        live.on_waypoint(0, log, load_map(out / "maps" / "mission_00.npz"))
        paths = {path for _, path in decode_commands(live.viewer.static_html())}
        assert {"/sim3d/missions/00", "/sim3d/camera", "/sim3d/map"} <= paths
    finally:
        live.viewer.close()


@pytest.fixture(scope="module")
def clicks_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "clicks"
    labelling = {"strategy": "clicks", "clicks": {"per_mission": 5}, "cost": {"click_s": 3.0}}
    return out, run_campaign(smoke(threads=1, labelling=labelling), out, progress=False)


def test_the_cost_model_totals_on_smoke_campaigns(smoke_run, clicks_run):
    header = (smoke_run[0] / "metrics.csv").read_text().splitlines()[0]
    assert (
        ",flight_time_s,human_clicks,human_seconds,validation_images,validation_pixels,"
        "validation_seconds,pseudo_accuracy,iou_"
    ) in header
    for row in read_rows(smoke_run[0]):  # semi: 2.4 s per sparse human pixel
        assert int(row["human_clicks"]) == 0
        assert float(row["human_seconds"]) == pytest.approx(2.4 * int(row["human_pixels"]))
    rows = read_rows(clicks_run[0])  # clicks: 3 s per click (overridden), pixels free
    assert [int(r["human_clicks"]) for r in rows] == [5, 10]
    assert [float(r["human_seconds"]) for r in rows] == [15.0, 30.0]


def test_strategy_clicks_runs_a_smoke_campaign_end_to_end(clicks_run, tmp_path):
    import numpy as np

    from semial.labelling.clicks import Answers
    from semial.mapping import load_map
    from semial.viz import export_run_html
    from sim3d.recipes import resolve_scene
    from tests.fixtures import decode_commands

    out, result = clicks_run
    assert [r["strategy"] for r in result.rows] == ["clicks", "clicks"]
    final = load_map(out / "maps" / "mission_01.npz")
    answered = []
    for m in (0, 1):
        with np.load(out / "clicks" / f"mission_{m:02d}.npz") as data:
            answers = Answers.from_arrays(dict(data))
        assert len(answers) == 5 and np.all(np.diff(answers.score) <= 0)
        # Fixed in the map for good: re-fusion with the re-trained models kept them.
        np.testing.assert_array_equal(
            final.human_class_of(answers.voxel_ids), answers.voxel_classes()
        )
        assert np.all(final.train_count_of(answers.voxel_ids) >= 1)  # counted as training data
        answered.append(answers.voxel_ids)
    assert np.sum(final.human_classes() != 255) == sum(map(len, answered))
    for r in result.rows:  # every human pixel comes from an answered segment
        assert 0 < r["human_images"] <= r["train_images"] and r["human_pixels"] > 0

    html = export_run_html(out, tmp_path / "clicks.html")
    cmds = decode_commands(html.read_text())
    assert {"/sim3d/clicks/mission_00", "/sim3d/clicks/mission_01", "/sim3d/map"} <= {
        path for _, path in cmds
    }
    # The last mission's answered voxels, coloured by the class answered.
    (geom,) = cmds[("set_object", "/sim3d/clicks/mission_01")]["object"]["geometries"]
    colours = geom["data"]["attributes"]["color"]["array"].data
    colours = np.frombuffer(colours, np.uint8).reshape(-1, 3)
    table = resolve_scene(campaign_preset("smoke").scene).classes
    np.testing.assert_array_equal(colours, table.colourise(answers.voxel_classes()[None])[0])


def test_the_report_puts_clicks_against_semi_in_seconds(smoke_run, clicks_run, tmp_path):
    from semial.analysis.report import write_report

    report = write_report([smoke_run[0], clicks_run[0]], tmp_path / "report").read_text()
    assert (tmp_path / "report" / "curves_vs_seconds.png").is_file()
    assert "| frontier / clicks | 1 | 1 |" in report and " | 10 | 30 | " in report
    table = report.split("## Clicks to reach semi's final mIoU")[1].split("##")[0]
    semi = read_rows(smoke_run[0])[-1]
    level, spent = float(semi["miou"]), float(semi["human_seconds"])
    assert f"| frontier / clicks | {level:.3f} | {spent:.0f} |" in table


@pytest.fixture
def small_disk(tmp_path):
    """A 16 MB tmpfs (a file system that fills up), mounted for the test; skipped where
    mounting is not allowed (not root, or a container without the capability)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    cmd = ["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mnt)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True)
    except FileNotFoundError:
        pytest.skip("no mount command here")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _one_error_line(cmd: list[str], **env: str) -> str:
    """Run the CLI ``cmd`` (one thread); it must refuse with exit code 2 and exactly one
    line on stderr, no traceback. Returns that line."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", **env)
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    return lines[0]


def test_a_full_disk_is_one_line_and_resume_ends_as_the_uninterrupted_run(smoke_run, small_disk):
    out_ref, _ = smoke_run
    out = small_disk / "run"
    filler = small_disk / "filler"
    free = shutil.disk_usage(small_disk).free
    filler.write_bytes(b"\0" * (free - 3_000_000))  # the run folder needs ~10 MB
    cmd = [sys.executable, "-m", "semial", "campaign", "--preset", "smoke"]
    cmd += ["--planner", PLANNER, "--out", str(out), "--threads", "1", "--quiet"]
    line = _one_error_line(cmd)
    assert line.startswith("error: no space left on the file system of ") and str(out) in line
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # no half-written file

    filler.unlink()  # space freed: the run continues where it stopped
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    subprocess.run([*cmd, "--resume"], env=env, check=True, capture_output=True)
    assert (out / "metrics.csv").read_bytes() == (out_ref / "metrics.csv").read_bytes()


def test_a_full_cache_disk_is_one_line_and_the_next_run_builds_the_entries(
    smoke_run, small_disk, tmp_path
):
    out_ref, _ = smoke_run
    cache = small_disk / "cache"
    filler = small_disk / "filler"
    free = shutil.disk_usage(small_disk).free
    filler.write_bytes(b"\0" * (free - 200_000))  # a scene and a checkpoint need more
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "semial", "campaign", "--preset", "smoke"]
    cmd += ["--planner", PLANNER, "--out", str(out), "--threads", "1", "--quiet"]
    line = _one_error_line(cmd, SEMIAL_CACHE=str(cache))
    assert line.startswith("error: no space left on the file system of ") and str(cache) in line
    left = [p for p in cache.rglob("*") if p.is_file()]
    assert not [p for p in left if p.name.endswith(".tmp")]  # no half-written entry
    assert not [p for p in left if p.suffix in (".pt", ".npz")]  # no entry that a run trusts

    filler.unlink()  # space freed: the entries are built and the run goes on as usual
    again = [*cmd, "--resume"] if (out / "config.toml").is_file() else cmd
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", SEMIAL_CACHE=str(cache))
    subprocess.run(again, env=env, check=True, capture_output=True)
    assert (out / "metrics.csv").read_bytes() == (out_ref / "metrics.csv").read_bytes()


@pytest.fixture(scope="module")
def first_of_two(tmp_path_factory):
    """A run folder with mission 0 of 2 committed (what a kill after mission 0 leaves; made
    by a 1-mission run whose config then asks for 2, so no kill timing is involved), and
    that folder resumed undamaged (the reference)."""
    root = tmp_path_factory.mktemp("damaged")
    base = root / "base"
    run_campaign(smoke(threads=1, missions=1), base, progress=False)
    config = base / "config.toml"
    config.write_text(config.read_text().replace("missions = 1\n", "missions = 2\n"))
    ref = root / "ref"
    shutil.copytree(base, ref)
    run_campaign(None, ref, resume=True, progress=False)
    return base, ref


def _damage(path, how: str) -> None:
    data = bytearray(path.read_bytes())
    if how == "cut":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif how == "flip":
        mid = len(data) // 2
        data[mid : mid + 8] = bytes(b ^ 0xFF for b in data[mid : mid + 8])
        path.write_bytes(bytes(data))
    else:  # one digit of a metric: still valid JSON, a wrong number without the checksum
        text = path.read_text()
        key = '"miou": 0.'
        at = text.index(key) + len(key)
        path.write_text(text[:at] + str((int(text[at]) + 1) % 10) + text[at + 1 :])


@pytest.mark.parametrize(
    "name, how",
    [
        ("state.json", "cut"),
        ("state.json", "flip"),
        ("state.json", "digit"),
        ("config.toml", "cut"),
        ("checkpoints/mission_00.pt", "cut"),
        ("checkpoints/mission_00.pt", "flip"),
        ("maps/mission_00.npz", "cut"),
        ("maps/mission_00.npz", "flip"),
        ("labels/mission_00.npz", "cut"),
        ("frames/mission_00/0003.npz", "flip"),
    ],
)
def test_a_damaged_file_is_named_in_one_line_and_nothing_changes(first_of_two, tmp_path, name, how):
    base, _ = first_of_two
    out = tmp_path / "run"
    shutil.copytree(base, out)
    _damage(out / name, how)
    before = sorted((p, p.read_bytes()) for p in out.rglob("*") if p.is_file())
    cmd = [sys.executable, "-m", "semial", "campaign", "--out", str(out), "--resume", "--quiet"]
    assert str(out / name) in _one_error_line(cmd)
    assert sorted((p, p.read_bytes()) for p in out.rglob("*") if p.is_file()) == before


def test_a_damaged_metrics_csv_is_written_again_from_the_state(first_of_two, tmp_path):
    base, ref = first_of_two
    out = tmp_path / "run"
    shutil.copytree(base, out)
    _damage(out / "metrics.csv", "cut")
    run_campaign(None, out, resume=True, progress=False)
    assert (out / "metrics.csv").read_bytes() == (ref / "metrics.csv").read_bytes()


class _StopAfterMission0(CampaignCallback):
    def on_mission_end(self, row, result, examples):
        raise KeyboardInterrupt  # as Ctrl-C just after mission 0 is committed


def test_a_run_folder_travels_resume_and_report_from_another_folder(tmp_path, monkeypatch):
    """Started in one folder on a scene folder given relative to it, stopped after mission
    0; moved, then resumed and reported from another folder: it finishes its missions on
    the scene it started with."""
    from semial.analysis.report import load_run
    from sim3d.recipes import resolve_scene
    from tests.semial.cli.runner import semial_cli

    start, elsewhere = tmp_path / "start", tmp_path / "elsewhere"
    resolve_scene("smoke").save(start / "scenes_out" / "synth")
    elsewhere.mkdir()
    monkeypatch.chdir(start)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(
            smoke(threads=1, scene="scenes_out/synth"),
            "runs/a",
            progress=False,
            callbacks=[_StopAfterMission0()],
        )
    monkeypatch.chdir(elsewhere)
    moved = tmp_path / "moved"
    shutil.move(start / "runs" / "a", moved)
    result = semial_cli("campaign", "--resume", "--out", moved, "--quiet", "--no-tensorboard")
    assert result.exit_code == 0, result.output
    rows = load_run(moved).rows
    assert [r["mission"] for r in rows] == [0, 1]
    assert load_run(moved).config.scene == str(start / "scenes_out" / "synth")
    result = semial_cli("report", moved, "--out", "report")
    assert result.exit_code == 0, result.output
    assert "| frontier / semi | 1 | 1 |" in (elsewhere / "report" / "report.md").read_text()


def _start_script_run(out):
    """A campaign run from Python (not the ``semial`` command, which has its own SIGTERM
    handler), in a subprocess, once it has stored its first frame."""
    code = (
        "import sys; from semial.campaign import campaign_preset, run_campaign, with_overrides\n"
        "run_campaign(with_overrides(campaign_preset('smoke'), {'threads': 1}), sys.argv[1],"
        " progress=False, tensorboard=False)"
    )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.time() + 600
    while not any((out / "frames" / "mission_00").glob("*.npz")):
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read()
        time.sleep(0.02)
    return proc


def test_a_script_run_stopped_by_sigterm_or_sigkill_reads_as_stopped(tmp_path):
    """run_campaign from a script: SIGTERM unwinds it as Ctrl-C (status.json says
    "stopped"); after SIGKILL the file keeps its last phase, and read_status says "stopped"
    since its process is gone."""
    from semial.campaign.tracking import read_status

    proc = _start_script_run(tmp_path / "terminated")
    proc.send_signal(signal.SIGTERM)
    proc.wait()
    assert b"Terminated" in proc.stderr.read()
    status = json.loads((tmp_path / "terminated" / "status.json").read_text())
    assert status["phase"] == "stopped" and status["detail"].startswith("Terminated")

    proc = _start_script_run(tmp_path / "killed")
    proc.kill()
    proc.wait()
    on_disk = json.loads((tmp_path / "killed" / "status.json").read_text())
    assert on_disk["phase"] not in ("stopped", "finished") and on_disk["pid"] == proc.pid
    status = read_status(tmp_path / "killed")
    assert status["phase"] == "stopped" and status["last_phase"] == on_disk["phase"]
    assert status["detail"].startswith(f"its process {proc.pid} is no longer running")
