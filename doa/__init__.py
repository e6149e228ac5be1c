"""doa: domain-of-attraction estimation for feasible-control-allocation MPC on over-actuated systems.

``from doa import EstimateConfig, estimate, load_plant`` — loaded on first use, so that a worker process
importing ``doa.estimator.worker`` does not pay for pandas, pyarrow and joblib.
"""

from doa._version import __version__

__all__ = ["EstimateConfig", "estimate", "load_plant", "__version__"]


def __getattr__(name):
    if name in ("EstimateConfig", "estimate"):
        from doa.estimator import batch

        return getattr(batch, name)
    if name == "load_plant":
        from doa.plant.model import load_plant

        return load_plant
    raise AttributeError(f"module 'doa' has no attribute {name!r}")
