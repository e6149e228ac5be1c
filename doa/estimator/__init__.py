"""The estimator: configuration, rays, the certified bisection, workers, batches, stores, pools.

Modules: ``batch``, ``bisection``, ``config``, ``jobs``, ``pool``, ``rays``, ``store``, ``validation``,
``worker``.  The names below are loaded on first use (importing the package imports none of its modules), so a
worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "BELIEF_COLUMNS": "batch",
    "estimate": "batch",
    "estimate_metadata": "batch",
    "prepare": "batch",
    "RETRY_BUDGET": "bisection",
    "search_ray": "bisection",
    "resolve": "config",
    "ESTIMATE_KEYS": "jobs",
    "estimate_config": "jobs",
    "end_process": "pool",
    "make_rays": "rays",
    "parse_outputs": "rays",
    "sphere_rays": "rays",
    "PartStore": "store",
    "exact_ncr_radius": "validation",
    "ncr_check": "validation",
    "radial_scan": "validation",
    "scan_ray": "validation",
    "scan_summary": "validation",
    "params_for": "worker",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
