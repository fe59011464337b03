r"""What-if for one operating condition of the locomotive: Tγ per wheel, regime, RCF index.

The planner's question "what happens to the rail if the train runs here at this speed and
notch?" answered by the surrogate, with the reference physics as a check (decision-support
layer: imports :mod:`physics` and the surrogate core; the CLI ``railtwin whatif`` and the
app's What-if page call these functions and only lay out what they return).

- :class:`Condition` holds one operating condition in the units a planner uses (km/h, m, mm,
  kN; the radius signed as in a route file: + right-hand, 0 tangent) and turns it into the
  SI condition table of :mod:`physics.conditions` (:meth:`Condition.to_frame`).
- :func:`evaluate` gives, per wheel of the locomotive's 12 (``11l`` ... ``23r``), Tγ [N],
  the ensemble's standard deviation [N], the damage regime for a rail grade (none / RCF /
  wear / severe wear, :func:`physics.damage.damage_regime`) and the RCF index per wheel pass
  (:func:`physics.damage.rcf_damage`); per rail, the damage of one locomotive pass and the
  paper's Table 1 quantities it implies (:func:`physics.damage.rail_damage_accounting`); and
  the surrogate's domain flag.
- :func:`check_physics` puts the steady-state reference physics (:func:`physics.tgamma`)
  beside the surrogate for the same condition.
- :func:`sweep` varies one input (speed, notch, radius, ...) with the others fixed.

References
----------
Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, sections 2.1 to 2.3, Table 1.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import numpy as np
import pandas as pd

from physics.conditions import MAX_CANT_M, MAX_SPEED_M_S, MIN_RADIUS_M, WHEELS
from physics.constants import DEFAULT_FRICTION_COEFFICIENT
from physics.damage import (
    REGIMES,
    damage_regime,
    high_low_rail,
    rail_damage_accounting,
    rail_grades,
    rcf_damage,
)
from physics.errors import InputError
from physics.params import DATA_DIR, load_toml

#: The locomotive type of the surrogate (its mass turns a locomotive pass into MGT).
LOCOMOTIVE_TYPE = "locomotive_ahmad2023"

#: Columns of :attr:`WhatIfResult.wheels` (one row per wheel).
WHEEL_COLUMNS = ("wheel", "bogie", "axle", "side", "rail", "high_low", "offset_m", "tgamma_n",
                 "tgamma_std_n", "regime", "rcf_damage")
#: Columns of :attr:`WhatIfResult.rails` (one row per rail).
RAIL_COLUMNS = ("rail", "high_low", "mean_tgamma_n", "max_tgamma_n", "damage_per_pass",
                "rcf_per_100mgt", "severity", "mgt_to_heavy")

#: Inputs of :class:`Condition` a sweep can vary: name -> (label with unit, integer?).
SWEEP_VARIABLES = {
    "speed_kmh": ("speed [km/h]", False),
    "notch": ("notch [-]", True),
    "radius_m": ("curve radius [m]", False),
    "cant_mm": ("cant [mm]", False),
    "friction_coefficient": ("friction coefficient [-]", False),
    "coupler_force_kn": ("coupler force FLong [kN]", False),
}
#: Most points in one sweep (the physics check of a sweep costs ~40 ms a point).
MAX_SWEEP_STEPS = 200


@functools.lru_cache(maxsize=1)
def friction_presets() -> dict:
    """Peak wheel-rail friction presets [-]: ``{"dry": 0.44, "wet": 0.30}``.

    Notes
    -----
    dry: the paper's friction cap (:data:`physics.constants.DEFAULT_FRICTION_COEFFICIENT`,
    the value the scan and the surrogate's defaults use); wet: the reference μ0 of Polach's
    wet-rail set (``data/contact/polach.toml``, ``[wet].reference_mu0``).

    References
    ----------
    Ahmad et al. (2023), section 3; Polach O (2005), Wear 258, 992-1000,
    doi:10.1016/j.wear.2004.03.046, Table 1.
    """
    wet = float(load_toml(DATA_DIR / "contact" / "polach.toml")["wet"]["reference_mu0"])
    return {"dry": float(DEFAULT_FRICTION_COEFFICIENT), "wet": wet}


@functools.lru_cache(maxsize=1)
def locomotive_mass_kg() -> float:
    """Mass of the surrogate's locomotive [kg] (``data/vehicles/locomotive_ahmad2023.toml``)."""
    from physics.lts.rolling_stock import load_vehicle_type

    return float(load_vehicle_type(LOCOMOTIVE_TYPE).mass_kg)


