"""Tests of scripts/world_gate.py on the smoke world with tiny training sets: every
training of the protocol runs once, a rerun resumes instead of re-training, the views are
what the protocol says, and the verdict follows the pre-registered thresholds."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("world_gate", ROOT / "scripts" / "world_gate.py")
gate = importlib.util.module_from_spec(spec)
spec.loader.exec_module(gate)


def test_the_thresholds_are_the_pre_registered_ones():
    assert (gate.MORE_DATA_PAYS, gate.PLACE_MATTERS) == (0.04, 0.03)
    assert gate.SPREAD_SIZES == (40, 160, 320) and gate.CLUSTERED_SIZES == (40,)
    assert gate.TRAIN_SEEDS == (1, 2)
    keys = [gate.key_of(t) for t in gate.trainings(capacity=True)]
    assert len(keys) == 9 and keys[-1] == ("spread", 320, 1, "paper")
    wide = [gate.key_of(t) for t in gate.trainings(capacity=False, capacity_200=True)][8:]
    assert wide == [("spread", 160, 1, "paper-200"), ("spread", 320, 1, "paper-200")]
    # the gate's terms first: spread 40, 160 and clustered 40 before spread 320
    assert [k[:2] for k in keys[:6:2]] == [("spread", 40), ("spread", 160), ("clustered", 40)]


def rows_of(cells):
    return [
        dict(variant=v, images=n, train_seed=s, model="study", miou=x, steps=100, train_s=9.0)
        for (v, n), values in cells.items()
        for s, x in enumerate(values, start=1)
    ]


def test_verdict_needs_both_terms():
    passing = rows_of(
        {("spread", 40): [0.50, 0.52], ("spread", 160): [0.56, 0.56], ("clustered", 40): [0.47]}
    )
    v = gate.verdict(passing)
    assert v["passes"] is True
    (more, _, ok_more), (place, _, ok_place) = v["terms"].values()
    assert more == pytest.approx(0.05) and ok_more and place == pytest.approx(0.04) and ok_place
    flat = rows_of(
        {("spread", 40): [0.50, 0.52], ("spread", 160): [0.53, 0.53], ("clustered", 40): [0.40]}
    )
    assert gate.verdict(flat)["passes"] is False  # +0.02 < 0.04
    assert gate.verdict(rows_of({("spread", 40): [0.5]}))["passes"] is None
    text = gate.markdown(flat, "tiny")
    assert "| more data pays: spread(160) - spread(40) | +0.020 | 0.04 | no |" in text
    assert "The world **fails** the gate" in text


def test_a_rerun_in_another_precision_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "gate.jsonl"
    row = dict(variant="spread", images=40, train_seed=1, model="study", precision="float32")
    out.write_text(json.dumps(row) + "\n")
    argv = ["world_gate.py", "--preset", "smoke", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", [*argv, "--set", "precision=bfloat16"])
    with pytest.raises(SystemExit, match="ran in float32, these would run in bfloat16"):
        gate.main()
    assert out.read_text() == json.dumps(row) + "\n"  # nothing added
    gate.check_precision([row], "float32", out, more=True)  # the same precision goes on
    gate.check_precision([row], "bfloat16", out, more=False)  # nothing left to run


@pytest.mark.slow
def test_a_tiny_gate_runs_every_training_once_and_resumes(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(gate, "SPREAD_SIZES", (4, 8))
    monkeypatch.setattr(gate, "CLUSTERED_SIZES", (4,))
    monkeypatch.setattr(gate, "TRAIN_SEEDS", (1,))
    monkeypatch.setattr(gate, "GATE_EVALUATION", {**gate.GATE_EVALUATION, "validation_images": 4})
    out = tmp_path / "gate" / "gate.jsonl"
    argv = ["world_gate.py", "--preset", "smoke", "--out", str(out)]
    argv += ["--set", "retraining.steps=20", "--set", "evaluation.test_fraction=0.45"]
    monkeypatch.setattr(sys, "argv", argv)
    gate.main()
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [gate.key_of(r) for r in rows] == [
        ("spread", 4, 1, "study"),
        ("spread", 8, 1, "study"),
        ("clustered", 4, 1, "study"),
    ]  # with 2 spread sizes there is no third to run after the clustered views
    for r in rows:
        assert 0 < r["miou"] <= 1 and 0 < r["steps"] <= 20 and r["validation_images"] == 4
        assert r["scene"] == "smoke" and len(r["iou"]) == len(r["class_names"]) == 6
        # keep = best: the kept weights are the run's best, scored once
        assert r["keep"] == "best" and r["kept_epoch"] == r["run_best_epoch"] >= 0
        assert r["miou_run_best"] == r["miou"]
    # smoke's test area is then the eastern strip of 54 x 120 m; 96 px views at 25 m cover
    # 50 m: one column of 2 non-overlapping tiles
    assert rows[0]["test_images"] == 2
    assert (out.parent / "gate.md").read_text().startswith("# World gate: smoke")
    mtime = out.stat().st_mtime_ns
    gate.main()  # everything is there: nothing is trained again
    assert out.stat().st_mtime_ns == mtime
    assert "| spread | 8 | study | 1 |" in capsys.readouterr().out


def test_clustered_views_are_coverages_first_lane_and_spread_views_are_nested():
    from semial.campaign.world import World

    config = gate.gate_config("smoke", {"evaluation": {"test_fraction": 0.45}})
    world = World(config)
    clustered = gate.clustered_poses(world, config, 6)[:, :2, 3]
    # smoke flies at 25 m with 90 degrees: 50 m footprints over a 66 m wide area; the lane
    # starts at the corner nearest the start and takes a view every 2 m/s * 6 s = 12 m
    # (less, to fit the lane): 3 views, then the next lane at most 40 m (80 %) away
    first, second = clustered[:3], clustered[3:]
    assert np.allclose(first[:, 1], first[0, 1]) and np.allclose(second[:, 1], second[0, 1])
    assert np.all(np.abs(np.diff(first[:, 0])) <= 12.0 + 1e-9)
    assert 0 < abs(first[0, 1] - second[0, 1]) <= 40.0
    assert np.allclose(second[:, 0], first[::-1, 0])  # boustrophedon
    start = world.start[:2]
    assert np.linalg.norm(clustered[0] - start) < 40.0
    a = gate.spread_poses(world, config, 8)
    assert np.array_equal(a[:4], gate.spread_poses(world, config, 8)[:4])


def test_held_out_validation_takes_a_share_of_the_views_and_never_trains_on_it(monkeypatch):
    from semial.campaign.world import World

    seen = []
    real_train = gate.train

    def capture(model, data, validation, config, **kwargs):
        seen.append((data, validation))
        assert kwargs["progress_file"].parent.name == "gate-progress"  # a cut training goes on
        return real_train(model, data, validation, config, **kwargs, progress=False)

    monkeypatch.setattr(gate, "train", capture)
    sets = {"validation": "held_out", "validation_share": 0.25, "retraining": {"steps": 10}}
    sets["evaluation"] = {"test_fraction": 0.45}
    config = gate.gate_config("smoke", sets)
    world = World(config)
    job = dict(variant="spread", images=8, train_seed=1, model="study")
    row = gate.run_training(job, config, world, "smoke", [])
    ((data, validation),) = seen
    assert len(data) == 6 and len(validation) == 2  # a quarter of the 8 views
    held = [s.rgb for s in validation]
    assert not any(np.array_equal(s.rgb, rgb) for s in data for rgb in held)
    assert row["validation"] == "held_out" and row["validation_images"] == 2
    assert row["validation_pixels"] == sum(int((s.labels != 255).sum()) for s in validation)
    assert row["passes"] == round(row["steps"] * 8 / 6, 1)  # passes over the 6 it trained on
    assert len(row["history"]) * row["validate_every"] == row["steps"]  # one per validation


def test_four_seeds_in_the_terms_cells_and_two_in_spread_320():
    keys = [gate.key_of(t) for t in gate.trainings(capacity=False, seeds=4)]
    assert len(keys) == 3 * 4 + 2
    assert [k[2] for k in keys[:4]] == [1, 2, 3, 4] and keys[:4][0][:2] == ("spread", 40)
    assert keys[-2:] == [("spread", 320, 1, "study"), ("spread", 320, 2, "study")]


def test_kept_epochs_read_from_a_history():
    # rate 3e-3 (validations 0-3), a drop, 3e-4 (4-5), a drop, 3e-5 (6-7)
    lrs = [1e-3, 3e-3, 3e-3, 3e-3, 3e-4, 3e-4, 3e-5, 3e-5]
    peak = [[v, lr] for v, lr in zip([0.3, 0.9, 0.5, 0.4, 0.6, 0.7, 0.65, 0.7], lrs, strict=True)]
    assert gate.last_plateau_start(peak) == 6
    assert gate.kept_epochs(peak) == (1, 7)  # the run's best at the peak rate; the plateau's
    late = [[v, lr] for v, lr in zip([0.3, 0.5, 0.4, 0.4, 0.6, 0.7, 0.8, 0.8], lrs, strict=True)]
    assert gate.kept_epochs(late) == (6, 6)  # the first of equal maxima
    assert gate.last_plateau_start([[0.1, 1e-3], [0.2, 2e-3]]) == 0  # the warm-up rises


def test_carried_rows_are_those_both_rules_keep_alike():
    config = gate.gate_config("smoke", {"retraining": {"keep": "last_plateau"}})
    lrs = [3e-3, 3e-3, 3e-4, 3e-4]
    base = dict(
        variant="spread",
        images=40,
        model="study",
        scene="smoke",
        precision=config.precision,
        test_scene=config.evaluation.scene,
        sets=["precision=float32"],
        commit="abc",
        miou=0.6,
        iou=[0.6],
    )

    def history(values):
        return [[v, lr] for v, lr in zip(values, lrs, strict=True)]

    alike = dict(base, train_seed=1, history=history([0.3, 0.5, 0.6, 0.55]))
    differ = dict(base, train_seed=2, history=history([0.3, 0.7, 0.6, 0.55]))
    other = dict(alike, train_seed=3, sets=["precision=float32", "scene=places-b"])
    sets = ["precision=float32", "retraining.keep=last_plateau"]
    rows = gate.carried([alike, differ, other], config, sets)
    assert [r["train_seed"] for r in rows] == [1]  # differ runs again; other is another world
    row = rows[0]
    assert (row["kept_epoch"], row["run_best_epoch"], row["miou_run_best"]) == (2, 2, 0.6)
    assert row["carried_from"] == "abc" and row["keep"] == "last_plateau" and row["sets"] == sets


def test_paired_terms_and_the_rule_comparison_in_the_table():
    rows = rows_of(
        {
            ("spread", 40): [0.60, 0.64, 0.62],
            ("spread", 160): [0.66, 0.69, 0.70],
            ("clustered", 40): [0.55, 0.60, 0.58],
        }
    )
    terms = gate.paired_terms(rows)
    assert terms["more data pays"].mean == pytest.approx((0.06 + 0.05 + 0.08) / 3)
    assert terms["place matters"].n == 3 and terms["place matters"].low < 0.05 - 1e-9
    for r in rows:
        r.update(kept_epoch=5, run_best_epoch=5, miou_run_best=r["miou"])
    rows[0].update(run_best_epoch=2, miou_run_best=0.55)  # the other rule: 0.05 lower
    text = gate.markdown(rows, "tiny")
    assert "keep different epochs in 1 of 9 trainings" in text
    assert "| spread | 40 | 1 | 0.600 (5) | 0.550 (2) | +0.050 |" in text
    assert "Under `keep = best` (each run's best): terms +0.080, +0.027; it fails." in text
    assert "- more data pays: +0.063 [" in text
