"""The two constrained MPC controllers of the paper, on one condensed QP each.

* ``fca`` — FCA-MPC (eq. 16-20, 22-23): MPC over the d virtual controls with the allocator's feasible
  region as the constraint on every one of the N predicted moves, then the pseudo-inverse allocator.
* ``standard`` — MPC over the m actuators with box constraints (stuck actuators fixed at their position),
  input cost on ``u - u*`` with the steady-state target of docs/theory.md §3 (``target="steady"``) or the
  naive ``u'Ru`` of the paper's comparison (``target="zero"``).

Both expose the affine first move ``u = E z + e0`` and the unconstrained law ``u = Ku x + ku`` used for
the terminal-set certificate, and ``v_range(c)``: the range of ``c'v`` over the virtual controls they can
produce (the feasible region for ``fca``, the attainable set for ``standard``), used for the NCR bound.
"""

from __future__ import annotations

import numpy as np

from doa.controllers.allocation import Polytope, actuator_label, build_allocator, pseudo_inverse
from doa.controllers.base import condense
from doa.controllers.protocols import Move, attainable_range, register
from doa.core.errors import DoaError, FaultError
from doa.core.outcomes import SOLVED
from doa.plant.actuators import ActuatorCondition as Fault
from doa.plant.model import Plant
from doa.plant.step import PlantStep
from doa.qp.backend import make_backend


def check_mpc_params(N, Q_scale, R_scale) -> None:
    """Horizon and weight scales, checked with the bad value in the message."""
    if N is not None and (not isinstance(N, (int, np.integer)) or isinstance(N, bool) or N < 1):
        raise DoaError(f"horizon N: got {N!r}, expected a positive integer")
    for name, val in (("Q_scale", Q_scale), ("R_scale", R_scale)):
        if not (isinstance(val, (int, float)) and not isinstance(val, bool) and np.isfinite(val) and val > 0):
            raise DoaError(f"{name}: got {val!r}, expected a positive finite number")


def check_budget(max_iter) -> None:
    """Check a solver budget: None (exact solves) or a positive integer number of QP iterations."""
    if max_iter is not None and (not isinstance(max_iter, (int, np.integer)) or isinstance(max_iter, bool)
                                 or max_iter < 1):
        raise DoaError(f"max_iter: got {max_iter!r}, expected a positive integer number of QP iterations per "
                       "sample (or none for exact solves)")


PROJ_TOL = 1e-10  # feasibility and multiplier tolerance of an exact projection's KKT point


def project_polytope(v: np.ndarray, G: np.ndarray, h: np.ndarray, guess: np.ndarray) -> np.ndarray:
    """Return the Euclidean projection of ``v`` onto ``{w : G w <= h}`` (shape (d,)), exact to rounding.

    An interior-point answer ``guess`` is accurate only to the square root of its tolerance on this
    problem (its objective is quadratic in the error), so its nearly active rows are taken as the active set
    and the equality-constrained projection is solved exactly; that KKT point is accepted when it is
    feasible with non-negative multipliers, else every active set of at most ``d`` rows is tried (``guess``
    is returned only if none is a KKT point, which rounding alone can cause).
    """
    def kkt(S):
        Gs = G[S]
        lam = np.linalg.lstsq(Gs @ Gs.T, Gs @ v - h[S], rcond=None)[0]
        w = v - Gs.T @ lam
        scale = 1.0 + np.abs(h).max()
        return w if np.all(G @ w - h <= PROJ_TOL * scale) and np.all(lam >= -PROJ_TOL * scale) else None

    slack = h - G @ guess
    w = kkt(np.flatnonzero(slack <= 1e-4 * (1.0 + np.abs(h))))
    if w is not None:
        return w
    from itertools import combinations

    for k in range(1, v.size + 1):  # the KKT point of a strictly convex QP is unique: the first found
        for S in combinations(range(G.shape[0]), k):
            w = kkt(list(S))
            if w is not None:
                return w
    return guess