@functools.lru_cache(maxsize=1)
def wheelset_offsets_m() -> np.ndarray:
    """Offset of each wheelset ahead of the locomotive's centre [m], leading first.

    The multibody model's (``LocomotiveModel.x``: bogie pivots ±6.85 m, axles 1.9 m apart;
    the paper's Table 2), the offsets the route scan uses too.
    """
    from physics.vehicle import default_model

    return np.asarray(default_model().x[3:], dtype=float).copy()


def _number(value, field, *, lo=None, hi=None, lo_open=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"must be a number, got {value!r}", field=field)
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"must be finite, got {value!r}", field=field)
    if integer and v != round(v):
        raise InputError(f"must be a whole number, got {value!r}", field=field)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise InputError(f"must be {'>' if lo_open else '>='} {lo:g}, got {v:g}", field=field)
    if hi is not None and v > hi:
        raise InputError(f"must be <= {hi:g}, got {v:g}", field=field)
    return int(round(v)) if integer else v


@dataclasses.dataclass(frozen=True)
class Condition:
    """One operating condition of the locomotive, in a planner's units (validated).

    Attributes
    ----------
    speed_kmh : float
        Speed [km/h], 0 to 160.
    notch : int
        Notch, -8 to 8 (negative = dynamic brake).
    radius_m : float
        Curve radius [m], signed as in a route file: + right-hand, - left-hand in the
        direction of travel, 0 = tangent track; otherwise |R| >= 100 m.
    cant_mm : float
        Applied cant [mm], 0 to 200 (raises the outer rail).
    friction_coefficient : float
        Peak wheel-rail friction [-], in (0, 1] (:func:`friction_presets`).
    coupler_force_kn : float or None
        Net longitudinal coupler force FLong = Fc_rear - Fc_front [kN] (the paper's Eq. 3,
        + in tension); None: the lead locomotive's steady balance at this speed, notch and
        curve (:func:`physics.traction.steady_coupler_force_n`).
    """

    speed_kmh: float
    notch: int
    radius_m: float = 0.0
    cant_mm: float = 0.0
    friction_coefficient: float = DEFAULT_FRICTION_COEFFICIENT
    coupler_force_kn: float | None = None

    def __post_init__(self):
        s = object.__setattr__
        s(self, "speed_kmh", _number(self.speed_kmh, "speed_kmh", lo=0.0,
                                     hi=MAX_SPEED_M_S * 3.6 + 1e-9))
        s(self, "notch", _number(self.notch, "notch", lo=-8, hi=8, integer=True))
        r = _number(self.radius_m, "radius_m")
        if r != 0.0 and abs(r) < MIN_RADIUS_M:
            raise InputError(f"must be 0 (tangent) or at least {MIN_RADIUS_M:g} m in "
                             f"magnitude, got {r:g}", field="radius_m")
        s(self, "radius_m", r)
        s(self, "cant_mm", _number(self.cant_mm, "cant_mm", lo=0.0, hi=MAX_CANT_M * 1e3))
        s(self, "friction_coefficient", _number(self.friction_coefficient,
                                                "friction_coefficient", lo=0.0, lo_open=True,
                                                hi=1.0))
        if self.coupler_force_kn is not None:
            s(self, "coupler_force_kn", _number(self.coupler_force_kn, "coupler_force_kn",
                                                lo=-5000.0, hi=5000.0))

    @property
    def curvature_1_m(self) -> float:
        """Signed curvature 1/R [1/m] (0 on tangent track)."""
        return 0.0 if self.radius_m == 0.0 else 1.0 / self.radius_m

    def to_frame(self) -> pd.DataFrame:
        """The condition as a one-row SI table (:func:`physics.conditions.validate_conditions`:
        the steady-balance coupler force filled in when none is given)."""
        return conditions_frame([self])


