"""The estimate: every (fault, controller, ray) searched in parallel with joblib, rows streamed to disk.

``estimate(config)`` is the one call behind ``doa estimate`` and ``doa run``; it returns the results as a
pandas DataFrame.  The configuration is resolved once (:func:`doa.estimator.config.resolve`: plant loaded
once, rays checked, every closed loop built once) and the resolved estimate travels whole to the workers, with
the tasks generated lazily (memory does not grow with the ray count).  Workers return rows; this process alone
writes, holding the output's lock (:mod:`doa.core.locking`: a second run on the same output fails at once,
naming the holder's PID).  Finished rays are written as atomic part files as they arrive
(:mod:`doa.estimator.store`), so a killed run loses at most the rays in flight; a rerun of the same
configuration computes only the missing rays, then merges every row into one Parquet file, checked against the
task list, and removes the parts.  A different configuration (tolerance, rays, plant file content, parameters)
has a different hash and never mixes its rows with the old ones.  SIGTERM and SIGINT flush the finished rows,
stop the workers and raise :class:`doa.core.signals.Interrupted`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Callable

from doa._version import __version__
from doa.core.errors import JobError, ResultsError
from doa.core.locking import output_lock
from doa.core.outputs import env_number, out_path
from doa.core.signals import Interrupted, Stop, signal_number, signals_ignored, stop_on_signals
from doa.estimator.config import (
    CONTROLLER_CHOICES,
    RAY_COST,
    EstimateConfig,
    ResolvedEstimate,
    belief_args,
    resolve,
)
from doa.estimator.pool import local_backend, pool_started, pool_starting, prestart, wait_warm
from doa.estimator.refine import Refiner, refine_columns
from doa.estimator.store import PartStore, check_output, stored_keys, with_belief_columns
from doa.estimator.worker import closed_loop, ray_row

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["BELIEF_COLUMNS",  # noqa: F822  (module __getattr__)
           "CONTROLLER_CHOICES", "EstimateConfig", "RAY_COST", "ResolvedEstimate",
           "belief_args", "estimate", "prepare", "resolve", "with_belief_columns"]



def __getattr__(name: str):
    """Build ``BELIEF_COLUMNS`` on first use: the columns after the schema's fixed ones.

    They are the fault the controller was designed for and the detection delay.  Built here so that
    importing the estimator does not import pyarrow (pandas, pyarrow and joblib are imported after the
    first ray, by the first part file or the pool).
    """
    if name == "BELIEF_COLUMNS":
        import pyarrow as pa

        return {"believed": pa.string(), "detection_delay": pa.int64()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


PART_ROWS = 64  # rows per part file (also flushed every PART_SECONDS)
PART_SECONDS = env_number("DOA_FLUSH_SECONDS", 2.0)  # at most this long between part files
# a local pool is started only when the rays left are estimated above POOL_MIN_S CPU seconds on one core,
# measured over the first PROBE_S seconds of the search (DOA_POOL_MIN_S=0: start it at once)
POOL_MIN_S = env_number("DOA_POOL_MIN_S", 6.0)  # a bad value: a one-line error naming the variable
PROBE_S = 0.25
SHARE_MIN = 0.8  # ... and only while this process gets at least this share of a core (the machine has room)
PASSES = 3  # searches of the missing rays (a part file found corrupt at the merge is searched again)

prepare = resolve  # the former name


def estimate(config: EstimateConfig | ResolvedEstimate, progress: Callable[[int, int], None] | None = None,
             notes: Callable[[str], None] | None = None,
             work: Callable[[float, float], None] | None = None,
             guesses: dict | None = None) -> pd.DataFrame:
    """Run (or resume) an estimate and return its rows, also written to ``config.out``.

    Parameters
    ----------
    config : EstimateConfig, or a ResolvedEstimate (resolved once already: a sweep's run)
    progress : callable ``(done, total)``, optional
        Called as ray searches finish (one per fault, controller and ray; stored ones count as done).
    notes : callable ``(text)``, optional
        Told what the caller should know (a clamped worker count, a corrupt file moved aside).
    work : callable ``(done, total)``, optional
        Like ``progress``, in units of CPU cost (:data:`RAY_COST` per controller's ray): a rate and an
        ETA from it account for the controllers' different costs and for the dispatch order (largest first).
    guesses : dict, optional
        ``(fault, controller, ray) -> (r_lo, r_ncr)`` of a similar estimate (a sweep's previous point): each
        ray's search starts from it.  Only the counters (``n_sims``, ``n_steps``, ``n_bisect``) change.

    Returns
    -------
    pandas.DataFrame
        One row per (fault, controller, ray), schema in :mod:`doa.results.schema`; ``df.attrs`` holds the
        metadata (``config``, ``config_hash``, ``plant_hash``, ``version``, ``seed``, ``names``, ...) plus
        ``path``, ``computed`` and ``replaced`` (the hash of a replaced file of another configuration).

    Raises
    ------
    doa.core.signals.Interrupted
        On SIGTERM or SIGINT, after the finished rows are stored.

    Examples
    --------
    >>> from doa import EstimateConfig, estimate
    >>> df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:8"))  # doctest: +SKIP
    """
    est = config if isinstance(config, ResolvedEstimate) else resolve(config)
    if est.rays.kind == "strata":  # pilot, allocation, the rest
        from doa.estimator.strata import pending, two_stage

        if pending(est.rays):
            return two_stage(est, lambda e: estimate(e, progress, notes, work, guesses))
    config = est.config
    note = notes or (lambda text: None)
    for text in est.notes:
        note(text)
    plant = est.plant
    out = out_path(config.out_path(plant.name))  # a symbolic link: its target, one lock for both
    meta = lambda: estimate_metadata(est)  # noqa: E731  (pandas-free until the first part file is written)
    with output_lock(out):
        existed = out.exists()
        previous = check_output(out, "estimate", config.force)
        store = PartStore(est, out, lambda: _schema(plant, config.refine), meta, note)
        store.clean_temporaries()
        computed = 0
        rounds = Refiner(est, note) if config.refine else None  # refined grid rays: round after round
        while True:
            for attempt in range(PASSES):
                rows = store.load() if rounds is None else rounds.current(store.load())
                if attempt == 0 and (rounds is None or rounds.est.rays.count == rounds.K):
                    _report(est, rows.controller, progress, work)
                if len(rows) == est.n_tasks:
                    break
                out.parent.mkdir(parents=True, exist_ok=True)
                computed += _search(est, store, rows, progress, work, guesses or {},
                                    rounds.tag if rounds else None)
            else:
                raise ResultsError(f"{out}: rows still missing after {PASSES} passes")
            if rounds is None or not rounds.advance(rows):
                break
            est = store.est = rounds.est
        store.finish(rows)
    from doa.results.schema import read_results

    result = read_results(out)
    result.attrs["path"] = str(out)
    result.attrs["computed"] = computed
    if existed and previous != est.config_hash:
        result.attrs["replaced"] = previous or "not a doa estimate results file"
    return result


def _schema(plant, refine: int = 0):
    from doa.results.schema import schema

    return schema(plant.n, plant.k, {**__getattr__("BELIEF_COLUMNS"), **(refine_columns() if refine else {})})


def estimate_metadata(est: ResolvedEstimate) -> dict[str, str]:
    """Return the key-value metadata of the results files of ``est`` (see :mod:`doa.results.schema`)."""
    from doa.results.schema import plant_metadata
    from doa.results.volume import replicates

    meta = {"kind": "estimate", "version": __version__,
            "config": json.dumps(est.record, sort_keys=True, default=str), "config_hash": est.config_hash,
            "plant_hash": est.plant.content_hash, "seed": est.config.seed, **plant_metadata(est.plant)}
    if est.rays.kind == "sphere":  # randomised QMC directions: the volume interval's replicates
        meta["ray_replicates"] = str(replicates(est.rays.count))
        meta["ncr_volume"] = json.dumps(_ncr_volumes(est))
    if est.rays.kind == "strata":  # its bands, pool and counts per stage (doa.results.stratified)
        meta["ray_strata"] = json.dumps(est.rays.design.record())
    return meta


def _ncr_volumes(est: ResolvedEstimate) -> dict:
    """Return ``{fault: {controller: volume}}`` of the NCRs ``r_ncr`` comes from, where finite."""
    from doa.core.errors import DoaError

    cfg, out = est.config, {}
    for fault in est.faults:
        for ctl in est.controllers:
            try:
                loop = closed_loop(est.plant, fault, ctl, est.params_for(ctl), cfg.max_steps,
                                   believed=cfg.believed, detection_delay=cfg.detection_delay,
                                   rates=cfg.rates)
            except DoaError:
                continue
            vol = loop.ncr.volume
            if math.isfinite(vol):
                out.setdefault(fault, {})[ctl] = vol
    return out


def _total_cost(est: ResolvedEstimate) -> float:
    return sum(est.cost(c) for c in est.controllers) * len(est.faults) * est.rays.count


def _report(est: ResolvedEstimate, controllers, progress, work) -> None:
    """Tell the callbacks what is stored before the search starts."""
    if progress:
        progress(len(controllers), est.n_tasks)
    if work:
        work(float(sum(est.cost(c) for c in controllers)), _total_cost(est))


def _search(est: ResolvedEstimate, store: PartStore, stored: pd.DataFrame,
            progress: Callable[[int, int], None] | None, work: Callable[[float, float], None] | None,
            guesses: dict, tag: Callable[[dict], dict] | None = None) -> int:
    """Search every task not in ``stored``; rows go to part files as they arrive.  Returns the count.

    ``tag``: adds columns of the estimate's own to each row (a refined estimate's ``refine_round``).
    """
    have = stored_keys(stored)
    total, n_todo, total_cost = est.n_tasks, est.n_tasks - len(have), _total_cost(est)
    # consecutive rays share the worker's active-set cache: batches of up to 16, at least 4 per worker
    block = max(1, min(16, n_todo // (4 * est.jobs)))
    tasks = est.tasks(skip=have)
    if guesses:
        tasks = (t._replace(guess=guesses.get((t.fault, t.controller, t.ray))) for t in tasks)
    buffer: list[dict] = []
    state = {"done": len(have), "flushed": time.monotonic(), "cost": sum(est.cost(c) for _, c, _ in have)}

    def flush():
        if buffer:
            store.write_part(buffer)
            buffer.clear()
        state["flushed"] = time.monotonic()

    def take(row):
        buffer.append(tag(row) if tag else row)
        state["done"] += 1
        if len(buffer) >= PART_ROWS or time.monotonic() - state["flushed"] > PART_SECONDS:
            flush()
        if progress:
            progress(state["done"], total)
        if work:
            state["cost"] += est.cost(row["controller"])
            work(state["cost"], total_cost)

    gen = None
    with stop_on_signals():
        try:
            here = _Here(est, tasks, total_cost - state["cost"])
            for task in here:  # this process searches first: all of a small estimate, or until workers start
                take(ray_row(est, task))
            if not here.exhausted:
                from joblib import Parallel, delayed

                with _backend(est):
                    calls = (delayed(ray_row)(est, task) for task in tasks)
                    gen = Parallel(n_jobs=est.jobs, return_as="generator_unordered", batch_size=block)(calls)
                    for row in gen:
                        take(row)
            flush()
        except (KeyboardInterrupt, Stop) as exc:
            with signals_ignored():
                if gen is not None:
                    gen.close()  # joblib aborts: the workers are terminated
                flush()
            raise Interrupted(signal_number(exc), state["done"], total) from None
    return state["done"] - len(have)


class _Here:
    """The tasks this process searches itself before the local pool takes the rest (iterate it once).

    A local pool pays for itself only when the work is large: each worker first imports numpy, scipy and
    the estimator (~0.7 s of CPU on the 2-core development machine, on cores this process also needs).  So
    the search starts here; after :data:`PROBE_S` seconds the CPU seconds per cost unit measured so far
    (:data:`~doa.estimator.config.RAY_COST`) estimate the work left, and only if it is above
    :data:`POOL_MIN_S` is the pool started, this process searching on until its workers are ready; and only
    while this process gets :data:`SHARE_MIN` of a core (CPU over wall seconds so far): on a machine busy
    with other work the workers would get no core of their own, only their start-up and cold caches.
    Otherwise every task is searched here (``exhausted`` is then true), as with one job.  The Dask backend:
    nothing here, everything to the pool.
    """

    def __init__(self, est: ResolvedEstimate, tasks, todo_cost: float):
        self.est, self.tasks, self.todo_cost = est, tasks, todo_cost
        self.exhausted = False

    def __iter__(self):
        est = self.est
        if est.config.backend != "loky":
            return
        if est.jobs < 2:  # one job: every task here, without joblib
            while (task := self._take()) is not None:
                yield task
            return
        if POOL_MIN_S > 0 and not pool_started():
            # the first PROBE_S seconds fill the active-set caches (their rays cost 2-3 times the later ones
            # and made small estimates start a pool): the work left is extrapolated from the rays after them
            t0, c0, cost, warm = time.perf_counter(), time.process_time(), 0.0, None
            while (task := self._take()) is not None:
                yield task
                cost += est.cost(task.controller)
                wall = time.perf_counter() - t0
                if wall < PROBE_S:
                    continue
                if warm is None:  # the warm-up ends here
                    t0, c0, warm = time.perf_counter(), time.process_time(), cost
                    continue
                cpu = time.process_time() - c0  # the work in CPU seconds; and a busy machine (a low share of
                # a core) gives workers no core of their own: they would only add start-up and cold caches
                if cpu >= SHARE_MIN * wall and (self.todo_cost - cost) * cpu / (cost - warm) > POOL_MIN_S:
                    break
            if self.exhausted:
                return
        prestart(est.jobs)
        while pool_starting() and (task := self._take()) is not None:
            yield task

    def _take(self):
        task = next(self.tasks, None)
        self.exhausted = task is None
        return task


def _backend(est: ResolvedEstimate):
    """Joblib's local process pool, or a Dask cluster through joblib's Dask backend."""
    config = est.config
    if config.backend == "dask":
        try:
            from distributed import Client
        except ImportError:
            raise JobError("backend 'dask' needs the distributed extra: "
                           "pip install '.[distributed]'") from None
        client = Client(config.scheduler)
        return _DaskContext(client)
    wait_warm()  # workers started early (doa.estimator.pool.prestart) are reused, already warm
    return local_backend()  # each worker watches its parent from its start: it exits when this process dies


class _DaskContext:
    """Run joblib on a Dask client for the duration of a ``with`` block, then close the client."""

    def __init__(self, client):
        from joblib import parallel_config

        self.client = client
        self.cfg = parallel_config(backend="dask")

    def __enter__(self):
        self.cfg.__enter__()
        return self

    def __exit__(self, *exc):
        self.cfg.__exit__(*exc)
        self.client.close()
        return False


def config_dict(config: EstimateConfig) -> dict:
    """Return a JSON-friendly view of the configuration."""
    return asdict(config)
