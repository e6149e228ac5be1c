"""Plants from Python: matrices or a python-control / scipy.signal system turned into plant-file data.

The dictionaries built here are exactly what a plant file holds, so :func:`doa.plant.reader.read_plant`
validates them with the same checks and one-line errors.  The content hash of such a plant is the SHA-256
of that data as canonical JSON (floats written exactly), so equal matrices give equal hashes and stored
results are reused.

python-control is optional (``pip install 'doa[control]'``): a system from it is recognised by its type's
module and read through its ``A``, ``B``, ``C``, ``D``, ``dt`` attributes; scipy.signal's ``StateSpace``,
``lti`` and ``dlti`` (any of their representations, converted with ``to_ss()``) need nothing extra.
"""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np

from doa.core.errors import PlantError


def plain(value):
    """``value`` with arrays, tuples and numpy scalars turned into lists and Python numbers (JSON-ready)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def _broadcast(value, B):
    """Return a scalar limit for every actuator (``B``'s columns); anything else unchanged."""
    if np.ndim(value) == 0 and value is not None and np.ndim(B) == 2:
        return [value] * np.shape(B)[1]
    return value


def state_space_data(A, Bv, C, B, lo, hi, *, Ts, name, description="", faults=None, controller=None,
                     state_names=None, output_names=None, actuator_names=None, rate=None,
                     continuous=False, units: dict | None = None) -> dict:
    """Return the plant-file dictionary of a state-space plant (for :meth:`Plant.from_state_space`)."""
    kind = "continuous_state_space" if continuous else "discrete_state_space"
    model = {"kind": kind, "A": A, "Bv": Bv, "C": C}
    if state_names is not None:
        model["state_names"] = state_names
    limits = {"lo": _broadcast(lo, B), "hi": _broadcast(hi, B)}
    if rate is not None:
        limits["rate"] = _broadcast(rate, B)
    data = {"name": name, "description": description, "sampling_time": Ts, "model": model,
            "effectiveness": {"kind": "constant", "B": B}, "limits": limits,
            "faults": {"none": {}} if faults is None else faults}
    if controller is not None:
        data["controller"] = controller
    if output_names is not None:
        data["output_names"] = output_names
    if actuator_names is not None:
        data["actuator_names"] = actuator_names
    for key, value in (units or {}).items():  # output_units, actuator_units, virtual_units, state_units
        if value is not None:
            data[key] = value
    return plain(data)


def data_hash(data: dict) -> str:
    """SHA-256 of a (validated) plant definition as canonical JSON."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=repr).encode()).hexdigest()


_GENERIC = re.compile(r"[xyu]\[\d+\]")  # python-control's default labels x[0], y[0], u[0]


def _labels(sys, attr: str):
    labels = getattr(sys, attr, None)
    if not labels or all(_GENERIC.fullmatch(str(s)) for s in labels):
        return None
    return [str(s) for s in labels]


def system_matrices(sys, Ts: float | None) -> dict:
    """Return ``A, Bv, C, Ts, continuous`` and non-default names of a python-control or scipy.signal system.

    A continuous system needs ``Ts`` (the sampling time of the zero-order hold); a discrete one has its
    own (``Ts``, if given, must agree).  A feedthrough ``D`` must be zero: the plant model has none.
    """
    module = type(sys).__module__ or ""
    if module.startswith("scipy.signal"):
        ss = sys.to_ss() if hasattr(sys, "to_ss") else sys
        dt = getattr(ss, "dt", None)
        continuous = dt is None
        names = {}
    elif module.startswith("control"):
        ss = sys
        if not hasattr(sys, "A"):
            import control

            ss = control.ss(sys)
        dt = ss.dt
        if dt is None:
            raise PlantError("system: got a python-control system with an unspecified time base (dt=None), "
                             "expected dt = 0 (continuous) or a sampling time")
        continuous = dt == 0 and dt is not True
        names = {"state_names": _labels(ss, "state_labels"), "output_names": _labels(ss, "output_labels")}
    else:
        raise PlantError(f"system: got a {type(sys).__name__}, expected a python-control or scipy.signal "
                         f"state-space system (or use Plant.from_state_space with matrices)")
    D = np.asarray(ss.D, dtype=float)
    if D.size and np.any(D != 0):
        raise PlantError(f"system: got a feedthrough D with max |D| = {np.abs(D).max():g}, expected D = 0 "
                         f"(the plant model y = C x has no direct term)")
    if not continuous and dt is True:  # python-control: discrete, sampling time unspecified
        Ts = 1.0 if Ts is None else Ts
    elif not continuous:
        if Ts is not None and not np.isclose(float(Ts), float(dt), rtol=1e-12, atol=0):
            raise PlantError(f"Ts: got {Ts!r} for a discrete system with sampling time {float(dt)!r}, "
                             f"expected the same or none")
        Ts = float(dt)
    elif Ts is None:
        raise PlantError("Ts: got none for a continuous-time system, expected the sampling time of the "
                         "zero-order hold in seconds")
    out = {"A": np.asarray(ss.A), "Bv": np.asarray(ss.B), "C": np.asarray(ss.C), "Ts": Ts,
           "continuous": continuous}
    out.update({k: v for k, v in names.items() if v is not None})
    return out
