"""doa: domain-of-attraction estimation for feasible-control-allocation MPC on over-actuated systems."""

__version__ = "0.1.0"

from .batch import EstimateConfig, estimate  # noqa: E402
from .plant import load_plant  # noqa: E402

__all__ = ["EstimateConfig", "estimate", "load_plant", "__version__"]
