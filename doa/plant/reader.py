"""Reading a plant definition: validated data in, the fields of a :class:`doa.plant.model.Plant` out.

The input is the dictionary of a plant file (``tomllib``) or the one
:meth:`doa.plant.model.Plant.from_state_space` builds, so plants from files and from Python pass the same
checks and fail with the same one-line errors.

Model kinds and effectiveness kinds are registries: a new kind is one function decorated with
:func:`model_kind` (or :func:`effectiveness_kind`), declaring the keys of its table beside the code that reads
them::

    @model_kind("discrete_state_space", "x+ = A x + Bv v, y = C x given directly",
                A="n×n", Bv="n×d", C="k×n", state_names="n names")
    def _discrete(rd, model, Ts): ...
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from doa.core.errors import PlantError
from doa.plant.actuators import ActuatorCondition
from doa.plant.disturbances import DisturbanceSet
from doa.plant.keys import (
    CONTROLLER_KEYS,
    DISTURBANCE_KEYS,
    FAULT_KEYS,
    LIMITS_KEYS,
    MAX_DELAY,
    MAX_HORIZON,
    MAX_STATES,
    NAME_RE,
    STUCK_KEYS,
    TOP_KEYS,
    FieldReader,
    check_keys,
)
from doa.plant.realization import cable_effectiveness, transfer_matrix_ss, zoh


class Model(NamedTuple):
    """What a model builder returns: discrete-time ``A`` (n, n), ``Bv`` (n, d), ``C`` (k, n), names, notes."""

    A: np.ndarray
    Bv: np.ndarray
    C: np.ndarray
    state_names: tuple[str, ...]
    notes: dict


@dataclass(frozen=True)
class Kind:
    """A registered model or effectiveness kind: its builder, a one-line summary and the keys of its table."""

    name: str
    build: Callable
    summary: str
    keys: dict[str, str]


MODEL_KINDS: dict[str, Kind] = {}
EFFECTIVENESS_KINDS: dict[str, Kind] = {}


def _registrar(registry: dict[str, Kind], kind: str, summary: str, keys: dict[str, str]):
    def deco(fn):
        registry[kind] = Kind(kind, fn, summary, {"kind": f"`\"{kind}\"`", **keys})
        return fn

    return deco


def model_kind(kind: str, summary: str, **keys: str):
    """Register ``fn(rd, model_table, Ts) -> Model`` as the builder of ``[model] kind = "<kind>"``."""
    return _registrar(MODEL_KINDS, kind, summary, keys)


def effectiveness_kind(kind: str, summary: str, **keys: str):
    """Register ``fn(rd, table, d) -> (B, motors, position_states)`` for ``[effectiveness] kind``."""
    return _registrar(EFFECTIVENESS_KINDS, kind, summary, keys)


# ------------------------------------------------------------------------------------------ models


def _square_system(rd: FieldReader, model: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A = rd.matrix(rd.get(model, "A", "model."), "model.A")
    if A.shape[0] != A.shape[1]:
        rd.fail("model.A", f"shape {A.shape}", "a square matrix")
    n = A.shape[0]
    Bv = rd.matrix(rd.get(model, "Bv", "model."), "model.Bv")
    if Bv.shape[0] != n:
        rd.fail("model.Bv", f"shape {Bv.shape}", f"{n} rows (as A)")
    C = rd.matrix(rd.get(model, "C", "model."), "model.C")
    if C.shape[1] != n:
        rd.fail("model.C", f"shape {C.shape}", f"{n} columns (as A)")
    return A, Bv, C


def _state_names(rd: FieldReader, model: dict, n: int) -> tuple[str, ...]:
    if "state_names" not in model:
        return tuple(f"x{i}" for i in range(n))
    return rd.names(model["state_names"], "model.state_names", n)


@model_kind("transfer_matrix",
            "elements `gain z^-delay / (z - pole)`, realised minimally (one delay line per input)",
            gain="k×d element gains (a zero gain: no element)", pole="k×d element poles",
            delay=f"k×d input delays, integers in 0..{MAX_DELAY} samples")
def _transfer_matrix(rd: FieldReader, model: dict, Ts: float) -> Model:
    g = rd.matrix(rd.get(model, "gain", "model."), "model.gain")
    pole = rd.matrix(rd.get(model, "pole", "model."), "model.pole", g.shape)
    delay = rd.matrix(rd.get(model, "delay", "model."), "model.delay", g.shape)
    if np.any(delay < 0) or np.any(delay != np.round(delay)) or np.any(delay > MAX_DELAY):
        rd.fail("model.delay", delay.tolist(), f"integers in 0..{MAX_DELAY}")
    n_states = int(np.count_nonzero(g)) + int(np.sum(np.max(np.where(g != 0, delay, 0), axis=0)))
    if n_states > MAX_STATES:
        rd.fail("model.delay", f"{n_states} states", f"a realization of at most {MAX_STATES} states")
    ss = transfer_matrix_ss(g, pole, delay.astype(int))
    return Model(ss.A, ss.B, ss.C, ss.state_names, {})


@model_kind("discrete_state_space", "`x+ = A x + Bv v`, `y = C x` at the sampling time",
            A="n×n state matrix", Bv="n×d input matrix of the virtual controls", C="k×n output matrix",
            state_names="n state names (default `x0 … x{n-1}`)")
def _discrete(rd: FieldReader, model: dict, Ts: float) -> Model:
    A, Bv, C = _square_system(rd, model)
    return Model(A, Bv, C, _state_names(rd, model, A.shape[0]), {})


@model_kind("continuous_state_space",
            "`dx/dt = A x + Bv v`, `y = C x`, discretised with a zero-order hold at Ts",
            A="n×n state matrix (continuous time)", Bv="n×d input matrix (continuous time)",
            C="k×n output matrix", state_names="n state names (default `x0 … x{n-1}`)")
def _continuous(rd: FieldReader, model: dict, Ts: float) -> Model:
    A, Bv, C = _square_system(rd, model)
    names = _state_names(rd, model, A.shape[0])
    Ad, Bd = zoh(A, Bv, Ts)
    return Model(Ad, Bd, C, names, {})


@model_kind("double_integrator",
            "planar point mass `M X'' = v` (states x, y, xdot, ydot; outputs x, y), ZOH at Ts",
            mass="mass M in kg (> 0)")
def _double_integrator(rd: FieldReader, model: dict, Ts: float) -> Model:
    mass = rd.number(rd.get(model, "mass", "model."), "model.mass", "a positive mass (kg)", 0.0, lo_open=True)
    Ac = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    Bc = np.vstack([np.zeros((2, 2)), np.eye(2) / mass])
    A, Bv = zoh(Ac, Bc, Ts)
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    return Model(A, Bv, C, ("x", "y", "xdot", "ydot"), {"mass": mass})


# ----------------------------------------------------------------------------------- effectiveness


@effectiveness_kind("constant", "a constant d×m matrix", B="d×m effectiveness matrix of rank d")
def _constant(rd: FieldReader, eff: dict, d: int):
    B = rd.matrix(rd.get(eff, "B", "effectiveness."), "effectiveness.B")
    if B.shape[0] != d:
        rd.fail("effectiveness.B", f"shape {B.shape}", f"{d} rows (the virtual controls of the model)")
    return B, None, ()


@effectiveness_kind("cable",
                    "planar cable robot: column i is the unit vector from the position to motor i (eq. 31)",
                    motors="m×2 motor positions",
                    position_states="the 2 state indices (0-based) of the position (default [0, 1])",
                    operating_point="position of the nominal B (default [0, 0])")
def _cable(rd: FieldReader, eff: dict, d: int):
    motors = rd.matrix(rd.get(eff, "motors", "effectiveness."), "effectiveness.motors")
    if motors.shape[1] != 2 or d != 2:
        rd.fail("effectiveness.motors", f"shape {motors.shape} for {d} virtual controls",
                "shape (m, 2) and a model with 2 virtual controls")
    pos = rd.get(eff, "position_states", "effectiveness.", [0, 1])
    if not isinstance(pos, (list, tuple)) or len(pos) != 2:
        rd.fail("effectiveness.position_states", pos, "two state indices")
    at = rd.matrix(rd.get(eff, "operating_point", "effectiveness.", [0.0, 0.0]),
                   "effectiveness.operating_point", (2,), ndim=1)
    if np.min(np.linalg.norm(motors - at, axis=1)) == 0:
        rd.fail("effectiveness.operating_point", at.tolist(), "a point distinct from every motor")
    return cable_effectiveness(motors, at), motors, tuple(pos)


def _kind_of(rd: FieldReader, table: dict, prefix: str, registry: dict[str, Kind], default=...) -> Kind:
    kind = rd.get(table, "kind", prefix, default)
    if not isinstance(kind, str) or kind not in registry:
        rd.fail(prefix + "kind", kind, f"one of {', '.join(registry)}")
    return registry[kind]


# ------------------------------------------------------------------------------------------- plant


def read_plant(data: dict, where: str) -> dict:
    """Validate a plant definition; return the keyword fields of :class:`doa.plant.model.Plant`.

    ``controller`` is returned as a dict of the :class:`doa.plant.model.ControllerDefaults` fields;
    ``content_hash`` and ``path`` are the caller's.  Every error is a :class:`PlantError` naming ``where``.
    """
    rd = FieldReader(where)
    if not isinstance(data, dict):
        rd.fail("(plant)", data, "a table of plant fields")
    check_keys(data, TOP_KEYS, where, "", "the top level")
    name = rd.string(rd.get(data, "name", ""), "name", NAME_RE)
    Ts = rd.number(rd.get(data, "sampling_time", ""), "sampling_time", "a positive number of seconds", 0.0,
                   lo_open=True)
    model_t = rd.table(data, "model", "")
    mk = _kind_of(rd, model_t, "model.", MODEL_KINDS)
    check_keys(model_t, mk.keys, where, "model.", f"[model] of kind {mk.name}")
    model: Model = mk.build(rd, model_t, Ts)
    n, d = model.Bv.shape
    k = model.C.shape[0]
    eff_t = rd.table(data, "effectiveness", "")
    ek = _kind_of(rd, eff_t, "effectiveness.", EFFECTIVENESS_KINDS, "constant")
    check_keys(eff_t, ek.keys, where, "effectiveness.", f"[effectiveness] of kind {ek.name}")
    B, motors, pos_states = ek.build(rd, eff_t, d)
    for i in pos_states:
        rd.integer(i, "effectiveness.position_states", 0, n - 1, "a state index")
    m = B.shape[1]
    if np.linalg.matrix_rank(B) < d:
        rd.fail("effectiveness.B", B.tolist(), f"rank {d} (the virtual-control dimension)")
    nominal, faults = _read_conditions(rd, data, B, d)
    return {
        "name": name, "description": rd.string(data.get("description", ""), "description"), "Ts": Ts,
        "A": model.A, "Bv": model.Bv, "C": model.C, "B": B, "state_names": tuple(model.state_names),
        "output_names": rd.names(data["output_names"], "output_names", k) if "output_names" in data
        else tuple(f"y{i + 1}" for i in range(k)),
        "actuator_names": rd.names(data["actuator_names"], "actuator_names", m) if "actuator_names" in data
        else tuple(f"u{i + 1}" for i in range(m)),
        **{key: rd.units(data[key], key, size) for key, size in
           (("output_units", k), ("actuator_units", m), ("virtual_units", d), ("state_units", n))
           if key in data},
        "limits": nominal, "faults": faults, "controller": _read_controller(rd, data, k, d, m),
        "motors": motors, "position_states": pos_states, "notes": model.notes,
        **({"disturbances": _read_disturbances(rd, data, model.Bv)} if "disturbances" in data else {}),
    }


def _read_disturbances(rd: FieldReader, data: dict, Bv: np.ndarray) -> dict[str, DisturbanceSet]:
    """``[disturbances.NAME]`` tables: ``lo``, ``hi`` (q), ``E`` (n×q, default I; ``"Bv"``), ``description``.

    ``E = "Bv"`` is a disturbance on the virtual controls (``q = d``): ``x+ = A x + B_v (v + w)``, what a
    plant given as a transfer matrix (whose states the file does not name) can say.
    """
    n = Bv.shape[0]
    table = rd.table(data, "disturbances", "")
    out = {}
    for name, dt in table.items():
        rd.string(name, "disturbances", NAME_RE)
        prefix = f"disturbances.{name}."
        if not isinstance(dt, dict):
            rd.fail(prefix[:-1], dt, "a table")
        check_keys(dt, DISTURBANCE_KEYS, rd.where, prefix, f"[disturbances.{name}]")
        if dt.get("E") == "Bv":
            E = Bv.copy()
        elif isinstance(dt.get("E"), str):
            rd.fail(prefix + "E", dt["E"], 'an n×q matrix or "Bv" (a disturbance on the virtual controls)')
        else:
            E = np.eye(n) if "E" not in dt else rd.matrix(dt["E"], prefix + "E")
        if E.ndim != 2 or E.shape[0] != n or E.shape[1] < 1:
            rd.fail(prefix + "E", list(E.shape), f"a matrix of {n} rows (one per state) and q columns")
        q = E.shape[1]
        for key in ("lo", "hi"):
            if key not in dt:
                rd.fail(prefix + key, None, f"{q} bounds of w")
        lo = rd.matrix(dt["lo"], prefix + "lo", (q,), ndim=1)
        hi = rd.matrix(dt["hi"], prefix + "hi", (q,), ndim=1)
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            rd.fail(prefix + "lo", float(lo[i]), f"lo <= hi for disturbance input {i + 1} (hi = {hi[i]:g})")
        desc = rd.string(dt.get("description", ""), prefix + "description")
        out[name] = DisturbanceSet(name, E, lo, hi, desc)
    return out


def _read_conditions(rd: FieldReader, data: dict, B: np.ndarray, d: int):
    m = B.shape[1]
    lim = rd.table(data, "limits", "")
    check_keys(lim, LIMITS_KEYS, rd.where, "limits.", "[limits]")
    lo = rd.vector(lim, "lo", "limits.", m)
    hi = rd.vector(lim, "hi", "limits.", m)
    if lo is None or hi is None:
        raise PlantError(f"{rd.where}: missing required field 'limits.lo' / 'limits.hi'")
    rate = rd.vector(lim, "rate", "limits.", m)
    nominal = _read_fault(rd, "nominal", {}, (lo, hi, rate), B, d)
    table = rd.table(data, "faults", "", {"none": {}})
    if not table:
        rd.fail("faults", table, "at least one fault table, e.g. [faults.none]")
    faults = {}
    for fname, ft in table.items():
        rd.string(fname, "faults", NAME_RE)
        faults[fname] = _read_fault(rd, fname, ft, (lo, hi, rate), B, d)
    return nominal, faults


def _read_stuck(rd: FieldReader, entries, prefix: str, m: int) -> tuple[tuple[int, float], ...]:
    if not isinstance(entries, (list, tuple)):
        rd.fail(prefix + "stuck", entries, "a list of {actuator = i, position = p}")
    stuck: list[tuple[int, float]] = []
    for entry in entries:
        if not isinstance(entry, dict):
            rd.fail(prefix + "stuck", entry, "{actuator = i (1-based), position = p (or position_deg)}")
        check_keys(entry, STUCK_KEYS, rd.where, prefix + "stuck.", "a stuck entry")
        if "actuator" not in entry or not {"position", "position_deg"} & set(entry):
            rd.fail(prefix + "stuck", entry, "{actuator = i (1-based), position = p (or position_deg)}")
        if "position" in entry and "position_deg" in entry:
            rd.fail(prefix + "stuck", entry, "one of position, position_deg")
        idx = rd.integer(entry["actuator"], prefix + "stuck.actuator", 1, m, "an actuator index")
        if any(i == idx - 1 for i, _ in stuck):
            rd.fail(prefix + "stuck.actuator", idx, "each actuator stuck at most once")
        key = "position" if "position" in entry else "position_deg"
        pos = rd.number(entry[key], prefix + "stuck." + key, "a finite position")
        stuck.append((idx - 1, float(np.deg2rad(pos)) if key == "position_deg" else pos))
    return tuple(stuck)


def _read_fault(rd: FieldReader, fname: str, ft, nominal, B: np.ndarray, d: int) -> ActuatorCondition:
    prefix = f"faults.{fname}."
    m = B.shape[1]
    if not isinstance(ft, dict):
        rd.fail(prefix[:-1], ft, "a table")
    check_keys(ft, FAULT_KEYS, rd.where, prefix, f"[faults.{fname}]")
    lo, hi, rate = nominal
    flo = rd.vector(ft, "lo", prefix, m, lo)
    fhi = rd.vector(ft, "hi", prefix, m, hi)
    frate = rd.vector(ft, "rate", prefix, m, rate)
    bad = np.flatnonzero(flo > fhi)
    if bad.size:
        i = int(bad[0])
        rd.fail(prefix + "lo", float(flo[i]), f"lo <= hi for actuator {i + 1} (hi = {fhi[i]:g})")
    if frate is not None and np.any(frate <= 0):
        rd.fail(prefix + "rate", frate.tolist(), "positive rate limits")
    stuck = _read_stuck(rd, ft.get("stuck", []), prefix, m)
    gains = None
    if "effectiveness" in ft:
        gains = rd.matrix(ft["effectiveness"], prefix + "effectiveness", (m,), ndim=1)
        if np.any(gains < 0) or np.any(gains > 1):
            rd.fail(prefix + "effectiveness", gains.tolist(), f"{m} gains in [0, 1]")
    fault = ActuatorCondition(name=fname, lo=flo, hi=fhi, rate=frate, stuck=stuck, effectiveness=gains,
                              description=rd.string(ft.get("description", ""), prefix + "description"))
    healthy = fault.healthy
    rank = np.linalg.matrix_rank(fault.B_eff(B)[:, healthy])
    if rank < d:
        if fault.lost_mask.any():
            rd.fail(prefix + "effectiveness", fault.gains.tolist(),
                    f"stuck or lost (k = 0) actuators leaving at least {d} independent healthy actuators "
                    f"(rank of the healthy effective columns is {rank})")
        rd.fail(prefix + "stuck", [i + 1 for i, _ in stuck],
                f"stuck actuators leaving at least {d} independent healthy actuators "
                f"(rank of the healthy columns is {rank})")
    return fault


def _read_controller(rd: FieldReader, data: dict, k: int, d: int, m: int) -> dict:
    ctl = rd.table(data, "controller", "", {})
    check_keys(ctl, CONTROLLER_KEYS, rd.where, "controller.", "[controller]")
    N = ctl.get("N", 10)
    if not isinstance(N, int) or isinstance(N, bool) or N < 1:
        rd.fail("controller.N", N, "a positive integer horizon")
    if N > MAX_HORIZON:
        rd.fail("controller.N", N, f"a horizon of at most {MAX_HORIZON} samples")
    return {"N": N, "Q": rd.weight(ctl.get("Q", 1.0), "controller.Q", k),
            "R_v": rd.weight(ctl.get("R_v", 1.0), "controller.R_v", d),
            "R_u": rd.weight(ctl.get("R_u", 1.0), "controller.R_u", m),
            "W_p": rd.weight(ctl.get("W_p", 1.0), "controller.W_p", m)}


def key_tables() -> dict[str, dict[str, str]]:
    """Every table of a plant definition and its valid keys with their meaning (``docs/plant-format.md``)."""
    tables = {"Top level": TOP_KEYS}
    tables.update({f'[model] kind = "{k.name}"': k.keys for k in MODEL_KINDS.values()})
    tables.update({f'[effectiveness] kind = "{k.name}"': k.keys for k in EFFECTIVENESS_KINDS.values()})
    tables.update({"[limits]": LIMITS_KEYS, "[faults.NAME]": FAULT_KEYS, "Stuck entries": STUCK_KEYS,
                   "[controller]": CONTROLLER_KEYS, "[disturbances.NAME]": DISTURBANCE_KEYS})
    return tables
