"""A real local Ray instance runs small smoke sweeps (one torch thread per trial)."""

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner

from semial.campaign import run_campaign
from semial.cli import app
from semial.config_io import write_toml_atomic
from semial.sweep import parse_spec, run_sweep

pytestmark = pytest.mark.slow

GRID = {
    "preset": "smoke",
    "cpus_per_trial": 1,
    "set": {"missions": 1},
    "grid": {"planner": ["coverage", "frontier"], "seed": [0, 1]},
}


def ray_sessions():
    """The session folders of Ray instances in the system temp directory."""
    return set((Path(tempfile.gettempdir()) / "ray").glob("session_2*"))


def listing(folder):
    return sorted((p.relative_to(folder), p.stat().st_mtime_ns) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweeps") / "grid"
    before = ray_sessions()
    result = run_sweep(parse_spec(GRID), out)
    assert ray_sessions() <= before  # the local instance's session folder went with it
    return out, result


def test_a_2x2_grid_runs_every_trial_into_its_run_folder(grid_sweep):
    out, result = grid_sweep
    names = ["coverage-seed0", "coverage-seed1", "frontier-seed0", "frontier-seed1"]
    assert [t.name for t in result.trials] == names
    assert not result.failed
    for name in names:
        rows = (out / name / "metrics.csv").read_text().splitlines()
        assert len(rows) == 2 and rows[1].startswith("0,")
        assert "threads = 1" in (out / name / "config.toml").read_text()
    report = (out / "report" / "report.md").read_text()
    assert "| coverage / semi | 0 | 2 |" in report and "| frontier / semi | 0 | 2 |" in report
    assert (out / "sweep.toml").is_file()
    leftovers = [p for p in out.rglob("*") if p.suffix in (".lock", ".tmp")]
    assert not leftovers  # the trials' locks were their folders themselves


def test_a_second_invocation_does_nothing(grid_sweep):
    out, _ = grid_sweep
    before = listing(out)
    start = time.perf_counter()
    result = run_sweep(parse_spec(GRID), out)
    assert time.perf_counter() - start < 10  # no Ray instance, no campaign
    assert not result.failed and listing(out) == before


def test_a_sweep_of_another_spec_is_refused(grid_sweep):
    from sim3d.files import OutputError

    out, _ = grid_sweep
    before = listing(out)
    with pytest.raises(OutputError, match="holds a sweep of another spec"):
        run_sweep(parse_spec(dict(GRID, set={"missions": 2})), out)
    assert listing(out) == before


def test_results_csv_has_every_mission_with_the_swept_keys(grid_sweep):
    import csv

    out, _ = grid_sweep
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    header = list(rows[0])
    assert header[:4] == ["trial", "planner", "seed", "mission"]  # swept keys, then metrics
    assert "miou" in header and any(c.startswith("iou_") for c in header)
    names = ["coverage-seed0", "coverage-seed1", "frontier-seed0", "frontier-seed1"]
    assert [r["trial"] for r in rows] == names  # one mission each
    assert [(r["planner"], r["seed"]) for r in rows] == [
        ("coverage", "0"), ("coverage", "1"), ("frontier", "0"), ("frontier", "1")
    ]  # fmt: skip
    for r in rows:
        with open(out / r["trial"] / "metrics.csv", newline="") as f:
            (metrics,) = list(csv.DictReader(f))
        assert {c: r[c] for c in metrics} == metrics  # planner and seed among them


def test_a_spec_that_adds_grid_values_continues_the_sweep(grid_sweep, tmp_path):
    import shutil

    from semial.config_io import load_toml

    out = tmp_path / "grid"
    shutil.copytree(grid_sweep[0], out)
    before = {name: listing(out / name) for name in ("coverage-seed0", "frontier-seed1")}
    wider = dict(GRID, grid={"planner": ["coverage", "frontier"], "seed": [0, 1, 2]})
    result = run_sweep(parse_spec(wider), out)
    assert {"coverage-seed2", "frontier-seed2"} <= {t.name for t in result.trials}
    assert not result.failed and (out / "frontier-seed2" / "metrics.csv").is_file()
    assert {name: listing(out / name) for name in before} == before  # not run again
    assert load_toml(out / "sweep.toml") == wider


def auto_precision_copy(grid_sweep, tmp_path):
    """A copy of the grid sweep as if its spec had left the precision to "auto": its trials
    recorded float32 (the smoke preset's), as on a CPU without bfloat16."""
    import shutil

    out = tmp_path / "grid"
    shutil.copytree(grid_sweep[0], out)
    auto = dict(GRID, set={"missions": 1, "precision": "auto"})
    write_toml_atomic(out / "sweep.toml", auto)
    assert 'precision = "float32"' in (out / "coverage-seed0" / "config.toml").read_text()
    return out, auto


def test_trials_left_are_refused_where_auto_resolves_to_another_precision(
    grid_sweep, tmp_path, monkeypatch
):
    import shutil

    import semial.model.device as device
    from sim3d.files import OutputError

    out, auto = auto_precision_copy(grid_sweep, tmp_path)
    shutil.rmtree(out / "frontier-seed1")  # a trial not yet begun
    before = listing(out)
    monkeypatch.setattr(device, "native_bfloat16", lambda d: True)  # a CPU with AVX-512 BF16
    with pytest.raises(OutputError) as err:
        run_sweep(parse_spec(auto), out)
    message = str(err.value)
    assert "ran in float32" in message and "resolves to bfloat16" in message
    assert "(frontier-seed1)" in message and '[set] precision = "float32"' in message
    assert listing(out) == before  # nothing started, nothing changed


def test_a_spec_that_pins_auto_to_the_trials_precision_continues_the_sweep(grid_sweep, tmp_path):
    from semial.config_io import load_toml
    from sim3d.files import OutputError

    out, auto = auto_precision_copy(grid_sweep, tmp_path)
    trials = {name: listing(out / name) for name in ("coverage-seed0", "frontier-seed1")}
    # pinning another precision than the trials ran in is another spec
    other = dict(GRID, set={"missions": 1, "precision": "bfloat16"})
    with pytest.raises(OutputError, match="holds a sweep of another spec"):
        run_sweep(parse_spec(other), out)
    pinned = dict(GRID, set={"missions": 1, "precision": "float32"})
    result = run_sweep(parse_spec(pinned), out)
    assert not result.failed and all(s.finished for s in result.trials)
    assert {name: listing(out / name) for name in trials} == trials  # none ran again
    assert load_toml(out / "sweep.toml") == pinned


def test_trials_run_by_an_older_preset_are_refused(grid_sweep, monkeypatch):
    from dataclasses import replace

    from semial.campaign.config import PRESETS
    from sim3d.files import OutputError

    out, _ = grid_sweep
    before = listing(out)
    monkeypatch.setitem(
        PRESETS,
        "smoke",
        replace(PRESETS["smoke"], retraining=replace(PRESETS["smoke"].retraining, steps=39)),
    )
    with pytest.raises(OutputError, match="4 trial folder.s. in .* another config"):
        run_sweep(parse_spec(GRID), out)
    assert listing(out) == before


def test_a_preset_with_precision_auto_resumes_its_trials(grid_sweep, monkeypatch):
    # A trial stores what "auto" resolved to (float32 here); the spec still says "auto".
    from dataclasses import replace

    from semial.campaign.config import PRESETS

    out, _ = grid_sweep
    before = listing(out)
    monkeypatch.setitem(PRESETS, "smoke", replace(PRESETS["smoke"], precision="auto"))
    result = run_sweep(parse_spec(GRID), out)
    assert not result.failed and len(result.trials) == 4
    assert listing(out) == before  # every trial was finished: none ran again


def test_finished_trials_kept_as_their_small_files_count_as_finished(grid_sweep, tmp_path):
    # A long study commits each finished trial's small files (docs/results/study/README.md):
    # copied back into a sweep folder they are not run again, and the report reads them.
    import shutil

    from semial.analysis.report import load_run

    out, _ = grid_sweep
    seed0 = dict(GRID, grid={"planner": ["coverage", "frontier"], "seed": [0]})
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "sweep.toml").write_text(tomli_w.dumps(seed0))
    for trial in ("coverage-seed0", "frontier-seed0"):
        (kept / trial).mkdir()
        for name in ("config.toml", "state.json", "metrics.csv", "timings.csv"):
            shutil.copy(out / trial / name, kept / trial)
        shutil.copytree(out / trial / "paths", kept / trial / "paths")
    before = {trial: listing(kept / trial) for trial in ("coverage-seed0", "frontier-seed0")}
    result = run_sweep(parse_spec(seed0), kept)
    assert not result.failed and [t.name for t in result.trials] == [
        "coverage-seed0",
        "frontier-seed0",
    ]
    assert {trial: listing(kept / trial) for trial in before} == before  # none ran again
    assert "| frontier / semi | 0 | 1 |" in (kept / "report" / "report.md").read_text()
    for trial in ("coverage-seed0", "frontier-seed0"):
        assert load_run(kept / trial).rows == load_run(out / trial).rows


