"""Reports over hand-written run folders: seeds aggregated per mission, the markdown table,
figures, and the output folder's refusals."""

import numpy as np
import pytest

from semial.analysis.report import load_run, write_report
from semial.campaign import RunFolder, RunFolderError, campaign_preset, with_overrides
from semial.campaign.records import METRICS_COLUMNS
from sim3d.files import OutputError

OLD_METRICS_COLUMNS = [c for c in METRICS_COLUMNS if c not in ("human_clicks", "human_seconds")]


def make_run(root, planner="frontier", seed=0, rows=(), strategy="semi"):
    """A run folder with a real config.toml and a hand-written metrics.csv of ``rows``
    (mission, human_images, human_pixels, miou, accuracy, ece), in the columns of runs written
    before the labelling cost columns existed (the report reads both)."""
    config = with_overrides(
        campaign_preset("smoke"),
        {"planner": planner, "seed": seed, "labelling": {"strategy": strategy}},
    )
    RunFolder.open(root, config, resume=False, force=False).close()
    lines = [",".join(OLD_METRICS_COLUMNS)]
    for m, images, pixels, miou, acc, ece in rows:
        lines.append(
            f"{m},{planner},{strategy},{seed},{images},{pixels},0,4,40,{miou},{acc},{ece},80.5"
        )
    (root / "metrics.csv").write_text("\n".join(lines) + "\n")
    return root


@pytest.fixture
def runs(tmp_path):
    return [
        make_run(
            tmp_path / "f0", seed=0, rows=[(0, 5, 1000, 0.2, 0.5, 0.1), (1, 9, 2000, 0.4, 0.6, 0.1)]
        ),
        # a second seed that has finished one mission less: the line stops at mission 0
        make_run(tmp_path / "f1", seed=1, rows=[(0, 7, 3000, 0.4, 0.7, 0.3)]),
        make_run(tmp_path / "c0", planner="coverage", rows=[(0, 4, 800, 0.125, 0.25, 0.5)]),
        make_run(tmp_path / "empty", planner="local"),  # nothing finished yet: left out
    ]


def test_load_run_reads_typed_rows(runs):
    record = load_run(runs[0])
    assert record.group == "frontier / semi" and record.config.seed == 0
    assert record.rows[1]["human_pixels"] == 2000 and isinstance(
        record.rows[1]["human_pixels"], int
    )
    assert record.rows[1]["miou"] == 0.4 and record.rows[1]["planner"] == "frontier"
    assert load_run(runs[3]).rows == []


