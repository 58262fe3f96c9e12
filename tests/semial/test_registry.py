"""One registry idiom for planners, strategies and memories: registered names, a
``"module:Class"`` name, installed entry points, and a clear error for each misfit."""

from importlib.metadata import EntryPoint

import pytest

from semial import registry
from semial.registry import PluginError, Registry


class Base:
    name = ""


class Good(Base):
    name = "good"


class Other(Base):
    name = "other"


class NotABase:
    name = "stray"


def test_registered_names_resolve_and_a_taken_name_is_refused():
    reg = Registry("widget", "semial.test-widgets", base=Base)
    assert reg.register(Good) is Good and reg.register(Good) is Good  # the same class again
    assert reg.get("good") is Good and "good" in reg and list(reg) == ["good"]

    class Impostor(Base):
        name = "good"

    with pytest.raises(PluginError, match="a widget named 'good' is registered already"):
        reg.register(Impostor)
    with pytest.raises(PluginError, match="needs a non-empty name"):
        reg.register(Base)
    with pytest.raises(PluginError, match="not a subclass of Base"):
        reg.register(NotABase)


def test_a_module_class_name_imports_the_class():
    reg = Registry("widget", "semial.test-widgets", base=Base)
    name = f"{__name__}:Other"
    assert reg.get(name) is Other and name in reg and reg.names() == ()  # listed: none
    with pytest.raises(PluginError, match="cannot import 'no_such_module'"):
        reg.get("no_such_module:Thing")
    with pytest.raises(PluginError, match=f"{__name__} has no class 'Missing'"):
        reg.get(f"{__name__}:Missing")
    with pytest.raises(PluginError, match="not a subclass of Base"):
        reg.get(f"{__name__}:NotABase")


def test_unknown_names_list_what_is_known():
    reg = Registry("widget", "semial.test-widgets", base=Base)
    reg.register(Good)
    with pytest.raises(PluginError, match="unknown widget 'bad'; choose one of good, or name"):
        reg.get("bad")
    assert "bad" not in reg and 3 not in reg


def test_installed_entry_points_are_found_and_checked(monkeypatch):
    points = [EntryPoint("other", f"{__name__}:Other", "semial.test-widgets")]
    monkeypatch.setattr(registry, "entry_points", lambda group: points)
    reg = Registry("widget", "semial.test-widgets", base=Base)
    assert reg.get("other") is Other and reg.names() == ("other",)

    points[:] = [EntryPoint("renamed", f"{__name__}:Other", "semial.test-widgets")]
    with pytest.raises(PluginError, match="whose name is 'other'; they must agree"):
        Registry("widget", "semial.test-widgets", base=Base).names()
    points[:] = [EntryPoint("gone", "no_such_module:Thing", "semial.test-widgets")]
    broken = Registry("widget", "semial.test-widgets", base=Base)
    for _ in range(2):  # named every time, not once and then forgotten
        with pytest.raises(PluginError, match="entry point 'no_such_module:Thing'.*cannot be"):
            broken.get("gone")


def test_semials_own_registries_hold_their_plug_ins():
    from semial.continual.memory import MEMORIES
    from semial.labelling.strategies import STRATEGIES
    from semial.planning import PLANNERS

    assert {"coverage", "coverage_rotating", "frontier", "local", "optimisation"} <= set(PLANNERS)
    assert {"sampling"} <= set(PLANNERS)
    assert {"full", "semi", "self", "clicks"} <= set(STRATEGIES)
    assert {"none", "full", "reservoir", "uncertain"} <= set(MEMORIES)
    for reg in (PLANNERS, STRATEGIES, MEMORIES):
        for name, cls in reg.items():
            assert cls.name == name
