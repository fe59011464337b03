r"""Design of experiments: space-filling plans of operating conditions for the surrogate.

A plan is an operating-condition table (:mod:`physics.conditions`) with one extra integer
column ``condition_id`` (0-based, stable: it names a condition across chunks and reruns).

The design space is data (``data/doe/design_space.toml``, with its sources): speed, notch,
curvature, cant, friction and a coupler-force perturbation around the lead-locomotive steady
balance. Points come from a scrambled Sobol' sequence (scipy.stats.qmc), so every projection is
evenly covered; a fixed fraction of the plan is tangent track.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

from physics.conditions import COLUMNS
from physics.errors import InputError
from physics.params import DATA_DIR, from_dict, load_toml

log = logging.getLogger(__name__)

#: The shipped design space.
DESIGN_SPACE_FILE = DATA_DIR / "doe" / "design_space.toml"
#: Column naming each condition of a plan.
ID_COLUMN = "condition_id"


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    """Ranges of the training plan (units in the field names; see the TOML for sources)."""

    speed_kmh: tuple[float, float]
    notch: tuple[int, int]
    min_radius_m: float
    cant_mm: tuple[float, float]
    friction_coefficient: tuple[float, float]
    coupler_perturbation_kn: tuple[float, float]
    coupler_force_limit_kn: float
    tangent_fraction: float

    def __post_init__(self):
        for name in ("speed_kmh", "notch", "cant_mm", "friction_coefficient",
                     "coupler_perturbation_kn"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise InputError(f"range must be increasing, got {[lo, hi]}", field=name)
        if self.min_radius_m <= 0:
            raise InputError("must be > 0", field="min_radius_m")
        if not 0.0 <= self.tangent_fraction < 1.0:
            raise InputError("must be in [0, 1)", field="tangent_fraction")


def load_design_space(path=None) -> DesignSpace:
    """Read a :class:`DesignSpace` from TOML (default ``data/doe/design_space.toml``)."""
    path = DESIGN_SPACE_FILE if path is None else Path(path)
    return from_dict(DesignSpace, load_toml(path), source=path)


def _default_balance(*, speed_m_s, notch, curvature_1_m):
    from physics.traction import steady_coupler_force_n

    return steady_coupler_force_n(speed_m_s=speed_m_s, notch=notch,
                                  curvature_1_m=curvature_1_m)


def sobol_plan(n_conditions: int, *, seed: int = 0, space: DesignSpace | None = None,
               coupler_balance=None) -> pd.DataFrame:
    r"""A scrambled-Sobol' plan of ``n_conditions`` operating conditions.

    Parameters
    ----------
    n_conditions : int
        Number of conditions (> 0).
    seed : int
        Seed of the Sobol' scrambling; the same seed gives the same plan.
    space : DesignSpace, optional
        Ranges (default: :func:`load_design_space`).
    coupler_balance : callable, optional
        ``f(speed_m_s=, notch=, curvature_1_m=) -> coupler force [N]``, the steady balance
        the coupler force is perturbed around (default
        :func:`physics.traction.steady_coupler_force_n`).

    Returns
    -------
    pandas.DataFrame
        ``condition_id`` and the operating-condition columns (SI units).

    Notes
    -----
    Seven Sobol' dimensions u1..u7 in [0, 1): speed, notch (floor of 17 equal bins),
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
    space = load_design_space() if space is None else space
    balance = _default_balance if coupler_balance is None else coupler_balance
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


def read_plan(path) -> pd.DataFrame:
    """Read a plan from CSV or Parquet and check it (operating-condition schema, unique ids).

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
        return check_plan(raw, source=str(path))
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


def check_plan(raw: pd.DataFrame, *, source="plan", validate=None) -> pd.DataFrame:
    """Validate a plan table; returns ``condition_id`` plus the operating-condition columns.

    Rows in messages are 1-based positions in ``raw``. An empty plan (no rows) is refused: it
    would generate nothing, and a folder run with it would hold no training set.
    """
    if validate is None:
        from physics.conditions import validate_conditions as validate
    if len(raw) == 0:
        raise InputError("has no conditions (a header only?): a plan needs at least one row",
                         file=source)
    frame = validate(raw.reset_index(drop=True), source=source)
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
