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

from ..actuators import ActuatorCondition as Fault
from ..allocation import Polytope, build_allocator, pseudo_inverse
from ..errors import DoaError, FaultError
from ..plant import Plant
from .base import condense
from .protocols import Move, attainable_range, register


def check_mpc_params(N, Q_scale, R_scale) -> None:
    """Horizon and weight scales, checked with the bad value in the message."""
    if N is not None and (not isinstance(N, (int, np.integer)) or isinstance(N, bool) or N < 1):
        raise DoaError(f"horizon N: got {N!r}, expected a positive integer")
    for name, val in (("Q_scale", Q_scale), ("R_scale", R_scale)):
        if not (isinstance(val, (int, float)) and not isinstance(val, bool) and np.isfinite(val) and val > 0):
            raise DoaError(f"{name}: got {val!r}, expected a positive finite number")


class MPCController:
    """Shared step and unconstrained-law logic; subclasses set ``qp``, ``E``, ``e0``, ``B`` and ``v_range``.

    Estimable (:class:`~doa.controllers.protocols.Estimable`): ``A_cl``, ``a_cl`` and :meth:`free_region` come
    from the QP's unconstrained minimiser, ``v_range`` from the subclass's admissible set.
    """

    name = "mpc"
    estimable = True

    def _finish(self, plant: Plant):
        self.plant = plant
        self.Ku = self.E @ self.qp.Kz
        self.ku = self.E @ self.qp.kz + self.e0
        # closed loop where no constraint is active: x+ = A_cl x + a_cl
        self.A_cl = plant.A + plant.Bv @ self.B @ self.Ku
        self.a_cl = plant.Bv @ (self.B @ self.ku)

    def step(self, x: np.ndarray, u_prev: np.ndarray | None = None, ref: np.ndarray | None = None) -> Move:
        """Solve the QP at ``x`` (tracking ``ref``, stacked (N k,), if given) and return the first move."""
        z, status = self.qp.solve(x, ref)
        u = self.E @ z + self.e0
        return Move(self.v_d_of(z, u), u, status)

    def free_region(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_free = {x : lo <= Gx x <= hi}``: states where the unconstrained plan meets every constraint."""
        G, lo, hi = self.qp.constraint_rows()
        off = G @ self.qp.kz
        return G @ self.qp.Kz, lo - off, hi - off


@register("fca")
class FCAMPC(MPCController):
    """FCA-MPC: constrained MPC in the virtual-control space plus the pseudo-inverse allocator.

    Parameters
    ----------
    plant, fault : the plant and its actuator condition
    N : horizon (default: the plant's); Q_scale, R_scale : multiply Q and R_v
    W_p : (m, m) allocation weight (default: the plant's)
    Q : (k, k), R : (d, d) weights overriding the plant's Q and R_v
    """

    def __init__(self, plant: Plant, fault: Fault, N: int | None = None, Q_scale: float = 1.0,
                 R_scale: float = 1.0, W_p: np.ndarray | None = None, Q: np.ndarray | None = None,
                 R: np.ndarray | None = None):
        check_mpc_params(N, Q_scale, R_scale)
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
        self.alloc = build_allocator(plant.B, fault, df.W_p if W_p is None else W_p)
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
                           G, lo, hi)
        self.E = np.hstack([self.alloc.F, np.zeros((plant.m, (self.N - 1) * d))])
        self.e0 = self.alloc.u0
        self._finish(plant)

    def v_d_of(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Return the desired virtual control: the first predicted move."""
        return z[: self.plant.d]

    def v_range(self, c: np.ndarray) -> tuple[float, float]:
        """``(min, max)`` of ``c'v`` over the feasible region (LP)."""
        return -self.region.support(-c), self.region.support(c)


@register("standard")
class StandardMPC(MPCController):
    """Standard MPC over the healthy actuators with box constraints.

    Parameters
    ----------
    target : ``"steady"`` (input cost on ``u - u*``, offset-free, docs/theory.md §3) or ``"zero"`` (``u'Ru``)
    N, Q_scale, R_scale, Q (k, k), R (m, m) : horizon and weights as for ``fca`` (R overrides R_u)
    """

    def __init__(self, plant: Plant, fault: Fault, N: int | None = None, Q_scale: float = 1.0,
                 R_scale: float = 1.0, target: str = "steady", Q: np.ndarray | None = None,
                 R: np.ndarray | None = None):
        if target not in ("steady", "zero"):
            raise DoaError(f"unknown standard-MPC target {target!r}; valid: steady, zero")
        check_mpc_params(N, Q_scale, R_scale)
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
                                 f"its steady-state target needs actuator {i + 1} at "
                                 f"{u_star[np.argmax(viol)]:.4g}, "
                                 f"outside [{fault.lo[i]:.4g}, {fault.hi[i]:.4g}]")
        self.u_star = u_star
        self.qp = condense(plant, plant.Bv @ Bsa, Q_scale * Q, Rh, self.N, u_star, plant.Bv @ self.v_st,
                           None, np.tile(self.lo_h, self.N), np.tile(self.hi_h, self.N))
        self.E = np.zeros((m, self.N * mh))
        self.E[np.flatnonzero(h), np.arange(mh)] = 1.0
        self.e0 = u_st
        self._finish(plant)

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
