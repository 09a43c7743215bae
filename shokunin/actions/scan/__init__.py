"""The scan workflow's actions (thesis Fig. 4.2): thin layers over the scan skills
(:mod:`shokunin.skills.scan`) and the motion skills, run on the cell's camera and arm over the bus.

The plate is held in the hand, so its frame is the hand's (the tcp's) at the start: a view is
registered by the arm's kinematics, corrected by ``hand_T_plate`` once the plate has slipped.
Blackboard entries they share: ``view`` (the latest capture, :class:`~.views.View`), ``points``
(its plate points, hand frame), ``cloud`` (the merged views, plate frame), ``directions`` (where
each view looked from, plate frame), ``hand_T_plate`` (the plate in the hand: identity until a
slip is found), ``completed`` and ``regions`` (the completion and its confidence),
``candidates`` and ``failed`` (the next configurations to try, and those that failed), and
``figures``, the run's result (:mod:`shokunin.actions.figures`).

The skills import Open3D and PyTorch; these modules import them inside the work, so that listing
the nodes or validating a tree stays light (tests/test_layout.py).
"""

from shokunin.actions.scan import decide, result, views  # noqa: F401  (registers the nodes)
