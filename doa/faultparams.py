"""Fault parameters: a named fault of a plant, modified by a few numbers (the sweepable fault knobs).

=================  =======  ==========================================================================
name               type     effect on the fault (applied to every fault of the estimate)
=================  =======  ==========================================================================
stuck_actuator     int      1-based actuator that is stuck; replaces the fault's stuck actuators
stuck_position     float    its position; alone, it moves the fault's one stuck actuator
limit_scale        float    multiplies the fault's position limits: ``[s lo, s hi]`` (s > 0)
=================  =======  ==========================================================================

``stuck_actuator`` without ``stuck_position`` keeps the position of the fault's one stuck actuator.  The
derived :class:`~doa.plant.Plant` carries the derived faults under their own names and a content hash that
covers the fault parameters (so per-process caches keyed by the plant hash never mix two derivations).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

from .errors import JobError
from .plant import Fault, Plant

FAULT_PARAMS = ("stuck_actuator", "stuck_position", "limit_scale")


def check_fault_params(fault_params: dict, m: int) -> None:
    """Validate names and values up front (``m`` actuators); errors list the valid names."""
    unknown = sorted(set(fault_params) - set(FAULT_PARAMS))
    if unknown:
        raise JobError(f"unknown fault parameter(s) {unknown}; valid: {', '.join(FAULT_PARAMS)}")
    a = fault_params.get("stuck_actuator")
    if a is not None and (not isinstance(a, int) or isinstance(a, bool) or not 1 <= a <= m):
        raise JobError(f"stuck_actuator: got {a!r}, expected an actuator index in 1..{m}")
    for name in ("stuck_position", "limit_scale"):
        v = fault_params.get(name)
        if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)):
            raise JobError(f"{name}: got {v!r}, expected a finite number")
    s = fault_params.get("limit_scale")
    if s is not None and s <= 0:
        raise JobError(f"limit_scale: got {s!r}, expected a positive scale of the position limits")


def derive_fault(fault: Fault, stuck_actuator: int | None = None, stuck_position: float | None = None,
                 limit_scale: float | None = None) -> Fault:
    """Return ``fault`` with its stuck actuator, stuck position or limit scale replaced (see module doc)."""
    lo, hi = fault.lo, fault.hi
    if limit_scale is not None:
        lo, hi = float(limit_scale) * lo, float(limit_scale) * hi
    stuck = fault.stuck
    if stuck_actuator is not None or stuck_position is not None:
        if stuck_position is None:
            if len(fault.stuck) != 1:
                raise JobError(f"stuck_actuator without stuck_position needs a fault with one stuck actuator; "
                               f"fault {fault.name!r} has {len(fault.stuck)}")
            stuck_position = fault.stuck[0][1]
        if stuck_actuator is None:
            if len(fault.stuck) != 1:
                raise JobError(f"stuck_position without stuck_actuator needs a fault with one stuck actuator; "
                               f"fault {fault.name!r} has {len(fault.stuck)}")
            stuck_actuator = fault.stuck[0][0] + 1
        stuck = ((int(stuck_actuator) - 1, float(stuck_position)),)
    return fault.replace(lo=lo, hi=hi, stuck=stuck)


def apply_fault_params(plant: Plant, fault_params: dict | None, faults: tuple[str, ...] = ()) -> Plant:
    """``plant`` with the named ``faults`` (default: all) derived by ``fault_params`` (none: the same plant)."""
    if not fault_params:
        return plant
    check_fault_params(fault_params, plant.m)
    names = faults or tuple(plant.faults)
    for name in names:
        plant.fault(name)
    faults = {name: derive_fault(f, **fault_params) if name in names else f for name, f in plant.faults.items()}
    tag = json.dumps(fault_params, sort_keys=True)
    digest = hashlib.sha256(f"{plant.content_hash}|{tag}".encode()).hexdigest()
    return dataclasses.replace(plant, faults=faults, content_hash=digest,
                               notes={**plant.notes, "file_hash": plant.content_hash, "fault_params": tag})
