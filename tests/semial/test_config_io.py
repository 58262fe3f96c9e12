from dataclasses import dataclass, field

import pytest

from semial.config_io import ConfigError, from_plain, load_toml, to_plain, write_toml_atomic


@dataclass(frozen=True)
class Inner:
    alpha: int = 1000
    beta: float = 0.05
    limit: int | None = None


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
    with pytest.raises(ConfigError, match=r"unknown key\(s\) alhpa in Outer.inner; .*alpha, beta"):
        from_plain(Outer, {"inner": {"alhpa": 3}})


def test_wrong_types_are_refused():
    with pytest.raises(ConfigError, match="Outer.name must be a str"):
        from_plain(Outer, {"name": 3})
    assert from_plain(Outer, {"inner": {"beta": 1}}).inner.beta == 1.0


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "nope.toml")
