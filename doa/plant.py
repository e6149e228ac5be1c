"""Plants: typed, frozen data loaded once from ``plants/*.toml`` and validated at load.

A plant file is data (read with :mod:`tomllib`, never executed).  Layout::

    name, description, sampling_time, output_names, actuator_names
    [model]          kind = "transfer_matrix" | "continuous_state_space" | "discrete_state_space"
                     | "double_integrator"
    [effectiveness]  kind = "constant" (B) | "cable" (motor positions, position-dependent B(X), eq. 31)
    [limits]         lo, hi (or lo_deg, hi_deg), optional rate (or rate_deg), per second
    [faults.NAME]    description, optional lo/hi/rate overrides, stuck = [{actuator = i (1-based), position}]
    [controller]     N, Q, R_v, R_u, W_p (a scalar means that multiple of the identity)

Every error names the file, the field, the value received and what was expected.
"""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .actuators import ActuatorCondition, Fault
from .errors import PlantError, unknown_name
from .realization import transfer_matrix_ss, zoh


@dataclass(frozen=True, eq=False)
class ControllerDefaults:
    """MPC defaults of a plant: horizon and weights (shapes in brackets).

    Q [k, k] weights outputs, R_v [d, d] the virtual control (FCA-MPC), R_u [m, m] the actuators
    (standard MPC), W_p [m, m] the pseudo-inverse allocator.
    """

    N: int
    Q: np.ndarray
    R_v: np.ndarray
    R_u: np.ndarray
    W_p: np.ndarray


@dataclass(frozen=True, eq=False)
class Plant:
    """A linear plant ``x+ = A x + B_v v``, ``v = B u``, ``y = C x`` with its actuators.

    Attributes
    ----------
    A : ndarray, shape (n, n)
        Discrete-time state matrix (sampling time ``Ts`` seconds).
    Bv : ndarray, shape (n, d)
    C : ndarray, shape (k, n)
    B : ndarray, shape (d, m)
        Control effectiveness at the nominal operating point.
    motors : ndarray, shape (m, 2) or None
        Motor positions when the effectiveness is position dependent (cable robot, eq. 31).
    """

    name: str
    description: str
    Ts: float
    A: np.ndarray
    Bv: np.ndarray
    C: np.ndarray
    B: np.ndarray
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    limits: Fault
    faults: dict[str, Fault]
    defaults: ControllerDefaults
    motors: np.ndarray | None = None
    position_states: tuple[int, ...] = ()
    content_hash: str = ""
    path: str = ""
    notes: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def d(self) -> int:
        """Number of virtual controls."""
        return self.Bv.shape[1]

    @property
    def m(self) -> int:
        """Number of actuators."""
        return self.B.shape[1]

    @property
    def k(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]

    def fault(self, name: str) -> Fault:
        """Return the named fault scenario (an unknown name lists the valid ones)."""
        if name not in self.faults:
            raise unknown_name(f"fault of plant {self.name!r}:", name, self.faults)
        return self.faults[name]

    def B_at(self, x: np.ndarray) -> np.ndarray:
        """Control effectiveness, shape (d, m), at state ``x`` (eq. 31 for a cable robot)."""
        if self.motors is None:
            return self.B
        return cable_effectiveness(self.motors, x[list(self.position_states)])


