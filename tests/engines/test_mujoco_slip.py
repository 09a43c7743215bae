"""Issue 41: on MuJoCo a pen pressed harder than its grip holds turns in the fingers, physically
(no fault file), and the draw tree sees it on the wrist: ``in_hand_slip``, journaled with its
cause, and its skip loop runs. Within the Hand-E's 20–130 N (``gripper: {force_n}``) the pads
hold more than the tree's checks let through (a push across the pen over 3 N is ``blocked`` first:
grip 20 N, ``force_n`` 12), so the grip here is a worn one's, 8 N, below the range a scene may set.
Measured (seed 0, lockstep): ``in_hand_slip`` at stroke 0 point 13, then at points 18 and 23,
each recovered by a skip (1 skip_backward, 5 skip_forward), the pen turned 41° and 25° in the
fingers while drawing (a grasp settles by 0.2°; grip 8 N at ``force_n`` 7: no slip); the turned
pen slips again wherever it resumes (the tree does not estimate it in the hand again), so the
recoveries are spent and the run fails (here with ``regrasps: 1``, after 64.6 s simulated,
70 s wall; with ``strategy: lift``, ``recoveries: 20``: 8 skip_forward, skip_rest, coverage 0.02).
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
        tree = load_tree("draw", {"force_n": FORCE_N, "regrasps": 1})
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
def test_a_pen_pressed_past_a_weak_grip_turns_in_the_fingers_and_the_tree_skips(slipping_draw):
    result, events, holds = slipping_draw
    assert not any(event.get("event") == "fault" for event in events)  # no fault injected or fired
    turned = [turn(hold) for hold in holds]  # from its grasp on, each time the pen is held
    assert max(turned) > 20.0  # the pen really turned in the fingers (a grasp settles by < 6°)
    slips = [e["slip"] for e in events if e.get("event") == "stroke_force" and e.get("slip")]
    assert slips and slips[0]["kind"] == "in_hand_slip", slips  # from the wrist sensor, before any block
    recoveries = [e for e in events if e.get("event") == "recovery" and e.get("slip") == "in_hand_slip"]
    assert recoveries and {r["kind"] for r in recoveries} <= {"skip_backward", "skip_forward", "skip_rest"}
    assert "in_hand_slip at stroke 0" in recoveries[0]["cause"]["message"]
    assert result.status == "FAILURE"  # the turned pen slips again where it resumes: the retries are spent
