"""Quadratic programs: the piqp backend and the exact active-set cache of the hot loop.

Modules: ``fastqp``, ``piqp_backend``.  The names below are loaded on first use (importing the package imports
none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "ActiveSetCache": "fastqp",
    "Entry": "fastqp",
    "dense_solver": "piqp_backend",
    "status_of": "piqp_backend",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
