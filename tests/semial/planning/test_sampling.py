import numpy as np
import pytest

from semial.planning.paths import PathPlanningError
from semial.planning.sampling import SamplingConfig, motions
from tests.semial.planning.map_fixtures import fly, fuse_leg_end

START = np.array([30.0, 45.0, 30.0])


def test_motion_set():
    m = motions((1, 2))
    assert m.shape == (2 + 8 * 2 * 3, 3)
    assert len(np.unique(m, axis=0)) == len(m)
    assert not np.any(np.all(m == 0, axis=1))  # staying put at the same level is no motion
    assert set(m[:, 2]) == {-1, 0, 1}


def test_same_seed_same_path(ctx):
    paths = []
    for global_seed in (3, 4):
        # the planner must not draw from (or be disturbed by) numpy's global generator
        np.random.seed(global_seed)  # noqa: NPY002
        planner = SamplingConfig().build(ctx)
        legs, _ = fly(planner, ctx, START, 60.0, seed=5)
        paths.append(np.concatenate([leg.points for leg in legs]))
    np.testing.assert_array_equal(paths[0], paths[1])


def test_tree_is_bounded(ctx):
    planner = SamplingConfig(max_nodes=40, iterations=300).build(ctx)
    leg = planner.next_leg(ctx, START, 300.0, np.random.default_rng(0))
    assert leg is not None
    tree = planner.tree
    assert tree.size == 40
    assert tree.visits[0] == 300
    # visits of the root's children add up to the root's (each simulation passes one)
    assert sum(tree.visits[c] for c in tree.children[0].values()) == 300


def test_final_choice_is_the_most_visited_child(ctx):
    planner = SamplingConfig().build(ctx)
    leg = planner.next_leg(ctx, START, 300.0, np.random.default_rng(0))
    tree = planner.tree
    best = planner.ranked_children(tree)[0]
    # the leg flies to the most visited child's lattice cell (grid units from the start)
    np.testing.assert_allclose(leg.end[:2], START[:2] + 12.0 * tree.cell[best, :2])
    kids = list(tree.children[0].values())
    most = max(kids, key=lambda c: tree.visits[c])
    assert tree.visits[planner.ranked_children(tree)[0]] == tree.visits[most]
    assert tree.depth[: tree.size].max() <= 3


def test_goes_towards_the_uncertain_side(ctx):
    planner = SamplingConfig().build(ctx)
    leg = planner.next_leg(ctx, START, 300.0, np.random.default_rng(0))
    assert leg.end[0] > START[0]


def test_budget_too_small_for_any_motion(ctx):
    planner = SamplingConfig().build(ctx)
    rng = np.random.default_rng(0)
    # the shortest motion is a 10 m climb: 6 s; 12 m across: 7 s
    assert planner.next_leg(ctx, START, 4.0, rng) is None
    assert planner.next_leg(ctx, START, 1e4, rng) is None  # ended for good


@pytest.mark.parametrize("corner", [(0.0, 0.0), (120.0, 90.0)])
def test_start_at_the_scene_corner(ctx, corner):
    planner = SamplingConfig().build(ctx)
    start = np.array([*corner, 30.0])
    leg = planner.next_leg(ctx, start, 300.0, np.random.default_rng(0))
    assert leg is not None
    assert 0 <= leg.end[0] <= 120 and 0 <= leg.end[1] <= 90


def test_whole_mission_within_budget_then_none(ctx, renderer):
    planner = SamplingConfig(iterations=100).build(ctx)
    legs, budget = fly(
        planner,
        ctx,
        START,
        100.0,
        fuse=fuse_leg_end(renderer),
    )
    assert len(legs) >= 3 and 0.8 * 100 < budget.spent_s <= 100.0
    assert planner.next_leg(ctx, legs[-1].end, budget.remaining_s, np.random.default_rng(0)) is None


def test_discounted_form_runs_without_pose_tables(ctx):
    from semial.planning.information import InformationConfig

    config = SamplingConfig(
        iterations=30, information=InformationConfig(form="discounted", rays=16)
    )
    leg = config.build(ctx).next_leg(ctx, START, 300.0, np.random.default_rng(0))
    assert leg is not None


def test_config_errors():
    with pytest.raises(PathPlanningError, match="step_units must be positive integers"):
        SamplingConfig(step_units=(1.5,))
    with pytest.raises(PathPlanningError, match="max_nodes >= 2"):
        SamplingConfig(max_nodes=1)