def conditions_frame(conditions) -> pd.DataFrame:
    """SI condition table of several :class:`Condition` (one row each, validated).

    Returns
    -------
    pandas.DataFrame
        :data:`physics.conditions.COLUMNS` (``speed_m_s``, ``notch``, ``curvature_1_m``,
        ``cant_m``, ``friction_coefficient``, ``coupler_force_n``).
    """
    from physics.conditions import validate_conditions

    conds = list(conditions)
    frame = {"speed_m_s": [c.speed_kmh / 3.6 for c in conds],
             "notch": [c.notch for c in conds],
             "curvature_1_m": [c.curvature_1_m for c in conds],
             "cant_m": [c.cant_mm * 1e-3 for c in conds],
             "friction_coefficient": [c.friction_coefficient for c in conds]}
    given = [c.coupler_force_kn is not None for c in conds]
    if any(given):
        frame["coupler_force_n"] = [c.coupler_force_kn * 1e3 if c.coupler_force_kn is not None
                                    else np.nan for c in conds]
    table = pd.DataFrame(frame)
    if any(given) and not all(given):
        fill = validate_conditions(table.drop(columns="coupler_force_n"))["coupler_force_n"]
        table["coupler_force_n"] = table["coupler_force_n"].fillna(fill)
    return validate_conditions(table)


def cant_deficiency_mm(condition: Condition) -> float:
    """Cant deficiency of the condition [mm] (negative = cant excess; 0 on tangent track).

    Notes
    -----
    h_d = s V² |k| / g − h with the rail spacing s = 1.503 m (the surrogate's feature,
    :func:`surrogate.model.cant_deficiency_m`); E = 11.82 V²/R − h in the paper's units.
    """
    from surrogate.model import cant_deficiency_m

    if condition.radius_m == 0.0:
        return 0.0
    return float(cant_deficiency_m(condition.speed_kmh / 3.6, condition.curvature_1_m,
                                   condition.cant_mm * 1e-3)) * 1e3


# ------------------------------------------------------------------------------ evaluation
@dataclasses.dataclass(frozen=True)
class WhatIfResult:
    """What :func:`evaluate` returns.

    Attributes
    ----------
    condition : Condition
    conditions_si : dict
        The SI condition the model saw (``coupler_force_n`` resolved), and
        ``cant_deficiency_mm``.
    rail_grade : str
    wheels : pandas.DataFrame
        :data:`WHEEL_COLUMNS`, one row per wheel (``11l`` ... ``23r``): its bogie (1 leads),
        axle (1 leads in its bogie), side (l/r in the direction of travel), rail, high/low
        ("" on tangent track), wheelset offset ahead of the centre [m], Tγ [N], its ensemble
        std [N], damage regime and RCF index per wheel pass [-].
    rails : pandas.DataFrame
        :data:`RAIL_COLUMNS`, one row per rail: mean and largest Tγ of its six wheels [N],
        ``damage_per_pass`` (the Miner damage of one locomotive pass: the sum of its six
        indices), and for traffic of this locomotive alone at this condition the Table 1
        quantities ``rcf_per_100mgt``, ``severity`` and ``mgt_to_heavy`` [MGT].
    out_of_domain : bool
        The condition lies outside the surrogate's training domain (values extrapolated).
    out_of_domain_feature : str
        The first feature outside ("" inside).
    wall_s : float
        Time of the evaluation [s].
    """

    condition: Condition
    conditions_si: dict
    rail_grade: str
    wheels: pd.DataFrame
    rails: pd.DataFrame
    out_of_domain: bool
    out_of_domain_feature: str
    wall_s: float


def _check_grade(rail_grade):
    if rail_grade not in rail_grades():
        raise InputError(f"must be one of {sorted(rail_grades())}, got {rail_grade!r}",
                         field="rail_grade")


