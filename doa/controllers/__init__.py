"""Controllers, pluggable by name: ``make_controller(name, plant, fault, **params)``.

The protocols (:class:`Controller`, :class:`Estimable`), the registry and its lookups are in
:mod:`doa.controllers.protocols`.  Importing this package imports every controller module, and each
registers its controllers with what they are (``@register(name, label=, color=, ray_cost=, sweep=)``):
``fca``, ``standard`` (:mod:`~doa.controllers.mpc`), ``unconstrained`` and ``dynamic-fca``
(:mod:`~doa.controllers.comparators`), ``fca-terminal`` and ``standard-terminal``
(:mod:`~doa.controllers.terminal`).  A new controller is its own module plus one line below.
"""

from doa.controllers import (
    comparators,  # noqa: F401  (registers unconstrained, dynamic-fca)
    mpc,  # noqa: F401  (registers fca, standard)
    terminal,  # noqa: F401  (registers fca-terminal, standard-terminal)
)
from doa.controllers.protocols import (
    COLORS,
    LABELS,
    RAY_COST,
    Controller,
    ControllerInfo,
    Estimable,
    Move,
    check_estimable,
    controller_class,
    controller_info,
    controller_names,
    controller_params,
    estimable_controllers,
    is_estimable,
    make_controller,
    register,
    resolve_controllers,
    sweep_params,
    sweep_type,
    unregister,
)
from doa.core.outcomes import SOLVED

__all__ = ["COLORS", "LABELS", "RAY_COST", "SOLVED", "Controller", "ControllerInfo", "Estimable", "Move",
           "check_estimable", "controller_class", "controller_info", "controller_names", "controller_params",
           "estimable_controllers", "is_estimable", "make_controller", "register", "resolve_controllers",
           "sweep_params", "sweep_type", "unregister"]
