"""The allocator and the priority functions as plain functions."""

import pytest

import fleet


def test_free_humans_go_to_the_highest_ranked_robots_and_holds_are_kept():
    # Human 0 teleoperates robot 3 for 2 of t_T = 5 steps: held. Human 1 is free.
    plan = fleet.allocate([5, 3, 1], [(0, 3, "teleop", 2, False)], robots=6, humans=2, min_teleop=5)
    assert plan == {"keep": [3], "release": [], "assign": [(1, 5)]}
    # After t_T, robot 3 is kept only while it is ranked: here it is not, and its human goes on.
    plan = fleet.allocate([5, 1], [(0, 3, "teleop", 5, False)], robots=6, humans=2, min_teleop=5)
    assert plan["release"] == [3]
    assert sorted(h for h, _ in plan["assign"]) == [0, 1]
    assert [r for _, r in plan["assign"]] == [5, 1]
    # A robot in a constraint state keeps its human through the reset, ranked or not.
    plan = fleet.allocate([], [(1, 2, "reset", 4, True)], robots=6, humans=2, min_teleop=5)
    assert plan == {"keep": [2], "release": [], "assign": []}


def test_bad_allocator_input_is_refused():
    with pytest.raises(ValueError, match="humans"):
        fleet.allocate([], [], robots=2, humans=3, min_teleop=5)
    with pytest.raises(ValueError, match="ranking"):
        fleet.allocate([7], [], robots=2, humans=1, min_teleop=5)
    with pytest.raises(ValueError, match="at most one"):
        fleet.allocate([], [(0, 1, "teleop", 0, False), (0, 0, "teleop", 0, False)], robots=2, humans=1, min_teleop=5)


def test_cur_ranks_violators_then_uncertain_robots():
    cur = fleet.Priority("Cur((order: \"CU\", uncertainty_threshold: 0.1))", robots=4, humans=1)
    ranking = cur.rank(constraint=[False, True, False, False], uncertainty=[0.5, 0.0, 0.05, 0.2])
    assert ranking == [1, 0, 3]
    with pytest.raises(ValueError, match="uncertainty"):
        cur.rank(constraint=[False] * 4, uncertainty=[float("nan")] * 4)
    with pytest.raises(ValueError, match="allocation"):
        fleet.Priority("Curr(())", robots=4, humans=1)
