"""Exact explicit solutions of the condensed MPC QP, cached per active set.

The QP ``min_z ½ z'Pz + c'z  s.t.  lo <= G z <= hi`` has a fixed ``P``, ``G``, ``lo``, ``hi``; only
``c = Lx x + c0`` moves with the parameter ``x`` (the state, or the state and a stacked reference).  For a
fixed active set ``A`` (rows at the bound ``b_A``, side ``s = +1`` upper, ``-1`` lower) the KKT system

    P z + G_A' λ = -c,    G_A z = b_A

has the solution, affine in ``x``,

    λ = M⁻¹ (G_A z_u - b_A),    z = z_u - P⁻¹ G_A' λ,    M = G_A P⁻¹ G_A',

with ``z_u = Kz x + kz`` the unconstrained minimiser.  It is *the* optimum of the strictly convex (so
uniquely solvable) QP exactly when it is primal feasible (every inactive row within its bounds) and dual
feasible (``s λ >= 0``).  An :class:`Entry` holds, for one active set, the matrix ``[Zx Cx]`` and offset
``[z0 c0]`` of ``v = Mx x + m0``: ``v[:nz]`` is the candidate ``z``, ``v[nz:]`` every feasibility margin,
shifted by its tolerance so that the candidate is accepted iff ``min(v[nz:]) >= 0``.

:meth:`ActiveSetCache.find` tries the last accepted active set, then the one that followed it last time,
then primal-dual active-set steps from it
(add the violated rows, drop the wrong-signed multipliers; Hintermüller-Ito-Kunisch); when no candidate
checks, the caller solves with a QP backend (:mod:`doa.qp.backend`) and hands the active set of its
solution to :meth:`ActiveSetCache.learn`.

Accepting a margin of ``-tol`` (1e-10) leaves ``z`` at the exact optimum of a QP whose bounds or linear
term moved by ``tol``: far below the interior-point backend's own error at ``eps_abs = 1e-12`` (1e-6 to
1e-3 on some recorded QPs, docs/performance.md).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

PRIMAL_TOL = 1e-10  # accepted violation of an inactive row (absolute; the bounds are O(1))
DUAL_TOL = 1e-10  # accepted wrong-signed multiplier of an active row
MAX_SETS = 2048  # cached active sets per QP (least recently used evicted); ~17 kB each on mimo2x5
MAX_BYTES = 32e6  # and at most this many bytes of cached entries per cache (arrays and the aux a caller adds)
SUCCESSORS = 3  # successors remembered per active set
PDAS_STEPS = 3  # primal-dual active-set steps tried before asking the QP backend
RANK_TOL = 1e-10  # active sets whose M = G_A P⁻¹ G_A' has a Cholesky pivot below this are not used
_min, _max = np.minimum.reduce, np.maximum.reduce  # ndarray.min/max less their Python wrappers (same value)


class Entry:
    """The affine solution of one active set: ``v = Mx @ x + m0``; ``v[:nz]`` is ``z``, the rest margins.

    Attributes
    ----------
    key : bytes, int8 side per row (-1 lower, 0 inactive, +1 upper)
    Mx : (nz + nc, n) C-contiguous; m0 : (nz + nc,) — margins ``[hi - Gz, Gz - lo]`` of the inactive
    rows, then ``s λ`` of the active rows with a free sign, each shifted by its tolerance
    Zx, z0 : views ``Mx[:nz]``, ``m0[:nz]`` (``z = Zx x + z0``)
    succ : the entries accepted after this one when it stopped checking, most recent first (at most
    ``SUCCESSORS``): a trajectory's next active set
    aux : slot for a caller's derived data (e.g. a fused closed-loop map), dropped with the entry; a caller
    that fills it counts its bytes with :meth:`ActiveSetCache.count`
    nbytes : the bytes of the entry's arrays and aux, counted against the cache's byte bound
    sides, free, signed : the key as int8 sides, the inactive rows and the active rows whose multiplier
    sign is checked (kept so that a primal-dual step does not recompute them)
    flips : ``(rows, sides)``, per margin the row a primal-dual step changes when that margin is negative and
    its new side (+1 above, -1 below its bounds, 0 a wrong-signed multiplier); built on the first step
    """

    __slots__ = ("key", "Mx", "m0", "Zx", "z0", "nfree", "succ", "aux", "sides", "free", "signed", "flips",
                 "nbytes")

    def __init__(self, key, Mx, m0, nz, nfree, sides=None, free=None, signed=None):
        self.key, self.Mx, self.m0, self.nfree = key, Mx, m0, nfree
        self.Zx, self.z0 = Mx[:nz], m0[:nz]
        self.sides, self.free, self.signed = sides, free, signed  # int8 sides, inactive, sign-checked rows
        self.succ: list[Entry] = []  # the active sets that followed this one, most recent first
        self.aux = None
        self.flips = None  # (rows, new sides) of the margins [hi - Gz; Gz - lo; s λ], made by step_sides
        self.nbytes = Mx.nbytes + m0.nbytes  # counted against the cache's bound while the entry is cached


class ActiveSetCache:
    """Per-active-set explicit solutions of ``min ½z'Pz + c'z, lo <= G z <= hi`` with ``c = Lx x + c0``.

    Parameters
    ----------
    P : (nz, nz) positive definite; Lx : (nz, n); c0 : (nz,)
    G : (q, nz) or None (box bounds, ``G = I``); lo, hi : (q,)
    max_sets, max_bytes : bounds on the cached entries, in number and in bytes of their arrays and aux
    (least recently used evicted)
    """

    def __init__(self, P, Lx, c0, G, lo, hi, max_sets: int = MAX_SETS,
                 primal_tol: float = PRIMAL_TOL, dual_tol: float = DUAL_TOL, max_bytes: float = MAX_BYTES):
        nz = P.shape[0]
        self.nz = nz
        self.G = np.eye(nz) if G is None else np.asarray(G, dtype=float)
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        self.q = self.G.shape[0]
        L = np.linalg.cholesky(P)
        Pinv = np.linalg.inv(L.T) @ np.linalg.inv(L)
        self.Kz = -Pinv @ Lx  # unconstrained minimiser z_u = Kz x + kz
        self.kz = -Pinv @ c0
        self.PiG = Pinv @ self.G.T  # P⁻¹ G' (nz, q)
        self.PiGT = np.ascontiguousarray(self.PiG.T)
        self.GPiG = self.G @ self.PiG  # (q, q)
        # gathers by take() on these transposes, transposed back: the F-ordered operands of G[:, rows]
        self.GPiGT = np.ascontiguousarray(self.GPiG.T)
        self.Ka = np.column_stack([self.Kz, self.kz])  # z_u = Ka [x; 1]
        self.GKa = self.G @ self.Ka
        self.eq = self.lo == self.hi  # two-sided equalities: multiplier sign is free
        self.signed = ~self.eq  # rows whose multiplier sign is checked when active
        self._flip_sides = np.array([1, -1, 0], dtype=np.int8)  # new side per margin block (step_sides)
        self.all_signed = bool(self.signed.all())  # no equality row: every active multiplier is checked
        # a bound on every Cholesky pivot of any M = G_A P⁻¹ G_A' (r_ii <= sqrt(M_ii)), with a margin for
        # rounding: a smallest pivot above RANK_TOL times it passes the rank test without the largest one
        self.piv_bound = max(1.0, float(np.sqrt(np.diagonal(self.GPiG).max(initial=0.0))) * (1 + 1e-6))
        self.bound = np.vstack([self.lo, self.lo, self.hi])  # bound[side + 1, row]: b_A of an active row
        # the same values flat, row-major per row: b_A = bound_flat[off3[rows] + sides[rows]] (one gather)
        self.bound_flat = np.ascontiguousarray(self.bound.T).ravel()
        self.off3 = 3 * np.arange(self.q) + 1
        self.hi_tol = self.hi + primal_tol  # margin offsets of the inactive rows
        self.lo_tol = self.lo - primal_tol
        self.max_sets, self.max_bytes = max_sets, max_bytes
        self.primal_tol, self.dual_tol = primal_tol, dual_tol
        self.sets: OrderedDict[bytes, Entry] = OrderedDict()
        self.nbytes = 0
        self.n_hit = self.n_succ = self.n_pdas = self.n_miss = self.n_learned = self.n_rejected = 0
        self.unconstrained = self.build(np.zeros(self.q, dtype=np.int8))
        self.last: Entry = self.unconstrained

    # -- building -------------------------------------------------------------------------------------
    def build(self, sides: np.ndarray) -> Entry | None:
        """Return the entry of active set ``sides`` (int8 (q,), -1/0/+1); None if G_A is rank deficient.

        The arithmetic of every array is fixed (the same products and sums in the same order whatever the
        path), so an entry is the same to the bit however often it is built; the call count is kept low
        because each numpy call, not the flops, is what a build costs at these sizes.
        """
        key = sides.tobytes()
        e = self.sets.get(key)
        if e is not None:
            self.sets.move_to_end(key)
            return e
        act = sides.astype(bool)  # sides are -1/0/+1: nonzero is active
        rows = act.nonzero()[0]
        nz, nA = self.nz, rows.size
        if nA > nz:
            return None
        free = (~act).nonzero()[0]
        nf = free.size
        if self.all_signed:
            sgn, d = None, rows  # every active row's multiplier sign is checked
        else:
            sgn = self.signed[rows]
            d = rows[sgn]  # active rows whose multiplier sign is checked
        # rows [z; hi - Gz; Gz - lo; s λ], columns [x 1]
        out = np.empty((nz + 2 * nf + d.size, self.Ka.shape[1]))
        GZ = out[nz + nf:nz + 2 * nf]
        if nA:
            Gr = self.GPiGT.take(rows, 0)  # (G P⁻¹ G')[:, rows]'
            cM, info = dpotrf(Gr.take(rows, 1).T, lower=False, clean=False, overwrite_a=True)
            if info != 0:
                return None
            piv = cM.diagonal()
            pmin = _min(piv)
            if pmin <= RANK_TOL * self.piv_bound and pmin <= RANK_TOL * max(1.0, _max(piv)):
                return None
            sr = sides[rows]
            rhs = self.GKa.take(rows, 0)
            rhs[:, -1] -= self.bound_flat.take(self.off3.take(rows) + sr)  # bound[sr + 1, rows]
            lam, info = dpotrs(cM, rhs, lower=False, overwrite_b=True)  # λ = lam [x; 1]
            np.subtract(self.Ka, self.PiGT.take(rows, 0).T @ lam, out=out[:nz])
            np.subtract(self.GKa.take(free, 0), Gr.take(free, 1).T @ lam, out=GZ)
            if sgn is None:
                np.multiply(sr[:, None], lam, out=out[nz + 2 * nf:])  # s λ (s = ±1: exact)
            else:
                np.multiply(sr[sgn][:, None], lam.compress(sgn, 0), out=out[nz + 2 * nf:])
        else:
            out[:nz] = self.Ka
            GZ[:] = self.GKa
        np.negative(GZ, out=out[nz:nz + nf])
        out[nz:nz + nf, -1] += self.hi_tol[free]
        GZ[:, -1] -= self.lo_tol[free]
        out[nz + 2 * nf:, -1] += self.dual_tol
        e = Entry(key, np.ascontiguousarray(out[:, :-1]), out[:, -1].copy(), nz, nf, sides.copy(), free, d)
        self.sets[key] = e
        self.nbytes += e.nbytes
        while len(self.sets) > self.max_sets or (self.nbytes > self.max_bytes and len(self.sets) > 1):
            _, old = self.sets.popitem(last=False)
            self.nbytes -= old.nbytes
            old.succ = []  # an evicted entry may stay a successor of a live one, but holds no others
            old.aux = None
        return e

    def count(self, e: Entry, nbytes: int) -> None:
        """Count ``nbytes`` more for entry ``e`` (its aux) if cached; evictions follow at the next build."""
        if self.sets.get(e.key) is e:
            e.nbytes += nbytes
            self.nbytes += nbytes

    # -- solving --------------------------------------------------------------------------------------
    def check(self, e: Entry, x: np.ndarray) -> np.ndarray | None:
        """``z`` of entry ``e`` at ``x`` if it is the optimum there (all margins >= 0), else None."""
        v = e.Mx @ x
        v += e.m0
        return v[: self.nz] if _min(v[self.nz:]) >= 0.0 else None

    def find(self, x: np.ndarray, pdas: bool = True) -> tuple[Entry | None, np.ndarray | None]:
        """Return the cached active set of the optimum at ``x`` and ``v = Mx x + m0``, or ``(None, None)``.

        The last accepted set, its successors, then (``pdas``) up to ``PDAS_STEPS`` primal-dual steps.
        """
        e = self.last
        nz = self.nz
        v = e.Mx @ x
        v += e.m0
        if _min(v[nz:]) >= 0.0:
            self.n_hit += 1
            return e, v
        prev = e
        for f in e.succ:
            w = f.Mx @ x
            w += f.m0
            if _min(w[nz:]) >= 0.0:
                self.n_succ += 1
                self.last = f
                return f, w
        for _ in range(PDAS_STEPS if pdas else 0):  # primal-dual active-set steps, each checked exactly
            e = self.build(self.step_sides(e, v))
            if e is None:
                break
            v = e.Mx @ x
            v += e.m0
            if _min(v[nz:]) >= 0.0:
                self.n_pdas += 1
                self._follow(prev, e)
                return e, v
        self.n_miss += 1
        return None, None

    def lookup(self, x: np.ndarray) -> np.ndarray | None:
        """Return the exact optimum ``z`` at ``x`` from cached or PDAS-built active sets, else None."""
        e, v = self.find(x)
        return None if e is None else v[: self.nz]

    def step_sides(self, e: Entry, v: np.ndarray) -> np.ndarray:
        """Sides after adding the violated inactive rows of ``e`` at ``v`` and dropping wrong-signed ones."""
        flips = e.flips
        if flips is None:  # a free row violates at most one of its bounds (lo <= hi): no row set twice
            nf = e.nfree
            flips = e.flips = (np.concatenate((e.free, e.free, e.signed)),
                               np.repeat(self._flip_sides, (nf, nf, e.signed.size)))
        rows, val = flips
        neg = v[self.nz:] < 0.0
        sides = e.sides.copy()
        sides[rows[neg]] = val[neg]
        return sides

    def learn(self, x: np.ndarray, sides: np.ndarray) -> tuple[Entry | None, np.ndarray | None]:
        """Cache the active set ``sides`` (int8 (q,), -1/0/+1) of a backend's solution at ``x``.

        Returns the entry and ``v`` at ``x`` if that active set checks there, else ``(None, None)``.
        """
        e = self.build(np.asarray(sides, dtype=np.int8))
        if e is not None:
            v = e.Mx @ x
            v += e.m0
            if _min(v[self.nz:]) >= 0.0:
                self.n_learned += 1
                self._follow(self.last, e)
                return e, v
        self.n_rejected += 1
        return None, None

    def _follow(self, prev: Entry, e: Entry) -> None:
        """Record ``e`` as a successor of ``prev`` and make it the last accepted set."""
        if e is not prev:
            prev.succ = [e] + [f for f in prev.succ if f is not e][: SUCCESSORS - 1]
        self.last = e

    def stats(self) -> dict:
        """Count the cache's hits, misses, learned and rejected sets and its size.

        Keys: hits of the last set, of its successors, PDAS hits, misses (the QP backend called), learned,
        rejected,
        sets.
        """
        return {"hits": self.n_hit, "succ": self.n_succ, "pdas": self.n_pdas, "misses": self.n_miss,
                "learned": self.n_learned, "rejected": self.n_rejected, "sets": len(self.sets)}
