"""The bend workflow's actions (thesis Fig. 5.7, 5.13): the machine's leaves over its driver
(``bender`` on the bus, docs/bender.md), planning with the bend skills
(:mod:`shokunin.skills.bend`), one bend with its springback measured and compensated, and the
result. Blackboard entries they share: ``goal`` (the dense goal), ``machine`` (its frame, as
detected), ``job`` (:class:`~.job.BendJob`: the plan, the bends made), ``step`` (the place in the
order), ``springback`` (the model), ``pressed`` / ``released`` (the captures), ``measurement``
and ``figures``, the run's result.

The skills import Open3D and SciPy; these modules import them inside the work, so that listing
the nodes or validating a tree stays light (tests/test_layout.py).
"""

from shokunin.actions.bend import bending, machine, planning, result  # noqa: F401  (registers the nodes)
