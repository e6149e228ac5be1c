"""Fault parameters: a named fault of a plant, modified by a few numbers (the sweepable fault knobs).

======================  =======  =====================================================================
name                    type     effect on the fault (applied to every fault of the estimate)
======================  =======  =====================================================================
stuck_actuator          int      1-based actuator that is stuck; replaces the fault's stuck actuators
stuck_position          float    its position; alone, it moves the fault's one stuck actuator
limit_scale             float    multiplies the fault's position limits: ``[s lo, s hi]`` (s > 0)
effectiveness_actuator  int      1-based actuator whose effectiveness gain ``effectiveness`` sets
effectiveness           float    that actuator's gain ``k`` in ``[0, 1]`` (the plant applies
                                 ``B diag(k) u``; 0: a lost actuator); replaces the fault's gain of
                                 that actuator, the other gains are kept; alone, it sets the gain of
                                 the fault's one actuator with a gain below 1
======================  =======  =====================================================================

``stuck_actuator`` without ``stuck_position`` keeps the position of the fault's one stuck actuator;
``effectiveness_actuator`` needs ``effectiveness``.  A derived fault whose healthy actuators no longer span
the virtual controls (a gain 0 on an actuator the plant cannot do without) is refused where the controllers
are built (a :class:`~doa.core.errors.FaultError`: an infeasible sweep point).  The
derived :class:`~doa.plant.model.Plant` carries the derived faults under their own names and a content hash
that covers the fault parameters (so per-process caches keyed by the plant hash never mix two derivations).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np

from doa.core.errors import JobError
from doa.plant.model import Fault, Plant

# each fault parameter and the type of its values (a sweep's results column: doa.sweep.points)
FAULT_PARAM_TYPES = {"stuck_actuator": int, "stuck_position": float, "limit_scale": float,
                     "effectiveness_actuator": int, "effectiveness": float}
FAULT_PARAMS = tuple(FAULT_PARAM_TYPES)


def check_fault_params(fault_params: dict, m: int) -> None:
    """Validate names and values up front (``m`` actuators); errors list the valid names."""
    unknown = sorted(set(fault_params) - set(FAULT_PARAMS))
    if unknown:
        raise JobError(f"unknown fault parameter(s) {unknown}; valid: {', '.join(FAULT_PARAMS)}")
    for name in ("stuck_actuator", "effectiveness_actuator"):
        a = fault_params.get(name)
        if a is not None and (not isinstance(a, int) or isinstance(a, bool) or not 1 <= a <= m):
            raise JobError(f"{name}: got {a!r}, expected an actuator index in 1..{m}")
    for name in ("stuck_position", "limit_scale", "effectiveness"):
        v = fault_params.get(name)
        if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)):
            raise JobError(f"{name}: got {v!r}, expected a finite number")
    s = fault_params.get("limit_scale")
    if s is not None and s <= 0:
        raise JobError(f"limit_scale: got {s!r}, expected a positive scale of the position limits")
    k = fault_params.get("effectiveness")
    if k is not None and not 0 <= k <= 1:
        raise JobError(f"effectiveness: got {k!r}, expected an effectiveness gain in [0, 1]")
    if "effectiveness_actuator" in fault_params and k is None:
        raise JobError(f"effectiveness_actuator: got {fault_params['effectiveness_actuator']!r} without "
                       "effectiveness, expected both (the actuator and its gain in [0, 1])")


def derive_fault(fault: Fault, stuck_actuator: int | None = None, stuck_position: float | None = None,
                 limit_scale: float | None = None, effectiveness_actuator: int | None = None,
                 effectiveness: float | None = None) -> Fault:
    """Return ``fault`` with its stuck actuator or position, limit scale or one gain replaced (module doc)."""
    lo, hi = fault.lo, fault.hi
    if limit_scale is not None:
        lo, hi = float(limit_scale) * lo, float(limit_scale) * hi
    stuck = fault.stuck
    if stuck_actuator is not None or stuck_position is not None:
        if stuck_position is None:
            if len(fault.stuck) != 1:
                raise JobError("stuck_actuator without stuck_position needs a fault with one stuck "
                               f"actuator; fault {fault.name!r} has {len(fault.stuck)}")
            stuck_position = fault.stuck[0][1]
        if stuck_actuator is None:
            if len(fault.stuck) != 1:
                raise JobError("stuck_position without stuck_actuator needs a fault with one stuck "
                               f"actuator; fault {fault.name!r} has {len(fault.stuck)}")
            stuck_actuator = fault.stuck[0][0] + 1
        stuck = ((int(stuck_actuator) - 1, float(stuck_position)),)
    gains = fault.effectiveness
    if effectiveness is not None:
        gains = _with_gain(fault, effectiveness_actuator, float(effectiveness))
    return fault.replace(lo=lo, hi=hi, stuck=stuck, effectiveness=gains)


def _with_gain(fault: Fault, actuator: int | None, k: float) -> np.ndarray:
    """Return the fault's gains with actuator ``actuator`` (1-based; None: its one gain below 1) at ``k``."""
    gains = fault.gains.copy()
    if actuator is None:
        weak = np.flatnonzero(gains < 1)
        if weak.size != 1:
            raise JobError("effectiveness without effectiveness_actuator needs a fault with one actuator "
                           f"at a gain below 1; fault {fault.name!r} has {weak.size}")
        actuator = int(weak[0]) + 1
    gains[actuator - 1] = k
    return gains


def apply_fault_params(plant: Plant, fault_params: dict | None, faults: tuple[str, ...] = ()) -> Plant:
    """Return ``plant`` with the named ``faults`` (default: all) derived by ``fault_params`` (or itself)."""
    if fault_params:
        check_fault_params(fault_params, plant.m)
    return derive_plant(plant, fault_params, faults)


def derive_plant(plant: Plant, fault_params: dict | None, faults: tuple[str, ...] = ()) -> Plant:
    """Run :func:`apply_fault_params` on parameters already checked (a sweep's points)."""
    if not fault_params:
        return plant
    names = faults or tuple(plant.faults)
    for name in names:
        plant.fault(name)
    faults = {name: derive_fault(f, **fault_params) if name in names else f
              for name, f in plant.faults.items()}
    tag = json.dumps(fault_params, sort_keys=True)
    digest = hashlib.sha256(f"{plant.content_hash}|{tag}".encode()).hexdigest()
    return dataclasses.replace(plant, faults=faults, content_hash=digest,
                               notes={**plant.notes, "file_hash": plant.content_hash, "fault_params": tag})