def test_a_driver_killed_while_writing_the_report_leaves_nothing_after_the_rerun(
    grid_sweep, tmp_path
):
    # The chaos run (benchmarks/chaos_sweep.py) once found a driver SIGKILLed inside
    # write_report: its temporary report folder stayed beside the report for good.
    import shutil

    out, _ = grid_sweep
    killed = tmp_path / "killed"
    shutil.copytree(out, killed)
    shutil.rmtree(killed / "report")
    (killed / ".report.6pirgyhg.tmp").mkdir()
    (killed / ".report.6pirgyhg.tmp" / "curves_vs_images.png").write_bytes(b"half a png")
    (killed / ".results.csv.k2j1.tmp").write_text("trial,mis")
    trials = {t: listing(killed / t) for t in ("coverage-seed0", "frontier-seed1")}
    result = run_sweep(parse_spec(GRID), killed)
    assert not result.failed
    assert not list(killed.rglob("*.tmp"))
    assert (killed / "report" / "report.md").read_text() == (
        out / "report" / "report.md"
    ).read_text()
    assert {t: listing(killed / t) for t in trials} == trials  # no trial ran again


def test_a_second_driver_of_a_sweep_folder_is_refused(grid_sweep):
    import ray

    from sim3d.files import FolderInUseError, FolderLock

    out, _ = grid_sweep
    before = listing(out)
    with FolderLock(out):  # another driver (another terminal) runs this sweep
        for force in (False, True):
            with pytest.raises(FolderInUseError, match=f"{out} is in use: .* sweep folder"):
                run_sweep(parse_spec(GRID), out, force=force)
    assert listing(out) == before and not ray.is_initialized()


