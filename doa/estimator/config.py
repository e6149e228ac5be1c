"""What an estimate computes: :class:`EstimateConfig` (as given) and :class:`ResolvedEstimate` (checked).

:func:`resolve` validates a configuration once, loads its plant once, checks its rays and builds each
(fault, controller) closed loop once (into this process's cache, :func:`doa.estimator.worker.closed_loop`,
which the in-process worker of ``jobs = 1`` reuses); the resulting :class:`ResolvedEstimate` is what travels
to the workers, whole.  It pickles without the rows of a directions file (each task carries its direction).

Kept free of pandas, pyarrow and joblib: a worker process unpickling a :class:`ResolvedEstimate` imports
only this module, the plant and the closed loop.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import weakref
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterator, NamedTuple

import numpy as np

from doa.controllers import RAY_COST, check_estimable
from doa.core.errors import JobError
from doa.estimator.pool import cpu_count
from doa.estimator.refine import check_refine
from doa.estimator.robust import check_robust, robust_setup
from doa.plant.model import Plant, plant_label

CONTROLLER_CHOICES = ("fca", "standard")
# RAY_COST: the relative CPU cost of a ray per controller, as each registers it (doa.controllers.register)
TOL_MIN = 1e-12  # below this the bracket r_hi - r_lo <= tol r_hi may never close in float64
MAX_STEPS_MAX = 10**7  # step budget of one run (retried once with 4x)
R_CAP_MAX = 1e15  # doubling cap of rays with no NCR bound (larger initial states lose every digit)
SEED_MAX = 2**63 - 1
PATH_FIELDS = ("plant", "true_plant", "directions", "out")  # EstimateConfig fields validate() does not read
_VALIDATED: weakref.WeakValueDictionary = weakref.WeakValueDictionary()  # id -> a configuration checked


@dataclass(frozen=True)
class EstimateConfig:
    """Everything that determines the rows of an estimate (the configuration hash covers it).

    ``jobs``, ``out``, ``backend``, ``scheduler`` and ``force`` only say where and how to run, not what.
    ``force`` allows ray counts above :data:`doa.estimator.rays.RAY_LIMIT` and replacing an output that is not
    a doa results file of the same kind.
    """

    plant: str | Plant  # a name, a path to a plant file or a Plant (doa.plant.model.resolve_plant)
    faults: tuple[str, ...] = ()
    controllers: tuple[str, ...] = CONTROLLER_CHOICES
    rays: str = "grid:32"
    outputs: tuple[int, int] = (0, 1)
    directions: str | None = None
    tol: float = 1e-3
    seed: int = 0
    max_steps: int = 2000
    r_cap: float = 1e6
    params: dict = field(default_factory=dict)
    # doa.plant.faultparams: stuck actuator/position, limit scale
    fault_params: dict = field(default_factory=dict)
    believed: str | None = None  # the fault the controllers are designed for (None: each true fault)
    detection_delay: int = 0  # samples of the `none` design before the believed one (doa.loop.closedloop)
    rates: bool = False  # apply the faults' rate limits in the closed loop (eq. 9)
    disturbances: tuple[str, ...] = ()  # the plant's disturbance sets acting together (robust domain, §14)
    disturbance_scale: float = 1.0  # the sets scaled about the origin (a sweep knob)
    true_plant: str | Plant | None = None  # the plant the loop runs on (default: `plant`, the design model)
    mismatch_A: float = 1.0  # the true plant's A scaled (doa.plant.mismatch; a sweep knob)
    mismatch_B: float = 1.0  # the true plant's B scaled
    stuck_error: float = 0.0  # the controller believes each stuck position off by this much
    refine: int = 0  # extra grid rays at most, where the boundary is uncertain (doa.estimator.refine; 0: off)
    jobs: int = 2
    out: str | None = None
    backend: str = "loky"
    scheduler: str | None = None
    force: bool = False

    def __post_init__(self):  # numpy scalars as the Python numbers they stand for (same hash, same JSON)
        for name in ("tol", "r_cap", "seed", "max_steps", "jobs", "detection_delay", "refine"):
            v = getattr(self, name)
            if isinstance(v, (np.integer, np.floating)) and not isinstance(v, np.bool_):
                object.__setattr__(self, name, v.item())

    def validate(self) -> None:
        """Check the options once, up front, with the bad value in the message (again: a no-op)."""
        if _VALIDATED.get(id(self)) is self:
            return
        self.check()
        _VALIDATED[id(self)] = self  # not a field (a replaced copy is checked again), not in __dict__

    def with_paths(self, **paths) -> EstimateConfig:
        """Return a copy with the path fields (:data:`PATH_FIELDS`) changed, validated if this one was.

        :meth:`validate` never reads the paths, so its verdict carries over (a job file's paths are
        resolved after its values are checked).
        """
        if set(paths) - set(PATH_FIELDS):
            raise ValueError(f"with_paths: {sorted(set(paths) - set(PATH_FIELDS))} are not path fields")
        new = replace(self, **paths)
        if _VALIDATED.get(id(self)) is self:
            _VALIDATED[id(new)] = new
        return new

    def check(self) -> None:
        """Run the checks of :meth:`validate` (every call runs them)."""
        if not (_number(self.tol) and TOL_MIN <= self.tol < 1):
            raise JobError(f"tol: got {self.tol!r}, expected a relative tolerance in [{TOL_MIN:g}, 1)")
        if not _integer(self.max_steps) or not 1 <= self.max_steps <= MAX_STEPS_MAX:
            raise JobError(f"max_steps: got {self.max_steps!r}, expected an integer in 1..{MAX_STEPS_MAX}")
        if not _integer(self.jobs) or self.jobs < 1:
            raise JobError(f"jobs: got {self.jobs!r}, expected a positive integer")
        if not (_number(self.r_cap) and 0 < self.r_cap <= R_CAP_MAX):
            raise JobError(f"r_cap: got {self.r_cap!r}, expected a positive radius up to {R_CAP_MAX:g}")
        if not _integer(self.seed) or not 0 <= self.seed <= SEED_MAX:
            raise JobError(f"seed: got {self.seed!r}, expected an integer in 0..{SEED_MAX}")
        if not (isinstance(self.outputs, (tuple, list)) and len(self.outputs) == 2
                and all(_integer(i) for i in self.outputs)):
            raise JobError(f"outputs: got {self.outputs!r}, expected two output indices")
        if not self.controllers:
            raise JobError("controllers: got an empty list, expected at least one controller")
        if self.out is not None and (not isinstance(self.out, (str, os.PathLike)) or not os.fspath(self.out)
                                     or "\0" in os.fspath(self.out)):
            raise JobError(f"out: got {self.out!r}, expected a file path (a string, no null byte) or None")
        for what, names in (("controller", self.controllers), ("fault", self.faults)):
            dup = [n for i, n in enumerate(names) if n in names[:i]]
            if dup:
                raise JobError(f"{what}s: {dup[0]!r} is listed twice, expected each {what} once")
        for c in self.controllers:  # registered and estimable (aliases are expanded by resolve_controllers)
            check_estimable(c, "controllers")
        if self.believed is not None and not isinstance(self.believed, str):
            raise JobError(f"believed: got {self.believed!r}, expected a fault name of the plant")
        if not _integer(self.detection_delay) or self.detection_delay < 0:
            raise JobError(f"detection_delay: got {self.detection_delay!r}, expected a non-negative integer "
                           "number of samples")
        for flag in ("rates", "force"):
            if not isinstance(getattr(self, flag), bool):
                raise JobError(f"{flag}: got {getattr(self, flag)!r}, expected true or false")
        check_robust(self)
        check_refine(self)
        if self.backend not in ("loky", "dask"):
            raise JobError(f"backend: got {self.backend!r}, expected one of loky, dask")
        if self.backend == "dask" and not self.scheduler:
            raise JobError("backend 'dask' needs a scheduler address (--scheduler tcp://HOST:PORT)")

    def default_out(self, name: str | None = None) -> Path:
        """Default results path under ``results/``, named after the plant's ``name`` (also given by path)."""
        rays = self.rays.replace(":", "")
        if self.rays.startswith("grid:") and tuple(self.outputs) != (0, 1):  # another plane, another file
            rays += f"-y{self.outputs[0]}{self.outputs[1]}"
        if self.refine:  # refined rays: another file beside the plain grid's
            rays += f"-refine{self.refine}"
        label = name if name is not None else plant_label(self.plant)
        return Path("results") / f"{label}-{'-'.join(self.faults) or 'all'}-{rays}.parquet"

    def out_path(self, name: str | None = None) -> Path:
        """``out``, or the default path under ``results/`` (``name``: the plant's, when already loaded)."""
        return Path(self.out) if self.out else self.default_out(name)


