"""Closed-loop simulation with the actuators the plant really has.

``x(t+1) = A x + B_v B(x) u`` (the step of the plant's true condition, :class:`doa.plant.step.PlantStep`)
where ``u`` is the controller's command clipped to the actuators' current limits (position limits, and with
rate limits eq. 9: ``max(lo, u(t-1) - r T) <= u <= min(hi, u(t-1) + r T)``), stuck actuators held at their
stuck position.  Fault schedules and state resets are data
(:class:`Event`); the record is a tidy DataFrame, one row per sample.

The plant applies its TRUE condition (``fault``, then the events); the controller is designed for what its
fault detection knows.  By default it knows at once (rebuilt at every fault event).  With
``detection_delay = K`` it keeps its previous design for ``K`` samples after each change (from t = 0 the
``none`` design, :func:`doa.plant.actuators.nominal_condition`); with ``believed`` it is designed for that
fault of the plant (after the delay) and ignores the events: a fault detection that never sees them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from doa.controllers import make_controller
from doa.core.errors import DoaError
from doa.core.outcomes import SOLVED
from doa.plant.actuators import check_detection_delay, nominal_condition
from doa.plant.model import Plant
from doa.plant.step import PlantStep

EVENT_KINDS = ("fault", "stick", "reset")


@dataclass(frozen=True)
class Event:
    """Something that happens at sample ``t`` (before the controller acts).

    kind ``"fault"``: switch to the plant's fault named ``fault``; ``"stick"``: actuator ``actuator``
    (0-based) sticks at its current position; ``"reset"``: the state is reset to ``x`` (or to x0).
    """

    t: int
    kind: str
    fault: str | None = None
    actuator: int | None = None
    x: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.kind not in EVENT_KINDS:
            raise DoaError(f"unknown event kind {self.kind!r}; valid: {', '.join(EVENT_KINDS)}")


@dataclass(frozen=True)
class SimulationSpec:
    """A closed-loop run: plant, controller (name and parameters), start, length, events.

    ``fault`` is the plant's true condition at t = 0; ``believed`` the fault the controller is designed for
    (None: the true one, and every event is known); ``detection_delay`` samples between a change and the
    controller's redesign (module docstring).
    """

    plant: Plant
    controller: str
    fault: str
    x0: np.ndarray
    steps: int
    events: tuple[Event, ...] = ()
    params: dict = field(default_factory=dict)
    reference: np.ndarray | None = None  # (steps + N, k) output reference w(t), optional
    enforce_rates: bool = True
    blowup: float = 1e8
    believed: str | None = None
    detection_delay: int = 0


def _apply_event(ev: Event, plant: Plant, fault, x: np.ndarray, u_prev: np.ndarray, x0):
    """Return the plant's condition and state after event ``ev``: ``(fault, x)``."""
    if ev.kind == "fault":
        extra = fault.stuck if ev.fault is None else ()
        fault = plant.fault(ev.fault)
        for i, p in extra:
            fault = fault.with_stuck(i, p)
    elif ev.kind == "stick":
        fault = fault.with_stuck(ev.actuator, float(u_prev[ev.actuator]))
    elif ev.kind == "reset":
        x = np.asarray(ev.x if ev.x is not None else x0, dtype=float).copy()
    return fault, x


def record_columns(n: int, k: int, d: int, m: int) -> list[str]:
    """Columns of a simulation record (0-based indices; :mod:`doa.simulation.files` writes them 1-based)."""
    return (["t", "time_s"] + [f"x_{i}" for i in range(n)] + [f"y_{i}" for i in range(k)]
            + [f"vd_{i}" for i in range(d)] + [f"v_{i}" for i in range(d)] + [f"ucmd_{i}" for i in range(m)]
            + [f"u_{i}" for i in range(m)] + [f"lo_{i}" for i in range(m)] + [f"hi_{i}" for i in range(m)]
            + ["status", "solve_us"])


