"""The bending machine's wire model and the pruned sequence planner (Algorithms 5–6)."""

import itertools
import re
from collections import Counter

import numpy as np
import pytest

from shokunin.skills.bend import goals as bend_goals
from shokunin.skills.bend import parameters as bend_parameters
from shokunin.skills.bend.bender import BENDING_RADIUS, CENTRE_RADIUS, ORBIT, Bender
from shokunin.skills.bend.motion import with_handle
from shokunin.skills.bend.sequence import SequencePlanner, order_costs, step_costs
from shokunin.skills.bend.wire import Bend, BendingSet, Wire

BENDER = Bender()


def test_a_straight_wire_meets_the_bending_roller_at_the_analytic_start_angle_and_bends_to_start_plus_theta():
    gamma = np.arccos((CENTRE_RADIUS + 2 * BENDER.wire_radius + BENDING_RADIUS) / ORBIT)
    found = BENDER.check(Wire.straight(0.2, 1e-3), 0.1, np.pi / 2, 0.0)
    assert found.feasible, found.reason
    assert found.start_angle == pytest.approx(gamma, abs=1e-3)
    assert found.end_angle == pytest.approx(gamma + np.pi / 2, abs=1e-3)
    low, high = BENDER.roller_range()
    assert low < 0.0 < gamma < high  # the roller turns both ways from zero, up to the die


def test_a_wire_too_short_either_side_of_the_bend_is_refused_with_the_reason():
    wire = Wire.straight(0.2, 1e-3)
    assert "reach the die" in BENDER.check(wire, 0.005, 1.0, 0.0).reason
    assert "bending roller" in BENDER.check(wire, 0.195, 1.0, 0.0).reason


def test_a_bend_whose_earlier_bend_hangs_the_wire_down_hits_the_machine_rolled_the_other_way_it_does_not():
    bent = Wire.straight(0.2, 1e-3).bent(
        0.13, np.pi / 2, np.pi / 2, BENDER.radius
    )  # 30 mm on, the wire turns out of plane
    up, down = BENDER.check(bent, 0.1, np.pi / 2, 0.0), BENDER.check(bent, 0.1, np.pi / 2, np.pi)
    assert up.feasible and not down.feasible
    assert "body" in down.reason or "table" in down.reason


def test_a_wire_curled_back_runs_into_a_roller_during_the_sweep():
    curled = Wire.straight(0.2, 1e-3).bent(0.12, 2.5, 0.0, BENDER.radius)
    found = BENDER.check(curled, 0.1, 2.0, 0.0)
    assert not found.feasible and "runs into" in found.reason and "°" in found.reason


def test_a_machine_checks_only_its_obstacles_and_a_wider_clearance_lets_a_grazing_wire_by():
    """Bender's ``obstacles`` and ``clearance`` (the benchmark's model of the thesis's code's
    checks): a wire through the bending roller runs into it only while it is an obstacle, and a
    wire 0.3 mm into the centre roller collides with a 0.2 mm clearance, not with 0.5 mm."""
    centre, radius = BENDER.rollers(0.4)["bending roller"]
    through = np.array([[*centre, 0.01]])
    s = np.array([0.05])
    assert "bending roller" in BENDER.collision(through, s, 0.0, 0.0, 0.4)
    without = Bender(obstacles=BENDER.obstacles - {"bending roller"})
    assert without.collision(through, s, 0.0, 0.0, 0.4) == ""
    grazing = np.array([[CENTRE_RADIUS + BENDER.wire_radius - 3e-4, 0.0, 0.01]])
    assert "centre roller" in BENDER.collision(grazing, s, 0.0, 0.0, 0.4)
    assert Bender(clearance=5e-4).collision(grazing, s, 0.0, 0.0, 0.4) == ""


def test_a_bend_s_sweep_all_at_once_is_the_wire_bent_at_each_angle():
    """Bender.check sweeps a bend with Wire.bent_sweep: the same points as bending the wire,
    already bent in 3D, at each angle on its own, the arc short of, at and past the wire's end."""
    wire = Wire.straight(0.08, 1e-3).bent(0.02, 1.1, 0.7, 0.006).bent(0.045, 0.6, -2.0, 0.006)
    for position, angles in ((0.03, np.linspace(0.0, np.pi, 19)), (0.075, np.array([0.0, 0.5, np.pi]))):
        swept = wire.bent_sweep(position, angles, 1.3, 0.006)
        for angle, points in zip(angles, swept, strict=True):
            assert np.allclose(points, wire.bent(position, angle, 1.3, 0.006).points, atol=1e-12)
    with pytest.raises(ValueError, match="bend angle"):
        wire.bent_sweep(0.03, np.array([0.0, 4.0]), 0.0, 0.006)


def test_algorithm_6_counts_pick_and_places_and_unstable_bends():
    assert order_costs((1, 0)) == (0, 0)  # far first: the wire to the hand stays straight (Fig. 5.9(b.ii))
    assert order_costs((0, 1)) == (1, 1)  # near first: pick and place, and the hand holds across a bend (b.i)
    assert order_costs((1, 0, 2)) == (2, 1)  # to 2 from 0, over the bent 1: twice
    assert step_costs((), 3) == (0, 0)


def _spread(m: int, length: float = 0.3) -> BendingSet:
    bends = tuple(Bend(0.03 + 0.035 * i, 0.5, 0.3 * i) for i in range(m))
    return BendingSet(bends, length, BENDER.radius)


