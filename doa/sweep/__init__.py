"""Sweeps: one estimate per point of a grid of fault, belief and controller parameters.

Modules: ``figures``, ``points``, ``sweeps``.  The names below are loaded on first use (importing the package
imports none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "sweep_stem": "figures",
    "write_sweep_figures": "figures",
    "plan": "sweeps",
    "read_sweep": "sweeps",
    "run_sweep": "sweeps",
    "sweep_from_table": "sweeps",
    "sweep_job": "sweeps",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
