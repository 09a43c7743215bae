"""Issue 41: on MuJoCo a pen pressed harder than its grip holds turns in the fingers, physically
(no fault file), and the draw tree sees it on the wrist, shows the pen to the camera, estimates
it in the hand again and draws on by its skip loop. Within the Hand-E's 20–130 N (``gripper:
{force_n}``) the pads hold more than the tree's checks let through (a push across the pen over 3 N
is ``blocked`` first: grip 20 N, ``force_n`` 12), so the grip here is a worn one's, 8 N, below the
range a scene may set. It holds ~0.2 N·m, less than the 0.3 N·m about the fingers the wrist reads
as a slip; what shows the turn is the moment at the pen's estimated tip, where a point contact
has none (``drawing.turned_in_hand``).
Measured (seed 0, lockstep): ``in_hand_slip`` at stroke 0 point 6, estimated again 7.3 mm off
its grasp (within ``max_in_hand_error_mm``, 15), a ``skip_backward`` to point 5, the stroke drawn
on to its end: SUCCESS, coverage 0.968; the pen turned 16° in the fingers from its first report
(a grasp settles by ~6°). At 8 N along the pen it turns faster: two slips and a regrasp, coverage
0.58. The default grip holds at the default force: test_mujoco_drivers.py."""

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
FORCE_N = 7.5  # N along the pen: across it 0.3 × 7.5 = 2.25 N, below the tree's 3 N block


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
def test_a_pen_pressed_past_a_weak_grip_turns_in_the_fingers_and_the_skip_loop_draws_on(slipping_draw):
    result, events, holds = slipping_draw
    assert not any(event.get("event") == "fault" for event in events)  # no fault injected or fired
    turned = [turn(hold) for hold in holds]  # from its grasp on, each time the pen is held
    assert max(turned) > 10.0  # the pen really turned in the fingers (a grasp settles by ~6°)
    slips = [e for e in events if e.get("event") == "stroke_force" and e.get("slip")]
    assert slips and slips[0]["slip"]["kind"] == "in_hand_slip", slips  # from the wrist sensor, before any block
    estimates = [
        e for e in events if e.get("event") == "figure" and e["node"].endswith("/estimate the pen again/EstimateInHand")
    ]
    assert estimates and estimates[0]["t"] >= slips[0]["t"]  # after the slip, shown to the camera
    assert 3.0 < estimates[0]["value"] < 15.0  # seen turned off its grasp, within max_in_hand_error_mm: drawn on
    (skip,) = [e for e in events if e.get("event") == "recovery"]
    assert skip["kind"] in ("skip_backward", "skip_forward") and skip["slip"] == "in_hand_slip", skip
    assert skip["failed_point"] == slips[0]["slip"]["point"]  # journaled with its cause: where and which slip
    assert result.status == "SUCCESS", result.message
    assert events[-1]["coverage"] >= 0.95, events[-1]