def test_bad_specs_are_refused_before_ray_or_any_folder(tmp_path):
    import ray

    runner = CliRunner()
    for text, match in (
        ('preset = "smoke"\nsett = 1\n', "unknown key(s) sett"),
        ('preset = "smoke"\n[grid]\nseed = []\n', "grid.seed must be a non-empty list"),
        ('preset = "smoke"\n[grid]\nplanner = ["zigzag"]\n', "unknown planner 'zigzag'"),
        ('preset = "smoke"\n[grid]\nscene = ["/nonexistent/dir"]\n', "no scene recipe"),
    ):
        (tmp_path / "spec.toml").write_text(text)
        result = runner.invoke(
            app, ["sweep", str(tmp_path / "spec.toml"), "--out", str(tmp_path / "o")]
        )
        assert result.exit_code != 0 and match in str(result.exception)
        assert not (tmp_path / "o").exists() and not ray.is_initialized()


def test_trials_equal_serial_campaigns(grid_sweep, tmp_path):
    out, _ = grid_sweep
    trial = parse_spec(GRID).trials[0]
    serial = run_campaign(trial.config, tmp_path / "serial", progress=False)
    assert (out / trial.name / "metrics.csv").read_bytes() == (
        serial.run / "metrics.csv"
    ).read_bytes()