def test_orders_come_cheapest_first_and_each_is_returned_once():
    planner = SequencePlanner(_spread(4), check=lambda order: "")
    orders = []
    while (order := planner.next()) is not None:
        orders.append(order)
    assert sorted(orders) == sorted(itertools.permutations(range(4)))
    costs = [order_costs(order) for order in orders]
    assert costs == sorted(costs) and orders[0] == (3, 2, 1, 0)


def test_a_long_set_s_cheapest_order_is_found_straight_down_it_and_one_bend_out_of_place_soon_after():
    m = 24  # a spiral's bends
    planner = SequencePlanner(_spread(m, length=1.0), check=lambda order: "")
    assert planner.next(timeout=30) == tuple(range(m - 1, -1, -1)) and planner.checked == m  # not 2^m subsets first
    blocked = SequencePlanner(_spread(m, length=1.0), check=lambda order: "" if order[0] != m - 1 else "not first")
    order = blocked.next(timeout=30)
    assert order is not None and order_costs(order) == (1, 1) and blocked.checked < 10 * m


def test_the_only_feasible_order_is_found_and_no_pruned_prefix_is_checked_again():
    only = (2, 0, 3, 1)
    seen: list[tuple[int, ...]] = []

    def check(order: tuple[int, ...]) -> str:
        seen.append(order)
        return "" if order == only[: len(order)] else "not this way"

    planner = SequencePlanner(_spread(4), check=check)
    assert planner.next() == only
    assert planner.next() is None
    assert len(seen) == len(set(seen))  # each prefix checked once
    pruned = [order for order in seen if order != only[: len(order)]]
    assert not any(
        other[: len(p)] == p and other != p for p in pruned for other in seen
    )  # never beyond a pruned prefix


def test_a_motion_level_rejection_prunes_every_order_through_it():
    planner = SequencePlanner(_spread(3), check=lambda order: "")
    first = planner.next()
    planner.reject(first[:1])
    rest = []
    while (order := planner.next()) is not None:
        rest.append(order)
    assert rest and all(order[0] != first[0] for order in rest)


def test_the_pentagon_is_bent_far_end_first_and_every_bend_of_the_order_passes_the_machine():
    _, fine = bend_parameters.parameterize(bend_goals.pentagon(), BENDER.radius)
    planner = SequencePlanner(fine.bending, BENDER)
    order = planner.next()
    assert order == (3, 2, 1, 0) and order_costs(order) == (0, 0)
    wire, rolls = Wire.straight(fine.bending.length, 1e-3), fine.bending.rolls()
    for k in order:
        bend = fine.bending.bends[k]
        assert BENDER.check(wire, bend.position, bend.angle, rolls[k]).feasible
        wire = wire.bent(bend.position, bend.angle, rolls[k], BENDER.radius)


def test_with_no_order_left_the_blame_names_the_bend_that_fails_every_time_and_the_bends_it_fails_after():
    never = SequencePlanner(_spread(3), check=lambda order: "bend 1: the die" if order[-1] == 1 else "")
    assert never.next() is None
    assert never.blame() == "bend 1 fails every time it was tried (5: after [], [0], [2], …): the die"

    def check(order: tuple[int, ...]) -> str:  # 0 and 2 each fail once the other is made
        last, made = order[-1], order[:-1]
        return f"bend {last}: the body" if last in (0, 2) and 2 - last in made else ""

    planner = SequencePlanner(_spread(3), check=check)
    assert planner.next() is None
    blamed = planner.blame().split("; ")
    assert {part.split(" (")[0] for part in blamed} == {"bend 0 fails after bend 2", "bend 2 fails after bend 0"}
    assert all(part.endswith(": the body") for part in blamed)


def zig_zag(amplitude: float, step: float, teeth: int) -> np.ndarray:
    """A 3D zig-zag (m): its points ``step`` apart along y, every odd one ``amplitude`` aside in
    -x, every even one after the first as far up or down in z, by turns."""
    i = np.arange(teeth + 1)
    return np.column_stack(
        [-amplitude * (i % 2), step * i, amplitude * (i % 2 == 0) * (i > 0) * (1 - 2 * (i % 4 == 2))]
    )


def test_a_zig_zag_the_machine_cannot_order_is_blamed_on_its_bends_and_what_they_hit():
    goal = bend_parameters.resample(zig_zag(0.005, 0.01, 8), 1e-4)  # corners 11 mm apart, turning 50–70°
    _, fine = bend_parameters.parameterize(goal, BENDER.radius)
    assert len(fine.bending.bends) == 7 and fine.rmse < 1.5e-3  # it fits: the machine cannot make it
    planner = SequencePlanner(with_handle(fine.bending), BENDER)
    assert planner.next() is None
    blamed = planner.blame().split("; ")
    assert len(blamed) == 3
    for part in blamed:
        bend = int(re.match(r"bend (\d+) fails ", part)[1])
        pruned = [reason for prefix, reason in planner.invalid.items() if prefix[-1] == bend]
        assert f"fails {len(pruned)} of the {len(pruned) + planner.passed[bend]} times" in part
        assert any(reason.removeprefix(f"bend {bend}: ") in part for reason in pruned)  # its commonest reason
        assert re.search(r"runs into the|hits the", part)
    worst = max(Counter(prefix[-1] for prefix in planner.invalid).values())
    assert f" {worst} of the " in blamed[0]  # the bend that pruned the most comes first
