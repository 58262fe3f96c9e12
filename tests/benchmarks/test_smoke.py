"""A smoke run of every benchmark at a tiny size (the full tier): each script runs to its
end on this machine and prints its figures. Timings are not judged here (benchmarks compare
against a baseline of the same run; tests never time anything), only that the script works,
so that a change cannot break a benchmark unnoticed (bench_scale.py once did)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

SMOKE_RUNS = {
    "bench_mapping.py": (["--quick"], "load average at end"),
    "bench_mission.py": (["--steps", "2", "--threads", "1"], "ratio sequential / batched step"),
    "chaos_sweep.py": (
        ["--trials", "1", "--kills", "1", "--missions", "1", "--node-kills", "1"],
        "missions lost: 0;",
    ),
    "bench_model.py": (
        ["--quick", "--presets", "cpu", "--batch", "1", "--precisions", "float32"],
        "mc sequential T=",
    ),
    "bench_planning.py": (["--budget", "60", "--starts", "1", "--legs", "3"], "OMPL legs:"),
    "bench_render.py": (["--repeats", "2"], "ratio full frame / crop"),
    "bench_scale.py": (["--quick"], "memory GiB"),
    "fuzz_inputs.py": (["--examples", "40"], "files lost: 0"),
    "kill_campaign.py": (["--kills", "1"], "metrics identical: 1/1 trials"),
}
"""Each benchmark's smallest arguments and a line its output must contain."""

NO_DATA_EXIT = 77
"""fuzz_inputs.py's exit code without the files of ../shared/data it cuts seeds from (its
``NO_DATA_EXIT``): the test skips, as the real-data tests do on such a clone."""


def test_every_benchmark_has_a_smoke_run():
    scripts = {p.name for p in (ROOT / "benchmarks").glob("*.py")}
    assert scripts == set(SMOKE_RUNS)


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMOKE_RUNS))
def test_the_benchmark_runs_at_a_tiny_size(script, tmp_path):
    args, expected = SMOKE_RUNS[script]
    if script == "bench_planning.py":
        args = [*args, "--png-dir", str(tmp_path / "paths")]
    if script in ("kill_campaign.py", "chaos_sweep.py"):
        args = [*args, "--work", str(tmp_path / "work")]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    out = done.stdout + done.stderr
    if script == "fuzz_inputs.py" and done.returncode == NO_DATA_EXIT:
        pytest.skip(done.stderr.strip())  # as the real-data tests skip on such a clone
    assert done.returncode == 0, out[-3000:]
    assert expected in out, out[-3000:]


def test_the_fuzz_run_without_the_shared_data_says_so_and_runs_nothing(tmp_path):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "SEMIAL_SHARED_DATA": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "fuzz_inputs.py"), "--examples", "1"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == NO_DATA_EXIT, done.stdout + done.stderr
    assert done.stdout == "" and list(tmp_path.iterdir()) == []
    line = done.stderr.strip()
    assert line.startswith(f"real data sets absent ({tmp_path / 'odm-brighton'}")
    assert line.endswith("put ../shared/data next to the repository or set SEMIAL_SHARED_DATA")
