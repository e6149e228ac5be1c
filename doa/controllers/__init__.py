"""Controllers, pluggable by name: ``make_controller(name, plant, fault, **params)``.

The protocols (:class:`Controller`, :class:`Estimable`) and the public registry lookups are in
:mod:`doa.controllers.protocols`; importing this package registers ``fca``, ``standard``, ``unconstrained``
``dynamic-fca``, ``fca-terminal`` and ``standard-terminal``.
"""

from doa.controllers import (
    comparators,  # noqa: F401  (registers unconstrained, dynamic-fca)
    mpc,  # noqa: F401  (registers fca, standard)
    terminal,  # noqa: F401  (registers fca-terminal, standard-terminal)
)
from doa.controllers.protocols import (
    Controller,
    Estimable,
    Move,
    check_estimable,
    controller_class,
    controller_names,
    controller_params,
    estimable_controllers,
    is_estimable,
    make_controller,
    register,
    resolve_controllers,
)
from doa.core.outcomes import SOLVED

__all__ = ["SOLVED", "Controller", "Estimable", "Move", "check_estimable", "controller_class",
           "controller_names", "controller_params", "estimable_controllers", "is_estimable",
           "make_controller", "register", "resolve_controllers"]
