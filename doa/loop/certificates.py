"""Certificates that end a simulation as soon as its outcome is certain (docs/theory.md §4, §6).

* :class:`~doa.loop.ncr.NullControllableRegion` (:mod:`doa.loop.ncr`) — supporting halfspaces of the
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

from doa.core.errors import DoaError
from doa.loop.ncr import (  # noqa: F401  (re-exported: the estimator's certificates live here)
    ANTISTABLE_TOL,
    DIVERGENCE_MARGIN,
    NullControllableRegion,
    null_controllable_region,
)

LYAP_COND_MAX = 1e12  # largest condition number of the terminal Lyapunov matrix P
GROWTH_MAX = 1e6  # largest prediction gain max_j ||A^j|| over the horizon (Hessian condition ~ its square)


def check_prediction_growth(A: np.ndarray, N: int) -> None:
    """Refuse a plant whose predictions over ``N`` steps grow beyond :data:`GROWTH_MAX` (one line).

    The condensed MPC Hessian ``S'QS + R`` has a condition number of the order of the square of the largest
    prediction gain ``max_{j <= N} ||A^j||``; past ``1e6`` its Cholesky factor and the exact active-set
    solves lose every significant digit (an eigenvalue of 1e3 with ``N = 10`` gives 1e30).
    """
    P, growth = np.eye(A.shape[0]), 1.0
    for _ in range(int(N)):
        P = A @ P
        growth = max(growth, float(np.linalg.norm(P, 2)))
        if not np.isfinite(growth) or growth > GROWTH_MAX:
            rho = float(np.abs(np.linalg.eigvals(A)).max())
            raise DoaError(f"plant too unstable for a condensed MPC over horizon N = {N}: prediction gain "
                           f"max_j ||A^j|| = {growth:.3g} (spectral radius of A {rho:.4g}) exceeds the limit "
                           f"{GROWTH_MAX:g}; shorten the sampling time or the horizon")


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
        P = solve_discrete_lyapunov(self.A_cl.T, np.eye(n))
        self.P = P = 0.5 * (P + P.T)
        ev = np.linalg.eigvalsh(P)
        if not np.all(np.isfinite(P)) or ev[0] <= 0 or ev[-1] / ev[0] > LYAP_COND_MAX:
            raise DoaError(f"terminal Lyapunov matrix of the unconstrained MPC law is ill-conditioned "
                           f"(condition number {ev[-1] / max(ev[0], 1e-300):.3g}, limit {LYAP_COND_MAX:g}): "
                           "rescale the plant's states")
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
