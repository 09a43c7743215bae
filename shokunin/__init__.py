"""shokunin: closed-loop behavior trees for skilled robot manipulation (draw, scan, bend).

Trees are YAML (or BehaviorTree.CPP v4 XML) composed from registered nodes; see ``docs/``. The
package imports nothing by itself, so ``shokunin.skills`` can be used without py_trees.
"""
