from pathlib import Path

import pytest

from semial.campaign import campaign_preset
from semial.config_io import ConfigError
from semial.sweep import load_spec, parse_spec


def test_grid_expands_in_order_with_readable_names():
    spec = parse_spec(
        {
            "preset": "smoke",
            "cpus_per_trial": 2,
            "set": {"missions": 1, "mission": {"budget_s": 60}},
            "grid": {
                "planner": ["coverage", "frontier"],
                "labelling.strategy": ["full"],
                "seed": [0, 1],
            },
        }
    )
    assert [t.name for t in spec.trials] == [
        "coverage-full-seed0",
        "coverage-full-seed1",
        "frontier-full-seed0",
        "frontier-full-seed1",
    ]
    last = spec.trials[-1].config
    assert (last.planner, last.labelling.strategy, last.seed) == ("frontier", "full", 1)
    assert (last.missions, last.mission.budget_s, last.threads) == (1, 60.0, 2)
    assert last.pretrain == campaign_preset("smoke").pretrain  # untouched keys keep the preset
    assert spec.cpus_per_trial == 2 and spec.gpus_per_trial == 0.0


def test_variants_cross_the_grid_and_nested_grid_tables_are_keys():
    spec = parse_spec(
        {
            "preset": "smoke",
            "grid": {"mission": {"budget_s": [60, 90]}},
            "variants": [
                {"name": "lawnmower", "planner": "coverage"},
                {"name": "frontier", "planner": "frontier"},
            ],
        }
    )
    assert [t.name for t in spec.trials] == [
        "lawnmower-budget_s60",
        "frontier-budget_s60",
        "lawnmower-budget_s90",
        "frontier-budget_s90",
    ]
    assert spec.trials[2].config.mission.budget_s == 90.0
    assert spec.trials[1].config.planner == "frontier"


def test_scene_folders_become_absolute(tmp_path, monkeypatch):
    from tests.fixtures import make_scene

    make_scene(h=300, w=300).save(tmp_path / "town")
    monkeypatch.chdir(tmp_path)
    spec = parse_spec({"preset": "smoke", "set": {"scene": "town"}})
    assert spec.trials[0].config.scene == str(tmp_path / "town")
    assert spec.trials[0].config.pretrain.scene == "smoke-source"  # a recipe name stays


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (
            {"presett": "smoke"},
            r"unknown key\(s\) presett in sweep spec; .*preset, device, cpus_per",
        ),
        ({"grid": {"seed": []}}, "grid.seed must be a non-empty list"),
        ({"grid": {"seed": 3}}, "grid.seed must be a non-empty list"),
        ({"grid": {"planner": ["zigzag"]}}, "trial zigzag: planner: unknown planner 'zigzag'"),
        ({"set": {"missions": 0}}, "missions: input should be greater than or equal to 1"),
        ({"grid": {"mission.budgett_s": [1]}}, r"unknown key\(s\) budgett_s in mission"),
        ({"cpus_per_trial": 0}, "cpus_per_trial must be an integer >= 1"),
        ({"gpus_per_trial": "one"}, "gpus_per_trial must be a number >= 0"),
        ({"device": "gpu"}, r"device: choose auto, cpu, cuda or cuda:N \(N = 0, 1, ...\), got"),
        ({"set": {"device": "cuda"}}, "device: where a run goes is not a config key"),
        ({"set": {"threads": 2}}, "set cpus_per_trial instead of threads"),
        ({"preset": "huge"}, "unknown preset 'huge'"),
        ({"grid": {"scene": ["../.hidden"]}}, "trial hidden: scene: no scene recipe"),
        ({"variants": [{"planner": "coverage"}, {"planner": "frontier"}]}, "each needs a name"),
        ({"grid": {"seed": [1, 1]}}, "two trials are both named 'seed1'"),
        # quiet acceptance, refused since: nothing silently chosen, overridden or escaping
        ({"set": {"seed": 1}, "grid": {"seed": [0]}}, "seed is set both in \\[set\\] and in"),
        (
            {"variants": [{"name": "a", "seed": 2}], "grid": {"seed": [0]}},
            "seed is set both in variant a and in",
        ),
        ({"variants": [{"name": ""}]}, "variant name '' must be letters"),
        ({"variants": [{"name": "../../escape"}]}, "variant name '../../escape' must be"),
        ({"set": {"scene": "/nonexistent/dir"}}, "trial trial: scene: no scene recipe"),
        ({"grid": {"scene": ["/nonexistent/dir"]}}, "trial nonexistent_dir: scene: no scene"),
    ],
)
def test_bad_specs_are_refused_with_the_key(data, match):
    if "presett" not in data:
        data = {"preset": "smoke", **data}
    with pytest.raises(ConfigError, match=match):
        parse_spec(data)


def test_an_empty_spec_runs_nothing_it_was_not_asked_for():
    with pytest.raises(ConfigError, match="sweep spec names no preset; start it with e.g."):
        parse_spec({})


def test_load_spec_names_the_file(tmp_path):
    (tmp_path / "s.toml").write_text('preset = "smoke"\n[grid]\nseed = [0, 1]\n')
    assert len(load_spec(tmp_path / "s.toml").trials) == 2
    (tmp_path / "bad.toml").write_text("[grid\n")
    with pytest.raises(ConfigError, match="bad.toml is not valid TOML"):
        load_spec(tmp_path / "bad.toml")


@pytest.mark.parametrize("path", sorted(Path(__file__).parents[3].glob("sweeps/*.toml")))
def test_the_shipped_sweep_specs_are_valid(path):
    spec = load_spec(path)
    assert spec.trials and all(t.config.threads == spec.cpus_per_trial for t in spec.trials)


def test_the_device_is_the_sweeps_not_the_trials_configs():
    spec = parse_spec({"preset": "smoke", "device": "cpu", "grid": {"seed": [0, 1]}})
    assert spec.device == "cpu"
    assert parse_spec({"preset": "smoke"}).device == "auto"
    # the trials' configs do not change with it, so a sweep may move and resume
    assert [t.config for t in spec.trials] == [
        t.config for t in parse_spec({"preset": "smoke", "grid": {"seed": [0, 1]}}).trials
    ]
