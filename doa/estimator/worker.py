"""The unit of work of an estimate: one ray, searched in a worker process.

Kept apart from :mod:`doa.estimator.batch` so that a worker imports only what a ray search needs (numpy,
scipy's linear algebra, piqp), not pandas, pyarrow or joblib.  A worker receives the whole
:class:`~doa.estimator.config.ResolvedEstimate` and a :class:`~doa.estimator.config.Task`; it keeps the
closed loops it built in a small per-process cache, and exits when the process that dispatched to it dies.
"""

from __future__ import annotations

import json
import math
import os
from collections import OrderedDict

import numpy as np

from doa.controllers import controller_params
from doa.core.errors import JobError
from doa.estimator.bisection import search_ray
from doa.estimator.pool import watch_parent
from doa.loop.closedloop import ClosedLoop
from doa.plant.keys import MAX_HORIZON  # the plant files' bound: dense QPs of N x m variables
from doa.plant.model import Plant


def check_params(controllers, params: dict, plant: Plant | None = None) -> None:
    """Refuse a parameter no listed controller accepts (listing the valid ones), and too long a horizon."""
    valid = sorted({n for c in controllers for n in controller_params(c)})
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise JobError(f"unknown controller parameter(s) {unknown} for {', '.join(controllers)}; "
                       f"valid: {', '.join(valid)}")
    N = params.get("N", plant.defaults.N if plant is not None else None)
    if isinstance(N, (int, np.integer)) and not isinstance(N, bool) and N > MAX_HORIZON:
        where = "params.N" if "N" in params else f"plant {plant.name!r} field 'controller.N'"
        raise JobError(f"{where}: got horizon {N}, expected at most {MAX_HORIZON}")


def params_for(controller: str, params: dict) -> dict:
    """Return the parameters ``controller`` accepts (``target`` reaches ``standard`` only, ``W_p`` fca)."""
    names = set(controller_params(controller))
    return {k: v for k, v in params.items() if k in names}


_LOOPS: OrderedDict = OrderedDict()  # per-process cache of built closed loops (least recently used evicted)
MAX_LOOPS = 4  # in a worker: 4 keeps it well under loky's 300 MB leak guard (a sweep visits many loops)
MAX_LOOPS_DISPATCHER = 16  # in the process that resolves an estimate: all its loops, up to this many
_CAPACITY = {"loops": MAX_LOOPS}
BUILT = {"loops": 0}  # closed loops built in this process (the tests count them)


def reserve_loops(n: int) -> None:
    """Let this process's cache hold the ``n`` loops of the estimate it resolves (up to 16).

    The loops built to validate an estimate are then the ones its in-process worker (``jobs = 1``) uses.
    """
    _CAPACITY["loops"] = max(MAX_LOOPS, min(n, MAX_LOOPS_DISPATCHER))


def closed_loop(plant: Plant, fault: str, controller: str, params: dict, max_steps: int,
                disturbance=None, true_plant: Plant | None = None, **belief) -> ClosedLoop:
    """Return the closed loop of (plant, fault, controller, parameters), built once per process and reused.

    ``true_plant``: the loop runs on it, the controller designed on ``plant``; ``disturbance``: a nonzero
    :class:`~doa.plant.disturbances.DisturbanceSet` acting on it (a :class:`~doa.loop.robust.RobustLoop`).
    """
    key = (plant.content_hash, fault, controller, json.dumps(params, sort_keys=True, default=str), max_steps,
           json.dumps(belief, sort_keys=True), None if true_plant is None else true_plant.content_hash,
           None if disturbance is None else json.dumps(disturbance.to_dict()))
    if key in _LOOPS:
        _LOOPS.move_to_end(key)
    else:
        check_params((controller,), params, plant)
        if true_plant is None:
            loop = ClosedLoop(plant, fault, controller, params, max_steps, **belief)
        else:
            loop = ClosedLoop(true_plant, fault, controller, params, max_steps, model=plant, **belief)
        if disturbance is not None:
            from doa.loop.robust import RobustLoop

            loop = RobustLoop(loop, disturbance)
        _LOOPS[key] = loop
        BUILT["loops"] += 1
        while len(_LOOPS) > _CAPACITY["loops"]:
            _LOOPS.popitem(last=False)
    return _LOOPS[key]


def guess_radius(loop: ClosedLoop, d: np.ndarray, guess: tuple[float, float] | None) -> float | None:
    """Scale a related search's ``(r_lo, r_ncr)`` to this loop's NCR bound along ``d`` (the same fraction).

    The fraction of the NCR bound carries over better than the radius: a ray that ended at the bound of
    the previous sweep point is guessed at this point's bound (measured on the stuck-position sweep).
    """
    if guess is None:
        return None
    r_lo, r_ncr_then = guess
    r_ncr = loop.ncr.radius(d)
    if not (r_lo > 0 and math.isfinite(r_lo)):
        return None
    if math.isfinite(r_ncr) and math.isfinite(r_ncr_then) and r_ncr_then > 0:
        return r_lo * r_ncr / r_ncr_then
    return r_lo


# est: doa.estimator.config.ResolvedEstimate, task: doa.estimator.config.Task (not imported: no cycle)
def ray_row(est, task) -> dict:
    """Search one ray and return its row (the unit of work a worker does)."""
    if os.getpid() != est.parent_pid:
        watch_parent()  # also started when the pool starts a worker (loky's initializer)
    plant, cfg = est.plant, est.config
    loop = closed_loop(plant, task.fault, task.controller, est.params_for(task.controller), cfg.max_steps,
                       believed=cfg.believed, detection_delay=cfg.detection_delay, rates=cfg.rates,
                       **est.robust)
    d = task.d
    res = search_ray(loop, d, tol=cfg.tol, r_cap=cfg.r_cap, r_guess=guess_radius(loop, d, task.guess))
    x = res.r_lo * d
    y = plant.C @ x
    yncr = plant.C @ (res.r_ncr * d) if np.isfinite(res.r_ncr) else np.full(plant.k, np.nan)
    row = {"plant": plant.name, "fault": task.fault, "controller": task.controller, "ray": task.ray,
           "theta": task.theta, "r_lo": res.r_lo, "r_hi": res.r_hi, "r_ncr": res.r_ncr, "status": res.status,
           "n_sims": res.n_sims, "n_steps": res.n_steps, "n_bisect": res.n_bisect, "wall_s": res.wall_s,
           "r_undecided": res.r_undecided, "r_bounded": res.r_bounded, "decided_by": res.decided_by,
           "believed": cfg.believed or task.fault,
           "detection_delay": cfg.detection_delay}
    row.update({f"d_{i}": v for i, v in enumerate(d)})
    row.update({f"x_{i}": v for i, v in enumerate(x)})
    row.update({f"y_{i}": v for i, v in enumerate(y)})
    row.update({f"yncr_{i}": v for i, v in enumerate(yncr)})
    return row
