"""Tests of scripts/device_check.py and .sh: a CPU dry run at toy sizes (the real check
needs a CUDA GPU), run as the GPU machine runs it, a bare python with only the repo root."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_figures_of_a_cpu_dry_run(tmp_path):
    env = {**os.environ, "PYTHONPATH": "", "OMP_NUM_THREADS": "1"}
    args = ["--device", "cpu", "--size", "32", "--width", "0.5", "--samples", "2"]
    args += ["--steps", "1", "--learn-steps", "2"]
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "device_check.py"), str(tmp_path), *args],
        check=True,
        cwd=tmp_path,  # not the repo: the script finds semial itself
        env=env,
        capture_output=True,
    )
    figures = json.loads((tmp_path / "model_figures.json").read_text())
    text = (tmp_path / "model_figures.txt").read_text()
    assert figures["settings"] == {"size": 32, "width": 0.5, "samples": 2, "steps": 1}
    assert figures["device"]["device"] == "cpu"
    t = figures["train_step"]
    assert len(t["device_fp32_s"]) == 1 and all(v > 0 for v in t["cpu_fp32_s"])
    assert t["peak_mib_train_fp32"] == 0.0  # no GPU memory without a GPU
    r = figures["reproducibility"]
    # on one device one seed gives one result, and the CPU agrees with itself exactly
    assert r["train_same_seed_bitwise"] and r["mc_same_seed_bitwise"]
    assert r["train_resumed_bitwise"]  # a cut-off training resumed ends as the whole one
    assert r["cpu_vs_device_max_abs_prob_diff"] == 0.0
    assert r["cpu_vs_device_label_agreement"] == 1.0
    assert 0 <= figures["miou"]["miou_train_fp32_eval_fp32"] <= 1
    assert "MC dropout, T=2, one 32 px image" in text


def test_shell_script_refuses_bad_arguments():
    script = str(ROOT / "scripts" / "device_check.sh")
    subprocess.run(["bash", "-n", script], check=True)
    bad = subprocess.run(["bash", script, "/tmp/x", "--now"], capture_output=True, text=True)
    assert bad.returncode == 2 and "usage: scripts/device_check.sh OUTDIR" in bad.stderr


def test_synthetic_task_labels_match_colours():
    import numpy as np

    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import device_check

        sample = device_check.synthetic_samples(1, 40, np.random.default_rng(0))[0]
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    # each pixel's colour is its class colour plus noise of std NOISE
    err = sample.rgb.astype(float) - device_check.COLOURS[sample.labels]
    assert abs(err.std() - device_check.NOISE) < 2.0 and sample.labels.max() < 6
