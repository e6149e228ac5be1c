"""Plants: typed, frozen data ``x+ = A x + B_v v``, ``v = B u``, ``y = C x`` with their actuator conditions.

A plant comes from a plant file (``plants/NAME.toml`` shipped with the tool, or a user's file: the format is
``docs/plant-format.md``; finding files is :mod:`doa.plant.files`, reading them :mod:`doa.plant.reader`), or
from Python (:meth:`Plant.from_state_space`, :meth:`Plant.from_control`).  Both paths run one reader, so they
accept the same keys and fail with the same one-line errors.  :func:`resolve_plant` turns whatever a user
passes (a :class:`Plant`, a name, a path) into a plant.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from doa.core.errors import PlantError, unknown_name
from doa.plant.actuators import ActuatorCondition, Fault
from doa.plant.files import available_plants, is_path, read_plant_file
from doa.plant.from_python import data_hash, state_space_data, system_matrices
from doa.plant.reader import read_plant
from doa.plant.realization import cable_effectiveness

__all__ = ["ActuatorCondition", "ControllerDefaults", "Fault", "Plant", "available_plants",
           "cable_effectiveness", "load_plant", "plant_label", "resolve_plant"]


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
    output_units: tuple[str, ...] = ()  # empty: not given (figures then print no unit)
    actuator_units: tuple[str, ...] = ()
    virtual_units: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    disturbances: dict = field(default_factory=dict)  # name -> doa.plant.disturbances.DisturbanceSet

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

    def disturbance(self, name: str):
        """Return the named disturbance set (an unknown name lists the valid ones)."""
        if name not in self.disturbances:
            raise unknown_name(f"disturbance of plant {self.name!r}:", name, self.disturbances)
        return self.disturbances[name]

    def B_at(self, x: np.ndarray) -> np.ndarray:
        """Control effectiveness, shape (d, m), at state ``x`` (eq. 31 for a cable robot)."""
        if self.motors is None:
            return self.B
        return cable_effectiveness(self.motors, x[list(self.position_states)])


    def to_dict(self) -> dict:
        """Return a JSON-friendly view: matrices, names, limits, faults (1-based actuators), hash."""
        d = self.defaults
        return {
            "name": self.name, "description": self.description, "sampling_time": self.Ts, "path": self.path,
            "A": self.A.tolist(), "Bv": self.Bv.tolist(), "C": self.C.tolist(), "B": self.B.tolist(),
            "state_names": list(self.state_names), "output_names": list(self.output_names),
            "actuator_names": list(self.actuator_names), "output_units": list(self.output_units),
            "actuator_units": list(self.actuator_units), "virtual_units": list(self.virtual_units),
            "state_units": list(self.state_units),
            "limits": {"lo": self.limits.lo.tolist(), "hi": self.limits.hi.tolist(),
                       "rate": None if self.limits.rate is None else self.limits.rate.tolist()},
            "faults": {f.name: f.to_dict() for f in self.faults.values()},
            "controller": {"N": d.N, "Q": d.Q.tolist(), "R_v": d.R_v.tolist(), "R_u": d.R_u.tolist(),
                           "W_p": d.W_p.tolist()},
            "content_hash": self.content_hash,
        }

    # ------------------------------------------------------------------------------ from Python

    @classmethod
    def from_state_space(cls, A, Bv, C, B, lo, hi, *, Ts: float, name: str = "custom", description: str = "",
                         faults: dict | None = None, controller: dict | None = None, state_names=None,
                         output_names=None, actuator_names=None, rate=None,
                         continuous: bool = False, output_units=None, actuator_units=None,
                         virtual_units=None, state_units=None, disturbances: dict | None = None) -> "Plant":
        """Build a plant from matrices, validated like a plant file.

        Parameters
        ----------
        A : array_like, shape (n, n)
        Bv : array_like, shape (n, d)
        C : array_like, shape (k, n)
        B : array_like, shape (d, m)
            Control effectiveness ``v = B u``.
        lo, hi : array_like, shape (m,), or scalars (the same limit for every actuator)
            Nominal position limits.
        Ts : float
            Sampling time in seconds; with ``continuous=True`` (``A``, ``Bv`` of ``dx/dt``) the step of the
            zero-order hold.
        name, description : str
        faults : dict, optional
            ``{fault name: {plant-file fault keys}}``, e.g. ``{"stuck": {"stuck": [{"actuator": 2,
            "position": 0.5}]}, "weak": {"effectiveness": [0.5] * m}}``; default one fault ``none``.
        controller : dict, optional
            Plant-file ``[controller]`` keys (``N``, ``Q``, ``R_v``, ``R_u``, ``W_p``).
        state_names, output_names, actuator_names : sequences of str, optional
            The plant file's ``model.state_names``, ``output_names`` and ``actuator_names``.
        rate : array_like, shape (m,), optional
            Rate limits per second.
        output_units, actuator_units, virtual_units, state_units : sequences of str, optional
            The plant file's keys of the same names (``"rad"``, ``"rad/s"`` and ``"rad/s^2"`` are drawn in
            degrees); figures and simulation files carry them.
        disturbances : dict, optional
            ``{name: {"lo": q bounds, "hi": q bounds, "E": n×q (default I), "description": str}}``: bounded
            additive disturbance sets ``x+ = A x + B_v v + E w`` (plant-file ``[disturbances.NAME]``).

        Returns
        -------
        Plant
            ``content_hash`` is the SHA-256 of the definition (same matrices, same hash); ``path`` is empty.
        """
        data = state_space_data(A, Bv, C, B, lo, hi, Ts=Ts, name=name, description=description, faults=faults,
                                controller=controller, state_names=state_names, output_names=output_names,
                                actuator_names=actuator_names, rate=rate, continuous=continuous,
                                units={"output_units": output_units, "actuator_units": actuator_units,
                                       "virtual_units": virtual_units, "state_units": state_units})
        if disturbances is not None:
            from doa.plant.from_python import plain

            data["disturbances"] = plain(disturbances)
        return _from_data(data, f"plant {name!r}", None, "")

    @classmethod
    def from_control(cls, sys, B, lo, hi, *, Ts: float | None = None, name: str = "custom",
                     **kwargs) -> "Plant":
        """Build a plant from a python-control or scipy.signal state-space system (inputs: virtual controls).

        A discrete system keeps its sampling time; a continuous one is discretised with a zero-order hold at
        ``Ts``.  The system's non-default state and output labels become the plant's names.  Other keywords
        are those of :meth:`from_state_space`.
        """
        m = system_matrices(sys, Ts)
        for key in ("state_names", "output_names"):
            if key in m and kwargs.get(key) is None:
                kwargs[key] = m[key]
        return cls.from_state_space(m["A"], m["Bv"], m["C"], B, lo, hi, Ts=m["Ts"], name=name,
                                    continuous=m["continuous"], **kwargs)


def _from_data(data: dict, where: str, digest: str | None, path: str) -> Plant:
    """Run a plant definition through the reader; ``digest`` defaults to the hash of the definition."""
    fields = read_plant(data, where)
    defaults = ControllerDefaults(**fields.pop("controller"))
    return Plant(**fields, defaults=defaults, content_hash=digest or data_hash(data), path=path)


def load_plant(name_or_path: str | os.PathLike) -> Plant:
    """Load and validate a plant by name (on the plant search path, :mod:`doa.plant.files`) or by path.

    A :class:`Plant` passes through unchanged (callers may hold either); see :func:`resolve_plant`.
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        return resolve_plant(name_or_path)
    data, where, digest = read_plant_file(name_or_path)
    return _from_data(data, where, digest, where)


def resolve_plant(obj) -> Plant:
    """Return a :class:`Plant` for a plant, a plant name or a path to a plant file."""
    if isinstance(obj, Plant):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return load_plant(obj)
    raise PlantError(f"plant: got a {type(obj).__name__}, expected a Plant, a plant name or a path to a "
                     f"plant file (a python-control or scipy system: use Plant.from_control)")


def plant_label(obj) -> str:
    """Return the name used in default file names: the ``name`` field, also for a plant given by path."""
    if isinstance(obj, Plant):
        return obj.name
    if isinstance(obj, (str, os.PathLike)) and is_path(obj):
        return load_plant(obj).name
    if isinstance(obj, str):
        return obj
    return resolve_plant(obj).name


def plant_file_path(obj) -> Path | None:
    """Return the file a plant reference points to, if any (``None`` for a plant built in Python)."""
    p = resolve_plant(obj)
    return Path(p.path) if p.path else None
