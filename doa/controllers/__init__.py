"""Controllers, pluggable by name: ``make_controller(name, plant, fault, **params)``."""

from . import (
    comparators,  # noqa: F401  (registers unconstrained, dynamic-fca)
    mpc,  # noqa: F401  (registers fca, standard)
)
from .base import SOLVED, Controller, Move, controller_names, make_controller, register

__all__ = ["SOLVED", "Controller", "Move", "controller_names", "make_controller", "register"]