def simulate(spec: SimulationSpec) -> pd.DataFrame:
    """Run ``spec`` and return the record (one row per sample; columns documented in the README).

    The run stops early when a QP solve fails (status recorded) or the state blows past ``spec.blowup``.
    """
    plant = spec.plant
    fault = plant.fault(spec.fault)
    K = check_detection_delay(spec.detection_delay)
    final = fault if spec.believed is None else plant.fault(spec.believed)
    ctl = make_controller(spec.controller, plant, nominal_condition(plant) if K else final, **spec.params)
    redesign = [(K, final)] if K else []  # (sample, condition) the controller is rebuilt for, in order
    designs = [(0, nominal_condition(plant).name if K else final.name)]
    events = {}
    for ev in spec.events:
        events.setdefault(ev.t, []).append(ev)
    n, m, k, d = plant.n, plant.m, plant.k, plant.d
    x = np.asarray(spec.x0, dtype=float).copy()
    if x.shape != (n,):
        raise DoaError(f"x0 has {x.size} entries, expected {n} (the states of plant {plant.name!r})")
    if not np.all(np.isfinite(plant.B_at(x))):
        raise DoaError(f"x0 = {x.tolist()}: the effectiveness B(x) of plant {plant.name!r} is undefined "
                       "there (the end effector on a motor, eq. 31)")
    u_prev = fault.origin_command()
    ps = PlantStep.of(plant, fault)  # the true plant's step, rebuilt when an event changes the condition
    N = getattr(ctl, "N", 1)
    rows = []
    status = SOLVED
    for t in range(spec.steps):
        for ev in events.get(t, ()):
            fault, x = _apply_event(ev, plant, fault, x, u_prev, spec.x0)
            if fault is not ps.cond:
                ps = PlantStep.of(plant, fault)
            if ev.kind in ("fault", "stick") and spec.believed is None:
                redesign.append((t + K, fault))
        while redesign and redesign[0][0] <= t:
            cond = redesign.pop(0)[1]
            ctl = make_controller(spec.controller, plant, cond, **spec.params)
            designs.append((t, cond.name))
        B = ps.effectiveness(x)
        if not np.all(np.isfinite(B)):  # e.g. the cable robot's end effector on a motor (eq. 31 undefined)
            status = "effectiveness_undefined"
            break
        ref = None
        if spec.reference is not None:
            ref = spec.reference[t + 1:t + 1 + N].reshape(-1)
        t0 = time.perf_counter()
        mv = ctl.step(x, u_prev, ref)
        solve_us = (time.perf_counter() - t0) * 1e6
        lo, hi = fault.bounds(u_prev, plant.Ts, spec.enforce_rates)
        u = np.clip(mv.u, lo, hi)
        v = ps.virtual(x, u, B)
        y = plant.C @ x
        rows.append((t, t * plant.Ts, *x, *y, *mv.v_d, *v, *mv.u, *u, *lo, *hi, mv.status, solve_us))
        if mv.status != SOLVED:
            status = mv.status
            break
        x = ps.advance(x, v)
        u_prev = u
        if not np.all(np.isfinite(x)) or np.abs(x).max() > spec.blowup:
            status = "blew_up"
            break
    df = pd.DataFrame.from_records(rows, columns=record_columns(n, k, d, m))
    df.attrs["final_status"] = status
    df.attrs["x_final"] = x.tolist()
    df.attrs["designs"] = designs  # (sample, condition) of every controller design used
    return df


def cost_js(record: pd.DataFrame, plant: Plant, t_from: int = 0, t_to: int | None = None,
            reference: np.ndarray | None = None) -> float:
    """Return the paper's J_s (eq. 28, the printed product read as the sum) over ``[t_from, t_to)``.

    ``J_s = (1/T) sum_t (y - w)'Q(y - w) + u'R u`` with ``Q`` the plant's output weight, ``R`` its actuator
    weight ``R_u`` and ``T`` the number of samples in the segment.
    """
    mask = record.t >= t_from
    if t_to is not None:
        mask &= record.t < t_to
    seg = record[mask]
    if seg.empty:
        raise DoaError(f"no samples in [{t_from}, {t_to})")
    y = seg[[f"y_{i}" for i in range(plant.k)]].to_numpy()
    if reference is not None:
        y = y - reference[seg.t.to_numpy()]
    u = seg[[f"u_{i}" for i in range(plant.m)]].to_numpy()
    Q, R = plant.defaults.Q, plant.defaults.R_u
    return float((np.einsum("ti,ij,tj->t", y, Q, y) + np.einsum("ti,ij,tj->t", u, R, u)).mean())