class MPCController:
    """Shared step and unconstrained-law logic; subclasses set ``qp``, ``E``, ``e0``, ``B`` and ``v_range``.

    Estimable (:class:`~doa.controllers.protocols.Estimable`): ``A_cl``, ``a_cl`` and :meth:`free_region` come
    from the QP's unconstrained minimiser, ``v_range`` from the subclass's admissible set.

    With a solver budget ``max_iter`` a step takes piqp's iterate after at most that many iterations (the
    exact active-set cache bypassed) and projects its first move onto the admissible set
    (:meth:`project_first`): the box for ``standard``, the feasible-region polytope for ``fca``.
    """

    name = "mpc"
    estimable = True
    max_iter: int | None = None

    def _finish(self, plant: Plant, fault: Fault):
        self.plant = plant
        self.Ku = self.E @ self.qp.Kz
        self.ku = self.E @ self.qp.kz + self.e0
        # closed loop where no constraint is active, on the design model: x+ = A_cl x + a_cl
        self.A_cl, self.a_cl = PlantStep.of(plant, fault).fused(self.Ku, self.ku)

    def step(self, x: np.ndarray, u_prev: np.ndarray | None = None, ref: np.ndarray | None = None) -> Move:
        """Solve the QP at ``x`` (tracking ``ref``, stacked (N k,), if given) and return the first move."""
        if self.max_iter is None:
            z, status = self.qp.solve(x, ref)
        else:
            z, status = self.qp.solve_budget(x, ref)
            if status == SOLVED:
                z, status = self.project_first(z)
        u = self.E @ z + self.e0
        return Move(self.v_d_of(z, u), u, status)

    def free_region(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_free = {x : lo <= Gx x <= hi}``: states where the unconstrained plan meets every constraint."""
        G, lo, hi = self.qp.constraint_rows()
        off = G @ self.qp.kz
        return G @ self.qp.Kz, lo - off, hi - off


# ray_cost: relative CPU of a ray (mimo2x5 stuck grid:32, one process: standard 0.67 s, fca 0.26 s)
@register("fca", label="FCA-MPC", color="tab:blue", ray_cost=1.0,
          sweep={"N": int, "Q_scale": float, "R_scale": float, "W_p": "json", "max_iter": str})
class FCAMPC(MPCController):
    """FCA-MPC: constrained MPC in the virtual-control space plus the pseudo-inverse allocator.

    Parameters
    ----------
    plant, fault : the plant and its actuator condition
    N : horizon (default: the plant's); Q_scale, R_scale : multiply Q and R_v
    W_p : (m, m) allocation weight (default: the plant's)
    Q : (k, k), R : (d, d) weights overriding the plant's Q and R_v
    max_iter : solver budget: at most this many piqp iterations per sample (None: exact solves)
    """

    def __init__(self, plant: Plant, fault: Fault, N: int | None = None, Q_scale: float = 1.0,
                 R_scale: float = 1.0, W_p: np.ndarray | None = None, Q: np.ndarray | None = None,
                 R: np.ndarray | None = None, max_iter: int | None = None):
        check_mpc_params(N, Q_scale, R_scale)
        check_budget(max_iter)
        self.max_iter = max_iter
        df = plant.defaults
        Q = df.Q if Q is None else np.asarray(Q, dtype=float)
        R = df.R_v if R is None else np.asarray(R, dtype=float)
        if W_p is not None:
            W_p = np.asarray(W_p, dtype=float)
            W_p = np.diag(W_p) if W_p.ndim == 1 else W_p
            if W_p.shape != (plant.m, plant.m) or not np.all(np.isfinite(W_p)) or \
                    np.linalg.eigvalsh((W_p + W_p.T) / 2).min() <= 0:
                raise DoaError(f"W_p: got shape {W_p.shape}, expected a positive definite "
                               f"({plant.m}, {plant.m}) "
                               f"matrix or a positive vector of {plant.m} diagonal entries")
        self.N = df.N if N is None else int(N)
        self.alloc = build_allocator(plant.B, fault, df.W_p if W_p is None else W_p,
                                     names=plant.actuator_names)
        self.B = fault.B_eff(plant.B)
        region = self.alloc.region()
        self.region = region
        d = plant.d
        h = self.alloc.healthy
        Fh = self.alloc.F[h]
        G = np.kron(np.eye(self.N), Fh)
        lo = np.tile(self.alloc.lo[h] - self.alloc.u0[h], self.N)
        hi = np.tile(self.alloc.hi[h] - self.alloc.u0[h], self.N)
        self.qp = condense(plant, plant.Bv, Q_scale * Q, R_scale * R, self.N, np.zeros(d), None,
                           G, lo, hi, max_iter)
        self._proj = None  # the projection QP of a budgeted step (built on first use)
        self.E = np.hstack([self.alloc.F, np.zeros((plant.m, (self.N - 1) * d))])
        self.e0 = self.alloc.u0
        self._finish(plant, fault)

    def v_d_of(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Return the desired virtual control: the first predicted move."""
        return z[: self.plant.d]

    def project_first(self, z: np.ndarray) -> tuple[np.ndarray, str]:
        """``z`` with its first move ``v`` replaced by its Euclidean projection onto the feasible region.

        A point already inside is kept as is; otherwise the small QP ``min |w - v|^2`` subject to
        ``lo <= F_h w <= hi`` (d variables) is solved by piqp and polished to its exact KKT point
        (:func:`project_polytope`), so the allocated command is inside the actuator box.
        """
        d = self.plant.d
        h = self.alloc.healthy
        Fh, lo, hi = self.alloc.F[h], self.alloc.lo[h] - self.alloc.u0[h], self.alloc.hi[h] - self.alloc.u0[h]
        v = z[:d]
        g = Fh @ v
        if np.all(g >= lo) and np.all(g <= hi):
            return z, SOLVED
        if self._proj is None:
            self._proj = make_backend("piqp", 1e-12)
            self._proj.setup(np.eye(d), -v, G=Fh, lo=lo, hi=hi)
        else:
            self._proj.update(c=-v)
        r = self._proj.solve()
        if r.status != SOLVED:
            return z, f"{r.status}(projection)"
        z = z.copy()
        z[:d] = project_polytope(v, np.vstack([Fh, -Fh]), np.concatenate([hi, -lo]), r.x)
        return z, SOLVED

    def v_range(self, c: np.ndarray) -> tuple[float, float]:
        """``(min, max)`` of ``c'v`` over the feasible region (LP)."""
        return -self.region.support(-c), self.region.support(c)


@register("standard", label="standard MPC", color="tab:red", ray_cost=2.6,
          sweep={"N": int, "Q_scale": float, "R_scale": float, "target": str, "max_iter": str})
class StandardMPC(MPCController):
    """Standard MPC over the healthy actuators with box constraints.

    Parameters
    ----------
    target : ``"steady"`` (input cost on ``u - u*``, offset-free, docs/theory.md §3) or ``"zero"`` (``u'Ru``)
    N, Q_scale, R_scale, Q (k, k), R (m, m) : horizon and weights as for ``fca`` (R overrides R_u)
    max_iter : solver budget as for ``fca`` (the first move clipped to the box)
    """

    def __init__(self, plant: Plant, fault: Fault, N: int | None = None, Q_scale: float = 1.0,
                 R_scale: float = 1.0, target: str = "steady", Q: np.ndarray | None = None,
                 R: np.ndarray | None = None, max_iter: int | None = None):
        if target not in ("steady", "zero"):
            raise DoaError(f"unknown standard-MPC target {target!r}; valid: steady, zero")
        check_mpc_params(N, Q_scale, R_scale)
        check_budget(max_iter)
        self.max_iter = max_iter
        df = plant.defaults
        self.N = df.N if N is None else int(N)
        self.B = fault.B_eff(plant.B)
        self.target = target
        h = fault.healthy
        self.healthy = h
        m = plant.m
        mh = int(h.sum())
        u_st = fault.u_stuck
        self.v_st = fault.v_st(plant.B)
        Bsa = self.B[:, h]
        Q = df.Q if Q is None else np.asarray(Q, dtype=float)
        R = df.R_u if R is None else np.asarray(R, dtype=float)
        Rh = R_scale * R[np.ix_(h, h)]
        self.lo_h = fault.lo[h].astype(float)
        self.hi_h = fault.hi[h].astype(float)
        u_star = np.zeros(mh)
        if target == "steady":
            u_star = -pseudo_inverse(Bsa, Rh) @ self.v_st
            viol = np.maximum(self.lo_h - u_star, u_star - self.hi_h)
            if np.any(viol > 0):
                i = int(np.flatnonzero(h)[np.argmax(viol)])
                raise FaultError(f"fault {fault.name!r}: the origin is not reachable for standard MPC: "
                                 f"its steady-state target needs actuator "
                                 f"{actuator_label(i, plant.actuator_names)} at "
                                 f"{u_star[np.argmax(viol)]:.4g}, "
                                 f"outside [{fault.lo[i]:.4g}, {fault.hi[i]:.4g}]")
        self.u_star = u_star
        self.qp = condense(plant, plant.Bv @ Bsa, Q_scale * Q, Rh, self.N, u_star, plant.Bv @ self.v_st,
                           None, np.tile(self.lo_h, self.N), np.tile(self.hi_h, self.N), max_iter)
        self.E = np.zeros((m, self.N * mh))
        self.E[np.flatnonzero(h), np.arange(mh)] = 1.0
        self.e0 = u_st
        self._finish(plant, fault)

    def project_first(self, z: np.ndarray) -> tuple[np.ndarray, str]:
        """``z`` with its first move clipped to the box (the Euclidean projection onto a box)."""
        mh = self.lo_h.size
        z = z.copy()
        z[:mh] = np.clip(z[:mh], self.lo_h, self.hi_h)
        return z, SOLVED

    def v_d_of(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Return ``B u``: standard MPC commands the actuators directly."""
        return self.B @ u

    def v_range(self, c: np.ndarray) -> tuple[float, float]:
        """``(min, max)`` of ``c'v`` over the attainable set ``{B_sa u + v_st}`` (closed form)."""
        return attainable_range(self.B[:, self.healthy], self.lo_h, self.hi_h, float(c @ self.v_st), c)

    @property
    def region(self) -> Polytope:
        """The attainable set as an H-polytope is not needed; use :meth:`v_range`."""
        raise AttributeError("standard MPC has no feasible-region polytope; use v_range")


__all__ = ["FCAMPC", "StandardMPC", "MPCController"]
