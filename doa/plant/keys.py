"""The keys a plant definition may hold, their limits, and the field reader that enforces them.

A plant definition (a plant file, or the dictionary :meth:`doa.plant.model.Plant.from_state_space` builds) is
strict: a key that is not listed here for its table is an error naming the valid keys of that table, with a
"did you mean" for near misses (the reader, :class:`doa.core.fields.FieldReader`, is the one of every job
table too).  The tables of this module are the reference that ``docs/plant-format.md`` is tested against; the
keys of each model and effectiveness kind are declared with its builder (:mod:`doa.plant.reader`).

Sizes that could make the tool allocate absurd memory are bounded (:data:`MAX_HORIZON`,
:data:`MAX_DELAY`, :data:`MAX_STATES`, :data:`MAX_NAME`).
"""

from __future__ import annotations

import re

from doa.core.fields import MAX_NAME, FieldReader, check_keys  # noqa: F401  (the plant tables' reader)

MAX_HORIZON = 1000  # controller.N: the condensed QP has N·d (FCA) or N·m (standard) variables
MAX_DELAY = 1000  # model.delay, samples: each delay sample is one state
MAX_STATES = 2000  # states of a realised transfer matrix
NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*")  # plant and fault names: used in file names

TOP_KEYS = {
    "name": "plant name (letters, digits, `_ . + -`; used in result and figure file names)",
    "description": "one line shown by `doa plants`",
    "sampling_time": "sampling time Ts in seconds (> 0); the ZOH step of continuous models",
    "output_names": "k names of the outputs `y = C x` (default `y1 … yk`)",
    "actuator_names": "m names of the actuators (default `u1 … um`)",
    "output_units": ("k units of the outputs, as figures label their axes (`rad`, `rad/s` and `rad/s^2` are "
                     "drawn in degrees; optional, default none)"),
    "actuator_units": "m units of the actuator positions (same conventions; optional)",
    "virtual_units": "d units of the virtual controls `v = B u` (same conventions; optional)",
    "state_units": "n units of the states (same conventions; optional; trajectories and tables show them)",
    "model": "table: the dynamics `x+ = A x + B_v v`, `y = C x` (a `kind` and its keys)",
    "effectiveness": "table: the control effectiveness `v = B u` (a `kind` and its keys)",
    "limits": "table: the nominal actuator limits",
    "faults": "table of tables: the named actuator conditions (default: one fault `none`)",
    "controller": "table: MPC horizon and weights (optional)",
    "disturbances": "table of tables: named bounded additive disturbance sets (optional, default none)",
}

LIMITS_KEYS = {
    "lo": "m lower position limits",
    "hi": "m upper position limits",
    "lo_deg": "`lo` in degrees (converted to radians)",
    "hi_deg": "`hi` in degrees (converted to radians)",
    "rate": "m positive rate limits, units per second (optional; static actuators without)",
    "rate_deg": "`rate` in degrees per second",
}

FAULT_KEYS = {
    "description": "one line describing the condition",
    "lo": "m lower limits replacing the nominal ones",
    "hi": "m upper limits replacing the nominal ones",
    "lo_deg": "`lo` in degrees",
    "hi_deg": "`hi` in degrees",
    "rate": "m rate limits replacing the nominal ones",
    "rate_deg": "`rate` in degrees per second",
    "stuck": "list of stuck actuators, each `{actuator = i, position = p}`",
    "effectiveness": "m gains k in [0, 1]: the plant applies `B diag(k) u` (k = 0: a lost actuator)",
}

DISTURBANCE_KEYS = {
    "description": "one line describing the disturbance",
    "lo": "q lower bounds of w",
    "hi": "q upper bounds of w (lo <= hi)",
    "E": "n×q input matrix: the plant is `x+ = A x + B_v v + E w` (default the identity, q = n); or "
         "`\"Bv\"`: a disturbance on the virtual controls, `x+ = A x + B_v (v + w)` (q = d), what a plant "
         "given as a transfer matrix can say",
}

STUCK_KEYS = {
    "actuator": "1-based actuator number",
    "position": "the position it is stuck at",
    "position_deg": "`position` in degrees",
}

CONTROLLER_KEYS = {
    "N": f"horizon, an integer in 1..{MAX_HORIZON} (default 10)",
    "Q": ("k×k output weight: a positive scalar (times I), a positive diagonal vector or an SPD matrix "
          "(default 1)"),
    "R_v": "d×d virtual-control weight of FCA-MPC (same forms, default 1)",
    "R_u": "m×m actuator weight of standard MPC (same forms, default 1)",
    "W_p": "m×m weight of the pseudo-inverse allocator (same forms, default 1)",
}
