"""``semial cache``: the listing and ``--clear`` on a cache of its own."""

from tests.semial.cli.runner import semial_cli
from tests.semial.test_cache import cache  # noqa: F401  (the fixture)


def test_semial_cache_lists_and_clears(cache):  # noqa: F811
    result = semial_cli("cache")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f"cache {cache}: 3 entries, ")
    assert lines[1].startswith("scene  ") and "scenes/tiny-" in lines[1]
    assert lines[1].endswith("recipe tiny: 100 x 100 px at 1 m/px (100 x 100 m), target style")
    models = lines[2:]
    assert all(m.startswith("model  ") and "models/pretrained-cpu-" in m for m in models)
    assert len(lines) == 4  # nothing removed without --clear
    result = semial_cli("cache", "--clear")
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[-1].startswith("removed 3 entries, ")
    assert semial_cli("cache").stdout == f"cache {cache}: 0 entries, 0.0 MB\n"
    assert (cache / "gate-progress" / "row.json").is_file()
