"""The DAQP backend of :mod:`doa.qp.backend`: a dual active-set solver (C), hot-started from an active set.

DAQP (Arnström, Bemporad, Axehill, IEEE TAC 2022) solves ``min ½x'Hx + f'x`` subject to simple bounds on the
first variables and two-sided rows ``bl <= A x <= bu``; each constraint carries a ``sense`` flag, which is
also how a solve is hot-started: a row flagged active (upper, or lower) starts in the working set.  Its
answer is the exact solution of its final working set (to the rounding of its LDL' factors), and its
multipliers say which rows are active (positive: upper bound, negative: lower bound).  This module is the
only one that names daqp.

The package uses it for the miss path of the exact active-set cache
(:class:`doa.controllers.base.CondensedMPC`), hot-started from the cache's last accepted active set; the
set it returns is then rebuilt exactly by :mod:`doa.qp.fastqp` and checked, and when DAQP fails or its set
does not check, the interior-point backend (piqp) solves instead.
"""

from __future__ import annotations

import daqp
import numpy as np

from doa.core.outcomes import SOLVED, solver_failed
from doa.qp.result import QPResult

ACTIVE, LOWER, EQUALITY = 1, 2, 4 + 1  # DAQP sense bits: in the working set, at its lower bound; equality row
EXITFLAGS = {1: "optimal", 2: "soft_optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
             -4: "iteration_limit", -5: "nonconvex", -6: "overdetermined_start", -7: "setup_failed"}
PRIMAL_TOL = 1e-11  # DAQP's primal feasibility tolerance (its default, 1e-6, is far above the cache's 1e-10)
DUAL_TOL = 1e-12


class DaqpBackend:
    """DAQP's ``Model`` behind :class:`doa.qp.backend.QPBackend`, with :meth:`hot_start`.

    Bounds ``box_lo <= z <= box_hi`` are DAQP's simple bounds, rows ``lo <= G z <= hi`` its constraint rows,
    ``A z = b`` rows flagged as equalities.  ``eps`` sets nothing here (an active-set solver ends exactly on
    its working set); ``max_iter`` is DAQP's iteration limit.
    """

    name = "daqp"

    def __init__(self, eps: float = 0.0, max_iter: int = 500):
        self.model = daqp.Model()
        self.max_iter = max(int(max_iter), 1)
        self.n_box = self.n_G = 0
        self.base_sense = None
        self.sense = None

    def setup(self, P, c, *, G=None, lo=None, hi=None, box_lo=None, box_hi=None, A=None, b=None) -> None:
        """Set DAQP up: simple bounds first, then the ``G`` rows, then the equality rows."""
        n = np.shape(P)[0]
        rows, bu, bl, sense = [], [], [], []
        if box_lo is not None or box_hi is not None:
            self.n_box = n
            bl.append(np.full(n, -np.inf) if box_lo is None else np.asarray(box_lo, dtype=float))
            bu.append(np.full(n, np.inf) if box_hi is None else np.asarray(box_hi, dtype=float))
            sense.append(np.where(bl[-1] == bu[-1], EQUALITY, 0))
        if G is not None:
            G = np.asarray(G, dtype=float)
            self.n_G = G.shape[0]
            rows.append(G)
            bl.append(np.asarray(lo, dtype=float))
            bu.append(np.asarray(hi, dtype=float))
            sense.append(np.where(bl[-1] == bu[-1], EQUALITY, 0))
        if A is not None:
            A = np.asarray(A, dtype=float)
            rows.append(A)
            bl.append(np.asarray(b, dtype=float))
            bu.append(np.asarray(b, dtype=float))
            sense.append(np.full(A.shape[0], EQUALITY))
        self.A = np.vstack(rows) if rows else np.zeros((0, n))
        self.bl, self.bu = np.concatenate(bl), np.concatenate(bu)
        self.base_sense = np.concatenate(sense).astype(np.int32) if sense else np.zeros(0, dtype=np.int32)
        self.sense = self.base_sense.copy()
        self.P, self.c = np.ascontiguousarray(P, dtype=float), np.ascontiguousarray(c, dtype=float)
        self._setup()

    def _setup(self) -> None:
        self.model = daqp.Model()
        flag, _ = self.model.setup(self.P, self.c, np.ascontiguousarray(self.A), self.bu, self.bl, self.sense)
        self.model.settings = {"primal_tol": PRIMAL_TOL, "dual_tol": DUAL_TOL, "iter_limit": self.max_iter}
        self.setup_flag = flag

    def update(self, *, P=None, c=None, G=None, lo=None, hi=None, box_lo=None, box_hi=None, A=None,
               b=None) -> None:
        """Change the data; a new ``P`` or matrix sets DAQP up again (its factors depend on them)."""
        nb = self.n_box
        if box_lo is not None:
            self.bl[:nb] = box_lo
        if box_hi is not None:
            self.bu[:nb] = box_hi
        if lo is not None:
            self.bl[nb:nb + self.n_G] = lo
        if hi is not None:
            self.bu[nb:nb + self.n_G] = hi
        if b is not None:
            self.bl[nb + self.n_G:] = b
            self.bu[nb + self.n_G:] = b
        if G is not None:
            self.A[:self.n_G] = G
        if A is not None:
            self.A[self.n_G:] = A
        if c is not None:
            self.c = np.ascontiguousarray(c, dtype=float)
        if P is not None or G is not None or A is not None:
            if P is not None:
                self.P = np.ascontiguousarray(P, dtype=float)
            self._setup()
        elif box_lo is None and box_hi is None and lo is None and hi is None and b is None:
            self.model.update(f=self.c)  # the working set of the last solve is the next one's start
        else:
            self.model.update(f=self.c, bupper=self.bu, blower=self.bl)

    def hot_start(self, sides: np.ndarray | None = None, box_sides: np.ndarray | None = None) -> None:
        """Start the next solve from this active set (int8 sides of the ``G`` rows and of the box)."""
        s = self.base_sense.copy()
        for off, sd in ((self.n_box, sides), (0, box_sides)):
            if sd is None:
                continue
            sd = np.asarray(sd)
            seg = s[off:off + sd.size]
            free = seg != EQUALITY
            seg[free & (sd > 0)] = ACTIVE
            seg[free & (sd < 0)] = ACTIVE | LOWER
        self.sense = s
        self.model.update(sense=s)

    def solve(self) -> QPResult:
        """Solve; the sides come from the signs of DAQP's multipliers."""
        x, _, flag, info = self.model.solve()
        x = np.array(x, dtype=float)
        if flag != 1:
            return QPResult(x, solver_failed(f"daqp_{EXITFLAGS.get(flag, flag)}"), None, None, flag == -4)
        lam = np.asarray(info["lam"], dtype=float)
        sides = np.sign(lam).astype(np.int8)
        nb = self.n_box
        return QPResult(x, SOLVED, sides[nb:nb + self.n_G] if self.n_G else None,
                        sides[:nb] if nb else None, False)
