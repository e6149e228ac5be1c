"""The one field reader of every table a user writes: plant files, and the job tables of every kind.

:class:`FieldReader` gives typed access to the fields of a table; every error is one line naming the
source (a file), the field, the value received (cut to 200 characters) and what was expected, raised as
the reader's ``error`` class (a :class:`~doa.core.errors.DoaError`: :class:`~doa.core.errors.PlantError` for
plant definitions, :class:`~doa.core.errors.JobError` and its subclasses for job files).
:meth:`FieldReader.known` refuses unknown fields of a job table (listing the valid ones); :func:`check_keys`
the unknown keys of a plant table (with a "did you mean" for near misses).
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping

import numpy as np

from doa.core.errors import DoaError, PlantError

MAX_NAME = 64  # characters of a plant, fault, state, output or actuator name
REQUIRED = ...  # the default of a field that must be given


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
    """Typed field access; errors name the source, the field, the value received and what was expected.

    ``where`` is the source named first in every message (a file path, or ``plant 'name'``); ``error`` the
    exception class raised (default :attr:`error`, :class:`~doa.core.errors.PlantError`).
    """

    error: type[DoaError] = PlantError

    def __init__(self, where, error: type[DoaError] | None = None):
        self.where = str(where)
        if error is not None:
            self.error = error

    def known(self, table: Mapping, valid, table_name: str) -> None:
        """Refuse the fields of ``table`` not in ``valid`` in one line (``unknown field(s) [...] in [x]``)."""
        unknown = sorted(set(table) - set(valid))
        if unknown:
            raise self.error(f"{self.where}: unknown field(s) {unknown} in {table_name}; "
                             f"valid: {', '.join(sorted(valid))}")

    def typed(self, table: Mapping, key: str, prefix: str, kind, what: str, default=REQUIRED):
        """Return ``table[key]`` if it is a ``kind`` (a type or tuple of types; a bool is no number).

        A missing key is an error unless a default is given.
        """
        v = self.get(table, key, prefix, default)
        if key not in table:
            return v
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if not isinstance(v, kinds) or (isinstance(v, bool) and bool not in kinds):
            self.fail(prefix + key, v, what)
        return v

    def fail(self, fieldname: str, got, expected: str):
        """Raise the one-line error for ``fieldname``."""
        raise self.error(f"{self.where}: field '{fieldname}': got {_fmt(got)}, expected {expected}")

    def get(self, table: Mapping, key: str, prefix: str, default=...):
        """``table[key]``; a missing key is an error unless a default is given."""
        if key not in table:
            if default is ...:
                raise self.error(f"{self.where}: missing required field '{prefix}{key}'")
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
            if arr.dtype.kind not in "iuf" or _holds_bool(value):  # [true, 1.0] would read as [1.0, 1.0]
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
            raise self.error(f"{self.where}: fields '{prefix}{key}' and '{prefix}{key}_deg' both given; "
                             f"expected one of them")
        if key in table:
            return self.matrix(table[key], prefix + key, (m,), ndim=1)
        if key + "_deg" in table:
            return np.deg2rad(self.matrix(table[key + "_deg"], prefix + key + "_deg", (m,), ndim=1))
        return default


def _holds_bool(value) -> bool:
    """Whether a (nested) list holds a boolean anywhere (numpy would read ``true`` as 1.0)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, (bool, np.bool_)):
            return True
        if isinstance(v, (list, tuple)):
            stack.extend(v)
    return False
