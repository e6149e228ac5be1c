"""Foundations every stage stands on: errors, outcomes, atomic writes, locks, signals, job files, fields.

The field reader (``fields``) reads every table a user writes.

Modules: ``atomic``, ``errors``, ``fields``, ``jobfiles``, ``lazy``, ``locking``, ``outcomes``, ``outputs``
(the output discipline every command asks), ``signals``.  The names
below are loaded on first use (importing the package imports none of its modules), so a worker pays only for
what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "atomic_path": "atomic",
    "save_figure": "atomic",
    "write_bytes": "atomic",
    "write_text": "atomic",
    "AllocatorError": "errors",
    "ControllerError": "errors",
    "CorruptResults": "errors",
    "DoaError": "errors",
    "FaultError": "errors",
    "JobError": "errors",
    "MarginError": "errors",
    "PlantError": "errors",
    "ResultsError": "errors",
    "ScenarioError": "errors",
    "unknown_name": "errors",
    "FieldReader": "fields",
    "check_keys": "fields",
    "JOB_KINDS": "jobfiles",
    "check_sweep_size": "jobfiles",
    "find_job": "jobfiles",
    "job_path": "jobfiles",
    "shipped_job": "jobfiles",
    "shipped_jobs": "jobfiles",
    "read_job": "jobfiles",
    "OutputBusy": "locking",
    "output_lock": "locking",
    "verify_held": "locking",
    "OutputRefused": "outputs",
    "claim": "outputs",
    "env_number": "outputs",
    "out_path": "outputs",
    "BOUNDED": "outcomes",
    "NO_CERTIFICATE": "outcomes",
    "NO_EQUILIBRIUM": "outcomes",
    "OK_SIMULATED": "outcomes",
    "RAY_STATUSES": "outcomes",
    "SOLVED": "outcomes",
    "SOLVER_FAILED": "outcomes",
    "solver_failed": "outcomes",
    "Interrupted": "signals",
    "Stop": "signals",
    "signal_number": "signals",
    "signals_ignored": "signals",
    "stop_on_signals": "signals",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
