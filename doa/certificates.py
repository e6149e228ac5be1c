"""Certificates that end a simulation as soon as its outcome is certain (docs/theory.md §4, §6).

* :class:`~doa.ncr.NullControllableRegion` (:mod:`doa.ncr`) — supporting halfspaces of the
  null-controllable region of the anti-stable modes (real: exact intervals; complex pairs: an outer polygon
  from the convergent support series).  Outside one of them: certified divergence.  Along a ray
  ``x0 = r d`` they give the radius bound ``r_ncr(d)`` (an upper bound of the true NCR radius).
* :class:`TerminalCertificate` — where no constraint is active the MPC is the linear law ``x+ = A_cl x``.
  The Lyapunov ellipsoid ``{x'Px <= γ}`` of ``A_cl`` inside ``X_free`` is positively invariant; a state
  whose linear roll-out stays in ``X_free`` until it enters the ellipsoid is in the maximal positively
  invariant set inside ``X_free`` (Gilbert & Tan 1991), evaluated pointwise: certified convergence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from .errors import DoaError
from .ncr import (  # noqa: F401  (re-exported: the estimator's certificates live here)
    ANTISTABLE_TOL,
    DIVERGENCE_MARGIN,
    NullControllableRegion,
    null_controllable_region,
)

LYAP_COND_MAX = 1e12  # largest condition number of the terminal Lyapunov matrix P (after state scaling)


@dataclass(eq=False)
class TerminalCertificate:
    """Certified convergence of an MPC whose unconstrained law is ``x+ = A_cl x`` on ``X_free``.

    Attributes
    ----------
    A_cl : (n, n) Schur closed-loop matrix of the unconstrained MPC law
    Gx, lo, hi : ``X_free = {x : lo <= Gx x <= hi}`` (shape (q, n), (q,), (q,))
    P, gamma : the invariant ellipsoid ``{x'Px <= gamma}`` inside ``X_free``
    rollout : longest linear roll-out (steps) tried from a state in ``X_free``
    """

    A_cl: np.ndarray
    Gx: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    rollout: int = 2000

    def __post_init__(self):
        rho = np.abs(np.linalg.eigvals(self.A_cl)).max()
        if rho >= 1:
            raise DoaError(f"the unconstrained MPC law is not stabilising (spectral radius {rho:.6g}); "
                           "no terminal set exists: lengthen the horizon or change the weights")
        if np.any(self.lo >= 0) or np.any(self.hi <= 0):
            raise DoaError("the origin is on the boundary of X_free (a constraint is active at the "
                           "origin): no terminal set with the origin in its interior")
        n = self.A_cl.shape[0]
        self.P = solve_discrete_lyapunov(self.A_cl.T, np.eye(n))
        Pinv = np.linalg.inv(self.P)
        scale = np.einsum("ij,jk,ik->i", self.Gx, Pinv, self.Gx)  # g' P^-1 g per row
        keep = scale > 1e-14
        margin = np.minimum(self.hi, -self.lo)[keep]
        self.gamma = float(np.min(margin**2 / scale[keep])) * (1 - 1e-9) if keep.any() else np.inf

    def in_ellipsoid(self, x: np.ndarray) -> bool:
        """Whether ``x'Px <= gamma`` (certified convergence by invariance)."""
        return float(x @ self.P @ x) <= self.gamma

    def in_free(self, x: np.ndarray) -> bool:
        """Whether the unconstrained plan at ``x`` meets every constraint."""
        g = self.Gx @ x
        return bool(np.all(g <= self.hi) and np.all(g >= self.lo))

    def certifies(self, x: np.ndarray) -> tuple[bool, int]:
        """Roll the linear law out from ``x`` while in ``X_free``; True if it reaches the ellipsoid.

        Returns the verdict and the number of roll-out steps taken.  Exact: every state of the roll-out is
        in ``X_free``, where the MPC equals the linear law, so the closed loop follows it.
        """
        for s in range(self.rollout):
            if self.in_ellipsoid(x):
                return True, s
            if not self.in_free(x):
                return False, s
            x = self.A_cl @ x
        return False, self.rollout
