r"""Design of experiments: space-filling plans of operating conditions for the surrogate.

A plan is an operating-condition table (:mod:`physics.conditions`) with one extra integer
column ``condition_id`` (0-based, stable: it names a condition across chunks and reruns).

The design space is data (``data/doe/design_space.toml``, with its sources): speed, notch,
curvature, cant, friction and a coupler-force perturbation around the vehicle's steady balance
(the lead locomotive's at the top level of the file; a wagon's in its ``[vehicles.NAME]``
table, notch fixed at 0). Points come from a scrambled Sobol' sequence (scipy.stats.qmc), so
every projection is evenly covered; a fixed fraction of the plan is tangent track.

The vehicle a surrogate stands for (:class:`SurrogateVehicle`: its name, kind and wheels) is
resolved here by :func:`surrogate_vehicle`, for the whole pipeline: the plan, the physics run
and its output columns (:mod:`surrogate.generate`), the features and outputs of the model
(:mod:`surrogate.model`), training and the registry. ``None`` is the paper's locomotive (the
default of :func:`physics.tgamma`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

from physics.conditions import COLUMNS
from physics.errors import InputError
from physics.params import DATA_DIR, from_dict, load_toml
from physics.profiles import DEFAULT_PROFILE_PAIR, check_profile_pair_name

log = logging.getLogger(__name__)

#: The shipped design space.
DESIGN_SPACE_FILE = DATA_DIR / "doe" / "design_space.toml"
#: Column naming each condition of a plan.
ID_COLUMN = "condition_id"
#: Name of the paper's locomotive as a surrogate vehicle (``physics.tgamma``'s default vehicle).
LOCOMOTIVE = "locomotive_ahmad2023"
#: Kinds of surrogate vehicles: with traction (notch features) or without (notch 0).
VEHICLE_KINDS = ("locomotive", "wagon")


@dataclasses.dataclass(frozen=True)
class SurrogateVehicle:
    """The vehicle a surrogate stands for.

    Attributes
    ----------
    name : str
        The multibody vehicle's name (:func:`physics.vehicle.available_vehicles`, e.g.
        ``"locomotive_ahmad2023"``, ``"wagon_ore_92t"``); also the LTS vehicle type of a train
        file (``data/vehicles/NAME.toml``).
    kind : str
        ``"locomotive"`` (traction: the notch and the tractive-effort features) or ``"wagon"``
        (no traction: notch 0).
    wheels : tuple of str
        Wheel names ``{bogie}{axle}{side}`` in the order of the physics' output columns.
    """

    name: str
    kind: str
    wheels: tuple

    def __post_init__(self):
        if self.kind not in VEHICLE_KINDS:
            raise InputError(f"must be one of {list(VEHICLE_KINDS)}, got {self.kind!r}",
                             field="vehicle.kind")
        wheels = tuple(self.wheels)
        if not wheels or len(set(wheels)) != len(wheels) or any(
                not isinstance(w, str) or w[-1:] not in ("l", "r") for w in wheels):
            raise InputError(f"must be distinct wheel names ending in l or r, got {wheels!r}",
                             field="vehicle.wheels")
        object.__setattr__(self, "wheels", wheels)

    @property
    def tgamma_columns(self) -> tuple:
        """The per-wheel Tγ columns ``tgamma_{wheel}`` [N]."""
        return tuple(f"tgamma_{w}" for w in self.wheels)

    @property
    def physics_vehicle(self):
        """The ``vehicle`` argument of :func:`physics.tgamma` (None: the default locomotive)."""
        return None if self.name == LOCOMOTIVE else self.name

    @property
    def has_traction(self) -> bool:
        return self.kind == "locomotive"

    def describe(self) -> dict:
        """JSON-ready: ``name``, ``kind``, ``wheels`` (as a model's sidecar records them)."""
        return {"name": self.name, "kind": self.kind, "wheels": list(self.wheels)}

    def validate(self, conditions, *, source="conditions") -> pd.DataFrame:
        """Validated conditions of this vehicle (:func:`physics.conditions.validate_conditions`).

        A vehicle without traction (a wagon) takes notch 0 only
        (:func:`physics.vehicle.wagon.check_no_traction`), and its default coupler force is
        its own balance (:meth:`coupler_balance`), as :func:`physics.tgamma` does.
        """
        from physics.conditions import validate_conditions

        if self.has_traction:
            return validate_conditions(conditions, source=source)
        from physics.vehicle import vehicle_model
        from physics.vehicle.simulation import vehicle_conditions

        return vehicle_conditions(conditions, vehicle_model(self.name), source=source)

    def coupler_balance(self, *, speed_m_s, notch, curvature_1_m):
        """The vehicle's steady coupler force FLong [N], the default of its conditions.

        The lead locomotive's balance (:func:`physics.traction.steady_coupler_force_n`) for a
        locomotive; a wagon's own (minus its resistances:
        :meth:`physics.vehicle.wagon.WagonModel.default_coupler_force_n`).
        """
        if self.has_traction:
            from physics.traction import steady_coupler_force_n

            return steady_coupler_force_n(speed_m_s=speed_m_s, notch=notch,
                                          curvature_1_m=curvature_1_m)
        from physics.vehicle import vehicle_model

        return vehicle_model(self.name).default_coupler_force_n(
            np.asarray(speed_m_s, dtype=float), np.asarray(curvature_1_m, dtype=float))


#: The paper's locomotive (its 12 wheels, :data:`physics.conditions.WHEELS`).
def _locomotive() -> SurrogateVehicle:
    from physics.conditions import WHEELS

    return SurrogateVehicle(LOCOMOTIVE, "locomotive", WHEELS)


def vehicle_name(vehicle=None) -> str:
    """The canonical name of ``vehicle`` (:func:`surrogate_vehicle`) without building a model:
    :data:`LOCOMOTIVE` for None or ``"locomotive"``, a ``_multibody`` suffix dropped."""
    if isinstance(vehicle, SurrogateVehicle):
        return vehicle.name
    if vehicle is not None and not isinstance(vehicle, str):
        raise InputError(f"must be a vehicle name, got {type(vehicle).__name__}",
                         field="vehicle")
    name = "" if vehicle is None else vehicle.strip().removesuffix("_multibody")
    return LOCOMOTIVE if name in ("", "locomotive") else name


def surrogate_vehicle(vehicle=None) -> SurrogateVehicle:
    """The :class:`SurrogateVehicle` of ``vehicle``.

    Parameters
    ----------
    vehicle : None, str or SurrogateVehicle
        None, ``"locomotive"`` or ``"locomotive_ahmad2023"``: the paper's locomotive (without
        building its model); another name of :func:`physics.vehicle.available_vehicles`
        (``"wagon_ore_92t"``; a ``_multibody`` suffix is dropped): its kind and wheels from
        its multibody model (built once per process); a SurrogateVehicle is returned as is.

    Raises
    ------
    InputError
        An unknown vehicle name (the message lists the available ones).
    """
    if isinstance(vehicle, SurrogateVehicle):
        return vehicle
    return _named_vehicle(vehicle_name(vehicle))


@functools.lru_cache(maxsize=16)
def _named_vehicle(name: str) -> SurrogateVehicle:
    if name == LOCOMOTIVE:
        return _locomotive()
    from physics.vehicle import vehicle_model

    model = vehicle_model(name)
    return SurrogateVehicle(name, "locomotive" if model.traction is not None else "wagon",
                            tuple(model.wheel_names))


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    """Ranges of the training plan (units in the field names; see the TOML for sources), and
    the wheel/rail profile pair the training set is generated with (``profiles``, a name of
    ``data/profiles/pairs.toml``; :func:`surrogate.generate.generate` runs and records it)."""

    speed_kmh: tuple[float, float]
    notch: tuple[int, int]
    min_radius_m: float
    cant_mm: tuple[float, float]
    friction_coefficient: tuple[float, float]
    coupler_perturbation_kn: tuple[float, float]
    coupler_force_limit_kn: float
    tangent_fraction: float
    profiles: str = DEFAULT_PROFILE_PAIR

    def __post_init__(self):
        for name in ("speed_kmh", "notch", "cant_mm", "friction_coefficient",
                     "coupler_perturbation_kn"):
            lo, hi = getattr(self, name)
            if not (lo <= hi if name == "notch" else lo < hi):   # a notch may be fixed
                raise InputError(f"range must be increasing, got {[lo, hi]}", field=name)
        if self.min_radius_m <= 0:
            raise InputError("must be > 0", field="min_radius_m")
        if not 0.0 <= self.tangent_fraction < 1.0:
            raise InputError("must be in [0, 1)", field="tangent_fraction")
        check_profile_pair_name(self.profiles)


#: Table of the design-space file holding the spaces of other vehicles, by vehicle name.
VEHICLES_TABLE = "vehicles"


def load_design_space(path=None, *, vehicle=None) -> DesignSpace:
    """Read a :class:`DesignSpace` from TOML (default ``data/doe/design_space.toml``).

    The file's top level is the locomotive's space; ``[vehicles.NAME]`` the space of vehicle
    NAME (``vehicle``, see :func:`surrogate_vehicle`).

    Raises
    ------
    InputError
        A bad file, or no table for ``vehicle`` in it.
    """
    path = DESIGN_SPACE_FILE if path is None else Path(path)
    data = dict(load_toml(path))
    tables = data.pop(VEHICLES_TABLE, {})
    spec = surrogate_vehicle(vehicle)
    if spec.name == LOCOMOTIVE:
        return from_dict(DesignSpace, data, source=path)
    if not isinstance(tables, dict) or spec.name not in tables:
        raise InputError(f"has no design space for vehicle {spec.name!r} (a "
                         f"[{VEHICLES_TABLE}.{spec.name}] table)", file=path,
                         field=f"{VEHICLES_TABLE}.{spec.name}")
    space = from_dict(DesignSpace, tables[spec.name], source=path,
                      table=f"{VEHICLES_TABLE}.{spec.name}")
    if not spec.has_traction and space.notch != (0, 0):
        raise InputError(f"a vehicle without traction takes notch 0 only, got {list(space.notch)}",
                         file=path, field=f"{VEHICLES_TABLE}.{spec.name}.notch")
    return space


def sobol_plan(n_conditions: int, *, seed: int = 0, space: DesignSpace | None = None,
               coupler_balance=None, vehicle=None) -> pd.DataFrame:
    r"""A scrambled-Sobol' plan of ``n_conditions`` operating conditions.

    Parameters
    ----------
    n_conditions : int
        Number of conditions (> 0).
    seed : int
        Seed of the Sobol' scrambling; the same seed gives the same plan.
    space : DesignSpace, optional
        Ranges (default: :func:`load_design_space` of ``vehicle``).
    coupler_balance : callable, optional
        ``f(speed_m_s=, notch=, curvature_1_m=) -> coupler force [N]``, the steady balance
        the coupler force is perturbed around (default: the vehicle's,
        :meth:`SurrogateVehicle.coupler_balance`).
    vehicle : None, str or SurrogateVehicle
        The vehicle (:func:`surrogate_vehicle`; default the locomotive).

    Returns
    -------
    pandas.DataFrame
        ``condition_id`` and the operating-condition columns (SI units).

    Notes
    -----
    Seven Sobol' dimensions u1..u7 in [0, 1): speed, notch (floor of n_hi - n_lo + 1 equal
    bins: 17 for -8..8, one for a wagon's fixed 0),
    curvature (uniform in [-1/R_min, 1/R_min]), cant, friction, coupler perturbation, and u7
    < tangent_fraction selecting tangent track (curvature 0 and cant 0). Coupler force
    F = clip(F_balance(V, n, kappa) + dF, -F_lim, F_lim). The first n points of a
    2^m-point sequence are used (no balance warning, still low-discrepancy).

    References
    ----------
    Sobol' I.M., 1967, USSR Comput. Math. Math. Phys. 7(4), doi:10.1016/0041-5553(67)90144-9;
    Owen A.B., 1998, scrambling, doi:10.1145/272991.273010 (as scipy.stats.qmc.Sobol).
    """
    if int(n_conditions) != n_conditions or n_conditions <= 0:
        raise InputError(f"must be a positive integer, got {n_conditions!r}",
                         field="n_conditions")
    from scipy.stats import qmc  # here: scipy.stats takes a second to import

    n = int(n_conditions)
    spec = surrogate_vehicle(vehicle)
    space = load_design_space(vehicle=spec) if space is None else space
    balance = spec.coupler_balance if coupler_balance is None else coupler_balance
    sampler = qmc.Sobol(d=7, scramble=True, seed=seed)
    u = sampler.random_base2(max(1, math.ceil(math.log2(n))))[:n]

    def scale(col, lo, hi):
        return lo + (hi - lo) * u[:, col]

    speed = scale(0, *space.speed_kmh) / 3.6
    lo_n, hi_n = space.notch
    notch = np.minimum(np.floor(lo_n + (hi_n - lo_n + 1) * u[:, 1]), hi_n).astype(int)
    kappa_max = 1.0 / space.min_radius_m
    curvature = scale(2, -kappa_max, kappa_max)
    cant = scale(3, *space.cant_mm) / 1000.0
    tangent = u[:, 6] < space.tangent_fraction
    curvature[tangent] = 0.0
    cant[tangent] = 0.0
    friction = scale(4, *space.friction_coefficient)
    perturbation = scale(5, *space.coupler_perturbation_kn) * 1e3
    f_balance = np.asarray(balance(speed_m_s=speed, notch=notch, curvature_1_m=curvature),
                           dtype=float)
    limit = space.coupler_force_limit_kn * 1e3
    coupler = np.clip(f_balance + perturbation, -limit, limit)
    plan = pd.DataFrame({ID_COLUMN: np.arange(n, dtype=np.int64), "speed_m_s": speed,
                         "notch": notch, "curvature_1_m": curvature, "cant_m": cant,
                         "friction_coefficient": friction, "coupler_force_n": coupler})
    return plan[[ID_COLUMN, *COLUMNS]]


def write_plan(plan: pd.DataFrame, path) -> Path:
    """Write a plan to CSV (``.csv``) or Parquet (otherwise); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".csv":
        plan.to_csv(path, index=False, float_format="%.17g")
    else:
        plan.to_parquet(path, index=False)
    return path


def read_plan(path, *, vehicle=None) -> pd.DataFrame:
    """Read a plan from CSV or Parquet and check it (operating-condition schema, unique ids).

    ``vehicle`` (:func:`surrogate_vehicle`): a vehicle without traction (a wagon) takes notch
    0 only (:func:`check_plan`).

    A plan without ``condition_id`` gets ids 0..n-1 in file order. A CSV file is read with
    :func:`physics.io.read_csv_table` (UTF-8 with or without BOM, CRLF, ``#`` comments; rows
    are the file's line numbers, the header is line 1); in a Parquet file rows are 1-based
    positions. A column that is neither a condition column nor ``condition_id`` is logged as a
    warning.

    Raises
    ------
    InputError
        The file is missing, unreadable or of another encoding, a column is missing, a value is
        invalid (row and field named), ids repeat, or there are no conditions.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        raw, lines = _read_plan_csv(path)
    else:
        if not path.is_file():
            raise InputError("plan file not found", file=path)
        try:
            raw = pd.read_parquet(path)
        except Exception as exc:  # noqa: BLE001 - any reader failure is bad input here
            detail = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
            raise InputError(f"is not a readable Parquet plan ({detail}); plans are .csv or "
                             ".parquet files", file=path) from None
        unknown = [str(c) for c in raw.columns if c not in (ID_COLUMN, *COLUMNS)]
        if unknown:
            log.warning("%s: column(s) %s not used (known columns: %s)", path, unknown,
                        [ID_COLUMN, *COLUMNS])
        lines = None
    try:
        return check_plan(raw, source=str(path), vehicle=vehicle)
    except InputError as exc:
        if lines is None or exc.row is None:
            raise
        raise InputError(exc.reason, file=path, row=int(lines[exc.row - 1]),
                         field=exc.field) from None


def _read_plan_csv(path: Path) -> tuple[pd.DataFrame, np.ndarray]:
    """The numeric columns of a CSV plan and the file line number of each row."""
    from physics.conditions import OPTIONAL, REQUIRED
    from physics.io import float_column, read_csv_table

    table = read_csv_table(path, required=REQUIRED, optional=(ID_COLUMN, *OPTIONAL),
                           what="plan file")
    raw = pd.DataFrame({c: float_column(table, c) for c in table.columns
                        if c in (ID_COLUMN, *COLUMNS)})
    return raw, table.index.to_numpy()


def check_plan(raw: pd.DataFrame, *, source="plan", validate=None,
               vehicle=None) -> pd.DataFrame:
    """Validate a plan table; returns ``condition_id`` plus the operating-condition columns.

    Rows in messages are 1-based positions in ``raw``. An empty plan (no rows) is refused: it
    would generate nothing, and a folder run with it would hold no training set. For a vehicle
    without traction (``vehicle``, a wagon) a notch other than 0 is refused
    (:func:`physics.vehicle.wagon.check_no_traction`): the physics would fail every such row.
    """
    if validate is None:
        from physics.conditions import validate_conditions as validate
    if len(raw) == 0:
        raise InputError("has no conditions (a header only?): a plan needs at least one row",
                         file=source)
    frame = validate(raw.reset_index(drop=True), source=source)
    if vehicle is not None and not surrogate_vehicle(vehicle).has_traction:
        from physics.vehicle.wagon import check_no_traction

        check_no_traction(frame["notch"].to_numpy(), source=source)
    if ID_COLUMN in raw.columns:
        ids = pd.to_numeric(raw[ID_COLUMN], errors="coerce").to_numpy()
        bad = ~np.isfinite(ids) | (ids != np.round(ids)) | (ids < 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError("must be a non-negative integer", file=source, row=i + 1,
                             field=ID_COLUMN)
        dup = pd.Series(ids).duplicated().to_numpy()
        if dup.any():
            i = int(np.flatnonzero(dup)[0])
            raise InputError(f"repeats id {int(ids[i])}", file=source, row=i + 1,
                             field=ID_COLUMN)
        ids = ids.astype(np.int64)
    else:
        ids = np.arange(len(frame), dtype=np.int64)
    frame.insert(0, ID_COLUMN, ids)
    return frame
