"""The actuator condition: the one owner of limits, rates, stuck actuators and effectiveness gains.

For ``m`` actuators an :class:`ActuatorCondition` holds the position box ``[lo, hi]``, optional rate limits
(units per second), the stuck set with positions and the effectiveness gains ``k`` (the plant applies
``B diag(k) u``; ``k = 1`` healthy, ``0 < k < 1`` a loss of effectiveness, ``k = 0`` a lost actuator).  Every
question the pipeline asks of "the actuators" goes through it:

============================  ==========================================================================
``bounds(u_prev, Ts)``        the instantaneous box of eq. 9 (rate limits when given), stuck entries pinned
``pinned()``                  the position box with stuck entries pinned (static actuators)
``B_eff(B)``                  the effective ``B diag(k)``, shape (d, m)
``healthy``                   mask of actuators that are neither stuck nor lost (``k > 0``)
``u_stuck``                   the stuck positions (zeros elsewhere), shape (m,)
``v_offset(B)``               the virtual control the actuators add whatever they are commanded (None: none)
``v_st(B)``                   what the actuators produce beyond the healthy ones' commands (eq. 21):
                              ``B_eff[:, stuck] u_stuck`` plus ``v_offset``
============================  ==========================================================================

The true plant's step under a condition, ``x+ = A x + B_v (B_eff u + v_offset)``, is
:class:`doa.plant.step.PlantStep`: the closed loop, the fused loop, the simulator and the certificates ask it,
and it asks the condition.

A condition is frozen and is changed only with :func:`dataclasses.replace` (:meth:`replace`,
:meth:`with_stuck`), never rebuilt positionally, so a new field can never be dropped on the way.

The plant has one condition (what it really has); a controller is designed for another (what its fault
detection believes).  The two are separate arguments wherever both matter
(:class:`doa.loop.closedloop.ClosedLoop`, :func:`doa.simulation.runs.simulate`); by default they are the
same object.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from doa.core.errors import DoaError


@dataclass(frozen=True, eq=False)
class ActuatorCondition:
    """Limits, rates, stuck actuators and effectiveness gains of ``m`` actuators.

    Attributes
    ----------
    name : str
    lo, hi : ndarray, shape (m,)
        Position limits (a stuck actuator's entries are replaced by its position in :meth:`pinned`).
    rate : ndarray, shape (m,) or None
        Rate limits in units per second; ``None`` means static actuators.
    stuck : tuple of (int, float)
        0-based actuator index and the position it is stuck at.
    effectiveness : ndarray, shape (m,) or None
        Gains ``k`` in ``[0, 1]`` (``None``: every gain 1).
    description : str
    """

    name: str
    lo: np.ndarray
    hi: np.ndarray
    rate: np.ndarray | None = None
    stuck: tuple[tuple[int, float], ...] = ()
    effectiveness: np.ndarray | None = None
    description: str = ""

    # ------------------------------------------------------------------------------------ questions

    @property
    def m(self) -> int:
        """Number of actuators."""
        return int(self.lo.size)

    @property
    def gains(self) -> np.ndarray:
        """Effectiveness gains ``k``, shape (m,) (ones when none are set)."""
        return np.ones(self.m) if self.effectiveness is None else np.asarray(self.effectiveness, dtype=float)

    @property
    def stuck_mask(self) -> np.ndarray:
        """Boolean mask, shape (m,), of stuck actuators."""
        mask = np.zeros(self.m, dtype=bool)
        for i, _ in self.stuck:
            mask[i] = True
        return mask

    @property
    def lost_mask(self) -> np.ndarray:
        """Boolean mask, shape (m,), of lost actuators (effectiveness 0, not stuck)."""
        return (self.gains == 0) & ~self.stuck_mask

    @property
    def healthy(self) -> np.ndarray:
        """Boolean mask, shape (m,), of actuators that are neither stuck nor lost."""
        return ~self.stuck_mask & ~self.lost_mask

    @property
    def u_stuck(self) -> np.ndarray:
        """Positions, shape (m,), with the stuck positions and zeros elsewhere."""
        u = np.zeros(self.m)
        for i, p in self.stuck:
            u[i] = p
        return u

    def __post_init__(self):
        # asked every simulated sample (B_eff): computed once per condition, not per call
        nominal = self.effectiveness is None or bool(np.all(np.asarray(self.effectiveness) == 1.0))
        object.__setattr__(self, "_nominal", nominal)

    @property
    def nominal_effectiveness(self) -> bool:
        """Whether every gain is 1 (``B_eff(B)`` is ``B`` itself)."""
        return self._nominal

    def pinned(self) -> tuple[np.ndarray, np.ndarray]:
        """Position bounds ``(lo, hi)``, shape (m,) each, with stuck actuators pinned at their position."""
        lo = np.asarray(self.lo, dtype=float).copy()
        hi = np.asarray(self.hi, dtype=float).copy()
        for i, p in self.stuck:
            lo[i] = hi[i] = p
        return lo, hi

    def bounds(self, u_prev: np.ndarray | None = None, Ts: float | None = None,
               enforce_rates: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Instantaneous bounds of eq. 9, ``max(lo, u_prev - r Ts) <= u <= min(hi, u_prev + r Ts)``.

        Rate limits apply when the condition has them, ``enforce_rates`` is true and both ``u_prev`` and
        ``Ts`` are given; stuck actuators are pinned at their position in every case.
        """
        lo = np.asarray(self.lo, dtype=float).copy()
        hi = np.asarray(self.hi, dtype=float).copy()
        if enforce_rates and self.rate is not None and u_prev is not None and Ts is not None:
            lo = np.maximum(lo, u_prev - self.rate * Ts)
            hi = np.minimum(hi, u_prev + self.rate * Ts)
        for i, p in self.stuck:
            lo[i] = hi[i] = p
        return lo, hi

    def B_eff(self, B: np.ndarray) -> np.ndarray:
        """Return the effective control effectiveness ``B diag(k)``, shape (d, m) (``B`` at nominal gains)."""
        if self.nominal_effectiveness:
            return B
        return B * self.gains[None, :]

    def v_offset(self, B: np.ndarray) -> np.ndarray | None:
        """Virtual control, shape (d,), the actuators add whatever they are commanded (None: none).

        No fault kind so far adds one; a bias ``b`` of the healthy actuators would be ``B_eff[:, h] b[h]``
        (docs/architecture.md, "A fault kind").  The plant step adds it to every step, and :meth:`v_st`
        includes it, so the allocators and the MPCs' targets compensate it.
        """
        return None

    def v_st(self, B: np.ndarray) -> np.ndarray:
        """Virtual control the actuators produce beyond the healthy ones' commands (eq. 21), shape (d,).

        The stuck actuators' ``B_eff[:, stuck] u_stuck`` (effective gains), plus :meth:`v_offset` if any.
        """
        s = self.stuck_mask
        v = self.B_eff(B)[:, s] @ self.u_stuck[s]
        off = self.v_offset(B)
        return v if off is None else v + off

    def origin_command(self) -> np.ndarray:
        """Return the command inside the pinned box closest to zero (the actuators at rest), shape (m,)."""
        lo, hi = self.pinned()
        return np.clip(np.zeros(self.m), lo, hi)

    # ------------------------------------------------------------------------------------- changes

    def replace(self, **changes) -> "ActuatorCondition":
        """Return a copy with some fields changed (:func:`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)

    def with_stuck(self, index: int, position: float) -> "ActuatorCondition":
        """Return a copy with one more actuator (0-based ``index``) stuck at ``position``."""
        stuck = tuple(s for s in self.stuck if s[0] != index) + ((int(index), float(position)),)
        return dataclasses.replace(self, stuck=stuck)

    def to_dict(self) -> dict:
        """Return a JSON-friendly view (1-based actuator numbers, as in plant files)."""
        return {"description": self.description, "lo": self.lo.tolist(), "hi": self.hi.tolist(),
                "rate": None if self.rate is None else self.rate.tolist(),
                "stuck": [{"actuator": i + 1, "position": p} for i, p in self.stuck],
                "effectiveness": None if self.effectiveness is None else self.gains.tolist()}


def check_detection_delay(K) -> int:
    """Check a detection delay (a non-negative integer number of samples) and return it."""
    if not isinstance(K, (int, np.integer)) or isinstance(K, bool) or K < 0:
        raise DoaError(f"detection_delay: got {K!r}, expected a non-negative integer number of samples")
    return int(K)


def nominal_condition(plant) -> ActuatorCondition:
    """Return the condition designed for before any fault is detected: fault ``none``, else the limits."""
    return plant.faults.get("none", plant.limits)


Fault = ActuatorCondition  # the name the plant files and the paper use ("fault scenario")
