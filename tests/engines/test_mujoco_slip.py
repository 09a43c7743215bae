"""Issue 41: on MuJoCo a pen pressed harder than its grip holds turns in the fingers, physically
(no fault file), and the draw tree sees it on the wrist: ``in_hand_slip``, then shows the pen to
the camera and estimates it in the hand again. Within the Hand-E's 20–130 N (``gripper:
{force_n}``) the pads hold more than the tree's checks let through (a push across the pen over 3 N
is ``blocked`` first: grip 20 N, ``force_n`` 12), so the grip here is a worn one's, 8 N, below the
range a scene may set. It holds ~0.2 N·m, less than the 0.3 N·m the wrist reads as a slip, so the
wrist sees the slip only once the pen has turned far enough for the press to get a lever on it.
Measured (seed 0, lockstep): ``in_hand_slip`` at stroke 0 point 13, the pen turned 41° in the
fingers; estimated again 37.8 mm off its grasp (over ``max_in_hand_error_mm``, 15), so no re-plan
with it: a ``regrasp`` whose cause is that check; the pen is laid back level as it lies in the
hand (pushing the red and green pens 13–14 mm aside), detected and picked again 1.1–1.7 mm off
its grasp, but no grasp draws on: the flip grasp's close is not shown within 1 s, z+0mm_a+0 and
z-20mm_a+0 cannot plan the stroke's first point (unreachable), and "pick again" meets the same;
8 regrasps, the run fails after 140 s simulated (120 s wall, both cores busy). Forces 7.5–8.5 N
on grips of 8–9 N give turns of 21–45° before the wrist reads them (estimated 38–45 mm off, or
not found), grip 10 N at ``force_n`` 10 is ``blocked``, and grip 8 N at ``force_n`` 7 does not
slip: no setting was found where a slip is small enough to be drawn on with the pen estimated
again (9.6 mm off at 8° on the native cell: test_draw.py).
The default grip holds at the default force: test_mujoco_drivers.py."""

import io
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import shokunin.engines.mujoco.mjcf as mjcf
from shokunin.cell import Cell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

WORN_GRIP = 8.0  # N: each finger; the grip holds ~0.2 N·m about the pads' axis
FORCE_N = 8.0  # N along the pen: across it 0.3 × 8 = 2.4 N, below the tree's 3 N block


@pytest.fixture(scope="module")
def slipping_draw(tmp_path_factory):
    hand = mjcf._hand
    patch = pytest.MonkeyPatch()
    patch.setattr(
        mjcf, "_hand", lambda spec, flange, mount, opening, force=None: hand(spec, flange, mount, opening, WORN_GRIP)
    )
    try:
        tree = load_tree("draw", {"force_n": FORCE_N})
        cell = Cell.for_tree(tree, rate=None, engine="mujoco")
        in_hand = []

        def tap(key, message):
            message = getattr(message, "message", message)
            if isinstance(message, dict) and "true_in_hand" in message:
                in_hand.append(message["true_in_hand"] and message["true_in_hand"]["rpy"])

        cell.tap(tap)
        log = tmp_path_factory.mktemp("slip") / "journal.jsonl"
        result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=240, seed=0)
    finally:
        patch.undo()
    holds, hold = [], []  # the gripper's reports, one list each time it holds a pen
    for rpy in [*in_hand, None]:
        if rpy:
            hold.append(rpy)
        elif hold:
            holds.append(np.array(hold))
            hold = []
    return result, [json.loads(line) for line in log.read_text().splitlines()], holds


def turn(rpys: np.ndarray) -> float:
    """The most the pen turned in the hand (deg) from the first of the gripper's reports."""
    turns = Rotation.from_euler("xyz", rpys, degrees=True)  # pinocchio's rpy: extrinsic x, y, z
    return float(np.degrees((turns[0].inv() * turns).magnitude()).max())


@pytest.mark.slow
def test_a_pen_pressed_past_a_weak_grip_turns_in_the_fingers_is_estimated_again_and_grasped_again(slipping_draw):
    result, events, holds = slipping_draw
    assert not any(event.get("event") == "fault" for event in events)  # no fault injected or fired
    turned = [turn(hold) for hold in holds]  # from its grasp on, each time the pen is held
    assert max(turned) > 20.0  # the pen really turned in the fingers (a grasp settles by < 6°)
    slips = [e for e in events if e.get("event") == "stroke_force" and e.get("slip")]
    assert slips and slips[0]["slip"]["kind"] == "in_hand_slip", slips  # from the wrist sensor, before any block
    estimates = [
        e for e in events if e.get("event") == "figure" and e["node"].endswith("/estimate the pen again/EstimateInHand")
    ]
    assert estimates and estimates[0]["t"] >= slips[0]["t"]  # after the slip, shown to the camera
    assert estimates[0]["value"] > 15.0  # seen turned off its grasp, past max_in_hand_error_mm
    regrasps = [e for e in events if e.get("event") == "recovery" and e["kind"] == "regrasp"]
    cause = regrasps[0]["cause"]
    assert cause["node"].endswith("/estimate the pen again/in hand") and "does not hold" in cause["message"], cause
    picked_again = result.figures["in_hand_error_mm"][2]
    assert picked_again < 2.0  # put back as it lay in the hand: detected and picked again as planned
    assert result.status == "FAILURE"  # no grasp draws the stroke after the regrasp (the docstring)
