from dataclasses import dataclass, field
from typing import Annotated, Literal

import pytest
from pydantic import Field

from semial.config_io import ConfigError, from_plain, load_toml, to_plain, write_toml_atomic


@dataclass(frozen=True)
class Inner:
    alpha: Annotated[int, Field(ge=1)] = 1000
    beta: Annotated[float, Field(gt=0, le=1)] = 0.05
    limit: int | None = None
    mode: Literal["a", "b"] = "a"

    def __post_init__(self) -> None:
        if self.limit is not None and self.limit > self.alpha:
            raise ValueError(f"limit {self.limit} above alpha {self.alpha}")


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    start: tuple[float, float] = (0.5, 0.5)
    inner: Inner = field(default_factory=Inner)
    extra: dict = field(default_factory=dict)


def test_roundtrip_through_toml(tmp_path):
    cfg = Outer(name="run", start=(0.1, 0.9), inner=Inner(alpha=5), extra={"k": 1})
    write_toml_atomic(tmp_path / "c.toml", to_plain(cfg))
    back = from_plain(Outer, load_toml(tmp_path / "c.toml"))
    assert back == cfg
    assert "limit" not in to_plain(cfg)["inner"]


def test_unknown_keys_name_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) alhpa in inner; .*alpha, beta"):
        from_plain(Outer, {"inner": {"alhpa": 3}})


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"name": 3}, "name: input should be a valid string, got 3"),
        ({"inner": {"alpha": True}}, "inner.alpha: input should be a valid integer, got True"),
        ({"inner": {"alpha": 2.5}}, "inner.alpha: input should be a valid integer, got 2.5"),
        ({"inner": {"alpha": 0}}, "inner.alpha: input should be greater than or equal to 1"),
        ({"inner": {"beta": 1.5}}, "inner.beta: input should be less than or equal to 1"),
        ({"inner": {"mode": "c"}}, "inner.mode: input should be 'a' or 'b', got 'c'"),
        ({"start": [0.5]}, r"start: too few values \(item 1 is missing\), got \[0.5\]"),
        ({"start": [1, 2, 3]}, "start: tuple should have at most 2 items"),
        ({"start": "ab"}, "start: input should be a valid array"),
        ({"inner": {"alpha": 5, "limit": 9}}, "inner: limit 9 above alpha 5"),
        ({"inner": {"beta": float("nan")}}, "inner.beta: must be a finite number, got nan"),
        ({"inner": []}, r"inner: input should be an object, got \[\]"),
    ],
)
def test_bad_values_name_the_key_the_value_and_what_is_allowed(data, message):
    with pytest.raises(ConfigError, match=message):
        from_plain(Outer, data)


def test_every_problem_is_reported_at_once():
    with pytest.raises(ConfigError) as err:
        from_plain(Outer, {"name": 1, "inner": {"alpha": 0, "beta": 2.0}})
    assert str(err.value).count(";") == 2
    for key in ("name:", "inner.alpha:", "inner.beta:"):
        assert key in str(err.value)


def test_every_unknown_key_and_bad_number_is_reported_at_once():
    with pytest.raises(ConfigError) as err:
        from_plain(Outer, {"nmae": "x", "inner": {"alhpa": 3, "beta": float("inf")}})
    text = str(err.value)
    assert "unknown key(s) nmae in Outer" in text and "unknown key(s) alhpa in inner" in text
    assert "inner.beta: must be a finite number, got inf" in text and text.count(";") >= 2


def test_none_is_written_as_the_string_none_where_a_field_admits_it():
    assert from_plain(Outer, {"inner": {"limit": "none"}}).inner.limit is None
    with pytest.raises(ConfigError, match="name: input should be a valid string, got None"):
        from_plain(Outer, {"name": None})
    assert from_plain(Outer, {"name": "none"}).name == "none"  # a str field keeps the text


def test_ints_are_floats_but_not_the_other_way():
    cfg = from_plain(Outer, {"inner": {"beta": 1}, "start": [0, 1]})
    assert cfg.inner.beta == 1.0 and isinstance(cfg.inner.beta, float)
    assert cfg.start == (0.0, 1.0)


def test_where_prefixes_the_key_names():
    with pytest.raises(ConfigError, match="planner_options.inner.alpha: input should be greater"):
        from_plain(Outer, {"inner": {"alpha": -1}}, "planner_options")


def test_missing_and_broken_files_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "nope.toml")
    (tmp_path / "bad.toml").write_text("a = [1,\n")
    with pytest.raises(ConfigError, match="bad.toml is not valid TOML"):
        load_toml(tmp_path / "bad.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="bin.toml is not valid TOML"):
        load_toml(tmp_path / "bin.toml")
    with pytest.raises(ConfigError, match="is a folder"):
        load_toml(tmp_path)


def test_written_toml_has_normal_permissions(tmp_path):
    path = write_toml_atomic(tmp_path / "c.toml", {"a": 1})
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()
    assert [p.name for p in tmp_path.iterdir()] == ["c.toml"]


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask
