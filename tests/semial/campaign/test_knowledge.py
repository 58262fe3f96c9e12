import numpy as np
import pytest

from semial.campaign.knowledge import (
    CELLS_PER_TILE,
    buffer_class_counts,
    overview_poses,
    overview_prior,
)
from semial.training import IGNORE_INDEX, Sample
from sim3d.camera import Intrinsics
from sim3d.render import Renderer
from sim3d.scene import Scene


def test_overview_poses_cover_the_area_edge_to_edge():
    poses = overview_poses((120.0, 90.0), 50.0, 30.0)
    xy = poses[:, :2, 3]
    np.testing.assert_allclose(sorted(set(xy[:, 0])), [25.0, 60.0, 95.0])
    np.testing.assert_allclose(sorted(set(xy[:, 1])), [25.0, 65.0])
    assert np.all(poses[:, 2, 3] == 30.0)
    np.testing.assert_allclose(poses[:, :3, 2], np.tile([0.0, 0.0, -1.0], (6, 1)), atol=1e-12)
    # an area smaller than a footprint: one pose at its centre
    np.testing.assert_allclose(overview_poses((20.0, 10.0), 50.0, 30.0)[:, :2, 3], [[10.0, 5.0]])


def _sample(labels) -> Sample:
    labels = np.asarray(labels, np.uint8)
    h, w = labels.shape
    source = (labels != IGNORE_INDEX).astype(np.uint8)  # human, where labelled
    return Sample(np.zeros((h, w, 3), np.uint8), labels, source)


def test_buffer_class_counts_split_each_image_by_its_labelled_shares():
    none = IGNORE_INDEX
    samples = [_sample([[0, 0], [1, none]]), _sample([[2, 2], [2, 2]]), _sample([[none] * 2] * 2)]
    counts = buffer_class_counts(samples, 3, 0.5)
    np.testing.assert_allclose(counts, 0.5 * np.array([2 / 3, 1 / 3, 1.0]))
    np.testing.assert_allclose(buffer_class_counts([], 3, 0.5), np.zeros(3))


def test_overview_prior_bins_the_models_uncertainty_on_the_ground():
    # flat ground 120 x 80 m, bright east of x = 60 m; the "model" is unsure of bright pixels
    gsd = 0.5
    rgb = np.zeros((160, 240, 3), np.uint8)
    rgb[:, 120:] = 255
    scene = Scene(rgb, np.zeros((160, 240), np.float32), np.zeros((160, 240), np.uint8), gsd)
    camera = Intrinsics.from_fov(40, 40, 90.0)  # footprint 2 x height
    seen = []

    def uncertainty(images):
        seen.append(images.shape)
        return images[..., 0].astype(np.float32) / 255.0

    prior = overview_prior(scene, Renderer(scene), camera, 20.0, 0.0, 4, uncertainty)
    assert prior.cell_m == pytest.approx(40.0 / CELLS_PER_TILE)
    assert prior.grid.shape == (8, 12)
    assert all(shape[1:] == (40, 40, 3) for shape in seen)  # scaled back to the camera's size
    west, east = prior.grid[:, :5], prior.grid[:, 7:]
    assert west.max() < 0.05 and east.min() > 0.95
    rel = prior.relative(np.array([[10.0, 10.0], [110.0, 70.0]]))
    assert rel[0] < 0.1 and rel[1] > 1.9
