"""A press that bends nothing: the roller turned well past where it should have touched the wire,
and the drive's torque says nothing resisted it (the wire is not in the rollers)."""

import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.runtime.errors import LoadError

PRESS = """
Sequence:
  children:
    - SetBlackboard: {{output_key: torque, value: {torque}}}
    - PressedWire: {{reached_deg: {reached}, touch_deg: 20.0, torque_permille: "{{torque}}"}}
"""


@pytest.mark.parametrize(
    ("reached", "torque", "status"),
    [
        (80.0, 54, Status.SUCCESS),  # a steel wire's plastic moment through the gearbox
        (80.0, 7, Status.FAILURE),  # the gearbox's friction alone
        (-40.0, 7, Status.FAILURE),  # bent the other way: past its touch all the same
        (22.0, 7, Status.SUCCESS),  # 2° past its touch: too near to tell
    ],
)
def test_a_press_past_its_touch_angle_that_loaded_the_drive_with_nothing_bent_nothing(
    tmp_path, reached, torque, status
):
    harness = Harness(tree_text(PRESS.format(reached=reached, torque=torque)), tmp_path)
    assert harness.tick() == status
    if status == Status.FAILURE:
        node, message = harness.context.last_failure
        assert node.endswith("PressedWire") and "pressed no wire" in message and f"{torque}‰" in message


def test_its_thresholds_are_bounded_at_load(tmp_path):
    text = tree_text(
        PRESS.format(reached=80.0, torque=7).replace("torque_permille", "min_torque_permille: -1, torque_permille")
    )
    with pytest.raises(LoadError, match="min_torque_permille"):
        Harness(text, tmp_path)