def test_a_trial_that_raises_leaves_the_others_finished(tmp_path):
    spec = dict(
        GRID,
        # The second trial's config is valid, but its map cannot be allocated when the
        # mission starts.
        grid={"planner": ["frontier"], "seed": [0], "map.initial_capacity": [1 << 16, 1 << 40]},
    )
    (tmp_path / "spec.toml").write_bytes(tomli_w.dumps(spec).encode())
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["sweep", str(tmp_path / "spec.toml"), "--out", str(out)])
    good, bad = (
        "frontier-seed0-initial_capacity65536",
        "frontier-seed0-initial_capacity1099511627776",
    )
    assert result.exit_code == 1, result.output
    assert f"1 of 2 trials did not finish: {bad}" in result.output
    assert "MemoryError" in (out / bad / "error.txt").read_text()
    assert len((out / good / "metrics.csv").read_text().splitlines()) == 2
    assert not (out / good / "error.txt").exists()


def test_a_killed_driver_reruns_to_the_uninterrupted_metrics(grid_sweep, tmp_path):
    spec = dict(GRID, grid={"planner": ["frontier"], "seed": [0]})
    (tmp_path / "spec.toml").write_bytes(tomli_w.dumps(spec).encode())
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "semial", "sweep", str(tmp_path / "spec.toml"), "--out", str(out)]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    frames, deadline = out / "frontier-seed0" / "frames" / "mission_00", time.time() + 600
    while time.time() < deadline:  # kill mid-mission, once its first frames are on disk
        if frames.is_dir() and any(frames.glob("*.npz")):
            break
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended before it could be killed: {proc.stderr.read()}")
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = time.time()
    assert not (out / "frontier-seed0" / "metrics.csv").read_text().splitlines()[1:]
    # The trial's worker ends with its driver (watch_driver), so its run folder is free at
    # once, not after the minute or two Ray takes to notice.
    from sim3d.files import FolderInUseError, FolderLock

    while True:
        try:
            FolderLock(out / "frontier-seed0").acquire().release()
            break
        except FolderInUseError:
            assert time.time() - killed_at < 15, "the killed driver's worker runs on"
            time.sleep(0.2)
    killed_session = (out / ".ray-session").read_text()  # the killed driver's instance
    assert Path(killed_session).name.endswith(f"_{proc.pid}")
    subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=900)
    uninterrupted = grid_sweep[0] / "frontier-seed0" / "metrics.csv"
    assert (out / "frontier-seed0" / "metrics.csv").read_bytes() == uninterrupted.read_bytes()
    # The rerun ended what the killed driver's Ray instance left: processes and folder.
    import psutil

    assert not Path(killed_session).exists() and not (out / ".ray-session").exists()
    left = [
        p
        for p in psutil.process_iter(["cmdline"])
        if killed_session in " ".join(p.info["cmdline"] or ())
    ]
    assert left == []


def test_a_cluster_given_by_address_runs_the_same_trials(grid_sweep, tmp_path):
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)  # two Ray nodes as local processes
    try:
        spec = parse_spec(dict(GRID, grid={"planner": ["frontier"], "seed": [0, 1]}))
        result = run_sweep(spec, tmp_path / "out", address=cluster.address)
    finally:
        cluster.shutdown()
    assert not result.failed
    for name in ("frontier-seed0", "frontier-seed1"):
        got = (tmp_path / "out" / name / "metrics.csv").read_bytes()
        assert got == (grid_sweep[0] / name / "metrics.csv").read_bytes()


def test_a_trial_worker_ends_when_its_driver_is_gone():
    import psutil

    from semial.sweep.runner import watch_driver

    me = (os.getpid(), psutil.Process().create_time())
    exits = []
    watch_driver(me, poll_s=0.05, exit=exits.append)
    time.sleep(0.3)
    assert exits == []  # this process runs: nothing happens
    driver = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.5)"])
    identity = (driver.pid, psutil.Process(driver.pid).create_time())
    thread = watch_driver(identity, poll_s=0.05, exit=exits.append)
    driver.wait()
    thread.join(timeout=5)
    assert exits == [3]
    later = (os.getpid(), me[1] + 1.0)  # a pid now used by a later process: not the driver
    watch_driver(later, poll_s=0.05, exit=exits.append).join(timeout=5)
    assert exits == [3, 3]
