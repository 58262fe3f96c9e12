"""``semial sequence``: the sequence file is read as a sweep's [set] is, and bad input is
one error line before anything is written (the run itself: tests/semial/campaign/
test_sequence.py)."""

from pathlib import Path

from semial.config_io import load_toml
from semial.continual.sequence import parse_sequence
from tests.semial.cli.runner import assert_user_error, semial_cli

ROOT = Path(__file__).resolve().parents[3]


def test_the_example_sequence_file_reads():
    seq = parse_sequence(load_toml(ROOT / "sequences" / "target-winter-town.toml"))
    assert [d.scene for d in seq.deployments] == ["default", "winter", "town-2"]
    assert seq.deployments[0].test_scene == "default-test"
    assert (seq.campaign.preset, seq.campaign.planner) == ("quick", "frontier")
    assert seq.campaign.labelling.strategy == "semi"


def test_bad_sequence_files_are_one_line_and_write_nothing(tmp_path):
    out = tmp_path / "seq"
    cases = {
        'preset = "smoke"\n': "name the worlds as [[deployments]] tables",
        'preset = "smoke"\nworlds = 3\n': "unknown key(s) worlds in sequence file",
        'preset = "smoke"\n[set]\nmission.budgett_s = 1\n[[deployments]]\nscene = "smoke"\n': (
            "unknown key(s) budgett_s in mission"
        ),
        '[[deployments]]\nscene = "nowhere"\n': "no scene recipe 'nowhere'",
    }
    for text, match in cases.items():
        spec = tmp_path / "spec.toml"
        spec.write_text(text)
        assert_user_error(semial_cli("sequence", spec, "--out", out), match)
        assert not out.exists()
    usage = semial_cli("sequence", "--out", out)  # a usage error, as typer prints them
    assert usage.exit_code == 2 and "give the sequence file" in usage.output


def test_report_draws_sequences_and_refuses_a_mix(tmp_path):
    from tests.semial.continual.test_sequence_report import make_sequence

    seq = make_sequence(tmp_path / "a", 0, [[0.2, 0.1], [0.6, 0.2], [0.4, 0.7]])
    result = semial_cli("report", seq, "--out", tmp_path / "report")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "report" / "transfer_report.md").is_file()
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text("")
    mixed = semial_cli("report", seq, run, "--out", tmp_path / "mixed")
    assert mixed.exit_code == 2 and "not both" in mixed.output
    assert not (tmp_path / "mixed").exists()
