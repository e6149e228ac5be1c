"""Certificates of a closed loop whose controller is designed for another actuator condition (or rates).

The plant applies its TRUE condition (its effective ``B``, its pinned box, its rate limits); the controller
is designed for the condition its fault detection BELIEVES.  What remains certain (docs/theory.md §11):

* divergence: the null-controllable region of the TRUE attainable set
  ``{B_eff u + v_a : u in the pinned box}`` bounds every controller, since every applied ``u`` is clipped
  into that box (:meth:`doa.plant.step.PlantStep.v_range` of the true plant step);
* convergence: only if the origin is an equilibrium of the believed controller acting on the true plant,
  and then through the terminal set of THAT loop (:func:`loop_certificate`): the believed controller's
  unconstrained law ``u = Ku x + ku`` composed with the true plant step, ``x+ = (A + G_t[:, V] Ku[V]) x``
  (``V`` the actuators whose applied value follows the command; the others are constant), valid where the
  believed controller's constraints are inactive AND the true clip is inactive (extra rows
  ``lo_t <= Ku x + ku <= hi_t`` on ``V``), and with rate limits where they are inactive along the roll-out
  (rows ``|Ku (A_cl - I) x| <= r T``: the next command differs from this one by at most ``r T``).
"""

from __future__ import annotations

import numpy as np

from doa.controllers.protocols import EQUILIBRIUM_TOL, relative_push
from doa.core.errors import DoaError
from doa.core.outcomes import NO_CERTIFICATE, NO_EQUILIBRIUM, SOLVED
from doa.loop.certificates import TerminalCertificate
from doa.plant.step import PlantStep


class LoopCertificate:
    """The terminal certificate of ``ctl`` on the true plant, or the reason there is none.

    Attributes
    ----------
    cert : :class:`~doa.loop.certificates.TerminalCertificate` or None
    status : None, :data:`NO_EQUILIBRIUM` or :data:`NO_CERTIFICATE`; reason : str (why, when status is set)
    Ku, ku, varying : the command law and the mask of actuators whose applied value follows it
    rate_step : (m,) ``r T`` of the true condition when rate limits apply, else None
    """

    def __init__(self, ctl, plant, step: PlantStep, knows: bool, rates: bool, law):
        cond = step.cond
        self.cert, self.status, self.reason = None, None, ""
        self.rate_step = cond.rate * plant.Ts if rates else None
        self.Ku, self.ku = getattr(ctl, "Ku", None), getattr(ctl, "ku", None)
        if self.Ku is None or (np.abs(law.x_eq).max() > 0 and (rates or not knows)):
            self.status = NO_CERTIFICATE
            self.reason = ("the controller exposes no command law u = Ku x + ku near the origin"
                           if self.Ku is None else
                           "its law settles at an offset, and the rate rows need an exact equilibrium")
            return
        Gx, lo, hi = law.Gx, law.lo, law.hi
        moving = np.abs(self.Ku).max(axis=1) > 0
        if knows:  # the controller's own law and constraints; its commands are inside the true box
            A_cl = law.A_cl
            self.varying = moving & ~cond.stuck_mask
            rows = [(Gx, lo, hi)]
        else:
            A_cl, rows = self._true_loop(ctl, plant, step, Gx, lo, hi, moving)
            if A_cl is None:
                return
        if rates:
            v = self.varying
            r = self.rate_step[v]
            rows.append((self.Ku[v] @ (A_cl - np.eye(A_cl.shape[0])), -r, r))
        try:
            self.cert = TerminalCertificate(A_cl, *(np.concatenate(p) for p in zip(*rows, strict=True)))
        except DoaError as exc:
            self.status, self.reason = NO_CERTIFICATE, str(exc)

    def _true_loop(self, ctl, plant, step: PlantStep, Gx, lo, hi, moving):
        """``(A_cl_true, rows)`` of the believed law on the true plant step (None: no equilibrium)."""
        plo, phi = step.lo, step.hi
        if np.all(lo <= 0) and np.all(hi >= 0):  # the unconstrained plan is optimal at x = 0
            u_cmd0 = self.ku
        else:
            mv = ctl.step(np.zeros(plant.n))
            if mv.status != SOLVED:
                self.status, self.reason = NO_CERTIFICATE, f"the QP at x = 0 failed ({mv.status})"
                return None, None
            u_cmd0 = mv.u
        f0 = step.input(np.clip(u_cmd0, plo, phi))
        if relative_push(f0, step.G, plo, phi) > EQUILIBRIUM_TOL:  # relative to the actuators' authority
            self.status = NO_EQUILIBRIUM
            self.reason = (f"the controller's move at x = 0, applied by the true actuators, pushes the "
                           f"state by {np.abs(f0).max():.3g}: the origin is not an equilibrium of this loop")
            return None, None
        v = moving & ~step.cond.stuck_mask  # the others apply a constant (stuck position or clipped constant)
        self.varying = v
        A_cl = step.A + step.G[:, v] @ self.Ku[v]
        rows = [(Gx, lo, hi), (self.Ku[v], plo[v] - self.ku[v], phi[v] - self.ku[v])]
        return A_cl, rows

    def rate_ok(self, x: np.ndarray, u_prev: np.ndarray) -> bool:
        """Whether this sample's linear command is within ``r T`` of ``u_prev`` (True without rate limits)."""
        if self.rate_step is None:
            return True
        v = self.varying
        return bool(np.all(np.abs(self.Ku[v] @ x + self.ku[v] - u_prev[v]) <= self.rate_step[v]))
