"""Robust options of an estimate: disturbance sets, a true plant and the mismatch knobs (docs/theory.md §14).

:func:`robust_setup` turns a configuration's ``disturbances`` / ``disturbance_scale``, ``true_plant``,
``mismatch_A`` / ``mismatch_B`` and ``stuck_error`` into the plant the controllers are designed on, the
closed loop's keywords (``disturbance``, ``true_plant``) and what the configuration hash covers:

* the disturbance: the named sets combined, scaled about the origin; a set that is ``{0}`` passes no
  keyword (the undisturbed loop, object for object);
* the true plant: ``true_plant`` (default: the design plant itself) with its ``A`` / ``B`` scaled by the
  mismatch knobs (:func:`doa.plant.mismatch.scaled_plant`); the same content hash as the design plant
  passes no keyword (today's loop);
* ``stuck_error``: the design plant is the one whose stuck positions are off by the error
  (:func:`doa.plant.mismatch.believed_stuck`); the loop runs on the plant as given.

Knobs at their defaults enter neither the hash nor the loop: older hashes stay valid.
"""

from __future__ import annotations

import numpy as np

from doa.core.errors import JobError, PlantError
from doa.plant.mismatch import MISMATCH_DEFAULTS, believed_stuck, check_mismatch, scaled_plant


def check_robust(config) -> None:
    """Check the robust fields of an :class:`~doa.estimator.config.EstimateConfig` (values only)."""
    names = config.disturbances
    if not (isinstance(names, (tuple, list)) and all(isinstance(n, str) for n in names)):
        raise JobError(f"disturbances: got {config.disturbances!r}, expected a list of disturbance names")
    dup = [n for i, n in enumerate(names) if n in names[:i]]
    if dup:
        raise JobError(f"disturbances: {dup[0]!r} is listed twice, expected each disturbance once")
    s = config.disturbance_scale
    if isinstance(s, bool) or not isinstance(s, (int, float, np.integer, np.floating)) or not np.isfinite(s) \
            or s < 0:
        raise JobError(f"disturbance_scale: got {s!r}, expected a finite number >= 0")
    for name in MISMATCH_DEFAULTS:
        check_mismatch(name, getattr(config, name))


def robust_setup(config, plant) -> tuple[object, dict, dict]:
    """Return ``(design plant, loop keywords, hash record)`` of ``config`` on ``plant`` (module docstring)."""
    from doa.plant.disturbances import combine
    from doa.plant.faultparams import apply_fault_params
    from doa.plant.model import resolve_plant

    kw, rec = {}, {}
    true = plant
    if config.true_plant is not None:
        true = apply_fault_params(resolve_plant(config.true_plant), config.fault_params, config.faults)
        for what in ("n", "d", "m", "k"):
            if getattr(true, what) != getattr(plant, what):
                raise PlantError(f"true_plant: {true.name!r} has {what} = {getattr(true, what)}, the design "
                                 f"plant {plant.name!r} {getattr(plant, what)}: expected the same dimensions")
        for f in config.faults or tuple(plant.faults):
            if f not in true.faults:  # the true condition of each fault, by name
                raise PlantError(f"true_plant: {true.name!r} has no fault {f!r} (the true condition of the "
                                 f"design plant's fault); its faults: {', '.join(true.faults)}")
    knobs = {k: getattr(config, k) for k, v in MISMATCH_DEFAULTS.items() if getattr(config, k) != v}
    true = scaled_plant(true, config.mismatch_A, config.mismatch_B)
    design = believed_stuck(plant, config.stuck_error, config.faults or tuple(plant.faults))
    if config.disturbances:
        dist = combine(plant.disturbance(n) for n in config.disturbances)
        if config.disturbance_scale != 1.0:
            dist = dist.scaled(float(config.disturbance_scale))
        if np.any(dist.lo > 0) or np.any(dist.hi < 0):
            raise JobError(f"disturbances {list(config.disturbances)}: the box must contain 0 (the origin is "
                           "then the equilibrium the robust domain is of)")
        if not dist.zero:
            kw["disturbance"] = dist
        rec["disturbance"] = {**dist.to_dict(), "scale": config.disturbance_scale}
    if config.true_plant is not None or true is not plant or design is not plant:
        rec["true_plant"] = {"name": true.name, "hash": true.content_hash}
        if true.content_hash != design.content_hash:
            kw["true_plant"] = true
    if knobs:
        rec["mismatch"] = knobs
    return design, kw, rec


__all__ = ["check_robust", "robust_setup"]