def _wheel_tables(curvature_1_m, tgamma_n, std_n, rail_grade) -> pd.DataFrame:
    """Per-wheel rows of n conditions (arrays (n,), (n, 12), (n, 12)), condition by condition.

    Columns ``k`` (the condition's position) and :data:`WHEEL_COLUMNS`; NaN Tγ (no physics
    solution) gives NaN index and an empty regime.
    """
    curv = np.atleast_1d(np.asarray(curvature_1_m, dtype=float))
    tg = np.atleast_2d(np.asarray(tgamma_n, dtype=float))
    std = np.atleast_2d(np.asarray(std_n, dtype=float))
    n, m = tg.shape
    flat = tg.ravel()
    ok = np.isfinite(flat)
    regime = np.full(flat.size, "", dtype=object)
    index = np.full(flat.size, np.nan)
    if ok.any():
        regime[ok] = damage_regime(flat[ok], rail_grade)
        index[ok] = rcf_damage(flat[ok], rail_grade)
    rail = np.array(["left" if w[2] == "l" else "right" for w in WHEELS])
    hl = {r: high_low_rail(curv, r) for r in ("left", "right")}
    return pd.DataFrame({
        "k": np.repeat(np.arange(n), m),
        "wheel": np.tile(np.array(WHEELS, dtype=object), n),
        "bogie": np.tile([int(w[0]) for w in WHEELS], n),
        "axle": np.tile([int(w[1]) for w in WHEELS], n),
        "side": np.tile([w[2] for w in WHEELS], n), "rail": np.tile(rail, n),
        "high_low": np.where(np.tile(rail, n) == "left", np.repeat(hl["left"], m),
                             np.repeat(hl["right"], m)).astype(object),
        "offset_m": np.tile(np.repeat(wheelset_offsets_m(), 2), n), "tgamma_n": flat,
        "tgamma_std_n": std.ravel(), "regime": regime, "rcf_damage": index})


def _rail_tables(wheels: pd.DataFrame, n: int, rail_grade) -> pd.DataFrame:
    """Per rail and condition: the six wheels' Tγ and one locomotive pass's damage and
    Table 1 quantities (rows ``k``, left then right)."""
    mgt_pass = locomotive_mass_kg() / 1e9
    g = wheels.groupby(["k", "rail"], sort=True)
    d = g["rcf_damage"].sum(min_count=6).to_numpy()       # NaN unless all six wheels known
    ok = np.isfinite(d)
    rate = np.full(d.shape, np.nan)
    severity = np.full(d.shape, "", dtype=object)
    heavy = np.full(d.shape, np.nan)
    if ok.any():
        acc = rail_damage_accounting(d[ok], mgt_pass, rail_grade)
        rate[ok] = acc["rcf_per_100mgt"]
        severity[ok] = acc["severity"]
        heavy[ok] = acc["mgt_to_heavy"]
    keys = g.size().index
    return pd.DataFrame({"k": keys.get_level_values(0), "rail": keys.get_level_values(1),
                         "high_low": g["high_low"].first().to_numpy(),
                         "mean_tgamma_n": g["tgamma_n"].mean().to_numpy(),
                         "max_tgamma_n": g["tgamma_n"].max().to_numpy(), "damage_per_pass": d,
                         "rcf_per_100mgt": rate, "severity": severity, "mgt_to_heavy": heavy})


def _wheel_frame(curvature_1_m, tgamma_n, std_n, rail_grade) -> pd.DataFrame:
    """The per-wheel table of one condition (Tγ and std arrays in :data:`WHEELS` order)."""
    return _wheel_tables([curvature_1_m], [tgamma_n], [std_n],
                         rail_grade)[list(WHEEL_COLUMNS)]


def _rail_frame(wheels: pd.DataFrame, rail_grade) -> pd.DataFrame:
    """Per rail: the six wheels' Tγ and one locomotive pass's damage and Table 1 quantities."""
    return _rail_tables(wheels.assign(k=0), 1, rail_grade)[list(RAIL_COLUMNS)]


#: Torch threads for a what-if's prediction: a few rows, where the thread pool's start-up
#: dominates (one thread: ~8 ms a condition; two on a busy machine: ~140 ms).
TORCH_THREADS = 1


def _predict(model, frame: pd.DataFrame) -> pd.DataFrame:
    from physics.conditions import TGAMMA_COLUMNS
    from surrogate.scan.vehicles import torch_threads

    with torch_threads(TORCH_THREADS):
        pred = model.predict(frame)
    missing = [c for c in TGAMMA_COLUMNS if c not in pred.columns]
    if missing:
        raise InputError(f"the model's predictions lack {missing}", field="model")
    return pred


def evaluate(model, condition: Condition, rail_grade: str = "premium") -> WhatIfResult:
    """Tγ per wheel, uncertainty, regime and RCF index for one condition, from the surrogate.

    Parameters
    ----------
    model : object
        The surrogate (:func:`surrogate.load_model`): ``predict(conditions)`` with the
        ``tgamma_*``, ``tgamma_*_std`` and ``out_of_domain`` columns.
    condition : Condition
    rail_grade : str
        ``"premium"`` (R370CrHT, Hiensch & Steenbergen 2018) or ``"normal"`` (R260, Burstow
        2003).

    Returns
    -------
    WhatIfResult

    Notes
    -----
    Regimes by Tγ (:func:`physics.damage.damage_regime_code`), index per wheel pass
    d_w = rcf_damage(Tγ_w); per rail D = Σ_w d_w over its six wheels, RCF_100 =
    100 · D · I_vis / M_pass with M_pass the locomotive's mass in MGT
    (:func:`physics.damage.rail_damage_accounting`).
    """
    from physics.conditions import TGAMMA_COLUMNS

    _check_grade(rail_grade)
    t0 = time.perf_counter()
    frame = condition.to_frame()
    pred = _predict(model, frame)
    row = pred.iloc[0]
    std = [row[f"{c}_std"] if f"{c}_std" in pred.columns else np.nan for c in TGAMMA_COLUMNS]
    wheels = _wheel_frame(condition.curvature_1_m, [row[c] for c in TGAMMA_COLUMNS], std,
                          rail_grade)
    si = {k: (int(v) if k == "notch" else float(v)) for k, v in frame.iloc[0].items()}
    si["cant_deficiency_mm"] = cant_deficiency_mm(condition)
    ood = bool(row.get("out_of_domain", False))
    return WhatIfResult(condition=condition, conditions_si=si, rail_grade=rail_grade,
                        wheels=wheels, rails=_rail_frame(wheels, rail_grade),
                        out_of_domain=ood,
                        out_of_domain_feature=str(row.get("out_of_domain_feature", "") or ""),
                        wall_s=time.perf_counter() - t0)


# ---------------------------------------------------------------------------- physics check
#: Columns of :attr:`PhysicsCheck.wheels`.
CHECK_COLUMNS = ("wheel", "rail", "high_low", "tgamma_surrogate_n", "tgamma_std_n",
                 "tgamma_physics_n", "difference_n", "difference_in_std", "regime_surrogate",
                 "regime_physics", "regime_agrees")


@dataclasses.dataclass(frozen=True)
class PhysicsCheck:
    """What :func:`check_physics` returns.

    Attributes
    ----------
    wheels : pandas.DataFrame
        :data:`CHECK_COLUMNS`, one row per wheel: surrogate and physics Tγ [N], the
        difference surrogate − physics [N] and in units of the ensemble std, both regimes.
    converged : bool
        The physics found a steady state (False: its Tγ are NaN).
    max_abs_difference_n, mean_abs_difference_n : float
        Over the 12 wheels [N] (NaN when the physics did not converge).
    regimes_agree : int
        Wheels whose regime is the same by both.
    physics_wall_s : float
        Time of the physics [s].
    """

    wheels: pd.DataFrame
    converged: bool
    max_abs_difference_n: float
    mean_abs_difference_n: float
    regimes_agree: int
    physics_wall_s: float


def physics_tgamma(frame: pd.DataFrame) -> pd.DataFrame:
    """Steady-state reference Tγ per wheel [N] (:func:`physics.tgamma`); NaN where the
    physics finds no steady state (instead of an error: a check should report it)."""
    import physics

    return physics.tgamma(frame, on_failure="nan")


