"""The QP backend interface: every QP of the package is set up, updated and solved through it.

A backend solves

    min_z ½ z'P z + c'z   s.t.   lo <= G z <= hi   (rows),   box_lo <= z <= box_hi,   A z = b

with any of the three constraint blocks absent.  Its three calls:

==========================================  ===============================================================
``setup(P, c, G=, lo=, hi=, box_lo=, ...)``  take the problem (the solver's workspace is allocated once)
``update(c=..., ...)``                       change the data that moved (same shapes); the rest is kept
``solve() -> QPResult``                      ``(x, status, sides, box_sides, limit)``
==========================================  ===============================================================

``status`` is :data:`~doa.core.outcomes.SOLVED` or ``"solver_failed:<the backend's status name>"``;
``limit`` is true when the iteration limit stopped the solver (``x`` is then its last iterate: a budget);
``sides`` (int8 per row of ``G``) and ``box_sides`` (per variable) are the active set of the solution:
``-1`` at the lower bound, ``+1`` at the upper, ``0`` inactive (the exact active-set cache,
:mod:`doa.qp.fastqp`, rebuilds the exact optimum from them).  Backends are named in :data:`BACKENDS` and made
by :func:`make_backend`; a backend's own names (its classes, status codes and multiplier fields) stay in its
module: ``piqp`` (:mod:`doa.qp.piqp_backend`, interior point, the general one).
"""

from __future__ import annotations

from typing import Protocol

from doa.core.errors import unknown_name
from doa.qp.result import QPResult, sides_from_multipliers  # noqa: F401  (re-exported: the interface's types)


class QPBackend(Protocol):
    """``setup / update / solve`` of one QP (module docstring)."""

    name: str

    def setup(self, P, c, *, G=None, lo=None, hi=None, box_lo=None, box_hi=None, A=None, b=None) -> None:
        """Take the problem and allocate the workspace."""

    def update(self, *, P=None, c=None, G=None, lo=None, hi=None, box_lo=None, box_hi=None, A=None,
               b=None) -> None:
        """Change the given data (same shapes as at setup)."""

    def solve(self) -> QPResult:
        """Solve the problem as set up and updated."""


def _piqp(eps: float, max_iter: int):
    from doa.qp.piqp_backend import PiqpBackend

    return PiqpBackend(eps, max_iter)


BACKENDS = {"piqp": _piqp}


def backend_versions() -> dict[str, str]:
    """Installed version of each backend's package (``"?"`` when its metadata is missing)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in BACKENDS:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "?"
    return out


def make_backend(name: str = "piqp", eps: float = 1e-12, max_iter: int = 500) -> QPBackend:
    """Make backend ``name`` with tolerance ``eps`` and iteration limit ``max_iter`` (unknown: listed)."""
    if name not in BACKENDS:
        raise unknown_name("QP backend", name, BACKENDS)
    return BACKENDS[name](eps, int(max_iter))
