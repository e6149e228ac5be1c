"""The unit of work of an estimate: one ray, searched in a worker process.

Kept apart from :mod:`doa.batch` so that a worker imports only what a ray search needs (numpy, scipy's
linear algebra, piqp), not pandas, pyarrow or joblib.
"""

from __future__ import annotations

import json
from collections import OrderedDict

import numpy as np

from .bisection import search_ray
from .closedloop import ClosedLoop
from .controllers import controller_params
from .errors import JobError
from .plant import Plant


def check_params(controllers, params: dict) -> None:
    """A parameter no listed controller accepts is an error listing the valid ones."""
    valid = sorted({n for c in controllers for n in controller_params(c)})
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise JobError(f"unknown controller parameter(s) {unknown} for {', '.join(controllers)}; "
                      f"valid: {', '.join(valid)}")


def params_for(controller: str, params: dict) -> dict:
    """The parameters ``controller`` accepts (e.g. ``target`` reaches ``standard`` only, ``W_p`` ``fca`` only)."""
    names = set(controller_params(controller))
    return {k: v for k, v in params.items() if k in names}


_LOOPS: OrderedDict = OrderedDict()  # per-process cache of built closed loops (least recently used evicted)
MAX_LOOPS = 4  # a sweep visits many (point, fault, controller) loops; 4 keeps a worker well under loky's 300 MB leak guard


def _loop(plant: Plant, fault: str, controller: str, params: dict, max_steps: int, **belief) -> ClosedLoop:
    key = (plant.content_hash, fault, controller, json.dumps(params, sort_keys=True, default=str), max_steps,
           json.dumps(belief, sort_keys=True))
    if key in _LOOPS:
        _LOOPS.move_to_end(key)
    else:
        _LOOPS[key] = ClosedLoop(plant, fault, controller, params, max_steps, **belief)
        while len(_LOOPS) > MAX_LOOPS:
            _LOOPS.popitem(last=False)
    return _LOOPS[key]


def ray_row(plant: Plant, fault: str, controller: str, ray: int, d: np.ndarray, theta: float,
            params: dict, tol: float, max_steps: int, r_cap: float, believed: str | None = None,
            detection_delay: int = 0, rates: bool = False) -> dict:
    """Search one ray and return its row (the unit of work a worker does)."""
    loop = _loop(plant, fault, controller, params_for(controller, params), max_steps, believed=believed,
                 detection_delay=detection_delay, rates=rates)
    res = search_ray(loop, d, tol=tol, r_cap=r_cap)
    x = res.r_lo * d
    y = plant.C @ x
    yncr = plant.C @ (res.r_ncr * d) if np.isfinite(res.r_ncr) else np.full(plant.k, np.nan)
    row = {"plant": plant.name, "fault": fault, "controller": controller, "ray": ray, "theta": theta,
           "r_lo": res.r_lo, "r_hi": res.r_hi, "r_ncr": res.r_ncr, "status": res.status,
           "n_sims": res.n_sims, "n_steps": res.n_steps, "n_bisect": res.n_bisect, "wall_s": res.wall_s,
           "r_undecided": res.r_undecided, "r_bounded": res.r_bounded, "believed": believed or fault,
           "detection_delay": detection_delay}
    row.update({f"d_{i}": v for i, v in enumerate(d)})
    row.update({f"x_{i}": v for i, v in enumerate(x)})
    row.update({f"y_{i}": v for i, v in enumerate(y)})
    row.update({f"yncr_{i}": v for i, v in enumerate(yncr)})
    return row

