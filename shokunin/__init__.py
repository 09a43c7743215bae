"""shokunin: closed-loop behavior trees for skilled robot manipulation (draw, scan, bend).

Trees are YAML (or BehaviorTree.CPP v4 XML) composed from registered nodes; see ``docs/``.
"""

from .errors import LoadError, PortError, RuntimeFault, ShokuninError
from .loader import TreeSpec, load_tree
from .runner import RunResult, run_tree

__all__ = ["LoadError", "PortError", "RuntimeFault", "ShokuninError", "TreeSpec", "load_tree", "RunResult", "run_tree"]