def test_report_aggregates_seeds_per_mission(runs, tmp_path):
    path = write_report(runs, tmp_path / "report")
    assert path == tmp_path / "report" / "report.md"
    lines = path.read_text().splitlines()
    first = lines.index("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    table = lines[first - 1 : lines.index("", first)]  # the first table: group and mission
    del table[1]
    assert table == [
        "| planner / strategy | mission | seeds | human images | human pixels | clicks | human"
        " seconds | mIoU | accuracy | ECE |",
        # mean and sample standard deviation (ddof = 1) over seeds 0 and 1; these runs predate
        # the clicks and seconds columns
        "| coverage / semi | 0 | 1 | 4.0 | 800 | - | - | 0.125 | 0.250 | 0.500 |",  # one seed
        "| frontier / semi | 0 | 2 | 6.0 | 2000 | - | - | 0.300 ± 0.141 | 0.600 ± 0.141 | 0.200 |",
    ]
    assert lines[2] == "Runs: f0, f1, c0, empty"
    # f0 has two missions, f1 one: the group stops at mission 0, and says so
    assert "- frontier / semi: missions 0-0, those all 2 runs reached (f0 has 2, f1 has 1)" in lines
    # the runs table: schedule and budget, steps per mission and how many ended at the
    # budget (the smoke preset's 40 steps); a run without a mission says so
    smoke = "one-cycle, at most 40 steps"
    assert f"| f0 | frontier / semi | 0 | {smoke} | 40, 40 | 2/2 | 0.0 |" in lines
    assert f"| empty | local / semi | 0 | {smoke} | no mission yet | - | - |" in lines
    names = sorted(p.name for p in (tmp_path / "report").iterdir())
    figures = ["curves_vs_images.png", "curves_vs_missions.png", "curves_vs_pixels.png"]
    assert names == [*figures, "report.md"]  # no paths flown yet
    assert "![curves_vs_images](curves_vs_images.png)" in lines
    for name in figures:
        assert (tmp_path / "report" / name).read_bytes()[:4] == b"\x89PNG"


def test_flown_paths_get_a_figure(runs, tmp_path):
    run = RunFolder(runs[0], RunFolder.stored_config(runs[0]))
    run.save_arrays(
        "paths",
        0,
        path=np.array([[10.0, 10, 25], [40, 10, 25]]),
        waypoints=np.array([[10.0, 10, 25], [40, 10, 25]]),
    )
    write_report(runs[:1], tmp_path / "report")
    assert (tmp_path / "report" / "paths_f0.png").read_bytes()[:4] == b"\x89PNG"
    assert "![paths_f0](paths_f0.png)" in (tmp_path / "report" / "report.md").read_text()


def test_nothing_to_report_and_not_a_run(runs, tmp_path):
    with pytest.raises(RunFolderError, match="none of the runs has a finished mission yet"):
        write_report(runs[3:], tmp_path / "report")
    with pytest.raises(RunFolderError, match=f"{tmp_path} is not a run folder"):
        write_report([tmp_path], tmp_path / "report")
    assert not (tmp_path / "report").exists()


def test_the_report_folder_is_replaced_only_when_it_is_one(runs, tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("precious")
    for force in (False, True):
        with pytest.raises(OutputError, match="not a report folder"):
            write_report(runs, thesis, force=force)
    assert [p.name for p in thesis.iterdir()] == ["chapter1.tex"]

    out = tmp_path / "report"
    write_report(runs, out)
    (out / "paths_gone-seed0.png").write_bytes(b"an old report's figure of another run")
    (out / "convergence.md").write_text("a page put beside the report")
    (out / "notes").mkdir()
    (out / "notes" / "a.txt").write_text("mine")
    with pytest.raises(OutputError, match="already holds a report folder; pass --force"):
        write_report(runs, out)
    write_report(runs[:1], out, force=True)
    assert "frontier / semi | 1 | 1 | 9.0" in (out / "report.md").read_text()
    # The old report's own files not made again are gone; the user's files stay.
    assert not (out / "paths_gone-seed0.png").exists()
    assert (out / "curves_vs_images.png").stat().st_size > 1000
    assert (out / "convergence.md").read_text() == "a page put beside the report"
    assert (out / "notes" / "a.txt").read_text() == "mine"
    hidden = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert hidden == []  # no temporary or old folder left beside it


def test_full_runs_are_compared_with_coverage_at_equal_images(tmp_path):
    full = {"strategy": "full"}
    runs = [
        make_run(
            tmp_path / "c0",
            "coverage",
            0,
            [(0, 20, 8e5, 0.3, 0.5, 0), (1, 60, 2e6, 0.5, 0.6, 0)],
            **full,
        ),
        make_run(
            tmp_path / "f0",
            "frontier",
            0,
            [(0, 10, 4e5, 0.3, 0.5, 0), (1, 40, 1e6, 0.5, 0.6, 0)],
            **full,
        ),
    ]
    lines = write_report(runs, tmp_path / "report").read_text().splitlines()
    assert not any(line.startswith("Groups reach different missions") for line in lines)
    # coverage's final 0.5 needs 60 of its images and 40 of frontier's
    assert "| coverage / full | 60 (1 seed) | 1/1 |" in lines
    assert "| frontier / full | 40 (1 seed) | 1/1 |" in lines
    # at 40 images coverage has 0.4: frontier is 0.1 above; 10 images lie before its range
    # one seed: no interval, no spread to size a design by
    row = "| frontier / full | 1 | 40 (1 seed) | +0.100 (1 seed) | - | - | +0.100 (1 seed) | 1 |"
    assert row in lines

    # a group that has run fewer missions makes the finals incomparable, and says so
    runs.append(make_run(tmp_path / "l0", "local", 0, [(0, 30, 9e5, 0.2, 0.5, 0)], **full))
    lines = write_report(runs, tmp_path / "report", force=True).read_text().splitlines()
    assert (
        "Groups reach different missions (coverage / full 2, frontier / full 2, local / full 1):"
        " their finals do not compare." in lines
    )


def test_report_shows_per_class_iou_and_miou_without_clutter(tmp_path):
    names = ["impervious", "building", "low_vegetation", "tree", "car", "clutter"]
    runs = []
    for seed, ious in ((0, [0.8, 0.7, 0.6, 0.5, 0.4, 0.1]), (1, [0.6, 0.7, 0.6, 0.5, 0.2, None])):
        config = with_overrides(campaign_preset("smoke"), {"seed": seed})
        run = RunFolder.open(tmp_path / f"s{seed}", config, resume=False, force=False)
        row = {c: 0 for c in METRICS_COLUMNS} | {"mission": 0, "planner": "frontier"}
        row |= {"strategy": "semi", "seed": seed, "miou": 0.5, "iou": ious}
        run.commit_mission(row)
        run.close()
        runs.append(run.root)
    lines = write_report(runs, tmp_path / "report").read_text().splitlines()
    head = lines.index("## Test IoU per class at the last mission")
    assert lines[head + 2] == "| planner / strategy | " + " | ".join(names) + (
        " | mIoU without clutter |"
    )
    # impervious 0.8, 0.6: mean 0.7, sample std 0.141; clutter absent from seed 1's images;
    # without clutter: seed 0 (0.8+0.7+0.6+0.5+0.4)/5 = 0.6, seed 1 0.52
    assert lines[head + 4] == (
        "| frontier / semi | 0.700 ± 0.141 | 0.700 ± 0.000 | 0.600 ± 0.000 | 0.500 ± 0.000 | "
        "0.300 ± 0.141 | 0.100 (1 seed) | 0.560 ± 0.057 |"
    )
    assert any(line.startswith("Verdict rules as set on 2026-12-25") for line in lines)


def test_report_shows_the_class_mix_of_the_areas_and_the_test_images(tmp_path):
    config = with_overrides(campaign_preset("smoke"), {"seed": 0})
    run = RunFolder.open(tmp_path / "s0", config, resume=False, force=False)
    row = {c: 0 for c in METRICS_COLUMNS} | {"mission": 0, "planner": "frontier"}
    run.commit_mission(row | {"strategy": "full", "miou": 0.5})
    mixes = {
        "flown_area": {"tree": 0.25, "car": 0.75},
        "test_area": {"tree": 0.148, "car": 0.852},
        "test_images": {"tree": 0.234, "car": 0.766},
        "flown_districts": {"centre": 1.0},
    }
    run.set_state("mixes", mixes)
    run.close()
    lines = write_report([run.root], tmp_path / "report").read_text().splitlines()
    head = lines.index(f"## Flown and test area ({config.scene} / {config.evaluation.scene})")
    # the pixels of perspective views are not the ground's shares, and the report says so
    assert lines[head + 2].startswith("Areas are shares of the label map seen from straight")
    classes = lines.index("| classes | flown area | test area | test images |")
    assert lines[classes + 2 : classes + 4] == [
        "| tree | 25.0 % | 14.8 % | 23.4 % |",
        "| car | 75.0 % | 85.2 % | 76.6 % |",
    ]
    # districts only where the generator recorded them: the test town has none here
    assert "| districts | flown districts |" in lines and "| centre | 100.0 % |" in lines


def test_a_sweep_over_another_key_is_reported_per_value_not_pooled(tmp_path):
    runs = []
    for steps, seed, miou in ((30, 0, 0.2), (30, 1, 0.4), (40, 0, 0.6)):
        root = make_run(
            tmp_path / f"s{steps}-{seed}", seed=seed, rows=[(0, 5, 1000, miou, 0.5, 0.1)]
        )
        text = (root / "config.toml").read_text()
        assert "[retraining]" in text and "\nsteps = 40\n" in text  # the smoke preset's
        (root / "config.toml").write_text(text.replace("\nsteps = 40\n", f"\nsteps = {steps}\n"))
        runs.append(root)
    lines = write_report(runs, tmp_path / "report").read_text().splitlines()
    assert (
        "| frontier / semi [retraining.steps=30] | 0 | 2 | 5.0 | 1000 | - | - | 0.300 ± 0.141 | "
        "0.500 ± 0.000 | 0.100 |" in lines
    )
    assert (
        "| frontier / semi [retraining.steps=40] | 0 | 1 | 5.0 | 1000 | - | - | 0.600 | "
        "0.500 | 0.100 |" in lines
    )
    assert "## At retraining.steps=30" in lines and "## At retraining.steps=40" in lines


def test_missions_with_evaluation_retrainings_are_scored_by_their_mean(tmp_path):
    import json

    runs = []
    for seed, (own, extra) in enumerate([(0.50, [0.56, 0.53]), (0.60, [0.57, 0.60])]):
        root = make_run(tmp_path / f"f{seed}", seed=seed, rows=[(0, 5, 1000, own, 0.5, 0.1)])
        state = {"missions": [{
            "mission": 0, "planner": "frontier", "strategy": "semi", "seed": seed,
            "human_images": 5, "human_pixels": 1000, "miou": own, "accuracy": 0.5, "ece": 0.1,
            "eval_mious": extra, "eval_miou": round(float(np.mean([own, *extra])), 5),
        }], "baseline": None}  # fmt: skip
        (root / "state.json").write_text(json.dumps(state))
        runs.append(root)
    text = write_report(runs, tmp_path / "report").read_text()
    # (0.50 + 0.56 + 0.53) / 3 = 0.53 and (0.60 + 0.57 + 0.60) / 3 = 0.59: mean 0.56
    assert "| frontier / semi | 0 | 2 | 5.0 | 1000 | - | - | 0.560 ± 0.042 |" in text
    assert "| frontier / semi | 0 | 0.560 ± 0.042 | 0.550 ± 0.071 |" in text  # own beside it


def test_the_paths_figure_outlines_the_held_out_test_area(runs, tmp_path):
    from semial.analysis.report import scene_areas

    smoke = campaign_preset("smoke")  # a 120 m scene, its eastern quarter held out
    scene, offset, test = scene_areas(smoke)
    assert scene.size_m == pytest.approx((120.0, 120.0))
    assert offset == (0.0, 0.0) and test == pytest.approx((90.0, 0.0, 30.0, 120.0))
    west = with_overrides(smoke, {"evaluation": {"test_side": "west", "test_fraction": 0.5}})
    _, offset, test = scene_areas(west)  # paths of the eastern half, drawn in the scene
    assert offset == pytest.approx((60.0, 0.0)) and test == pytest.approx((0.0, 0.0, 60.0, 120.0))
    rect = with_overrides(smoke, {"evaluation": {"test_rect": [10.0, 20.0, 40.0, 60.0]}})
    _, offset, test = scene_areas(rect)
    assert offset == pytest.approx((40.0, 0.0)) and test == pytest.approx((10.0, 20.0, 30.0, 40.0))
    assert scene_areas(campaign_preset("quick"))[2] is None  # a separate test town