def _number(v) -> bool:  # numpy scalars too (np.float32(0.01) is a tolerance like 0.01)
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) \
        and math.isfinite(v)


def _integer(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


class Task(NamedTuple):
    """One ray search: which loop, which ray, and its direction (computed where the rays are generated).

    ``guess``: ``(r_lo, r_ncr)`` of the same ray in a similar estimate (the previous point of a sweep), or
    None; it changes how many radii the search simulates, not its bracket
    (:func:`~doa.estimator.bisection.search_ray`).
    """

    fault: str
    controller: str
    ray: int
    d: np.ndarray
    theta: float
    guess: tuple[float, float] | None = None


@dataclass(frozen=True, eq=False)
class ResolvedEstimate:
    """A validated estimate: the loaded plant, its ray source, faults, hash and the worker count to use."""

    config: EstimateConfig
    plant: Plant
    rays: object  # doa.estimator.rays.RaySource
    faults: tuple[str, ...]
    record: dict  # what the configuration hash covers (stored as doa.estimator.config)
    config_hash: str
    notes: tuple[str, ...] = ()
    parent_pid: int = field(default_factory=os.getpid)  # the process that dispatches (and writes)
    robust: dict = field(default_factory=dict)  # the loops' disturbance and true_plant, when set

    @property
    def jobs(self) -> int:
        """Workers to use: ``config.jobs``, clamped to the CPUs for the local backend by :func:`resolve`."""
        return self.config.jobs

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers, in the configuration's order."""
        return tuple(self.config.controllers)

    @property
    def n_tasks(self) -> int:
        """Ray searches of the estimate: faults × controllers × rays."""
        return len(self.faults) * len(self.controllers) * self.rays.count

    def params_for(self, controller: str) -> dict:
        """Return the controller parameters ``controller`` accepts."""
        from doa.estimator.worker import params_for

        return params_for(controller, self.config.params)

    def is_task(self, fault: str, controller: str, ray: int) -> bool:
        """Whether ``(fault, controller, ray)`` is one of this estimate's tasks."""
        limit = self.rays.count - len(self.rays.refined) + self.config.refine  # refined rays follow the base
        return fault in self.faults and controller in self.controllers and 0 <= ray < limit

    def by_cost(self) -> tuple[str, ...]:
        """Return the controllers, costliest rays first (:data:`RAY_COST`; stable for equal costs)."""
        return tuple(sorted(self.controllers, key=lambda c: -RAY_COST.get(c, 1.0)))

    def cost(self, controller: str) -> float:
        """Relative CPU cost of one ray of ``controller`` (what the progress ETA weighs)."""
        return RAY_COST.get(controller, 1.0)

    def tasks(self, skip=frozenset()) -> Iterator[Task]:
        """Every task not in ``skip`` (keys ``(fault, controller, ray)``), generated lazily.

        Largest first: the costliest controller's rays (all faults) go out first, so that the cheap ones
        fill every worker at the end; within a controller, fault after fault, so a worker keeps one loop.
        """
        for c in self.by_cost():
            for f in self.faults:
                for start, D, theta in self.rays.chunks():
                    for j in range(len(D)):
                        if (f, c, start + j) not in skip:
                            yield Task(f, c, start + j, D[j], float(theta[j]))


def belief_args(config: EstimateConfig, only_set: bool = False) -> dict:
    """Return the closed loop's ``believed``, ``detection_delay``, ``rates`` (``only_set``: if set)."""
    args = {"believed": config.believed, "detection_delay": config.detection_delay, "rates": config.rates}
    if only_set:
        return {k: v for k, v in args.items() if v not in (None, 0, False)}
    return args


def _file_hash(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def without_refused(config: EstimateConfig) -> tuple[EstimateConfig, list[str]]:
    """``config`` without the controllers whose closed loop is refused under one of its faults, and notes.

    For ``--controller all``: a controller the estimator cannot use for this plant and fault (no origin
    equilibrium, not estimable) is skipped with a note naming it and why; the others run.  When every
    controller is refused, the first refusal is raised.
    """
    import dataclasses

    from doa.core.errors import DoaError
    from doa.estimator.worker import closed_loop, params_for
    from doa.plant.faultparams import apply_fault_params
    from doa.plant.model import resolve_plant

    config.validate()
    plant = apply_fault_params(resolve_plant(config.plant), config.fault_params, config.faults)
    faults = config.faults or tuple(plant.faults)
    keep, notes, first = [], [], None
    for c in config.controllers:
        try:
            for f in faults:
                closed_loop(plant, f, c, params_for(c, config.params), config.max_steps,
                            **belief_args(config))
        except DoaError as exc:
            first = first or exc
            notes.append(f"controller {c!r} skipped (--controller all): {' '.join(str(exc).split())}")
            continue
        keep.append(c)
    if not keep:
        raise first
    return dataclasses.replace(config, controllers=tuple(keep)), notes


def resolve(config: EstimateConfig, plant: Plant | None = None) -> ResolvedEstimate:
    """Validate ``config``, load its plant (unless given) and rays, build every closed loop once.

    Bad input raises a :class:`~doa.core.errors.DoaError` naming the field; nothing is simulated here.
    """
    from doa.estimator.worker import reserve_loops
    from doa.plant.faultparams import apply_fault_params
    from doa.plant.model import resolve_plant

    config.validate()
    base = plant if plant is not None else resolve_plant(config.plant)
    plant = apply_fault_params(base, config.fault_params, config.faults)
    faults = config.faults or tuple(plant.faults)
    for f in (*faults, *([config.believed] if config.believed else [])):
        plant.fault(f)
    reserve_loops(len(faults) * len(config.controllers))
    return resolve_checked(config, plant)


def resolve_checked(config: EstimateConfig, plant: Plant, rays=None) -> ResolvedEstimate:
    """Resolve a configuration already validated, on its plant with ``config.fault_params`` already applied.

    What a sweep does for each of its runs (:func:`doa.sweep.sweeps.plan`): the base configuration is
    validated once, the plant loaded once and derived once per point, the faults checked once, and ``rays`` (a
    :class:`~doa.estimator.rays.RaySource`, default: made from the configuration) shared by every run.
    The closed loops are built here, once, into this process's cache.
    """
    from doa.estimator.rays import ray_source
    from doa.estimator.worker import check_params, closed_loop, params_for

    faults = config.faults or tuple(plant.faults)
    if rays is None:
        rays = ray_source(config.rays, plant.C, config.seed, tuple(config.outputs), config.directions,
                          config.force)
    check_params(config.controllers, config.params, plant)
    plant, robust, robust_record = robust_setup(config, plant)
    for f in faults:  # a fault that cannot be realised fails here; the loops stay in this process's cache
        for c in config.controllers:
            closed_loop(plant, f, c, params_for(c, config.params), config.max_steps, **belief_args(config),
                        **robust)
    if getattr(rays, "kind", "") == "strata":  # its bands come from the loops' NCRs (doa.estimator.strata)
        from doa.estimator.strata import bind

        rays = bind(rays, [closed_loop(plant, f, c, params_for(c, config.params), config.max_steps,
                                       **belief_args(config), **robust).ncr for f in faults
                           for c in config.controllers])
    record = {
        "plant": plant.name, "plant_hash": plant.content_hash, "faults": list(faults),
        "controllers": list(config.controllers), "rays": rays.spec, "outputs": list(config.outputs),
        "directions_hash": _file_hash(config.directions) if config.directions else None,
        "tol": config.tol, "seed": config.seed, "max_steps": config.max_steps, "r_cap": config.r_cap,
        "params": config.params,
        **({"fault_params": config.fault_params} if config.fault_params else {}),
        **belief_args(config, only_set=True),  # in the hash only when set: older hashes stay valid
        **({"refine": config.refine} if config.refine else {}),
        **robust_record,
    }
    digest = hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()[:16]
    notes = []
    if config.backend == "loky" and config.jobs > cpu_count():
        notes.append(f"--jobs {config.jobs} is above the {cpu_count()} CPUs available: using {cpu_count()} "
                     "workers")
        config = replace(config, jobs=cpu_count())  # one value from here on: est.jobs is config.jobs
    return ResolvedEstimate(config, plant, rays, tuple(faults), record, digest, tuple(notes), robust=robust)
