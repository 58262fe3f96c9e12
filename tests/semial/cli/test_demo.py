"""``semial demo --preset smoke`` (shortened to one mission on one thread): a run folder
and its report; a second call only re-reports; bad options refused before any work."""

import csv
import json

import pytest

import semial.campaign.config as campaign_config
from semial.campaign import campaign_preset, with_overrides
from tests.semial.cli.runner import assert_user_error, semial_cli


@pytest.fixture
def one_mission(monkeypatch):
    short = with_overrides(campaign_preset("smoke"), {"missions": 1, "threads": 1})
    monkeypatch.setitem(campaign_config.PRESETS, "smoke", short)


@pytest.mark.slow
def test_demo_runs_the_campaign_then_only_reports_it(one_mission, tmp_path):
    out = tmp_path / "demo"
    result = semial_cli("demo", "--out", out, "--preset", "smoke")
    assert result.exit_code == 0, result.output
    with (out / "metrics.csv").open() as f:
        (row,) = csv.DictReader(f)
    assert (row["mission"], row["planner"], row["strategy"]) == ("0", "frontier", "semi")
    # the report's table is printed, its numbers those of metrics.csv
    table_row = (
        f"| frontier / semi | 0 | 1 | {float(row['human_images']):.1f} | "
        f"{float(row['human_pixels']):.0f} | {float(row['human_clicks']):.0f} | "
        f"{float(row['human_seconds']):.0f} | {float(row['miou']):.3f} |"
    )
    assert table_row in result.stdout
    report = out / "report" / "report.md"
    assert result.stdout.splitlines()[-1] == f"report: {report.resolve()}"
    assert table_row in report.read_text() and (out / "report" / "paths_demo.png").is_file()

    metrics = (out / "metrics.csv").read_bytes()
    again = semial_cli("demo", "--out", out, "--preset", "smoke")
    assert again.exit_code == 0, again.output
    assert again.stdout.startswith(f"{out} exists: resuming it (delete it to start over)")
    assert table_row in again.stdout
    assert (out / "metrics.csv").read_bytes() == metrics  # nothing flown again
    sessions = json.loads((out / "state.json").read_text())["sessions"]
    assert [s["first_mission"] for s in sessions] == [0, 1]


def test_demo_refuses_bad_options_and_foreign_folders(tmp_path):
    out = tmp_path / "demo"
    assert_user_error(
        semial_cli("demo", "--out", out, "--planner", "zigzag"), "planner: unknown planner 'zigzag'"
    )
    assert_user_error(
        semial_cli("demo", "--out", out, "--strategy", "lazy"),
        "labelling.strategy: unknown strategy 'lazy'; choose one of full, semi, self, clicks",
    )
    assert_user_error(semial_cli("demo", "--out", out, "--preset", "huge"), "unknown preset 'huge'")
    assert not out.exists()
    (tmp_path / "thesis.tex").write_text("precious")
    assert_user_error(
        semial_cli("demo", "--out", tmp_path, "--preset", "smoke"), "not a semial run folder"
    )
    assert [p.name for p in tmp_path.iterdir()] == ["thesis.tex"]


def test_demo_refuses_new_options_over_a_run_of_other_settings(tmp_path):
    from semial.campaign import RunFolder

    out = tmp_path / "demo"
    config = with_overrides(campaign_preset("smoke"), {"planner": "frontier"})
    RunFolder.open(out, config, resume=False, force=False).close()
    before = sorted(p.name for p in out.iterdir())
    line = assert_user_error(
        semial_cli("demo", "--out", out, "--preset", "smoke", "--planner", "coverage"),
        "holds a demo of other settings: --planner coverage (the run has frontier)",
        "give another --out",
    )
    assert "--strategy" not in line
    assert sorted(p.name for p in out.iterdir()) == before