def check_physics(model, condition: Condition, rail_grade: str = "premium", *,
                  surrogate: WhatIfResult | None = None) -> PhysicsCheck:
    """The surrogate beside the steady-state reference physics for one condition.

    Parameters
    ----------
    model : object
        The surrogate.
    condition : Condition
    rail_grade : str
    surrogate : WhatIfResult, optional
        :func:`evaluate` of the same condition and grade, if already computed.

    Returns
    -------
    PhysicsCheck

    Notes
    -----
    The physics is :func:`physics.tgamma` (the multibody locomotive's steady curving solution,
    Polach creep forces), ~20-50 ms per condition; the surrogate was trained on it, so on
    design track and inside the domain the two agree to its error budget (MAE <= 2 N).
    """
    from physics.conditions import TGAMMA_COLUMNS

    res = surrogate if surrogate is not None else evaluate(model, condition, rail_grade)
    if res.condition != condition or res.rail_grade != rail_grade:
        raise InputError("the given surrogate result is of another condition or grade",
                         field="surrogate")
    t0 = time.perf_counter()
    phys = physics_tgamma(condition.to_frame()).iloc[0]
    wall = time.perf_counter() - t0
    tg_p = np.array([phys[c] for c in TGAMMA_COLUMNS], dtype=float)
    w = res.wheels
    pw = _wheel_frame(condition.curvature_1_m, tg_p, np.full(len(WHEELS), np.nan), rail_grade)
    diff = w["tgamma_n"].to_numpy() - tg_p
    with np.errstate(divide="ignore", invalid="ignore"):
        z = diff / w["tgamma_std_n"].to_numpy()
    converged = bool(np.all(np.isfinite(tg_p)))
    agree = (w["regime"].to_numpy() == pw["regime"].to_numpy()) & np.isfinite(tg_p)
    table = pd.DataFrame({
        "wheel": w["wheel"], "rail": w["rail"], "high_low": w["high_low"],
        "tgamma_surrogate_n": w["tgamma_n"], "tgamma_std_n": w["tgamma_std_n"],
        "tgamma_physics_n": tg_p, "difference_n": diff, "difference_in_std": z,
        "regime_surrogate": w["regime"], "regime_physics": pw["regime"],
        "regime_agrees": agree})[list(CHECK_COLUMNS)]
    ad = np.abs(diff)
    return PhysicsCheck(wheels=table, converged=converged,
                        max_abs_difference_n=float(ad.max()) if converged else math.nan,
                        mean_abs_difference_n=float(ad.mean()) if converged else math.nan,
                        regimes_agree=int(agree.sum()), physics_wall_s=wall)


# ------------------------------------------------------------------------------------ sweeps
@dataclasses.dataclass(frozen=True)
class Sweep:
    """What :func:`sweep` returns.

    Attributes
    ----------
    variable : str
        The varied input (a :data:`SWEEP_VARIABLES` name).
    label : str
        Its label with the unit.
    values : numpy.ndarray
        Its values, in the input's unit.
    wheels : pandas.DataFrame
        Long table, one row per value and wheel: ``value``, :data:`WHEEL_COLUMNS`,
        ``out_of_domain`` and, with the physics, ``tgamma_physics_n`` and
        ``rcf_damage_physics``.
    rails : pandas.DataFrame
        One row per value and rail: ``value``, :data:`RAIL_COLUMNS`, ``out_of_domain`` (and
        ``damage_per_pass_physics``, ``rcf_per_100mgt_physics`` with the physics).
    base : Condition
        The condition whose other inputs are held fixed.
    rail_grade : str
    """

    variable: str
    label: str
    values: np.ndarray
    wheels: pd.DataFrame
    rails: pd.DataFrame
    base: Condition
    rail_grade: str


def sweep_values(variable: str, start: float, stop: float, steps: int) -> np.ndarray:
    """Evenly spaced values of a sweep (whole numbers for the notch, duplicates dropped).

    Raises
    ------
    InputError
        An unknown variable (valid ones listed), fewer than 2 or more than
        :data:`MAX_SWEEP_STEPS` steps, non-finite or equal ends, or a radius sweep through
        or below 100 m.
    """
    if variable not in SWEEP_VARIABLES:
        raise InputError(f"unknown sweep variable {variable!r}; valid are "
                         f"{list(SWEEP_VARIABLES)}", field="sweep")
    steps = _number(steps, "steps", lo=2, hi=MAX_SWEEP_STEPS, integer=True)
    a = _number(start, "from")
    b = _number(stop, "to")
    if a == b:
        raise InputError(f"the sweep needs two different ends, got {a:g} twice", field="to")
    if variable == "radius_m":
        if a * b <= 0 or min(abs(a), abs(b)) < MIN_RADIUS_M:
            raise InputError(f"a radius sweep stays on one side of tangent track, |R| >= "
                             f"{MIN_RADIUS_M:g} m (sweep the radius of one curve), got "
                             f"{a:g} to {b:g}", field="from")
    values = np.linspace(a, b, steps)
    if SWEEP_VARIABLES[variable][1]:
        values = np.unique(np.round(values)).astype(float)
        if a > b:
            values = values[::-1]
    return values


