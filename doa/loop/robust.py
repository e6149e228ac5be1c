"""Robust domains: the closed loop under a bounded additive disturbance ``x+ = A x + B_v v + E w`` (§14).

The robust domain is the set of states from which the loop stays bounded, stays on its near-origin law from
some time on and converges to the minimal robust invariant set of that law, for EVERY admissible disturbance
sequence.

* divergence — :func:`~doa.loop.ncr.null_controllable_region` with the disturbance: outside the robust NCR
  some admissible sequence makes every controller diverge (a state reached under any sequence may be
  continued by that one, so the initial state is not in the robust domain);
* convergence — :class:`RobustTerminalCertificate`: the nominal roll-out of ``x+ = A_cl x`` meets the
  constraints of ``X_free`` tightened by the reachable disturbance set ``F_t = sum_{j<t} A_cl^j E W`` until it
  is inside the P-ball that the whole ``F_inf`` leaves room for: then every sequence keeps the loop on its
  linear law forever (certified);
* in between, :class:`RobustLoop` simulates a set of disturbance sequences (per anti-stable mode the one
  pushing that mode outwards, the one maximising the terminal Lyapunov function, constant vertices, random
  vertices).  One diverging run proves divergence; convergence of all of them is a simulation verdict; an
  autonomous sequence that settles on a cycle away from the origin (:meth:`RobustLoop.classify`, a recurrence
  test) is a bounded non-convergence (heuristic, like the nominal one).

What the bisection records (issue 17's ``decided_by``): the search reads ``certified`` once, after a ray.
It is True only when every run of that ray that converged did so because the robust certificate held at its
initial state (lower end ``terminal_set``, status ``ok``); a convergence seen only by simulating the
sequences makes it False (lower end ``simulated``, status ``ok_simulated``).  The loop tells the rays apart
by the direction of the initial states (a new direction starts a new record).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from doa.controllers.protocols import near_origin_law
from doa.core.outcomes import CONVERGED, DIVERGED, NO_CERTIFICATE, SOLVED, UNDECIDED
from doa.loop.ncr import null_controllable_region
from doa.loop.orbits import ORBIT_WINDOW, classify_orbit

RANDOM_SEQUENCES = 2  # random-vertex sequences per run (seeded: the same for every run)
AUTONOMOUS = ("mode", "lyapunov", "hi", "lo")  # state-only policies: the loop under them is autonomous
CHUNK = 32  # roll-out states per matrix product in RobustTerminalCertificate.certifies


class RobustTerminalCertificate:
    """Certified robust convergence of ``x+ = A_cl x + E w`` on ``X_free = {lo <= Gx x <= hi}``.

    The maximal robust positively invariant set of the law in ``X_free`` (Kolmanovsky & Gilbert 1998),
    evaluated pointwise: the nominal roll-out ``l_t = A_cl^t x`` must meet ``X_free`` tightened by the support
    of the reachable disturbance set ``F_t = sum_{j<t} A_cl^j E W`` at every step until ``|l_t|_P <= s``,
    where ``P`` is the Lyapunov matrix of ``A_cl`` (so ``|A_cl l|_P <= |l|_P``) and ``s`` is the largest
    P-ball inside ``X_free`` tightened by the whole ``F_inf`` (an upper bound of its support): from there no
    later step can leave.  Every sequence then keeps the loop on its law forever, and the state converges to
    the minimal RPI set ``F_inf``.  ``ok`` is False (with ``reason``) when ``F_inf`` does not fit inside
    ``X_free``.
    """

    def __init__(self, A_cl, Gx, lo, hi, dist, rollout: int = 2000):
        n = A_cl.shape[0]
        self.A_cl, self.Gx, self.lo, self.hi, self.dist, self.rollout = A_cl, Gx, lo, hi, dist, rollout
        P = solve_discrete_lyapunov(A_cl.T, np.eye(n))
        self.P = P = 0.5 * (P + P.T)
        self.T = T = max(int(rollout), 1)
        up_inf, dn_inf = self._tight(T)
        g_norm = np.sqrt(np.einsum("ij,ij->i", Gx, np.linalg.solve(P, Gx.T).T))
        margin = np.minimum(hi - up_inf, -lo - dn_inf)  # room left by F_inf on each row
        keep = g_norm > 1e-14
        self.ok = bool(np.all(margin[keep] > 0)) and bool(np.all(margin > -np.inf))
        self.s = float(np.min(margin[keep] / g_norm[keep])) * (1 - 1e-9) if keep.any() and self.ok else 0.0
        self.reason = "" if self.ok else (
            "the minimal robust invariant set of the near-origin law does not fit in the region where "
            f"the law holds (smallest room {float(np.min(margin)):.3g}): "
            "the disturbance is too large for a certificate")
        pw = [np.eye(n)]
        for _ in range(CHUNK):
            pw.append(A_cl @ pw[-1])
        self.Phi, self.Ak = np.vstack(pw[:CHUNK]), pw[CHUNK]

    def _tight(self, T: int) -> tuple[np.ndarray, np.ndarray]:
        """Store the tightenings ``h_{F_t}(±g)`` per step (rows ``hi_t``, ``lo_t``, (T+1, q)).

        Return bounds of ``F_inf``'s.
        """
        G = self.Gx.T.copy()  # columns A'^j g
        up = np.zeros((T + 1, G.shape[1]))
        dn = np.zeros_like(up)
        norms = 0.0  # sum_{s<T} |A^s|_2
        for t in range(T):
            up[t + 1] = up[t] + self.dist.support(G)
            dn[t + 1] = dn[t] + self.dist.support(-G)
            G = self.A_cl.T @ G
        An = np.linalg.matrix_power(self.A_cl, T)
        q = float(np.linalg.norm(An, 2))
        Ap = np.eye(self.A_cl.shape[0])
        for _ in range(T):
            norms += float(np.linalg.norm(Ap, 2))
            Ap = self.A_cl @ Ap
        self.hi_t = self.hi[None, :] - up
        self.lo_t = self.lo[None, :] + dn
        if q >= 1:
            return np.full(G.shape[1], np.inf), np.full(G.shape[1], np.inf)
        # terms j = T(k+1) + s: |A^j| <= q^(k+1) |A^s|; each term at most |g| |E|_2 |w|_2 |A^j|
        wmax = float(np.linalg.norm(np.maximum(np.abs(self.dist.lo), np.abs(self.dist.hi))))
        tail = (np.linalg.norm(self.Gx, axis=1) * float(np.linalg.norm(self.dist.E, 2)) * wmax * norms
                * q / (1 - q))
        return up[T] + tail, dn[T] + tail

    def certifies(self, x: np.ndarray) -> bool:
        """Whether every sequence from ``x`` keeps the law forever (the roll-out against tightened rows).

        The roll-out ``A_cl^t x`` is taken :data:`CHUNK` states at a time (stacked powers, equal to rounding).
        """
        if not self.ok:
            return False
        P, s, k, n, T = self.P, self.s, CHUNK, self.A_cl.shape[0], self.T
        for t0 in range(0, T, k):
            m = min(k, T - t0)
            X = (self.Phi[: m * n] @ x).reshape(m, n)
            inside = np.einsum("ij,jk,ik->i", X, P, X) <= s * s
            g = X @ self.Gx.T
            out = ((g > self.hi_t[t0:t0 + m]) | (g < self.lo_t[t0:t0 + m])).any(axis=1)
            hit = inside | out
            i = int(hit.argmax())
            if hit[i]:
                return bool(inside[i] and not out[i])  # in the final ball before leaving a tightened row
            x = self.Ak @ x
        return False


class RobustLoop:
    """A :class:`~doa.loop.closedloop.ClosedLoop` under the disturbance ``dist`` (what the bisection asks)."""

    def __init__(self, base, dist, seed: int = 0):
        self.base, self.dist, self.seed = base, dist, seed
        self._ray: np.ndarray | None = None  # unit direction of the ray being searched
        self._ray_certified = False  # every converging run of that ray certified at x0 (none yet: False)
        self._ray_converged = 0
        plant, ctl = base.plant, base.ctl
        self.max_steps = base.max_steps
        self.plant, self.ctl = plant, ctl
        v_range = ctl.v_range if base.knows else base.plant_step.v_range
        self.ncr = null_controllable_region(plant.A, plant.Bv, v_range, dist=dist)
        self.status, self.reason = base.status, base.reason
        self.cert = None
        if base.cert is not None:
            law = near_origin_law(ctl)
            Gx, lo, hi, A_cl = (law.Gx, law.lo, law.hi, law.A_cl) if base.lcert is None else \
                (base.cert.Gx, base.cert.lo, base.cert.hi, base.cert.A_cl)
            if np.abs(law.x_eq).max() > 0:
                self.status, self.reason = NO_CERTIFICATE, "the near-origin law settles at an offset"
            else:
                self.cert = RobustTerminalCertificate(A_cl, Gx, lo, hi, dist)
                if not self.cert.ok:
                    self.status, self.reason = NO_CERTIFICATE, self.cert.reason
        self.lterm = base.cert  # the nominal terminal certificate's P (the adversary's Lyapunov function)
        self.x_end = None
        self._pending = None
        self.policies = self._policies()

    @property
    def certified(self) -> bool:
        """Whether every converging run of the current ray was certified at its initial state (module doc)."""
        return self._ray_converged > 0 and self._ray_certified

    def _record(self, x0: np.ndarray, converged: bool, at_x0: bool) -> None:
        """Keep the ray's record: a new direction resets it; a converged run updates it."""
        norm = float(np.linalg.norm(x0))
        d = x0 / norm if norm > 0 else x0
        if self._ray is None or d.shape != self._ray.shape or float(np.abs(d - self._ray).max()) > 1e-9:
            self._ray, self._ray_certified, self._ray_converged = d, True, 0
        if converged:
            self._ray_converged += 1
            self._ray_certified = self._ray_certified and at_x0

    def sequences(self):
        """Return the disturbance policies of one run: ``(name, policy(t, x, x_next_nominal) -> w)``."""
        return self.policies

    def _policies(self):
        d = self.dist
        out = [(f"mode{i}", (lambda t, x, xn, g=g: d.worst(np.sign(g @ xn) * g if g @ xn != 0 else g)))
               for i, g in enumerate(self._mode_rows())]
        if self.lterm is not None:
            P = self.lterm.P
            out.append(("lyapunov", lambda t, x, xn: d.worst(P @ xn)))
        out.append(("hi", lambda t, x, xn: d.hi))
        out.append(("lo", lambda t, x, xn: d.lo))
        for k in range(RANDOM_SEQUENCES):
            rng = np.random.default_rng([self.seed, k])
            W = np.where(rng.random((1024, d.q)) < 0.5, d.lo, d.hi)  # periodic beyond 1024 samples
            out.append((f"random{k}", lambda t, x, xn, W=W: W[t % len(W)]))
        return out

    def _mode_rows(self):
        """One row per real anti-stable mode and per complex pair (its first direction row)."""
        seen, rows = set(), []
        for g, lam in zip(self.ncr.W, self.ncr.eigenvalues, strict=True):
            key = complex(lam)
            if key in seen:
                continue
            seen.add(key)
            rows.append(g)
        return rows

    def run(self, x0: np.ndarray, budget: int | None = None) -> tuple[str, int]:
        """Return ``(outcome, steps)``: converged only when every sequence converged (or x0 is certified)."""
        budget = self.max_steps if budget is None else budget
        x0 = np.asarray(x0, dtype=float)
        if self.ncr.left(x0):
            self._record(x0, False, False)
            return DIVERGED, 0
        if self.cert is not None and self.cert.certifies(x0):
            self._record(x0, True, True)
            return CONVERGED, 0
        total, verdict = 0, CONVERGED
        self._pending = None  # (x_end, policy) of the first undecided run under an autonomous policy
        for name, policy in self.sequences():
            out, steps = self._run_one(x0, policy, budget)
            total += steps
            if out == DIVERGED or (out != CONVERGED and out != UNDECIDED):
                self._record(x0, False, False)
                self._pending = None
                return out, total
            if out == UNDECIDED:
                verdict = UNDECIDED
                if self._pending is None and name.startswith(AUTONOMOUS):
                    self._pending = (self.x_end, policy)
        self._record(x0, verdict == CONVERGED, False)
        return verdict, total

    def _run_one(self, x0, policy, budget) -> tuple[str, int]:
        ctl, ncr, cert = self.ctl, self.ncr, self.cert
        ps, E = self.base.plant_step, self.dist.E
        x = np.array(x0, dtype=float)
        next_try, wait = 0, 1
        for t in range(budget):
            if ncr.left(x):
                return DIVERGED, t
            if t >= next_try and cert is not None:
                if cert.certifies(x):
                    return CONVERGED, t
                next_try, wait = t + wait, wait * 2
            mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, t + 1
            xn = ps.next(x, ps.clip(mv.u))
            x = xn + E @ policy(t, x, xn)
        self.x_end = x
        return (DIVERGED if ncr.left(x) else UNDECIDED), budget

    def classify(self, band: bool = True, steps: int = ORBIT_WINDOW) -> tuple[str, int]:
        """Continue the last run's first undecided autonomous sequence and test it for recurrence.

        Under a policy of the state alone (``mode*``, ``lyapunov``, ``hi``, ``lo``) the disturbed loop is
        autonomous and deterministic, so a state revisited to :data:`~doa.loop.orbits.RECURRENCE_TOL` is a
        cycle (``p = 1``: an equilibrium away from the origin, e.g. the offset a constant disturbance leaves
        a controller without integral action) that never reaches the robust terminal set: ``bounded``, a
        tolerance test like the nominal one (the ray is ``orbit_heuristic``).  Leaving the robust NCR on the
        way is a certified divergence.  The band test is not applied (``band`` is ignored): under a
        disturbance a trendless Lyapunov level says nothing.  Otherwise ``undecided``.
        """
        if self._pending is None:
            return UNDECIDED, 0
        x, policy = self._pending
        self._pending = None
        ps, E, ncr, ctl = self.base.plant_step, self.dist.E, self.ncr, self.ctl
        X = np.empty((steps, x.size))
        for t in range(steps):
            if ncr.left(x):
                return DIVERGED, t
            X[t] = x
            mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, t + 1
            xn = ps.next(x, ps.clip(mv.u))
            x = xn + E @ policy(t, x, xn)
        V = np.einsum("ij,ij->i", X, X) if self.lterm is None else \
            np.einsum("ij,jk,ik->i", X, self.lterm.P, X) / self.lterm.gamma
        return classify_orbit(X, V, band=False), steps


__all__ = ["RobustLoop", "RobustTerminalCertificate"]
