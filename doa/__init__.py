"""doa: domain-of-attraction estimation for feasible-control-allocation MPC on over-actuated systems."""

__version__ = "0.1.0"
