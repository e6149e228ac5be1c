"""The closed loop of an MPC controller as one mat-vec per step (the estimator's hot loop).

Within one active set ``A`` of the condensed QP (:mod:`doa.qp.fastqp`) everything a step of
:meth:`doa.loop.closedloop.ClosedLoop.run` computes is affine in the state: the first move
``u = E Zx x + ...``, the next state ``x+ = A x + G u + a`` (the plant step,
:class:`doa.plant.step.PlantStep`), the QP's feasibility margins, the null-controllable-region margins and
the terminal certificate's ``X_free`` margins.  :class:`FusedLoop` stacks them, per active set, into one
matrix acting on ``[x; 1]``; a step is one mat-vec and one ``min`` over the margins that must be positive.
When a margin fails the step is redone the long way: the NCR and terminal tests as before, the QP's active
set from the cache or piqp, the clip of ``u`` to the actuator limits.

Equal, to rounding, to the step-by-step loop (:meth:`ClosedLoop.run_steps`): the one shortcut is that a
command within ``CLIP_TOL`` of a limit is not clipped (an error below 1e-12 in ``u``).
"""

from __future__ import annotations

import numpy as np

from doa.core.outcomes import CONVERGED, DIVERGED, SOLVED, UNDECIDED
from doa.qp.fastqp import Entry

CLIP_TOL = 1e-12  # a command this close outside its limit is applied unclipped


class FusedLoop:
    """One-mat-vec steps of ``x+ = A x + G clip(u(x)) + a`` with the run's early-exit tests.

    Parameters
    ----------
    step : :class:`~doa.plant.step.PlantStep`, the true plant (``A``, ``G = B_v B_eff``, ``a``, pinned box)
    ctl : an MPC controller (``qp`` a :class:`~doa.controllers.base.CondensedMPC`, ``u = E z + e0``)
    ncr : :class:`~doa.loop.certificates.NullControllableRegion`
    cert : :class:`~doa.loop.certificates.TerminalCertificate`
    """

    def __init__(self, step, ctl, ncr, cert):
        lo, hi = step.lo, step.hi
        n = step.A.shape[0]
        self.n = n
        self.step, self.lo, self.hi = step, lo, hi
        self.ctl, self.qp, self.cache = ctl, ctl.qp, ctl.qp.cache
        self.E, self.e0 = ctl.E, ctl.e0
        self.ncr, self.cert = ncr, cert
        one = np.ones((1, 1))
        # rows that do not depend on the active set: NCR margins (> 0 inside), X_free margins (>= 0)
        W = ncr.W
        ncr_rows = np.vstack([np.hstack([W, -ncr._lo_out[:, None]]), np.hstack([-W, ncr._hi_out[:, None]])])
        Gx = cert.Gx
        free_rows = np.vstack([np.hstack([Gx, -cert.lo[:, None]]), np.hstack([-Gx, cert.hi[:, None]])])
        self.ncr_rows, self.free_rows = ncr_rows, free_rows
        # actuators pinned exactly by the controller (zero row of E, e0 at lo = hi) never need a clip
        fixed = (np.abs(self.E).max(axis=1) == 0) & (lo == hi) & (self.e0 == lo)
        self.clip_idx = np.flatnonzero(~fixed)
        i = self.clip_idx
        self.all_clip = i.size == lo.size  # every actuator is clip-checked: no gather of its rows
        self.lo_clip, self.hi_clip = lo[i], hi[i]
        self.last_row = np.hstack([np.zeros((1, n)), one])
        self.fixed_rows = np.vstack([self.last_row, ncr_rows])  # the same in every entry's fused matrix
        self.n_ncr = ncr_rows.shape[0]
        self.n_free = free_rows.shape[0]
        self.rollout = Rollout(cert)

    def fused(self, e: Entry) -> tuple:
        """Return ``(F, a, q0, a)`` for entry ``e`` (built once, kept in ``e.aux``).

        ``v = F [x; 1]``; ``v[:n+1]`` is ``[x+; 1]``, ``v[n+1:a]`` must be > 0 (NCR, QP, clip margins),
        ``v[q0:a]`` are the QP and clip margins.  The X_free margins, the same for every entry, stay in
        ``self.free_rows`` (kept out of the per-entry matrices to bound memory).
        """
        if e.aux is not None:
            return e.aux
        n, n1, i = self.n, self.n + 1, self.clip_idx
        E, e0 = self.E, self.e0
        Ux = E @ e.Zx
        u0 = E @ e.z0 + e0
        nz = e.Zx.shape[0]
        q0 = n1 + self.n_ncr
        nq = e.Mx.shape[0] - nz
        b = q0 + nq + 2 * i.size
        F = np.empty((b, n1))  # rows [x+; 1; NCR; QP; clip], columns [x 1]
        self.step.fused(Ux, u0, out=F[:n])  # x+ rows [A + G Ux, G u0 + a], written in place
        F[n:q0] = self.fixed_rows
        F[q0:q0 + nq, :n] = e.Mx[nz:]
        F[q0:q0 + nq, n] = e.m0[nz:]
        c, ni = q0 + nq, i.size
        Ui, ui = (Ux, u0) if self.all_clip else (Ux[i], u0[i])
        F[c:c + ni, :n] = Ui
        col = F[c:c + ni, n]
        np.subtract(ui, self.lo_clip, out=col)
        col += CLIP_TOL
        np.negative(Ui, out=F[c + ni:, :n])
        col = F[c + ni:, n]
        np.subtract(self.hi_clip, ui, out=col)
        col += CLIP_TOL
        e.aux = (F, b, q0, b)
        self.cache.count(e, F.nbytes)
        return e.aux

    def run(self, x0: np.ndarray, budget: int) -> tuple[str, int]:
        """As :meth:`doa.loop.closedloop.ClosedLoop.run_steps`: ``(outcome, QP steps taken)``."""
        n, n1 = self.n, self.n + 1
        ncr_lo = n1 + self.n_ncr
        cache, qp = self.cache, self.qp
        xa = np.append(np.asarray(x0, dtype=float), 1.0)
        e = cache.last
        F, a, q0, b = self.fused(e)
        free_rows = self.free_rows
        mn = np.minimum.reduce
        dot = np.dot
        witness = free_rows[0]  # an X_free margin row found negative last time (in_free is false while it is)
        next_try, wait = 0, 1  # roll-out attempts back off after a failure
        has_ncr = self.n_ncr > 0  # no anti-stable mode: no divergence certificate (the NCR is the space)
        for t in range(budget):
            v = dot(F, xa)
            fast = mn(v[n1:a]) > 0.0
            if not fast and has_ncr and mn(v[n1:ncr_lo]) <= 0.0:
                return DIVERGED, t
            if t >= next_try and dot(witness, xa) >= 0.0:
                fm = dot(free_rows, xa)
                j = int(fm.argmin())
                if fm[j] >= 0.0:
                    ok = self.rollout.certifies(xa[:n])
                    if ok:
                        return CONVERGED, t
                    next_try, wait = t + wait, wait * 2
                else:
                    witness = free_rows[j]
            if fast:
                xa = v[:n1]
                continue
            # the QP's active set changed: try the sets that followed this one before, then the long way
            for f in e.succ:
                Ff, af, qf, bf = f.aux or self.fused(f)
                w = dot(Ff, xa)
                if mn(w[qf:af]) > 0.0:
                    e, F, a, q0, b = f, Ff, af, qf, bf
                    cache.last = f
                    break
            else:
                w = None
            if w is not None:
                xa = w[:n1]
                continue
            x = xa[:n].copy()
            found, z, status = qp.find(cache, x, x, None)
            if status != SOLVED:
                return status, t + 1
            if found is not None:
                e = found
                F, a, q0, b = self.fused(e)
                v = dot(F, xa)
                if mn(v[q0:a]) >= 0.0:  # the QP margins hold (as found) and no command needs a clip
                    xa = v[:n1]
                    continue
            u = self.E @ z + self.e0
            u = np.minimum(np.maximum(u, self.lo), self.hi)
            xa = np.append(self.step.next(x, u), 1.0)
        x = xa[:n]
        self.x_end = x  # where an undecided run stopped (continued by ClosedLoop.classify)
        if self.ncr.left(x):
            return DIVERGED, budget
        return UNDECIDED, budget


