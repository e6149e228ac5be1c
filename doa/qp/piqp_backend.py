"""The piqp backend of :mod:`doa.qp.backend`: the one module that names piqp.

Every piqp solver of the package is made here with one settings block; its callers differ only in the
tolerance ``eps`` (piqp ``eps_abs``; ``eps_rel = eps * 1e-2``) and the iteration limit.  piqp's own names
(``DenseSolver``, its status codes, the multiplier and slack fields read for the active set) appear nowhere
else.
"""

from __future__ import annotations

import numpy as np
import piqp

from doa.core.outcomes import SOLVED, solver_failed
from doa.qp.result import QPResult, sides_from_multipliers


def dense_solver(eps: float, max_iter: int = 500) -> piqp.DenseSolver:
    """Make a silent piqp ``DenseSolver``: ``eps_abs = eps``, ``eps_rel = eps * 1e-2``, ``max_iter``."""
    s = piqp.DenseSolver()
    st = s.settings
    st.verbose = False
    st.compute_timings = False
    st.eps_abs = eps
    st.eps_rel = eps * 1e-2
    st.max_iter = max_iter
    return s


def status_of(st) -> str:
    """Return the package's status of a piqp status: ``"solved"`` or ``"solver_failed:<name>"``."""
    return SOLVED if st == piqp.PIQP_SOLVED else solver_failed(st.name)


def _f(M):
    return None if M is None else np.asfortranarray(M)


def _c(v):
    return None if v is None else np.ascontiguousarray(v)


class PiqpBackend:
    """piqp's dense interior-point solver behind :class:`doa.qp.backend.QPBackend`.

    piqp's problem is ``min ½x'Px + c'x, A x = b, h_l <= G x <= h_u, x_l <= x <= x_u``: the interface's
    blocks map one to one.  The active set is read from the multipliers and slacks of the solution
    (:func:`doa.qp.backend.sides_from_multipliers`), of the ``G`` rows when there are any, else of the box.
    """

    name = "piqp"

    def __init__(self, eps: float, max_iter: int = 500):
        self.solver = dense_solver(eps, max_iter=max_iter)
        self.has_G = False

    def setup(self, P, c, *, G=None, lo=None, hi=None, box_lo=None, box_hi=None, A=None, b=None) -> None:
        """Set piqp up (``DenseSolver.setup``)."""
        self.has_G, self.has_box = G is not None, box_lo is not None or box_hi is not None
        self.solver.setup(_f(P), _c(c), _f(A), _c(b), _f(G), _c(lo), _c(hi), _c(box_lo), _c(box_hi))

    def update(self, *, P=None, c=None, G=None, lo=None, hi=None, box_lo=None, box_hi=None, A=None,
               b=None) -> None:
        """Update piqp's data (``DenseSolver.update``), only what is given."""
        kw = {k: v for k, v in (("P", _f(P)), ("c", _c(c)), ("A", _f(A)), ("b", _c(b)), ("G", _f(G)),
                                ("h_l", _c(lo)), ("h_u", _c(hi)), ("x_l", _c(box_lo)), ("x_u", _c(box_hi)))
              if v is not None}
        self.solver.update(**kw)

    def solve(self) -> QPResult:
        """Solve; the sides are read only when piqp solved (an unfinished iterate has no active set)."""
        st = self.solver.solve()
        r = self.solver.result
        sides = box_sides = None
        if st == piqp.PIQP_SOLVED:
            if self.has_G:
                sides = sides_from_multipliers(r.z_l, r.z_u, r.s_l, r.s_u)
            if self.has_box:
                box_sides = sides_from_multipliers(r.z_bl, r.z_bu, r.s_bl, r.s_bu)
        return QPResult(r.x.copy(), status_of(st), sides, box_sides, st == piqp.PIQP_MAX_ITER_REACHED)
