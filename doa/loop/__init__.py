"""One closed-loop run until its outcome is certain: certificates, the null-controllable region, beliefs.

Modules: ``belief``, ``certificates``, ``closedloop``, ``fastloop``, ``ncr``, ``orbits``.  The names below are
loaded on first use (importing the package imports none of its modules), so a worker pays only for what it
asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "LoopCertificate": "belief",
    "ClosedLoop": "closedloop",
    "PolygonSupport": "ncr",
    "series_support": "ncr",
    "classify_orbit": "orbits",
    "period": "orbits",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
