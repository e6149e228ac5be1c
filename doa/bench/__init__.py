"""Benchmarks (``doa bench`` and ``python -m doa.bench``).

Modules: ``run``, ``targets``, ``walls``.  The names below are loaded on first use (importing the package
imports none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "estimate_states": "run",
    "format_table": "run",
    "run_bench": "run",
    "step_benchmarks": "run",
    "format_targets": "targets",
    "fused_step": "targets",
    "sweep_extrapolation": "targets",
    "amdahl_bound": "walls",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
