"""Job files (``jobs/*.toml``): data describing a batch run, executed with ``doa run JOB``.

A job file holds one top-level table naming its kind.  ``[estimate]`` keys mirror ``doa estimate``::

    [estimate]
    plant = "mimo2x5"
    faults = ["none", "tighter", "stuck"]     # default: every fault of the plant
    controllers = ["fca", "standard"]         # estimable names; "all": every one, "both": these two
    rays = "grid:64"                          # or "sphere:K"; or directions = "file.npy"
    outputs = [0, 1]
    tol = 1e-3
    seed = 0
    max_steps = 2000
    r_cap = 1e6
    jobs = 2
    out = "../results/figs10-12.parquet"      # relative paths are relative to the job file
    figures = "../results/figs10-12"          # optional: write the figures there (default: none)
    backend = "loky"                          # or "dask" with scheduler = "tcp://HOST:PORT"
    believed = "none"                         # optional: the fault the controllers are designed for
    detection_delay = 0                       # optional: samples of the none design first
    rates = false                             # optional: apply the rate limits (eq. 9)
    disturbances = ["gust"]                   # optional: the plant's disturbance sets (robust domain)
    disturbance_scale = 1.0                   # optional: the sets scaled about the origin
    true_plant = "admire"                     # optional: the plant the loop runs on (same dimensions)
    mismatch_A = 1.0                          # optional: the true plant's A scaled (doa.plant.mismatch)
    mismatch_B = 1.0                          # optional: the true plant's B scaled
    stuck_error = 0.0                         # optional: believed stuck position minus the true one
    refine = 0                                # optional: extra grid rays where the boundary is uncertain
    projection = 16                           # optional: true 2-D projection, this many output directions
    projection_evals = 24                     # optional: its search budget per direction (default 4 n)
    svg = false                               # optional: an SVG beside each PNG figure

Paths in a job file (``out``, ``figures``, ``directions``, a ``plant`` ending in ``.toml``) are resolved
relative to the job file and must stay under the job file's folder or the working directory: a job file
cannot make ``doa run`` write (or read) elsewhere without a word.  A path given on the command line is
taken as given; with ``--out`` on the command line, the job's figures go beside that results file.

Reading job files, the registry of kinds and the path rules live in :mod:`doa.core.jobfiles`.
"""

from __future__ import annotations

from pathlib import Path

from doa.controllers import resolve_controllers
from doa.core.errors import JobError
from doa.core.fields import FieldReader
from doa.core.jobfiles import job_path
from doa.estimator.batch import CONTROLLER_CHOICES, EstimateConfig

ESTIMATE_KEYS = {"plant", "faults", "controllers", "rays", "outputs", "directions", "tol", "seed",
                 "max_steps", "r_cap", "params", "jobs", "out", "figures", "backend", "scheduler",
                 "believed", "detection_delay", "rates", "disturbances", "disturbance_scale", "true_plant",
                 "mismatch_A", "mismatch_B", "stuck_error", "refine",
                 "projection", "projection_evals", "svg"}


def estimate_options(table: dict, p: Path, sweep: bool = False) -> dict:
    """``{"projection": K, "projection_evals": E, "svg": bool}`` of an ``[estimate]`` (or ``[sweep]``) table.

    ``projection``: output directions of the support search (:mod:`doa.estimator.projection`; 0: none);
    refused in a sweep; ``projection_evals``: its ray searches per direction (None: ``4 n``).  ``svg``: an
    SVG beside each PNG figure.  None of them is in the configuration hash: they change what is computed or
    written besides the rows, never a row.
    """
    rd = FieldReader(p, JobError)
    where = "sweep." if sweep else "estimate."
    proj = rd.typed(table, "projection", where, int, "a number of output directions in 3..360", 0)
    if proj and not 3 <= proj <= 360:
        raise JobError(f"{p}: field '{where}projection': got {proj!r}, expected a number of output "
                       "directions in 3..360 (0: none)")
    if proj and sweep:
        raise JobError(f"{p}: field 'sweep.projection': got {proj!r}, expected none (projections are "
                       "computed for [estimate] jobs only)")
    evals = rd.typed(table, "projection_evals", where, int, "a positive number of searches", None)
    if evals is not None and evals < 1:
        raise JobError(f"{p}: field '{where}projection_evals': got {evals!r}, expected a positive number of "
                       "searches")
    return {"projection": proj, "projection_evals": evals,
            "svg": rd.typed(table, "svg", where, bool, "true or false", False)}


