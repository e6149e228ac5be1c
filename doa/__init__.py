"""doa: domain-of-attraction estimation for feasible-control-allocation MPC on over-actuated systems.

``from doa import Plant, EstimateConfig, estimate, load_plant`` — loaded on first use, so that a worker
process importing ``doa.estimator.worker`` does not pay for pandas, pyarrow and joblib.  Also here:
``read_results`` (a results file, verified, ``df.attrs`` its metadata) and ``summarize`` (its domain sizes).
"""

from doa._version import __version__

__all__ = ["EstimateConfig", "Plant", "estimate", "load_plant", "read_results", "summarize", "__version__"]

_EXPORTS = {"EstimateConfig": "doa.estimator.batch", "estimate": "doa.estimator.batch",
            "Plant": "doa.plant.model", "load_plant": "doa.plant.model",
            "read_results": "doa.results.schema", "summarize": "doa.results.metrics"}


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'doa' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_EXPORTS])
