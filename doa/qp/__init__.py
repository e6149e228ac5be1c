"""Quadratic programs: the backend interface, its backends (piqp) and the exact active-set cache.

Modules: ``backend``, ``fastqp``, ``piqp_backend``, ``result``.  The names below are loaded on first use
(importing the package imports none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "ActiveSetCache": "fastqp",
    "Entry": "fastqp",
    "BACKENDS": "backend",
    "QPResult": "backend",
    "make_backend": "backend",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
