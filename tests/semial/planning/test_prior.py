from dataclasses import replace

import numpy as np
import pytest

from semial.planning import PlanningContext
from semial.planning.information import InformationConfig
from semial.planning.prior import UnknownPrior
from tests.semial.planning.map_fixtures import empty_map


def test_relative_is_the_grid_over_its_mean_and_clips_outside():
    prior = UnknownPrior(np.array([[1.0, 3.0]], np.float32), cell_m=10.0)
    xy = np.array([[5.0, 5.0], [15.0, 5.0], [-3.0, 100.0], [50.0, 0.0]])
    np.testing.assert_allclose(prior.relative(xy), [0.5, 1.5, 0.5, 1.5])
    zeros = UnknownPrior(np.zeros((2, 2), np.float32), cell_m=1.0)
    np.testing.assert_allclose(zeros.relative(xy), np.ones(4))


@pytest.mark.parametrize(
    "grid, cell",
    [
        (np.zeros(3), 1.0),
        (np.full((2, 2), np.nan), 1.0),
        (-np.ones((2, 2)), 1.0),
        (np.ones((2, 2)), 0.0),
    ],
)
def test_bad_priors_are_refused(grid, cell):
    with pytest.raises(ValueError):
        UnknownPrior(grid, cell)


def test_arrays_round_trip():
    prior = UnknownPrior(np.arange(6, dtype=np.float32).reshape(2, 3), 7.5)
    back = UnknownPrior.from_arrays(prior.to_arrays())
    np.testing.assert_array_equal(back.grid, prior.grid)
    assert back.cell_m == 7.5


def _east_prior(scene) -> UnknownPrior:
    """Cells of 10 m: 0 west of x = 60 m, 2 east of it (mean 1)."""
    nx, ny = round(scene.size_m[0] / 10), round(scene.size_m[1] / 10)
    grid = np.zeros((ny, nx), np.float32)
    grid[:, nx // 2 :] = 2.0
    return UnknownPrior(grid, 10.0)


def test_the_prior_weighs_unknown_space(scene):
    ctx = PlanningContext.from_scene(scene, map=empty_map(scene))
    at = np.array([[20.0, 45.0, 10.0], [100.0, 45.0, 10.0]])  # footprints 20 m wide
    plain = InformationConfig().build(ctx)
    plain.refresh(ctx.map)
    np.testing.assert_allclose(plain.score(plain.views(ctx.map, at)), [1.0, 1.0])
    informed = InformationConfig().build(replace(ctx, unknown_prior=_east_prior(scene)))
    informed.refresh(ctx.map)
    views = informed.views(ctx.map, at)
    # each unknown ray counts the prior's relative value at its ground point
    np.testing.assert_allclose(views.unknown, [0.0, 2.0 * informed.rays])
    np.testing.assert_allclose(informed.score(views), [0.0, 2.0])
    flat = UnknownPrior(np.full((9, 12), 0.3, np.float32), 10.0)
    same = InformationConfig().build(replace(ctx, unknown_prior=flat))
    same.refresh(ctx.map)
    np.testing.assert_allclose(same.score(same.views(ctx.map, at)), [1.0, 1.0])


def test_class_counts_discount_the_classes_a_buffer_covers(ctx):
    at = np.array([[100.0, 45.0, 20.0]])  # ground (class 0) only, east of the tower
    plain = InformationConfig().build(ctx)
    plain.refresh(ctx.map)
    before = plain.score(plain.views(ctx.map, at))[0]
    lent = InformationConfig().build(replace(ctx, class_counts=np.array([10.0, 0.0, 0.0])))
    lent.refresh(ctx.map)
    # every ray's voxel gets 10 counts: the ratio's denominator grows from 1 to 10 R + 1
    after = lent.score(lent.views(ctx.map, at))[0]
    assert after == pytest.approx(before / (10 * lent.rays + 1), rel=1e-6)
    other = InformationConfig().build(replace(ctx, class_counts=np.array([0.0, 10.0, 0.0])))
    other.refresh(ctx.map)
    assert other.score(other.views(ctx.map, at))[0] == pytest.approx(before, rel=1e-12)
