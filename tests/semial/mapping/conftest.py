"""Fixtures of the mapping tests (scenes in tests/semial/mapping/scenes.py)."""

from __future__ import annotations

import pytest

from sim3d.camera import Intrinsics
from sim3d.render import Renderer
from sim3d.scene import Scene
from tests.semial.mapping.scenes import box_scene


@pytest.fixture(scope="session")
def scene() -> Scene:
    return box_scene()


@pytest.fixture(scope="session")
def renderer(scene: Scene) -> Renderer:
    return Renderer(scene)


@pytest.fixture(scope="session")
def camera() -> Intrinsics:
    return Intrinsics.from_fov(400, 400, 90.0)
