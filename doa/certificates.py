"""Certificates that end a simulation as soon as its outcome is certain (docs/theory.md §4, §6).

* :class:`NullControllableRegion` — for each real eigenvalue ``|λ| > 1`` of ``A`` with left eigenvector
  ``w``, the modal coordinate ``z = w'x`` obeys ``z+ = λ z + w'B_v v``; with ``v`` confined to the
  controller's admissible set ``V`` it can return only from an open interval.  Outside it: certified
  divergence.  Along a ray ``x0 = r d`` this gives the radius bound ``r_ncr(d)``.
* :class:`TerminalCertificate` — where no constraint is active the MPC is the linear law ``x+ = A_cl x``.
  The Lyapunov ellipsoid ``{x'Px <= γ}`` of ``A_cl`` inside ``X_free`` is positively invariant; a state
  whose linear roll-out stays in ``X_free`` until it enters the ellipsoid is in the maximal positively
  invariant set inside ``X_free`` (Gilbert & Tan 1991), evaluated pointwise: certified convergence.

Complex anti-stable pairs are not used (they give no interval bound here); rays that excite only such
modes fall back to doubling (status ``capped`` when the cap is reached).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from .errors import DoaError

ANTISTABLE_TOL = 1e-9  # |λ| > 1 + this counts as anti-stable
# Divergence is declared only past the interval widened by this relative margin, so that v a hair
# outside V (QP tolerance ~1e-9 on the allocator rows) cannot produce a false certificate.
DIVERGENCE_MARGIN = 1e-6


@dataclass(frozen=True, eq=False)
class NullControllableRegion:
    """Intervals ``lo_i < w_i'x < hi_i`` for the real anti-stable modes (``W`` rows, shape (q, n))."""

    W: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    eigenvalues: np.ndarray

    def __post_init__(self):
        width = self.hi - self.lo
        object.__setattr__(self, "_lo_out", self.lo - DIVERGENCE_MARGIN * width)
        object.__setattr__(self, "_hi_out", self.hi + DIVERGENCE_MARGIN * width)

    @property
    def empty(self) -> bool:
        """True when the plant has no real anti-stable mode."""
        return self.W.shape[0] == 0

    def left(self, x: np.ndarray) -> bool:
        """Whether ``x`` is certainly outside the NCR (certified divergence)."""
        z = self.W @ x
        return bool(np.any(z <= self._lo_out) or np.any(z >= self._hi_out))

    def radius(self, d: np.ndarray) -> float:
        """``r_ncr(d)``: the largest ``r`` with ``r d`` inside every interval (``inf`` if no mode is excited)."""
        r = np.inf
        for wd, lo, hi in zip(self.W @ d, self.lo, self.hi):
            if wd > 1e-12:
                r = min(r, hi / wd)
            elif wd < -1e-12:
                r = min(r, lo / wd)
        return float(r)


def null_controllable_region(A: np.ndarray, Bv: np.ndarray, v_range) -> NullControllableRegion:
    """NCR intervals for the real anti-stable modes of ``A`` with ``v`` in a set given by ``v_range``.

    ``v_range(c) -> (min, max)`` of ``c'v`` over the admissible virtual controls (an LP for a feasible
    region, closed form for the attainable zonotope).
    """
    lam, vecs = np.linalg.eig(A.T)
    rows, los, his, eigs = [], [], [], []
    for i in np.flatnonzero((np.abs(lam) > 1 + ANTISTABLE_TOL) & (np.abs(lam.imag) < 1e-12)):
        lr = float(lam[i].real)
        w = np.real(vecs[:, i])
        w = w / np.linalg.norm(w)
        gmin, gmax = v_range(Bv.T @ w)
        if lr > 1:
            lo, hi = -gmax / (lr - 1), -gmin / (lr - 1)
        else:  # λ < -1: two-step map, interval ((|λ| gmin - gmax), (|λ| gmax - gmin)) / (λ² - 1)
            a = abs(lr)
            lo, hi = (a * gmin - gmax) / (lr * lr - 1), (a * gmax - gmin) / (lr * lr - 1)
        if not lo < 0 < hi:
            raise DoaError(f"the origin is not inside the null-controllable interval of mode λ = {lr:.4g} "
                           f"({lo:.4g}, {hi:.4g}): the admissible virtual controls cannot hold it")
        rows.append(w)
        los.append(lo)
        his.append(hi)
        eigs.append(lr)
    n = A.shape[0]
    return NullControllableRegion(np.array(rows).reshape(-1, n), np.array(los), np.array(his), np.array(eigs))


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
