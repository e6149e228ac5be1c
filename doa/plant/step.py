"""The true plant's one-step map under an actuator condition: the one place ``x+`` is computed.

For a plant ``(A, B_v, B)`` whose actuators are in condition ``cond``
(:class:`~doa.plant.actuators.ActuatorCondition`) a :class:`PlantStep` is

    x+ = A x + B_v (B_eff u + v_a) + w  =  A x + G u + a + w,     G = B_v B_eff,  a = B_v v_a,

with ``u`` the APPLIED actuator positions (the command clipped into the condition's box, stuck entries at
their position), ``B_eff = B diag(k)`` (:meth:`ActuatorCondition.B_eff`), ``v_a`` the virtual control the
actuators add whatever they are commanded (:meth:`ActuatorCondition.v_offset`; none for every fault kind so
far) and ``w`` an optional additive disturbance of one step.  Everything that moves the true plant asks it:

=========================  ==================================================================================
``next(x, u, w)``          ``A x + G u + a (+ w)``: the closed loop, the fused loop's long way
``fused(Ux, u0)``          ``(A + G Ux, G u0 + a)``: the affine map of a step where ``u = Ux x + u0``
``input(u)``               ``G u + a``: what a command adds to ``A x`` (equilibria, the belief test)
``virtual``, ``advance``   ``v = B_eff(x) u + v_a`` and ``A x + B_v v`` (the simulator; ``B`` may be ``B(x)``)
``v_range(c)``             ``(min, max)`` of ``c'v`` over the true attainable set
                           ``{B_eff u + v_a : u in the pinned box}`` (the NCR bound)
=========================  ==================================================================================

The same object describes a controller's DESIGN model (built from the believed condition): the MPCs' and the
comparators' near-origin law ``x+ = A_cl x + a_cl`` is ``fused(Ku, ku)``.  A fault kind that changes how
commands reach the plant is a question of the condition (``B_eff``, ``v_offset``, ``v_st``): nothing here or
in its callers changes (docs/architecture.md, "A fault kind").  A true plant that differs from the model is
the same object built with other matrices (``PlantStep.of(plant, cond, A=..., Bv=..., B=...)``); an
additive disturbance enters :meth:`next` as ``w``.

Arithmetic is kept as it always was, so results are unchanged: the fused ``G = B_v B_eff`` on the estimator's
paths, ``B_v (B_eff u)`` in the simulator (where ``B`` may depend on ``x``), and no ``+ a`` when there is no
offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from doa.plant.actuators import ActuatorCondition


def attainable_range(B: np.ndarray, lo: np.ndarray, hi: np.ndarray, base: float, c: np.ndarray
                     ) -> tuple[float, float]:
    """``(min, max)`` of ``c'v`` over ``{B u + v0 : lo <= u <= hi}`` in closed form; ``base = c'v0``.

    B : (d, p) effectiveness of the moving actuators; lo, hi : (p,); c : (d,)
    """
    a = B.T @ c
    top = np.maximum(a * lo, a * hi).sum()
    bot = np.minimum(a * lo, a * hi).sum()
    return float(bot + base), float(top + base)


@dataclass(frozen=True, eq=False)
class PlantStep:
    """``x+ = A x + G u + a (+ w)`` of one plant under one actuator condition (module docstring).

    Attributes
    ----------
    cond : the actuator condition the plant has
    A : (n, n); Bv : (n, d)
    B : (d, m) effective effectiveness ``B_eff`` at the nominal point
    G : (n, m) ``B_v B_eff``
    v_a : (d,) or None, the virtual control added whatever the command (None: zero)
    a : (n,) or None, ``B_v v_a``
    lo, hi : (m,) the pinned box (stuck actuators at their position)
    B_at : callable ``x -> (d, m)`` nominal effectiveness at ``x`` (eq. 31), or None for a constant ``B``
    """

    cond: ActuatorCondition
    A: np.ndarray
    Bv: np.ndarray
    B: np.ndarray
    G: np.ndarray
    v_a: np.ndarray | None
    a: np.ndarray | None
    lo: np.ndarray
    hi: np.ndarray
    B_at: object = None

    @classmethod
    def of(cls, plant, cond: ActuatorCondition, *, A=None, Bv=None, B=None) -> "PlantStep":
        """Build the step of ``plant`` under condition ``cond``.

        ``A``, ``Bv``, ``B`` default to the plant's; others describe a true plant other than the model.
        """
        A = plant.A if A is None else np.asarray(A, dtype=float)
        Bv = plant.Bv if Bv is None else np.asarray(Bv, dtype=float)
        Bnom = plant.B if B is None else np.asarray(B, dtype=float)
        Be = cond.B_eff(Bnom)
        v_a = cond.v_offset(Bnom)
        lo, hi = cond.pinned()
        B_at = plant.B_at if (B is None and getattr(plant, "motors", None) is not None) else None
        return cls(cond, A, Bv, Be, Bv @ Be, v_a, None if v_a is None else Bv @ v_a, lo, hi, B_at)

    # ------------------------------------------------------------------ the estimator's (fused G) paths

    def next(self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Return ``A x + G u + a (+ w)`` for the applied ``u`` (m,)."""
        x = self.A @ x + self.G @ u
        if self.a is not None:
            x = x + self.a
        if w is not None:
            x = x + w
        return x

    def input(self, u: np.ndarray) -> np.ndarray:
        """``G u + a``: what the applied ``u`` adds to ``A x``, shape (n,)."""
        f = self.G @ u
        return f if self.a is None else f + self.a

    def fused(self, Ux: np.ndarray, u0: np.ndarray,
              out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(A + G Ux, G u0 + a)``: ``x+ = M x + c`` of a step whose applied ``u = Ux x + u0``.

        ``out``: an (n, n + 1) array (or view) the two are written into, as ``[M c]`` (the same values).
        """
        if out is None:
            return self.A + self.G @ Ux, self.input(u0)
        n = self.A.shape[0]
        np.add(self.A, self.G @ Ux, out=out[:, :n])
        out[:, n] = self.input(u0)
        return out[:, :n], out[:, n]

    def clip(self, u: np.ndarray) -> np.ndarray:
        """Return the applied positions: ``u`` clipped into the pinned box."""
        return np.minimum(np.maximum(u, self.lo), self.hi)

    def v_range(self, c: np.ndarray) -> tuple[float, float]:
        """``(min, max)`` of ``c'v`` over ``{B_eff u + v_a : u in the pinned box}`` (closed form)."""
        return attainable_range(self.B, self.lo, self.hi, 0.0 if self.v_a is None else float(c @ self.v_a), c)

    # ---------------------------------------------------------------- the simulator's (virtual) path

    def effectiveness(self, x: np.ndarray) -> np.ndarray:
        """``B_eff`` at state ``x``, shape (d, m) (the constant one unless ``B`` depends on ``x``)."""
        return self.B if self.B_at is None else self.cond.B_eff(self.B_at(x))

    def virtual(self, x: np.ndarray, u: np.ndarray, B: np.ndarray | None = None) -> np.ndarray:
        """``v = B_eff(x) u + v_a`` (``B`` an effectiveness already evaluated at ``x``), shape (d,)."""
        v = (self.effectiveness(x) if B is None else B) @ u
        return v if self.v_a is None else v + self.v_a

    def advance(self, x: np.ndarray, v: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Return ``A x + B_v v (+ w)`` for the virtual control ``v`` the actuators produced."""
        x = self.A @ x + self.Bv @ v
        return x if w is None else x + w
