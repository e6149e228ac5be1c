"""Parameters a sweep can vary, their validation and a ``[sweep]`` job's points (:mod:`doa.sweep.sweeps`).

Controller parameters (each controller declares its own when it registers: ``@register(..., sweep=...)``,
listed by :func:`controller_params` with the controllers that take them), fault parameters
(:data:`doa.plant.faultparams.FAULT_PARAMS`) and what the controller knows (:data:`BELIEF_PARAMS`, fields of
:class:`~doa.estimator.batch.EstimateConfig`); :func:`column_types` is the type of each one's results column.
The lists are read from the registry when asked, so a controller registered later is swept like the others.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pyarrow as pa

from doa.controllers import sweep_params, sweep_type
from doa.core.errors import JobError
from doa.estimator.batch import BELIEF_COLUMNS
from doa.plant.faultparams import FAULT_PARAM_TYPES, FAULT_PARAMS, check_fault_params
from doa.plant.mismatch import MISMATCH_PARAM_TYPES, check_mismatch

BELIEF_PARAMS = ("believed", "detection_delay")  # EstimateConfig fields; the rows carry them as columns
# EstimateConfig fields of the robust domain (docs/theory.md §14): the disturbance sets' scale, the true
# plant's A and B scales and the error of the stuck-position estimate (doa.plant.mismatch); a column each in a
# sweep
ROBUST_PARAM_TYPES = {"disturbance_scale": float, **MISMATCH_PARAM_TYPES}
ROBUST_PARAMS = tuple(ROBUST_PARAM_TYPES)
EXACT = "exact"  # the max_iter value of exact solves (no budget)
# a column per declared type: max_iter is a str parameter so that "exact" has a place among the budgets,
# W_p a "json" one (a list or matrix); believed and detection_delay have the types of the results' belief
# columns (doa.estimator.batch.BELIEF_COLUMNS)
ARROW_TYPES = {int: pa.int64(), float: pa.float64(), str: pa.string(), "json": pa.string()}


def controller_params() -> dict[str, tuple[str, ...]]:
    """Return each sweepable controller parameter with the controllers declaring it (the README's table)."""
    return sweep_params()


def sweep_param_names() -> tuple[str, ...]:
    """Return every parameter a sweep can vary: the controllers', faults', beliefs' and the robust ones."""
    return (*sweep_params(), *FAULT_PARAMS, *BELIEF_PARAMS, *ROBUST_PARAMS)


def column_types() -> dict[str, pa.DataType]:
    """Return the results column type of every sweep parameter."""
    return {**{k: ARROW_TYPES[sweep_type(k)] for k in sweep_params()},
            **{k: ARROW_TYPES[t] for k, t in FAULT_PARAM_TYPES.items()}, **BELIEF_COLUMNS,
            **{k: ARROW_TYPES[t] for k, t in ROBUST_PARAM_TYPES.items()}}


def column_value(name: str, value):
    """Return a swept value as its results column holds it (JSON text for a ``"json"`` parameter)."""
    if value is None or name not in sweep_params():
        return value
    kind = sweep_type(name)
    return json.dumps(value) if kind == "json" else str(value) if kind is str else value


def _positive(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _count(v, least: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= least


def check_value(name: str, value, m: int, fault_names: tuple[str, ...] | None = None) -> None:
    """Validate one swept value (``m`` actuators, the plant's faults) with the bad value in the message."""
    names = sweep_param_names()
    if name not in names:
        raise JobError(f"unknown sweep parameter {name!r}; valid: {', '.join(names)}")
    if name == "N" and not _count(value, 1):
        raise JobError(f"sweep parameter N: got {value!r}, expected a positive integer horizon")
    if name == "max_iter" and not (_count(value, 1) or value == EXACT):
        raise JobError(f"sweep parameter max_iter: got {value!r}, expected a positive integer number of QP "
                       f"iterations per sample or {EXACT!r}")
    if name == "detection_delay" and not _count(value, 0):
        raise JobError(f"sweep parameter detection_delay: got {value!r}, expected a non-negative integer "
                       "number of samples")
    if name == "believed" and not (isinstance(value, str) and (fault_names is None or value in fault_names)):
        valid = f"one of {', '.join(fault_names)}" if fault_names else "a fault name of the plant"
        raise JobError(f"sweep parameter believed: got {value!r}, expected {valid}")
    if name in ("Q_scale", "R_scale") and not _positive(value):
        raise JobError(f"sweep parameter {name}: got {value!r}, expected a positive finite scale")
    if name == "target" and value not in ("steady", "zero"):
        raise JobError(f"sweep parameter target: got {value!r}, expected one of steady, zero")
    if name == "W_p":
        W = np.asarray(value, dtype=object)
        ok = W.shape in ((m,), (m, m)) and all(_positive(w) or (W.ndim == 2 and isinstance(w, (int, float))
                                                                and not isinstance(w, bool)) for w in W.flat)
        if ok and W.ndim == 2:
            Wf = W.astype(float)
            ok = np.allclose(Wf, Wf.T) and np.linalg.eigvalsh(Wf).min() > 0
        if not ok:
            raise JobError(f"sweep parameter W_p: got {value!r}, expected {m} positive diagonal weights "
                           f"or a symmetric positive definite {m}x{m} matrix")
    if name == "disturbance_scale" and not (_positive(value) or value == 0):
        raise JobError(f"sweep parameter disturbance_scale: got {value!r}, expected a finite number >= 0")
    if name in MISMATCH_PARAM_TYPES:
        try:
            check_mismatch(name, value)
        except JobError as exc:
            raise JobError(f"sweep parameter {exc}") from None
    if name in FAULT_PARAMS:
        check_fault_params({name: value}, m)
    elif name not in BELIEF_PARAMS and name not in ROBUST_PARAMS and name not in CHECKED:
        # declared by a controller: its type only
        kind = sweep_type(name)
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = {int: number and isinstance(value, int), float: number and math.isfinite(value),
              str: isinstance(value, str)}.get(kind, True)
        if not ok:
            raise JobError(f"sweep parameter {name}: got {value!r}, expected {_WHAT[kind]} (the controller's "
                           "constructor checks the value further when the sweep is planned)")


CHECKED = ("N", "max_iter", "Q_scale", "R_scale", "target", "W_p")  # parameters with their own check above
_WHAT = {int: "an integer", float: "a finite number", str: "a string"}


def expand(grid: dict | None, points: list | None, m: int,
           fault_names: tuple[str, ...] | None = None) -> tuple[tuple[str, ...], tuple[dict, ...]]:
    """Parameter names and points of a sweep: the Cartesian product of ``grid`` or the list ``points``.

    ``m`` is the plant's number of actuators and ``fault_names`` its faults (for ``believed``).
    """
    valid = ", ".join(sweep_param_names())
    if grid is not None and points is not None:
        raise JobError("a sweep takes either [sweep.grid] (Cartesian product) or points = [...], not both")
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise JobError(f"empty sweep: [sweep.grid] names no parameter; valid: {valid}")
        for name, values in grid.items():
            if name not in sweep_param_names():
                raise JobError(f"unknown sweep parameter {name!r}; valid: {valid}")
            if not isinstance(values, list) or not values:
                raise JobError(f"empty sweep: parameter {name!r} needs a non-empty list of values, "
                               f"got {values!r}")
        names = tuple(grid)
        pts = tuple(dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values()))
    elif points is not None:
        if not isinstance(points, list) or not points or not all(isinstance(p, dict) and p for p in points):
            raise JobError("empty sweep: points must be a non-empty list of tables of parameters; "
                           f"valid: {valid}")
        names = tuple(dict.fromkeys(k for p in points for k in p))
        pts = tuple(dict(p) for p in points)
    else:
        raise JobError(f"empty sweep: give [sweep.grid] or points = [...]; valid parameters: {valid}")
    for p in pts:
        for name, value in p.items():
            if name not in FAULT_PARAMS:
                check_value(name, value, m, fault_names)
        fp = {k: v for k, v in p.items() if k in FAULT_PARAMS}
        if fp:
            check_fault_params(fp, m)  # once per point: each value and the combination
    keys = [json.dumps(p, sort_keys=True) for p in pts]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise JobError(f"sweep point {dup} appears twice")
    return names, pts
