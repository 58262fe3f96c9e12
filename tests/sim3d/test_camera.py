import numpy as np
import pytest

from sim3d.camera import (
    CameraError,
    Intrinsics,
    camera_pose,
    footprint,
    footprint_size,
    ray_directions,
)


def test_intrinsics_from_fov():
    k = Intrinsics.from_fov(400, 400, 90)
    assert k.fx == pytest.approx(200.0)
    assert (k.cx, k.cy) == (200, 200)
    assert k.fov_deg[0] == pytest.approx(90.0)
    small = k.scaled(0.25)
    assert (small.width, small.height) == (100, 100)
    assert small.fov_deg[0] == pytest.approx(90.0)


@pytest.mark.parametrize("fov", [0, -10, 180])
def test_bad_fov_is_refused(fov):
    with pytest.raises(CameraError, match="field of view"):
        Intrinsics.from_fov(100, 100, fov)


def test_nadir_pose_axes():
    pose = camera_pose(1, 2, 30)
    r = pose[:3, :3]
    np.testing.assert_allclose(r[:, 2], [0, 0, -1])  # optical axis down
    np.testing.assert_allclose(r[:, 0], [1, 0, 0])  # image right = east
    np.testing.assert_allclose(r[:, 1], [0, -1, 0])  # image down = south
    np.testing.assert_allclose(np.linalg.det(r), 1.0)
    np.testing.assert_allclose(pose[:3, 3], [1, 2, 30])


def test_yaw_and_pitch():
    # Yaw 90 turns the image top from north to west.
    r = camera_pose(0, 0, 10, yaw_deg=90)[:3, :3]
    np.testing.assert_allclose(-r[:, 1], [-1, 0, 0], atol=1e-12)
    # Pitch 90 looks north at the horizon.
    r = camera_pose(0, 0, 10, pitch_deg=90)[:3, :3]
    np.testing.assert_allclose(r[:, 2], [0, 1, 0], atol=1e-12)


def test_footprint_at_altitude():
    k = Intrinsics.from_fov(400, 200, 90)
    assert footprint_size(k, 30) == pytest.approx((60.0, 30.0))
    corners = footprint(k, camera_pose(100, 100, 30), ground_z=0)
    np.testing.assert_allclose(corners, [[70, 115], [130, 115], [130, 85], [70, 85]])
    with pytest.raises(CameraError):
        footprint(k, camera_pose(0, 0, 30, pitch_deg=80))


def test_ray_directions_have_unit_z():
    d = ray_directions(Intrinsics.from_fov(4, 2, 90))
    assert d.shape == (2, 4, 3)
    np.testing.assert_allclose(d[..., 2], 1.0)
    np.testing.assert_allclose(d[0, 0, :2], [-0.75, -0.25])
