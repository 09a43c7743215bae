"""The draw workflow's actions (thesis Fig. 3.3): thin layers that call the draw skills and the
motion skills and run the result on the cell's drivers over the bus.

Blackboard entries they share: ``surface`` (its detected pose) and ``pens`` (name → pose) from
:class:`~.perception.DetectObjects`; ``jobs`` (one per pen, in drawing order) and ``goal`` from
:class:`~.mapping.MapStrokes`; per pen ``grasps`` (common grasps, best first), ``in_hand`` (the
estimated ``tcp_T_pen``); per stroke ``progress`` (stroke → next point) and ``slip`` (the last
slippage); and ``figures``, the run's result (:mod:`shokunin.actions.figures`).
"""

from shokunin.actions.draw import mapping, pens, perception, recovery, score, strokes  # noqa: F401  (registers the nodes)