def estimate_config(table: dict, p: Path, **overrides) -> tuple[EstimateConfig, str | None]:
    """Build the :class:`EstimateConfig` of an ``[estimate]`` table (plus its figures folder).

    ``overrides`` come from the command line (``jobs``, ``out``, ``backend``, ``scheduler``, ``force``):
    ``None`` values are ignored; paths among them are taken as given.  The values are validated here, once
    (:meth:`EstimateConfig.validate`; the configuration returned carries it, so
    :func:`~doa.estimator.config.resolve` does not check them again).
    """
    rd = FieldReader(p, JobError)
    rd.known(table, ESTIMATE_KEYS, "[estimate]")
    estimate_options(table, p)
    rd.get(table, "plant", "estimate.")  # required

    def field(key, kind, what, default):
        return rd.typed(table, key, "estimate.", kind, what, default)

    outputs = field("outputs", list, "two output indices", [0, 1])
    if len(outputs) != 2 or not all(isinstance(i, int) for i in outputs):
        raise JobError(f"{p}: field 'estimate.outputs': got {outputs!r}, expected two output indices")
    kw = dict(
        plant=field("plant", str, "a plant name", None),
        faults=tuple(field("faults", list, "a list of fault names", [])),
        controllers=resolve_controllers(
            field("controllers", list, "a list of controller names", list(CONTROLLER_CHOICES)),
            f"{p}: field 'estimate.controllers'"),
        rays=field("rays", str, "a ray spec grid:K or sphere:K", "grid:32"),
        outputs=tuple(outputs),
        directions=field("directions", str, "a path", None),
        tol=field("tol", (int, float), "a relative tolerance in (0, 1)", 1e-3),
        seed=field("seed", int, "an integer seed", 0),
        max_steps=field("max_steps", int, "a positive integer", 2000),
        r_cap=field("r_cap", (int, float), "a positive radius", 1e6),
        params=field("params", dict, "a table of controller parameters", {}),
        jobs=field("jobs", int, "a positive integer", 2),
        out=field("out", str, "a path", None),
        backend=field("backend", str, "loky or dask", "loky"),
        scheduler=field("scheduler", str, "a scheduler address", None),
        believed=field("believed", str, "a fault name of the plant", None),
        detection_delay=field("detection_delay", int, "a non-negative number of samples", 0),
        rates=field("rates", bool, "true or false", False),
        disturbances=tuple(field("disturbances", list, "a list of disturbance names", [])),
        disturbance_scale=field("disturbance_scale", (int, float), "a non-negative number", 1.0),
        true_plant=field("true_plant", str, "a plant name or path", None),
        mismatch_A=field("mismatch_A", (int, float), "a positive scale of the true plant's A", 1.0),
        mismatch_B=field("mismatch_B", (int, float), "a positive scale of the true plant's B", 1.0),
        stuck_error=field("stuck_error", (int, float), "the error of the stuck-position estimate", 0.0),
        refine=field("refine", int, "a number of extra grid rays (0: off)", 0),
    )
    given = {k: v for k, v in overrides.items() if v is not None}
    kw.update(given)
    checked = EstimateConfig(**kw)
    checked.validate()  # values first (a bad option is named before a path is looked at); once: kept below
    for key in ("directions", "out"):  # resolved against the job file unless given on the command line
        if kw[key] is not None and key not in given:
            kw[key] = job_path(p, kw[key], f"estimate.{key}", output=key == "out")
    for key in ("plant", "true_plant"):
        if isinstance(kw[key], str) and kw[key].endswith(".toml") and key not in given:
            kw[key] = job_path(p, kw[key], f"estimate.{key}")
    figures = field("figures", str, "a folder path", None)
    if figures is not None:
        if "out" in given:  # beside the results file named on the command line
            figures = str(Path(given["out"]).parent)
        else:
            figures = job_path(p, figures, "estimate.figures", output=True)
    cfg = checked.with_paths(**{k: kw[k] for k in ("plant", "true_plant", "directions", "out")})
    return cfg, figures