class Rollout:
    """:meth:`TerminalCertificate.certifies` on ``chunk`` states of the linear roll-out at a time.

    The states ``A_cl^j x`` come from stacked powers instead of repeated products (equal to rounding).
    """

    def __init__(self, cert, chunk: int = 32):
        n = cert.A_cl.shape[0]
        pw = [np.eye(n)]
        for _ in range(chunk):
            pw.append(cert.A_cl @ pw[-1])
        self.Phi = np.vstack(pw[:chunk])  # (chunk n, n): rows of A_cl^j, j = 0..chunk-1
        self.Ak = pw[chunk]
        self.chunk, self.n = chunk, n
        self.P, self.gamma, self.GxT = cert.P, cert.gamma, np.ascontiguousarray(cert.Gx.T)
        self.lo, self.hi, self.steps = cert.lo, cert.hi, cert.rollout

    def certifies(self, x: np.ndarray) -> bool:
        """Whether the roll-out from ``x`` enters the ellipsoid before leaving ``X_free`` (in the limit)."""
        k, n, steps = self.chunk, self.n, self.steps
        Phi, Ak, P, gamma, GxT, lo, hi = self.Phi, self.Ak, self.P, self.gamma, self.GxT, self.lo, self.hi
        for s0 in range(0, steps, k):
            X = (Phi @ x).reshape(k, n)
            ell = np.einsum("ij,jk,ik->i", X, P, X) <= gamma
            g = X @ GxT
            hit = ((g > hi) | (g < lo)).any(axis=1)  # left X_free
            hit |= ell
            i = int(hit.argmax() if s0 + k <= steps else hit[:steps - s0].argmax())  # first entry or exit
            if hit[i]:
                return bool(ell[i])  # entered the ellipsoid no later than it left X_free
            x = Ak @ x
        return False
