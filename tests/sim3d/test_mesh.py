import numpy as np
import pytest
import trimesh

from sim3d.mesh import terrain_mesh
from tests.fixtures import make_scene


def test_grid_mesh_counts_and_positions():
    s = make_scene(h=20, w=30)
    m = terrain_mesh(s)
    assert m.vertices.shape == (600, 3)
    assert m.num_triangles == 2 * 19 * 29
    # First vertex = pixel (0, 0) centre, at ground height.
    np.testing.assert_allclose(m.vertices[0], [0.25, 9.75, 0.0])
    assert m.uvs.min() >= 0 and m.uvs.max() <= 1
    # Triangles face up (counter-clockwise seen from above).
    v = m.vertices[m.triangles]
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    assert np.all(normals[:, 2] > 0)


def test_downsampled_mesh_keeps_the_edges():
    s = make_scene(h=20, w=30)
    m = terrain_mesh(s, step=4)
    # rows 0,4,..,16 and 19; cols 0,4,..,28 and 29.
    assert m.vertices.shape == (6 * 9, 3)
    assert m.vertices[:, 0].max() == pytest.approx(14.75)
    with pytest.raises(ValueError, match="step"):
        terrain_mesh(s, step=0)


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_export_roundtrip(tmp_path, suffix):
    m = terrain_mesh(make_scene(), step=2)
    path = m.export(tmp_path / f"terrain{suffix}")
    loaded = trimesh.load(path, force="mesh", process=False)
    assert len(loaded.faces) == m.num_triangles


def test_export_refuses_unknown_format(tmp_path):
    with pytest.raises(ValueError, match="use one of"):
        terrain_mesh(make_scene()).export(tmp_path / "x.stl")
