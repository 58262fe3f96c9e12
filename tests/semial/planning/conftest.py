"""Fixtures of the planner tests (scenes and maps in tests/semial/planning/map_fixtures.py);
a test module overrides ``scene`` to fly over another scene."""

from __future__ import annotations

import pytest

from semial.planning import PlanningContext
from sim3d.render import Renderer
from sim3d.scene import Scene
from tests.semial.planning.map_fixtures import TOWER, box_scene, mapped_context


@pytest.fixture(scope="module")
def scene() -> Scene:
    return box_scene((TOWER,))


@pytest.fixture(scope="module")
def renderer(scene: Scene) -> Renderer:
    return Renderer(scene)


@pytest.fixture
def ctx(scene: Scene, renderer: Renderer) -> PlanningContext:
    """A fresh context over ``scene`` mapped by a lawn of images, uncertain east."""
    return mapped_context(scene, renderer)