def cable_effectiveness(motors: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Columns ``(p_i - X) / |p_i - X|`` of the planar robot's effectiveness (paper eq. 31), shape (2, m)."""
    diff = motors - position[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):  # on a motor: NaN columns, caught by the caller
        return (diff / np.linalg.norm(diff, axis=1, keepdims=True)).T


# --------------------------------------------------------------------------------------------- loading


def plants_dir() -> Path:
    """Folder searched for plant names: ``$DOA_PLANTS`` or the repository's ``plants/``."""
    env = os.environ.get("DOA_PLANTS")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "plants"


def available_plants() -> list[str]:
    """Names of the plant files in :func:`plants_dir`."""
    return sorted(p.stem for p in plants_dir().glob("*.toml"))


def load_plant(name_or_path: str | os.PathLike) -> Plant:
    """Load and validate a plant by name (``plants/NAME.toml``) or by path."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = plants_dir() / f"{name_or_path}.toml"
        if not p.is_file():
            raise unknown_name("plant", str(name_or_path), available_plants())
    if not p.is_file():
        raise PlantError(f"{p}: plant file not found")
    raw = p.read_bytes()
    try:
        data = tomllib.loads(raw.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PlantError(f"{p}: malformed TOML: {exc}") from None
    return _build(data, str(p), hashlib.sha256(raw).hexdigest())


class _Reader:
    """Field access with errors naming the file and field."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, fieldname: str, got, expected: str):
        raise PlantError(f"{self.where}: field '{fieldname}': got {got!r}, expected {expected}")

    def get(self, table: dict, key: str, prefix: str, default=...):
        if key not in table:
            if default is ...:
                raise PlantError(f"{self.where}: missing required field '{prefix}{key}'")
            return default
        return table[key]

    def matrix(self, value, fieldname: str, shape=None, ndim=2) -> np.ndarray:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(fieldname, value, "a numeric matrix with rows of equal length" if ndim == 2
                      else "a numeric vector")
        if arr.ndim != ndim:
            self.fail(fieldname, value, f"a {ndim}-D array")
        if shape is not None and arr.shape != tuple(shape):
            self.fail(fieldname, f"shape {arr.shape}", f"shape {tuple(shape)}")
        if not np.all(np.isfinite(arr)):
            self.fail(fieldname, value, "finite numbers")
        return arr

    def weight(self, value, fieldname: str, size: int) -> np.ndarray:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not (math.isfinite(value) and value > 0):
                self.fail(fieldname, value, "a positive finite scalar or a matrix")
            return float(value) * np.eye(size)
        W = self.matrix(value, fieldname, (size, size))
        if not np.allclose(W, W.T) or np.linalg.eigvalsh((W + W.T) / 2).min() <= 0:
            self.fail(fieldname, value, "a symmetric positive definite matrix")
        return W


def _vector(rd: _Reader, table: dict, key: str, prefix: str, m: int, default=None):
    """Read ``key`` or ``key_deg`` (converted to radians) as a length-m vector."""
    if key in table:
        return rd.matrix(table[key], prefix + key, (m,), ndim=1)
    if key + "_deg" in table:
        return np.deg2rad(rd.matrix(table[key + "_deg"], prefix + key + "_deg", (m,), ndim=1))
    return default


def _build(data: dict, where: str, digest: str) -> Plant:
    rd = _Reader(where)
    name = str(rd.get(data, "name", ""))
    Ts = rd.get(data, "sampling_time", "")
    if not isinstance(Ts, (int, float)) or isinstance(Ts, bool) or not (math.isfinite(Ts) and Ts > 0):
        rd.fail("sampling_time", Ts, "a positive number of seconds")
    model = rd.get(data, "model", "")
    kind = rd.get(model, "kind", "model.")
    notes: dict = {}
    if kind == "transfer_matrix":
        g = rd.matrix(rd.get(model, "gain", "model."), "model.gain")
        pole = rd.matrix(rd.get(model, "pole", "model."), "model.pole", g.shape)
        delay = rd.matrix(rd.get(model, "delay", "model."), "model.delay", g.shape)
        if np.any(delay < 0) or np.any(delay != np.round(delay)):
            rd.fail("model.delay", model["delay"], "non-negative integers")
        ss = transfer_matrix_ss(g, pole, delay.astype(int))
        A, Bv, C, states = ss.A, ss.B, ss.C, ss.state_names
    elif kind in ("continuous_state_space", "discrete_state_space"):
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
        if kind == "continuous_state_space":
            A, Bv = zoh(A, Bv, float(Ts))
        states = tuple(rd.get(model, "state_names", "model.", [f"x{i}" for i in range(n)]))
    elif kind == "double_integrator":
        mass = rd.get(model, "mass", "model.")
        if not isinstance(mass, (int, float)) or not mass > 0:
            rd.fail("model.mass", mass, "a positive mass (kg)")
        Ac = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
        Bc = np.vstack([np.zeros((2, 2)), np.eye(2) / float(mass)])
        A, Bv = zoh(Ac, Bc, float(Ts))
        C = np.hstack([np.eye(2), np.zeros((2, 2))])
        states = ("x", "y", "xdot", "ydot")
        notes["mass"] = float(mass)
    else:
        rd.fail("model.kind", kind,
                "one of transfer_matrix, continuous_state_space, discrete_state_space, double_integrator")
    n, d = Bv.shape
    if len(states) != n:
        rd.fail("model.state_names", states, f"{n} names")

    eff = rd.get(data, "effectiveness", "")
    ekind = rd.get(eff, "kind", "effectiveness.", "constant")
    motors = None
    pos_states: tuple[int, ...] = ()
    if ekind == "constant":
        B = rd.matrix(rd.get(eff, "B", "effectiveness."), "effectiveness.B")
        if B.shape[0] != d:
            rd.fail("effectiveness.B", f"shape {B.shape}", f"{d} rows (the virtual controls of the model)")
    elif ekind == "cable":
        motors = rd.matrix(rd.get(eff, "motors", "effectiveness."), "effectiveness.motors")
        if motors.ndim != 2 or motors.shape[1] != 2:
            rd.fail("effectiveness.motors", f"shape {motors.shape}", "shape (m, 2)")
        pos_states = tuple(int(i) for i in rd.get(eff, "position_states", "effectiveness.", [0, 1]))
        at = rd.matrix(rd.get(eff, "operating_point", "effectiveness.", [0.0, 0.0]),
                       "effectiveness.operating_point", (2,), ndim=1)
        if np.min(np.linalg.norm(motors - at, axis=1)) == 0:
            rd.fail("effectiveness.operating_point", at.tolist(), "a point distinct from every motor")
        B = cable_effectiveness(motors, at)
    else:
        rd.fail("effectiveness.kind", ekind, "one of constant, cable")
    m = B.shape[1]
    if np.linalg.matrix_rank(B) < d:
        rd.fail("effectiveness.B", B.tolist(), f"rank {d} (the virtual-control dimension)")

    lim = rd.get(data, "limits", "")
    lo = _vector(rd, lim, "lo", "limits.", m)
    hi = _vector(rd, lim, "hi", "limits.", m)
    if lo is None or hi is None:
        raise PlantError(f"{where}: missing required field 'limits.lo' / 'limits.hi'")
    rate = _vector(rd, lim, "rate", "limits.", m)
    nominal = _fault(rd, "nominal", {}, lo, hi, rate, m, d, B)
    faults = {fname: _fault(rd, fname, ft, lo, hi, rate, m, d, B)
              for fname, ft in rd.get(data, "faults", "", {"none": {}}).items()}

    ctl = rd.get(data, "controller", "", {})
    N = ctl.get("N", 10)
    if not isinstance(N, int) or isinstance(N, bool) or N < 1:
        rd.fail("controller.N", N, "a positive integer horizon")
    k = C.shape[0]
    defaults = ControllerDefaults(
        N=N,
        Q=rd.weight(ctl.get("Q", 1.0), "controller.Q", k),
        R_v=rd.weight(ctl.get("R_v", 1.0), "controller.R_v", d),
        R_u=rd.weight(ctl.get("R_u", 1.0), "controller.R_u", m),
        W_p=rd.weight(ctl.get("W_p", 1.0), "controller.W_p", m),
    )
    outputs = tuple(data.get("output_names", [f"y{i + 1}" for i in range(k)]))
    actuators = tuple(data.get("actuator_names", [f"u{i + 1}" for i in range(m)]))
    if len(outputs) != k:
        rd.fail("output_names", list(outputs), f"{k} names")
    if len(actuators) != m:
        rd.fail("actuator_names", list(actuators), f"{m} names")
    return Plant(name=name, description=str(data.get("description", "")), Ts=float(Ts), A=A, Bv=Bv, C=C,
                 B=B, state_names=tuple(states), output_names=outputs, actuator_names=actuators,
                 limits=nominal, faults=faults, defaults=defaults, motors=motors, position_states=pos_states,
                 content_hash=digest, path=where, notes=notes)


def _fault(rd: _Reader, fname: str, ft: dict, lo, hi, rate, m: int, d: int, B) -> Fault:
    prefix = f"faults.{fname}."
    if not isinstance(ft, dict):
        rd.fail(prefix[:-1], ft, "a table")
    flo = _vector(rd, ft, "lo", prefix, m, lo)
    fhi = _vector(rd, ft, "hi", prefix, m, hi)
    frate = _vector(rd, ft, "rate", prefix, m, rate)
    bad = np.flatnonzero(flo > fhi)
    if bad.size:
        i = int(bad[0])
        rd.fail(prefix + "lo", float(flo[i]), f"lo <= hi for actuator {i + 1} (hi = {fhi[i]:g})")
    if frate is not None and np.any(frate <= 0):
        rd.fail(prefix + "rate", frate.tolist(), "positive rate limits")
    stuck = []
    for entry in ft.get("stuck", []):
        if not isinstance(entry, dict) or "actuator" not in entry or not {"position", "position_deg"} & set(entry):
            rd.fail(prefix + "stuck", entry, "{actuator = i (1-based), position = p (or position_deg)}")
        idx = entry["actuator"]
        if not isinstance(idx, int) or isinstance(idx, bool) or not 1 <= idx <= m:
            rd.fail(prefix + "stuck.actuator", idx, f"an actuator index in 1..{m}")
        pos = entry.get("position", None)
        if pos is None and "position_deg" in entry:
            pos = math.radians(entry["position_deg"]) if isinstance(entry["position_deg"], (int, float)) else None
        if isinstance(pos, bool) or not isinstance(pos, (int, float)) or not math.isfinite(pos):
            rd.fail(prefix + "stuck.position", pos, "a finite position")
        stuck.append((idx - 1, float(pos)))
    fault = ActuatorCondition(name=fname, lo=flo, hi=fhi, rate=frate, stuck=tuple(stuck),
                              description=str(ft.get("description", "")))
    healthy = fault.healthy
    if np.linalg.matrix_rank(B[:, healthy]) < d:
        rd.fail(prefix + "stuck", [i + 1 for i, _ in stuck],
                f"stuck actuators leaving at least {d} independent healthy actuators "
                f"(rank of the healthy columns is {np.linalg.matrix_rank(B[:, healthy])})")
    return fault
