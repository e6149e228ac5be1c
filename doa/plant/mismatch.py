"""Plants that differ from the model by a few numbers: the model-mismatch sweep knobs (docs/theory.md §14).

======================  =======  =====================================================================
name                    type     effect
======================  =======  =====================================================================
mismatch_A              float    the TRUE plant's state matrix is ``mismatch_A * A`` (default 1)
mismatch_B              float    the TRUE plant's effectiveness is ``mismatch_B * B`` (default 1): every
                                 actuator is that much more (or less) effective than the model says
stuck_error             float    the controller's estimate of each stuck position is off by this much:
                                 it believes ``p + stuck_error`` while the actuator is at ``p``
                                 (the plant file's position); default 0
======================  =======  =====================================================================

The scales act on the discrete-time matrices the controllers predict with (``A`` of the plant file after
its realisation or zero-order hold).  ``mismatch_A = 1.02`` makes every mode 2 % faster: on a scalar mode
``a`` the true pole is ``1.02 a``.  The derived plants carry a content hash covering the knob (so the loop
caches never mix two of them); a knob at its default derives nothing (the same object, the same rows).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math

from doa.core.errors import JobError
from doa.plant.model import Plant

MISMATCH_PARAM_TYPES = {"mismatch_A": float, "mismatch_B": float, "stuck_error": float}
MISMATCH_DEFAULTS = {"mismatch_A": 1.0, "mismatch_B": 1.0, "stuck_error": 0.0}
SCALE_MAX = 10.0  # a scale of A or B beyond this is not a mismatch but another plant


def check_mismatch(name: str, value) -> None:
    """Validate one knob value with the bad value in the one-line message."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise JobError(f"{name}: got {value!r}, expected a finite number")
    if name in ("mismatch_A", "mismatch_B") and not 0 < value <= SCALE_MAX:
        raise JobError(f"{name}: got {value!r}, expected a positive scale up to {SCALE_MAX:g}")


def _tagged(plant: Plant, tag: str, **changes) -> Plant:
    digest = hashlib.sha256(f"{plant.content_hash}|{tag}".encode()).hexdigest()
    return dataclasses.replace(plant, content_hash=digest, notes={**plant.notes, "mismatch": tag}, **changes)


def scaled_plant(plant: Plant, mismatch_A: float = 1.0, mismatch_B: float = 1.0) -> Plant:
    """Return ``plant`` with ``A`` and ``B`` scaled (itself when both scales are 1)."""
    if mismatch_A == 1.0 and mismatch_B == 1.0:
        return plant
    return _tagged(plant, f"A*{float(mismatch_A)!r},B*{float(mismatch_B)!r}",
                   A=float(mismatch_A) * plant.A, B=float(mismatch_B) * plant.B)


def believed_stuck(plant: Plant, error: float, faults: tuple[str, ...]) -> Plant:
    """Return the plant the controller believes: each stuck position of ``faults`` moved by ``error``.

    Every named fault must have a stuck actuator, and the believed position must stay inside that
    actuator's nominal limits (else one line naming ``stuck_error``).  ``error = 0``: ``plant`` itself.
    """
    if error == 0.0:
        return plant
    lo, hi = plant.limits.lo, plant.limits.hi
    out = dict(plant.faults)
    for name in faults:
        f = plant.fault(name)
        if not f.stuck:
            raise JobError(f"stuck_error: got {error!r}, but fault {name!r} of plant {plant.name!r} has no "
                           "stuck actuator; expected only faults with stuck actuators")
        stuck = []
        for i, p in f.stuck:
            q = float(p) + float(error)
            if not lo[i] <= q <= hi[i]:
                raise JobError(f"stuck_error: got {error!r}, which puts the believed position of actuator "
                               f"{i + 1} at {q:g}, outside its limits [{lo[i]:g}, {hi[i]:g}]")
            stuck.append((i, q))
        out[name] = f.replace(stuck=tuple(stuck))
    return _tagged(plant, f"stuck+{float(error)!r}:{','.join(faults)}", faults=out)


__all__ = ["MISMATCH_DEFAULTS", "MISMATCH_PARAM_TYPES", "believed_stuck", "check_mismatch", "scaled_plant"]
