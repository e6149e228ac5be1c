"""What a controller is, what it declares it can do, and the registry that finds it by name.

* :class:`Controller` — ``step(x, u_prev, ref) -> Move``: all a simulation needs.
* :class:`Estimable` — what the estimator's certificates need (``doa/loop/certificates.py``): the admissible
  set of virtual controls (``v_range``), the affine law near the origin (``A_cl``, ``a_cl``) and the region
  where that law holds (``free_region``).  A class says it offers them with ``estimable = True``; an instance
  whose parameters take that away (e.g. a rate-dependent allocator) sets ``estimable = False`` and
  ``not_estimable_reason``.
* The registry: :func:`register` (class decorator) records what a controller is, beside its class: its
  label and colour in figures and tables, the relative CPU cost of one of its rays (the dispatch order and
  the progress ETA) and the parameters a ``[sweep]`` may vary (:class:`ControllerInfo`).  The lookups:
  :func:`controller_names`, :func:`estimable_controllers`, :func:`controller_class`, :func:`controller_info`,
  :func:`controller_params`, :func:`make_controller`, :func:`resolve_controllers` (``--controller`` /
  ``controllers = [...]`` names with the aliases ``all`` and ``both``), and the live read-only tables
  :data:`LABELS`, :data:`COLORS`, :data:`RAY_COST` (name -> that field of every registered controller).
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, Iterable, NamedTuple, Protocol, runtime_checkable

import numpy as np

from doa.core.errors import ControllerError, unknown_name
from doa.plant.step import attainable_range  # noqa: F401  (re-exported: the controllers' admissible sets)

if TYPE_CHECKING:
    from doa.plant.actuators import ActuatorCondition
    from doa.plant.model import Plant

# names the estimator accepts besides the registered estimable controllers
ALIASES = {"both": ("fca", "standard")}  # "all" expands to every estimable controller
NOT_ESTIMATOR_ARGS = ("self", "plant", "fault")  # constructor arguments that are not controller parameters


class Move(NamedTuple):
    """One controller decision.

    v_d : ndarray (d,) desired virtual control; u : ndarray (m,) actuator commands;
    status : ``"solved"`` or ``"solver_failed:<piqp status>"``.
    """

    v_d: np.ndarray
    u: np.ndarray
    status: str


class Controller(Protocol):
    """What the simulator needs of a controller."""

    name: str

    def step(self, x: np.ndarray, u_prev: np.ndarray | None = None, ref: np.ndarray | None = None) -> Move:
        """Decide the move at state ``x`` (n,); ``u_prev`` (m,) last position; ``ref`` (N k,) outputs."""


@runtime_checkable
class Estimable(Protocol):
    """What the estimator needs of a controller, declared by the controller (never inferred).

    Attributes
    ----------
    estimable : bool
        True on a class that offers the members below; an instance may set it False (then
        ``not_estimable_reason`` says why).
    A_cl : (n, n), a_cl : (n,)
        The closed loop ``x+ = A_cl x + a_cl`` wherever the state is in :meth:`free_region`.
    """

    estimable: ClassVar[bool]
    A_cl: np.ndarray
    a_cl: np.ndarray

    def v_range(self, c: np.ndarray) -> tuple[float, float]:
        """``(min, max)`` of ``c'v`` over every virtual control ``v = B_eff u`` the controller can make."""

    def free_region(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(Gx, lo, hi)``: the states ``lo <= Gx x <= hi`` where no constraint is active."""


def is_estimable(ctl) -> bool:
    """Whether the controller instance ``ctl`` declares every :class:`Estimable` member."""
    return isinstance(ctl, Estimable) and getattr(ctl, "estimable", False) is True


SWEEP_TYPES = (int, float, str, "json")  # a sweepable parameter's values: their results column's type


@dataclass(frozen=True)
class ControllerInfo:
    """What the package knows of a registered controller besides its class (given to :func:`register`).

    label : its name in figures, legends and tables; color : its matplotlib colour in figures (None: the
    figure picks a spare one); ray_cost : the CPU cost of one of its rays relative to an FCA-MPC ray (the
    estimator dispatches the costliest rays first and weighs the progress ETA by it); sweep : the parameters
    a ``[sweep]`` may vary for it, each with the type of its results column (:data:`SWEEP_TYPES`: ``int``,
    ``float``, ``str``, or ``"json"`` for a list or matrix stored as JSON text).
    """

    name: str
    cls: type
    label: str
    color: str | None = None
    ray_cost: float = 1.0
    sweep: Mapping[str, object] = field(default_factory=dict)


_REGISTRY: dict[str, type] = {}
_INFO: dict[str, ControllerInfo] = {}


def register(name: str, *, label: str | None = None, color: str | None = None, ray_cost: float = 1.0,
             sweep: Mapping[str, object] | None = None):
    """Register a controller class under ``name`` with what it is (:class:`ControllerInfo`): a decorator.

    ``label`` defaults to ``name``.  Every ``sweep`` parameter must be a constructor argument of the class
    (checked here, at import), with one of :data:`SWEEP_TYPES`, the same for every controller that declares
    it (the results have one column per parameter).
    """

    def deco(cls):
        sweep_ = dict(sweep or {})
        accepted = set(inspect.signature(cls.__init__).parameters) - set(NOT_ESTIMATOR_ARGS)
        for key, kind in sweep_.items():
            if key not in accepted:
                raise TypeError(f"register({name!r}): sweep parameter {key!r} is not an argument of "
                                f"{cls.__name__}")
            if kind not in SWEEP_TYPES:
                raise TypeError(f"register({name!r}): sweep parameter {key!r} has type {kind!r}, expected "
                                "int, float, str or 'json'")
            other = next((i for i in _INFO.values() if i.name != name and i.sweep.get(key, kind) != kind),
                         None)
            if other is not None:
                raise TypeError(f"register({name!r}): sweep parameter {key!r} is {kind!r} here but "
                                f"{other.sweep[key]!r} for {other.name!r}")
        if not (isinstance(ray_cost, (int, float)) and ray_cost > 0):
            raise TypeError(f"register({name!r}): ray_cost {ray_cost!r}, expected a positive number")
        cls.name = name
        _REGISTRY[name] = cls
        _INFO[name] = ControllerInfo(name, cls, label or name, color, float(ray_cost), sweep_)
        return cls

    return deco


def unregister(name: str) -> None:
    """Remove controller ``name`` from the registry (for a controller registered for a while, e.g. a test)."""
    _REGISTRY.pop(name, None)
    _INFO.pop(name, None)


def controller_names() -> list[str]:
    """List the registered controller names."""
    return sorted(_REGISTRY)


def controller_class(name: str) -> type:
    """Return the class registered as ``name`` (an unknown name lists the valid ones)."""
    if name not in _REGISTRY:
        raise unknown_name("controller", name, _REGISTRY)
    return _REGISTRY[name]


def controller_info(name: str) -> ControllerInfo:
    """Return what the registry knows of controller ``name`` (an unknown name lists the valid ones)."""
    controller_class(name)
    return _INFO[name]


class RegistryTable(Mapping):
    """A live, read-only ``name -> field`` table over the registered controllers (one field of their info).

    Live: a controller registered later is in it.  Controllers whose field is None are left out (e.g. a
    controller without a colour).
    """

    def __init__(self, fieldname: str):
        self.fieldname = fieldname

    def __getitem__(self, name: str):
        value = getattr(_INFO[name], self.fieldname)  # KeyError for a name that is not registered
        if value is None:
            raise KeyError(name)
        return value

    def __iter__(self) -> Iterator[str]:
        return iter([n for n in sorted(_INFO) if getattr(_INFO[n], self.fieldname) is not None])

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __repr__(self) -> str:
        return f"RegistryTable({dict(self)!r})"


LABELS = RegistryTable("label")  # controller -> its label in figures and tables
COLORS = RegistryTable("color")  # controller -> its colour in figures
RAY_COST = RegistryTable("ray_cost")  # controller -> relative CPU cost of one ray (FCA-MPC's is 1)


def sweep_params() -> dict[str, tuple[str, ...]]:
    """Return each sweepable controller parameter with the controllers declaring it (registration order)."""
    out: dict[str, list[str]] = {}
    for name in _INFO:
        for key in _INFO[name].sweep:
            out.setdefault(key, []).append(name)
    return {k: tuple(v) for k, v in out.items()}


def sweep_type(param: str):
    """Return the column type (:data:`SWEEP_TYPES`) of a sweepable controller parameter."""
    return next(i.sweep[param] for i in _INFO.values() if param in i.sweep)


def estimable_controllers() -> list[str]:
    """List the registered controllers whose class declares ``estimable = True``."""
    return sorted(n for n, cls in _REGISTRY.items() if getattr(cls, "estimable", False) is True)


def controller_params(name: str) -> list[str]:
    """List the parameter names the constructor of controller ``name`` accepts (besides plant and fault)."""
    sig = inspect.signature(controller_class(name).__init__)
    return [n for n in sig.parameters if n not in NOT_ESTIMATOR_ARGS]


def make_controller(name: str, plant: Plant, fault: ActuatorCondition, **params) -> Controller:
    """Build the controller registered as ``name`` for ``plant`` under ``fault``."""
    return controller_class(name)(plant, fault, **params)


def check_estimable(name, field: str = "controller", aliases: bool = False) -> None:
    """Raise :class:`~doa.core.errors.ControllerError` unless ``name`` is a registered estimable controller.

    The message names ``field`` and the value and lists the valid names (with ``all`` and ``both`` when
    ``aliases``).
    """
    est = estimable_controllers()
    if name in est or getattr(_REGISTRY.get(name), "simulation_estimable", False):
        return  # (a dynamic scheme is estimated by simulation only: doa.loop.closedloop)
    valid = ", ".join([*est, *(("all", *ALIASES) if aliases else ())])
    if name in _REGISTRY:
        raise ControllerError(f"{field}: got {name!r}, a controller the estimator cannot use (no fixed "
                              "admissible set of virtual controls, or no affine law near the origin); "
                              f"expected one of {valid}")
    raise ControllerError(f"{field}: got {name!r}, expected one of {valid}")


def resolve_controllers(names: Iterable[str], field: str = "--controller") -> tuple[str, ...]:
    """Estimable controller names from user input, aliases expanded, duplicates dropped, order kept.

    ``all`` is every estimable controller, ``both`` is ``fca`` and ``standard``.  An unknown or
    non-estimable name raises :class:`~doa.core.errors.ControllerError` naming ``field`` and listing the valid
    ones.
    """
    names = list(names)
    if not names:
        raise ControllerError(f"{field}: got no controller, expected one or more of "
                              f"{', '.join([*estimable_controllers(), 'all', *ALIASES])}")
    out: list[str] = []
    for name in names:
        if name == "all":
            expanded = estimable_controllers()
        elif isinstance(name, str) and name in ALIASES:
            expanded = list(ALIASES[name])
        else:
            check_estimable(name, field, aliases=True)
            expanded = [name]
        out.extend(c for c in expanded if c not in out)
    return tuple(out)


# ---------------------------------------------------------------------------------- the law near the origin

# Both tolerances are relative to the plant's scale (unit-free): an offset is measured by relative_offset, in
# fractions of the free region's extent along each of its constraints; a push at the origin by relative_push.
EQUILIBRIUM_TOL = 1e-10  # relative offset up to this is rounding: the origin is the equilibrium
OFFSET_TOL = 1e-6  # largest relative offset of an affine law's equilibrium estimated as convergence to x_eq


def relative_offset(x: np.ndarray, Gx: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """``max_i |g_i'x| / min(hi_i, -lo_i)``: how far ``x`` reaches into the free region ``lo <= Gx x <= hi``.

    Unit-free (a change of state units rescales ``Gx`` by the inverse), so a verdict that compares it with a
    tolerance does not depend on the units a plant is written in.  ``inf`` for a nonzero ``x`` when the
    region has no rows (nothing to measure it against), 0 for ``x = 0``.
    """
    x = np.asarray(x, dtype=float)
    if not np.any(x):
        return 0.0
    if Gx.shape[0] == 0:
        return np.inf
    half = np.minimum(np.asarray(hi, float), -np.asarray(lo, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.max(np.abs(Gx @ x) / half))


def relative_push(f: np.ndarray, ABv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """``max_i |f_i| / sum_j |ABv_ij| max(|lo_j|, |hi_j|)``: a push ``f`` as a fraction of the largest one.

    Unit-free like :func:`relative_offset`; a state no actuator moves counts any push in it as ``inf``.
    """
    f = np.abs(np.asarray(f, dtype=float))
    scale = np.abs(ABv) @ np.maximum(np.abs(lo), np.abs(hi))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(f > 0, f / scale, 0.0)
    return float(rel.max(initial=0.0))


class NearOriginLaw(NamedTuple):
    """``x+ = A_cl x + a_cl`` on ``lo <= Gx x <= hi``, as the terminal certificate uses it.

    ``x_eq`` (n,) is the law's equilibrium (zeros when its :func:`relative_offset` is at most
    ``EQUILIBRIUM_TOL``); ``Gx``, ``lo``, ``hi``
    are :meth:`Estimable.free_region` tightened so that the linear roll-out of ``x+ = A_cl x`` inside them
    certifies that the affine loop stays in the free region and converges to ``x_eq``.
    """

    A_cl: np.ndarray
    x_eq: np.ndarray
    Gx: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def near_origin_law(ctl: Estimable) -> NearOriginLaw:
    """Return the near-origin law of an estimable controller, its free region made safe for its offset.

    With ``a_cl != 0`` the loop settles at ``x_eq = (I - A_cl)⁻¹ a_cl`` and
    ``x_j = A_cl^j (x_0 - x_eq) + x_eq = ℓ_j + e_j`` with the linear roll-out ``ℓ_j = A_cl^j x_0`` and
    ``e_j = (I - A_cl^j) x_eq``.  With ``P`` the Lyapunov matrix of ``A_cl`` (``A_cl'P A_cl - P = -I``, so
    ``||A_cl^j y||_P <= ||y||_P``),
    ``|g'e_j| <= |g'x_eq| + ||g||_{P⁻¹} ||x_eq||_P =: δ``; a roll-out ``ℓ`` that stays in the region shrunk by
    ``δ`` keeps ``x`` in the free region, where the law holds.  An unstable ``A_cl`` is returned untouched
    (the terminal certificate refuses it).
    """
    Gx, lo, hi = ctl.free_region()
    A = ctl.A_cl
    n = A.shape[0]
    a = np.asarray(ctl.a_cl, dtype=float)
    if not np.any(a) or np.abs(np.linalg.eigvals(A)).max() >= 1.0:
        return NearOriginLaw(A, np.zeros(n), Gx, lo, hi)
    x_eq = np.linalg.solve(np.eye(n) - A, a)
    if relative_offset(x_eq, Gx, lo, hi) <= EQUILIBRIUM_TOL:  # rounding: the origin is the equilibrium
        return NearOriginLaw(A, np.zeros(n), Gx, lo, hi)
    from scipy.linalg import solve_discrete_lyapunov

    P = solve_discrete_lyapunov(A.T, np.eye(n))
    g_norm = np.sqrt(np.einsum("ij,ij->i", Gx, np.linalg.solve(P, Gx.T).T))  # ||g_i||_{P⁻¹}
    delta = np.abs(Gx @ x_eq) + g_norm * np.sqrt(x_eq @ P @ x_eq)
    return NearOriginLaw(A, x_eq, Gx, lo + delta, hi - delta)
