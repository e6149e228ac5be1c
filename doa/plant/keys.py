"""The keys a plant definition may hold, their limits, and the field reader that enforces them.

A plant definition (a plant file, or the dictionary :meth:`doa.plant.model.Plant.from_state_space` builds) is
strict: a key that is not listed here for its table is an error naming the valid keys of that table, with a
"did you mean" for near misses.  The tables of this module are the reference that ``docs/plant-format.md``
is tested against; the keys of each model and effectiveness kind are declared with its builder
(:mod:`doa.plant.reader`).

Sizes that could make the tool allocate absurd memory are bounded (:data:`MAX_HORIZON`,
:data:`MAX_DELAY`, :data:`MAX_STATES`, :data:`MAX_NAME`).
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping

import numpy as np

from doa.core.errors import PlantError

MAX_HORIZON = 1000  # controller.N: the condensed QP has N·d (FCA) or N·m (standard) variables
MAX_DELAY = 1000  # model.delay, samples: each delay sample is one state
MAX_STATES = 2000  # states of a realised transfer matrix
MAX_NAME = 64  # characters of a plant, fault, state, output or actuator name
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
    "E": "n×q input matrix: the plant is `x+ = A x + B_v v + E w` (default the identity, q = n)",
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


def check_keys(table: Mapping, valid: Mapping | set, where: str, prefix: str, table_name: str) -> None:
    """Raise :class:`PlantError` for the first key of ``table`` not in ``valid`` (with a near-miss hint)."""
    for key in table:
        if key in valid:
            continue
        names = [str(v) for v in valid]
        close = ([v for v in names if v.lower() == str(key).lower()]
                 or difflib.get_close_matches(str(key), names, n=1, cutoff=0.6)
                 or [v for v in names if len(str(key)) >= 2 and v.startswith(str(key))][:1])
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise PlantError(f"{where}: unknown key '{prefix}{key}'{hint}; valid keys of {table_name}: "
                         f"{', '.join(valid)}")


def _fmt(value) -> str:
    """Return a short repr of a received value (long structures are cut: error messages stay one line)."""
    text = repr(value).replace("\n", " ")
    return text if len(text) <= 200 else text[:197] + "..."


class FieldReader:
    """Typed field access; errors name the source, the field, the value received and what was expected."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, fieldname: str, got, expected: str):
        """Raise the one-line error for ``fieldname``."""
        raise PlantError(f"{self.where}: field '{fieldname}': got {_fmt(got)}, expected {expected}")

    def get(self, table: Mapping, key: str, prefix: str, default=...):
        """``table[key]``; a missing key is an error unless a default is given."""
        if key not in table:
            if default is ...:
                raise PlantError(f"{self.where}: missing required field '{prefix}{key}'")
            return default
        return table[key]

    def table(self, parent: Mapping, key: str, prefix: str, default=...) -> dict:
        """Return a sub-table (a dict); anything else is an error."""
        value = self.get(parent, key, prefix, default)
        if not isinstance(value, Mapping):
            self.fail(prefix + key, value, "a table")
        return dict(value)

    def number(self, value, fieldname: str, expected: str, lo: float = -math.inf, hi: float = math.inf,
               lo_open: bool = False) -> float:
        """Return a finite real in ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``); booleans are not numbers."""
        ok = isinstance(value, (int, float, np.integer, np.floating)) and \
            not isinstance(value, (bool, np.bool_))
        if ok:
            v = float(value)
            ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
        if not ok:
            self.fail(fieldname, value, expected)
        return float(value)

    def integer(self, value, fieldname: str, lo: int, hi: int, what: str) -> int:
        """Return an integer in ``lo..hi``."""
        if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)) or \
                not lo <= value <= hi:
            self.fail(fieldname, value, f"{what} in {lo}..{hi}")
        return int(value)

    def string(self, value, fieldname: str, pattern: re.Pattern | None = None) -> str:
        """Return a string of at most :data:`MAX_NAME` characters (matching ``pattern`` when given)."""
        if not isinstance(value, str) or (pattern is not None and not (len(value) <= MAX_NAME
                                                                        and pattern.fullmatch(value))):
            self.fail(fieldname, value, "a string" if pattern is None else
                      f"a name of at most {MAX_NAME} letters, digits or _ . + - (not starting with . + -)")
        return value

    def names(self, value, fieldname: str, count: int) -> tuple[str, ...]:
        """Return a list of ``count`` distinct non-empty strings of at most :data:`MAX_NAME` characters."""
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            self.fail(fieldname, value, f"a list of {count} names")
        if len(value) != count:
            self.fail(fieldname, f"{len(value)} names", f"{count} names")
        for v in value:
            if not isinstance(v, str) or not 0 < len(v) <= MAX_NAME:
                self.fail(fieldname, v, f"a non-empty string of at most {MAX_NAME} characters")
        if len(set(value)) != len(value):
            dup = next(v for v in value if list(value).count(v) > 1)
            self.fail(fieldname, dup, "distinct names")
        return tuple(value)

    def units(self, value, fieldname: str, count: int) -> tuple[str, ...]:
        """Return a list of ``count`` unit strings of at most :data:`MAX_NAME` characters (empty allowed)."""
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            self.fail(fieldname, value, f"a list of {count} unit strings")
        if len(value) != count:
            self.fail(fieldname, f"{len(value)} units", f"{count} units")
        for v in value:
            if not isinstance(v, str) or len(v) > MAX_NAME:
                self.fail(fieldname, v, f"a unit string of at most {MAX_NAME} characters")
        return tuple(value)

    def matrix(self, value, fieldname: str, shape=None, ndim: int = 2) -> np.ndarray:
        """Return a finite real array of ``ndim`` dimensions (and ``shape`` when given)."""
        what = "a numeric matrix with rows of equal length" if ndim == 2 else "a numeric vector"
        try:
            arr = np.asarray(value)
            if arr.dtype.kind not in "iuf":
                raise TypeError
            arr = arr.astype(float)
        except (TypeError, ValueError):
            self.fail(fieldname, value, what)
        if arr.ndim != ndim:
            self.fail(fieldname, value, f"a {ndim}-D array")
        if shape is not None and arr.shape != tuple(shape):
            self.fail(fieldname, f"shape {arr.shape}", f"shape {tuple(shape)}")
        if not np.all(np.isfinite(arr)):
            self.fail(fieldname, value, "finite numbers")
        return arr

    def weight(self, value, fieldname: str, size: int) -> np.ndarray:
        """Return a weight, shape (size, size), from a positive scalar (× I), a vector or an SPD matrix."""
        if np.ndim(value) == 0:
            return self.number(value, fieldname, "a positive finite scalar, vector or matrix", 0.0,
                               lo_open=True) * np.eye(size)
        if np.ndim(value) == 1:
            diag = self.matrix(value, fieldname, (size,), ndim=1)
            if np.any(diag <= 0):
                self.fail(fieldname, diag.tolist(), "positive diagonal entries")
            return np.diag(diag)
        W = self.matrix(value, fieldname, (size, size))
        if not np.allclose(W, W.T) or np.linalg.eigvalsh((W + W.T) / 2).min() <= 0:
            self.fail(fieldname, W.tolist(), "a symmetric positive definite matrix")
        return W

    def vector(self, table: Mapping, key: str, prefix: str, m: int, default=None):
        """``key`` or ``key_deg`` (converted to radians) as a length-m vector; both at once is an error."""
        if key in table and key + "_deg" in table:
            raise PlantError(f"{self.where}: fields '{prefix}{key}' and '{prefix}{key}_deg' both given; "
                             f"expected one of them")
        if key in table:
            return self.matrix(table[key], prefix + key, (m,), ndim=1)
        if key + "_deg" in table:
            return np.deg2rad(self.matrix(table[key + "_deg"], prefix + key + "_deg", (m,), ndim=1))
        return default
