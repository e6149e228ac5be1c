"""The one piqp factory: every QP of the package is set up here, with one settings block.

Controllers (:class:`doa.controllers.base.CondensedMPC`, dynamic FCA-MPC) and the optimisation allocators
(:mod:`doa.controllers.allocators`) differ only in the tolerance ``eps`` (piqp ``eps_abs``; ``eps_rel = eps * 1e-2``)
and the iteration limit they ask for.
"""

from __future__ import annotations

import piqp

from doa.core.outcomes import SOLVED, solver_failed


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
