"""The report of deployment sequences, on hand-made sequence folders: mean matrix and
spreads over seeds, the measures, and the memory table."""

import json

import pytest
import tomli_w

from semial.campaign import campaign_preset, with_overrides
from semial.campaign.run_folder import RunFolderError
from semial.continual.sequence import Deployment, SequenceConfig
from semial.continual.sequence_report import write_sequence_report


def make_sequence(root, seed, scores, memory="reservoir", rows=None):
    config = SequenceConfig(
        deployments=(Deployment("smoke"), Deployment("smoke-source")),
        campaign=with_overrides(campaign_preset("smoke"), {"seed": seed}),
        memory=memory,
        buffer_size=8,
    )
    root.mkdir(parents=True)
    (root / "sequence.toml").write_text(tomli_w.dumps(config.to_dict()))
    rows = rows or [{"miou": list(r)} for r in scores]
    for d, row in enumerate(rows[1:]):
        row.update(human_images=10 * (d + 1), human_seconds=100.0, replayed_images=8 * d)
        row.update(memory_images=8, memory_bytes=2_000_000, wall_time_s=90.0)
    (root / "transfer.json").write_text(
        json.dumps({"worlds": ["smoke", "smoke-source"], "rows": rows})
    )
    return root


def test_two_seeds_are_one_group_with_their_spread(tmp_path):
    a = make_sequence(tmp_path / "a", 0, [[0.2, 0.1], [0.6, 0.2], [0.4, 0.7]])
    b = make_sequence(tmp_path / "b", 1, [[0.2, 0.1], [0.8, 0.4], [0.6, 0.7]])
    report = write_sequence_report([a, b], tmp_path / "report")
    text = report.read_text()
    assert "## frontier / semi, memory reservoir 8: smoke -> smoke-source" in text
    assert "| after smoke | 0.700 ± 0.141 | 0.300 ± 0.141 |" in text
    # BWT: -0.2 at both seeds; FWT: 0.1 and 0.3
    assert "BWT -0.200 ± 0.000, FWT +0.200 ± 0.141, forgetting +0.200 ± 0.000" in text
    assert "| smoke-source | 20 | 100 | 8 | 8 | 2.0 | 1.5 |" in text
    assert (tmp_path / "report" / "transfer_0.png").stat().st_size > 1000


def test_unfinished_sequences_are_named_not_scored(tmp_path):
    done = make_sequence(tmp_path / "a", 0, [[0.2, 0.1], [0.6, 0.2], [0.4, 0.7]])
    half = make_sequence(tmp_path / "b", 1, [[0.2, 0.1], [0.6, 0.2]])
    text = write_sequence_report([done, half], tmp_path / "report").read_text()
    assert "seeds [0]" in text and f"Not finished (not scored): {half}" in text
    with pytest.raises(RunFolderError, match="none of the sequences has finished"):
        write_sequence_report([half], tmp_path / "other")
    assert not (tmp_path / "other").exists()


def test_a_report_over_an_old_one_keeps_the_pages_beside_it(tmp_path):
    a = make_sequence(tmp_path / "a", 0, [[0.2, 0.1], [0.6, 0.2], [0.4, 0.7]])
    out = tmp_path / "report"
    write_sequence_report([a], out)
    (out / "README.md").write_text("what the study shows")
    with pytest.raises(Exception, match="already holds a report folder"):
        write_sequence_report([a], out)
    write_sequence_report([a], out, force=True)
    assert (out / "README.md").read_text() == "what the study shows"
    assert sorted(p.name for p in out.iterdir()) == [
        "README.md",
        "transfer_0.png",
        "transfer_report.md",
    ]