def sweep(model, base: Condition, variable: str, start: float, stop: float, steps: int = 25,
          rail_grade: str = "premium", *, physics: bool = False) -> Sweep:
    """Tγ, regime and RCF of each wheel against one input, the others held at ``base``.

    Parameters
    ----------
    model : object
        The surrogate.
    base : Condition
        The fixed inputs.
    variable : str
        One of :data:`SWEEP_VARIABLES` (``speed_kmh``, ``notch``, ``radius_m``, ...), in the
        unit of :class:`Condition`. A radius sweep keeps its sign (+ right-hand).
    start, stop : float
        The ends of the sweep (inclusive).
    steps : int
        Number of values, 2 to :data:`MAX_SWEEP_STEPS` (the notch: the whole numbers
        between the ends, at most ``steps``).
    rail_grade : str
    physics : bool
        Also the reference physics at every value (~40 ms each).

    Returns
    -------
    Sweep

    Notes
    -----
    With ``coupler_force_kn = None`` the coupler force follows the steady balance at each
    value (it depends on speed, notch and curve), as in :meth:`Condition.to_frame`.
    """
    from physics.conditions import TGAMMA_COLUMNS

    _check_grade(rail_grade)
    values = sweep_values(variable, start, stop, steps)
    conds = [dataclasses.replace(base, **{variable: (int(v) if variable == "notch"
                                                     else float(v))}) for v in values]
    frame = conditions_frame(conds)
    pred = _predict(model, frame)
    tg = pred[list(TGAMMA_COLUMNS)].to_numpy(dtype=float)
    std_cols = [f"{c}_std" for c in TGAMMA_COLUMNS]
    std = (pred[std_cols].to_numpy(dtype=float) if all(c in pred for c in std_cols)
           else np.full(tg.shape, np.nan))
    ood = (pred["out_of_domain"].to_numpy(dtype=bool) if "out_of_domain" in pred
           else np.zeros(len(values), bool))
    tg_p = (physics_tgamma(frame)[list(TGAMMA_COLUMNS)].to_numpy(dtype=float) if physics
            else None)
    curv = np.array([c.curvature_1_m for c in conds])
    wheels = _wheel_tables(curv, tg, std, rail_grade)
    rails = _rail_tables(wheels, len(values), rail_grade)
    if tg_p is not None:
        wp = _wheel_tables(curv, tg_p, std, rail_grade)
        rp = _rail_tables(wp, len(values), rail_grade)
        wheels["tgamma_physics_n"] = wp["tgamma_n"].to_numpy()
        wheels["rcf_damage_physics"] = wp["rcf_damage"].to_numpy()
        rails["damage_per_pass_physics"] = rp["damage_per_pass"].to_numpy()
        rails["rcf_per_100mgt_physics"] = rp["rcf_per_100mgt"].to_numpy()
    for part in (wheels, rails):
        k = part.pop("k").to_numpy()
        part.insert(0, "value", values[k])
        part["out_of_domain"] = ood[k]
    return Sweep(variable=variable, label=SWEEP_VARIABLES[variable][0], values=values,
                 wheels=wheels, rails=rails, base=base, rail_grade=rail_grade)


__all__ = ["REGIMES", "WHEEL_COLUMNS", "RAIL_COLUMNS", "CHECK_COLUMNS", "SWEEP_VARIABLES",
           "MAX_SWEEP_STEPS", "Condition", "WhatIfResult", "PhysicsCheck", "Sweep",
           "friction_presets", "locomotive_mass_kg", "wheelset_offsets_m", "conditions_frame",
           "cant_deficiency_mm", "evaluate", "check_physics", "physics_tgamma", "sweep",
           "sweep_values"]
