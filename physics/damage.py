"""Rail surface damage from Tgamma: RCF index, wear rate, 40 m averaging, MGT to severity.

Conventions (written once here, used by every function):

- ``tgamma_n`` is the energy dissipated per metre rolled at one wheel-rail contact, Tγ [N = J/m]
  (the paper's Eq. 1), always >= 0.
- The RCF damage index is per wheel pass on the rail (one loading cycle), dimensionless.
  Positive = crack growth (RCF). Negative = wear dominates and removes cracks (the paper's
  Figure 2 convention); see :func:`accumulate_rcf` for how negative increments are summed.
- Miner's rule: damage adds per pass; failure (a visible 2 mm crack) at a sum of 1, so the number
  of cycles to failure is ``1 / rcf`` (the paper's Eq. 2).
- Tonnage: MGT = million gross tonnes of traffic over the rail.
- Breakpoints, severity thresholds and wear coefficients are data: ``data/damage/*.toml``, each
  with ``source`` and ``notes`` fields saying what was verified.

The route-scan accounting (per 40 m segment and per rail; :func:`rail_damage_accounting`)
----------------------------------------------------------------------------------------------
- Every wheel w of every vehicle v of the train that passes the segment has an index per wheel
  pass d_vw = rcf_damage(Tγ_vw, grade) from its own Tγ at its vehicle's own condition there;
  when a wheel is sampled at several points, d_vw is the distance-weighted mean of its index
  along the segment (each wheel's index from its own Tγ, then averaged:
  :func:`segment_means_by_wheel`, the definition of :func:`rcf_per_segment` too).
- ``damage_per_pass`` = Σ_v Σ_w d_vw over the rail's wheels: the Miner damage one train pass puts
  on that rail segment (Miner sum 1 = a visible 2 mm crack, see above).
- ``damage_per_mgt`` = damage_per_pass / (the train's gross mass per pass [MGT]).
- The crack depth grows as ``visible_crack_depth_mm`` (2 mm) × Miner sum, so the paper's Table 1
  quantities follow linearly: ``rcf_per_100mgt`` (index in Table 1's units) = 100 ×
  damage_per_mgt × ``visible_crack_index`` (premium 2.97e-6, normal 10e-6), i.e. the crack depth
  per 100 MGT times the index per mm; its severity by :func:`severity_class`; the MGT to light,
  medium and heavy = the traffic until the crack reaches 0.5, 1 and 3 mm (Table 1's depth
  bounds; equivalently the accumulated index reaches the Table 1 value: Miner sums
  Σ_X = T_X / visible_crack_index, :func:`miner_levels`), counted from an initial Miner sum
  Σ_0: MGT_X = max(0, Σ_X − Σ_0) / damage_per_mgt, ``inf`` where damage_per_mgt <= 0.

The paper's arithmetic in this accounting (Ahmad et al. 2023, section 6): its index 0.374e-6
at 6200 m read as the index *accumulated at 6.08 MGT* gives 0.374e-6 × 100 / 6.08 = 6.15e-6 per
100 MGT ("severe" on premium rail, Table 1), and with wagons at 90 % of a locomotive's damage
6.08 / 0.9 = 6.75 MGT and 5.5e-6 (:func:`rcf_per_100mgt`, :func:`wagon_corrected_mgt`). Read
instead as an index *per wheel pass* (the paper's Eq. 2, Nf = 1/RCF = 2.67e6 cycles), 6.08 MGT
implies 6.08e6 t / 2.67e6 = 2.27 t per loading cycle, a tenth of the locomotive's 22.7 t axle
load (:func:`mgt_to_failure`, Notes); no basis for it was found in the paper. This accounting
carries each wheel pass's own axle load: 0.374e-6 per wheel pass on every wheel of a train
with 22.67 t axles (136 t / 6) gives 0.374e-6 × 1e6 / 22.67 = 0.0165 Miner per MGT on each
rail, 4.90e-6 per 100 MGT (also "severe"), a visible 2 mm crack after 60.6 MGT, and light /
medium / heavy after 15.1 / 30.3 / 90.9 MGT.

References
----------
Ahmad S, Spiryagin M, Wu Q, Bernal E, Sun Y, Cole C, Makin B (2023). Development of a Digital Twin
for prediction of rail surface damage in heavy haul railway operations. Vehicle System Dynamics.
doi:10.1080/00423114.2023.2237620.
Burstow M (2003). Whole life rail model application and development: development of a rolling
contact fatigue damage parameter. RSSB / AEA Technology AEATR-ES-2003-832.
Hiensch M, Steenbergen M (2018). Rolling contact fatigue on premium rail grades: damage function
development from field data. Wear 394-395, 187-194. doi:10.1016/j.wear.2017.10.018.
Braghin F, Lewis R, Dwyer-Joyce RS, Bruni S (2006). A mathematical model to predict railway wheel
profile evolution due to wear. Wear 261, 1253-1264.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pandas as pd

from physics.conditions import WHEELS
from physics.errors import InputError, check_finite, check_non_negative
from physics.params import DATA_DIR, from_dict, load_toml

__all__ = [
    "REGIMES",
    "SEVERITY_LEVELS",
    "RcfDamageFunction",
    "UsfdWearParameters",
    "rail_grades",
    "load_damage_function",
    "load_usfd_parameters",
    "burstow_rcf_damage",
    "hiensch_steenbergen_rcf_damage",
    "rcf_damage",
    "damage_regime",
    "damage_regime_code",
    "usfd_wear_rate",
    "moving_average_40m",
    "segment_means",
    "wheel_chainage_m",
    "advancing_mask",
    "clip_series",
    "segment_means_by_wheel",
    "rcf_per_segment",
    "high_low_rail",
    "cycles_to_failure",
    "mgt_to_failure",
    "accumulate_rcf",
    "rcf_per_100mgt",
    "severity_class",
    "severity_thresholds",
    "wagon_corrected_mgt",
    "mgt_to_severity",
    "miner_levels",
    "crack_depth_mm",
    "rail_damage_accounting",
]

#: Damage regimes by Tγ, in the order of their integer codes 0..3.
REGIMES = ("none", "rcf", "wear", "severe_wear")

#: Severity classes of the paper's Table 1 ("none" = no RCF growth: rate <= 0).
SEVERITY_LEVELS = ("none", "light", "medium", "heavy", "severe")

DAMAGE_DIR = DATA_DIR / "damage"


# --------------------------------------------------------------------------------------------
# Parameter sets
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RcfDamageFunction:
    """A piecewise-linear RCF damage function of Tγ for one rail grade (``data/damage/rcf_*.toml``).

    Attributes
    ----------
    grade : str
        Grade name used by :func:`rcf_damage` (``"normal"``, ``"premium"``).
    rail_steel : str
        Steel description.
    function : str
        Name of the published function (``"burstow"``, ``"hiensch_steenbergen"``).
    tgamma_breakpoints_n : tuple of float
        Tγ breakpoints [N], strictly increasing, first = 0.
    damage_breakpoints : tuple of float
        Damage index per wheel pass at the breakpoints [-]: zeros up to the onset, a positive
        (RCF) hump, then a falling branch that reaches 0 at the zero crossing (a breakpoint or
        between two; it may also lie beyond the last breakpoint on the extrapolated segment).
        At least one value must be > 0.
    wear_branch : str
        Beyond the last breakpoint: ``"extrapolate"`` (continue the last segment's slope,
        negative index = wear) or ``"zero"`` (index 0).
    severe_wear_tgamma_n : float
        Tγ above which the regime is "severe_wear" [N].
    visible_crack_index : float
        Index for a visible crack of ``visible_crack_depth_mm`` [-].
    visible_crack_depth_mm : float
        Depth of that visible crack [mm].
    severity_light_per_100mgt, severity_medium_per_100mgt, severity_heavy_per_100mgt : float
        Upper bounds of the Table 1 classes, index per 100 MGT [-].
    """

    grade: str
    rail_steel: str
    function: str
    tgamma_breakpoints_n: tuple
    damage_breakpoints: tuple
    wear_branch: str
    severe_wear_tgamma_n: float
    visible_crack_index: float
    visible_crack_depth_mm: float
    severity_light_per_100mgt: float
    severity_medium_per_100mgt: float
    severity_heavy_per_100mgt: float

    def __post_init__(self):
        x = np.asarray(self.tgamma_breakpoints_n, dtype=float)
        y = np.asarray(self.damage_breakpoints, dtype=float)
        if x.ndim != 1 or x.size < 2 or x.size != y.size:
            raise InputError("tgamma_breakpoints_n and damage_breakpoints need the same "
                             "length >= 2", field="tgamma_breakpoints_n")
        if x[0] != 0.0 or np.any(np.diff(x) <= 0):
            raise InputError("must start at 0 and be strictly increasing",
                             field="tgamma_breakpoints_n")
        if not np.all(np.isfinite(x)) or not np.all(np.isfinite(y)):
            raise InputError("breakpoints must be finite", field="damage_breakpoints")
        if not np.any(y > 0):
            raise InputError("needs at least one positive value (the RCF peak)",
                             field="damage_breakpoints")
        if self.wear_branch not in ("extrapolate", "zero"):
            raise InputError(f"must be 'extrapolate' or 'zero', got {self.wear_branch!r}",
                             field="wear_branch")
        levels = (self.severity_light_per_100mgt, self.severity_medium_per_100mgt,
                  self.severity_heavy_per_100mgt)
        if not (0 < levels[0] < levels[1] < levels[2]):
            raise InputError("severity thresholds must be 0 < light < medium < heavy",
                             field="severity_light_per_100mgt")

    @property
    def onset_tgamma_n(self) -> float:
        """Tγ up to which the index is <= 0 [N]: the last zero before the first positive value.

        Interpolated between breakpoints if the value before the first positive one is negative.
        """
        x = np.asarray(self.tgamma_breakpoints_n, float)
        y = np.asarray(self.damage_breakpoints, float)
        i = int(np.flatnonzero(y > 0)[0])
        if i == 0:
            return float(x[0])
        return _crossing(x[i - 1], y[i - 1], x[i], y[i])

    @property
    def zero_crossing_tgamma_n(self) -> float:
        """First Tγ after the peak where the index reaches 0 [N] (start of the wear regime).

        Linear interpolation between the breakpoints that bracket it; if every breakpoint after
        the peak is positive, the extrapolated last segment's root (``wear_branch =
        "extrapolate"`` with a negative slope) or the last breakpoint (``"zero"``: the index
        drops to 0 there); ``inf`` if the index never returns to 0.
        """
        x = np.asarray(self.tgamma_breakpoints_n, float)
        y = np.asarray(self.damage_breakpoints, float)
        i_peak = int(np.argmax(y))
        after = np.flatnonzero(y[i_peak + 1:] <= 0)
        if after.size:
            j = i_peak + 1 + int(after[0])
            return _crossing(x[j - 1], y[j - 1], x[j], y[j])
        if self.wear_branch == "zero":
            return float(x[-1])
        slope = (y[-1] - y[-2]) / (x[-1] - x[-2])
        if slope < 0:
            return float(x[-1] - y[-1] / slope)
        return float("inf")

    @property
    def peak(self) -> tuple:
        """(Tγ [N], index [-]) of the maximum (the first breakpoint with the largest value)."""
        i = int(np.argmax(self.damage_breakpoints))
        return float(self.tgamma_breakpoints_n[i]), float(self.damage_breakpoints[i])


def _crossing(x0, y0, x1, y1) -> float:
    """Tγ where the segment (x0, y0)-(x1, y1), with y0 and y1 of opposite sign or one 0,
    reaches 0 [N]."""
    if y0 == 0.0:
        return float(x0)
    if y1 == 0.0:
        return float(x1)
    return float(x0 + (x1 - x0) * y0 / (y0 - y1))


@dataclasses.dataclass(frozen=True)
class UsfdWearParameters:
    """USFD wear-function coefficients (``data/damage/wear_usfd.toml``); x = Tγ/A [N/mm²].

    Wear rate [µg/(m·mm²)]: ``k1_slope * x`` (x < mild_severe_x); ``k2_plateau`` (up to
    severe_catastrophic_x); catastrophic branch per ``catastrophic_branch``.
    """

    model: str
    mild_severe_x: float
    severe_catastrophic_x: float
    k1_slope: float
    k2_plateau: float
    k3_slope: float
    k3_intercept_published: float
    catastrophic_branch: str

    def __post_init__(self):
        if self.catastrophic_branch not in ("continuous", "as_published"):
            raise InputError("must be 'continuous' or 'as_published', got "
                             f"{self.catastrophic_branch!r}", field="catastrophic_branch")


def _grade_files() -> dict:
    return {p.stem.removeprefix("rcf_"): p for p in sorted(DAMAGE_DIR.glob("rcf_*.toml"))}


def rail_grades() -> tuple:
    """Names of the rail grades with a damage function in ``data/damage/rcf_*.toml``."""
    return tuple(_grade_files())


@functools.lru_cache(maxsize=16)
def _load_damage_function_cached(path: str) -> RcfDamageFunction:
    return from_dict(RcfDamageFunction, load_toml(path), source=path)


def load_damage_function(rail_grade: str) -> RcfDamageFunction:
    """The damage function of ``rail_grade`` from ``data/damage/rcf_<grade>.toml``.

    Raises
    ------
    InputError
        Unknown grade (the message lists the valid grades), or a bad data file.
    """
    files = _grade_files()
    if not isinstance(rail_grade, str) or rail_grade not in files:
        raise InputError(f"unknown rail grade {rail_grade!r}; valid grades are {sorted(files)}",
                         field="rail_grade")
    return _load_damage_function_cached(str(files[rail_grade]))


@functools.lru_cache(maxsize=4)
def _load_usfd_cached(path: str) -> UsfdWearParameters:
    return from_dict(UsfdWearParameters, load_toml(path), source=path)


def load_usfd_parameters(path=None) -> UsfdWearParameters:
    """USFD wear coefficients from ``path`` (default ``data/damage/wear_usfd.toml``)."""
    return _load_usfd_cached(str(Path(path) if path is not None else DAMAGE_DIR / "wear_usfd.toml"))


def _tgamma(tgamma_n):
    return check_non_negative("tgamma_n", tgamma_n)


def _out(arr):
    """Return a numpy scalar for 0-d results, the array otherwise."""
    arr = np.asarray(arr)
    return arr[()] if arr.ndim == 0 else arr


# --------------------------------------------------------------------------------------------
# RCF damage per wheel pass
# --------------------------------------------------------------------------------------------
def _piecewise_damage(tg, fn: RcfDamageFunction):
    x = np.asarray(fn.tgamma_breakpoints_n, float)
    y = np.asarray(fn.damage_breakpoints, float)
    d = np.interp(tg, x, y)
    beyond = tg > x[-1]
    if fn.wear_branch == "extrapolate":
        slope = (y[-1] - y[-2]) / (x[-1] - x[-2])
        d = np.where(beyond, y[-1] + slope * (tg - x[-1]), d)
    else:
        d = np.where(beyond, 0.0, d)
    return d


def burstow_rcf_damage(tgamma_n, params: RcfDamageFunction | None = None):
    """RCF damage index per wheel pass, normal-grade rail (Burstow's WLRM function).

    Parameters
    ----------
    tgamma_n : array_like
        Tγ at the contact [N], >= 0.
    params : RcfDamageFunction, optional
        Breakpoints; default ``data/damage/rcf_normal.toml``.

    Returns
    -------
    numpy.ndarray
        Damage index per wheel pass [-]; negative above the zero crossing (wear).

    Notes
    -----
    D = 0 for Tγ <= 20 N; D = 2.22e-7·Tγ − 4.44e-6 for 20 < Tγ <= 65 N (peak 1.0e-5 at 65 N);
    D = −9.09e-8·Tγ + 1.59e-5 for 65 < Tγ <= 175 N; beyond 175 N the falling line is continued
    (negative index = wear removes cracks, the paper's Figure 2 convention). Implemented as linear
    interpolation of the data-file breakpoints (0, 0), (20, 0), (65, 1e-5), (175, 0). The onset is
    20 N, not 15 N: the published segment 2.22e-7·Tγ − 4.44e-6 is zero at 20 N.

    References
    ----------
    Burstow M (2003), RSSB AEATR-ES-2003-832; Ahmad et al. (2023), VSD,
    doi:10.1080/00423114.2023.2237620, section 2.
    """
    tg = _tgamma(tgamma_n)
    fn = params if params is not None else load_damage_function("normal")
    return _out(_piecewise_damage(tg, fn))


def hiensch_steenbergen_rcf_damage(tgamma_n, params: RcfDamageFunction | None = None):
    """RCF damage index per wheel pass, premium-grade rail R370CrHT (the paper's Figure 2).

    Parameters
    ----------
    tgamma_n : array_like
        Tγ at the contact [N], >= 0.
    params : RcfDamageFunction, optional
        Breakpoints; default ``data/damage/rcf_premium.toml``.

    Returns
    -------
    numpy.ndarray
        Damage index per wheel pass [-]; negative above the zero crossing (wear).

    Notes
    -----
    Linear interpolation of the data-file breakpoints (0, 0), (38, 0), (51.5, 2.97e-6),
    (65, 0), (200, −2.97e-6), the last segment continued beyond 200 N:
    D = 0 for Tγ <= 38 N; rising to 2.97e-6 at 51.5 N; falling to 0 at 65 N; then
    D = −2.97e-6·(Tγ − 65)/135 (negative = wear removes cracks), also beyond 200 N.

    From the paper's text (section 2.1): no RCF damage below Tγ = 38 N; RCF dominates between
    38 and 65 N; above 65 N the probability of RCF decreases and wear increases; severe wear
    above 200 N. Section 5.3.2: on the straight "all RCF values were negative ... considering
    Tgamma values were above 68", so the index is negative (wear) above ~65 N and the positive
    hump spans 38-65 N. Peak value 2.97e-6: the paper's visible-crack index for hardened rail
    "(Figure 2)".

    ASSUMPTIONS (Hiensch & Steenbergen's breakpoints are not published in the paper's text):
    the peak's position inside the hump, taken at the midpoint 51.5 N; the negative branch's
    magnitude, taken as linear from 0 at 65 N to −2.97e-6 (the peak's magnitude) at the 200 N
    severe-wear threshold and continued beyond. A harder grade might physically be expected
    to turn wear-dominated at a higher Tγ than R260's 175 N; the paper's text is taken as
    authoritative because it is the specification being reproduced. The Burstow-shaped
    variant (peak at 65 N, zero at 175 N) is the grade ``"premium_burstow_shape"``
    (``data/damage/rcf_premium_burstow_shape.toml``, with the record of the search for the
    published breakpoints).

    References
    ----------
    Hiensch M, Steenbergen M (2018), Wear 394-395, 187-194, doi:10.1016/j.wear.2017.10.018;
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.1, Figure 2.
    """
    tg = _tgamma(tgamma_n)
    fn = params if params is not None else load_damage_function("premium")
    return _out(_piecewise_damage(tg, fn))


_FUNCTIONS = {
    "burstow": burstow_rcf_damage,
    "hiensch_steenbergen": hiensch_steenbergen_rcf_damage,
}


def rcf_damage(tgamma_n, rail_grade: str):
    """RCF damage index per wheel pass from Tγ for a rail grade.

    Parameters
    ----------
    tgamma_n : array_like
        Tγ at the contact [N], >= 0, any shape.
    rail_grade : str
        One of :func:`rail_grades` (``"normal"``: Burstow; ``"premium"``: Hiensch & Steenbergen,
        as read from the paper; ``"premium_burstow_shape"``: the same grade with Burstow's
        shape, peak at 65 N and zero crossing at 175 N, an alternative reading).

    Returns
    -------
    numpy.ndarray
        Damage index per wheel pass [-], the shape of ``tgamma_n``.

    Raises
    ------
    InputError
        Unknown grade (lists the valid ones); negative or non-finite ``tgamma_n``.

    Notes
    -----
    Dispatches to the function named in the grade's data file (``function`` field) with that
    file's breakpoints.

    References
    ----------
    See :func:`burstow_rcf_damage` and :func:`hiensch_steenbergen_rcf_damage`.
    """
    fn = load_damage_function(rail_grade)
    try:
        impl = _FUNCTIONS[fn.function]
    except KeyError:
        raise InputError(f"unknown damage function {fn.function!r}; valid are {sorted(_FUNCTIONS)}",
                         file=_grade_files()[rail_grade], field="function") from None
    return impl(tgamma_n, params=fn)


def damage_regime_code(tgamma_n, rail_grade: str):
    """Integer damage regime by Tγ: 0 none, 1 rcf, 2 wear, 3 severe_wear (see :data:`REGIMES`).

    Parameters
    ----------
    tgamma_n : array_like
        Tγ [N], >= 0.
    rail_grade : str
        Rail grade.

    Returns
    -------
    numpy.ndarray of int8

    Notes
    -----
    none: Tγ <= onset; rcf: onset < Tγ < zero crossing (index > 0); wear: zero crossing <= Tγ <
    severe-wear Tγ; severe_wear: Tγ >= severe-wear Tγ (200 N, the paper, section 2.1). Onset
    and zero crossing come from the grade's breakpoints (:attr:`RcfDamageFunction.onset_tgamma_n`,
    :attr:`RcfDamageFunction.zero_crossing_tgamma_n`): premium none <= 38 < rcf < 65 <= wear <
    200 <= severe_wear [N]; normal none <= 20 < rcf < 175 <= wear < 200 <= severe_wear [N].

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.1.
    """
    tg = _tgamma(tgamma_n)
    fn = load_damage_function(rail_grade)
    edges = [fn.onset_tgamma_n, fn.zero_crossing_tgamma_n, fn.severe_wear_tgamma_n]
    code = (tg > edges[0]).astype(np.int8)
    code = np.where(tg >= edges[1], 2, code)
    code = np.where(tg >= edges[2], 3, code).astype(np.int8)
    return _out(code)


def damage_regime(tgamma_n, rail_grade: str):
    """Damage regime label by Tγ: "none", "rcf", "wear" or "severe_wear".

    Parameters
    ----------
    tgamma_n : array_like
        Tγ [N], >= 0.
    rail_grade : str
        Rail grade.

    Returns
    -------
    numpy.ndarray of str
        ``np.asarray(REGIMES)[damage_regime_code(...)]``; use ``pandas.Categorical(...,
        categories=REGIMES)`` if a categorical is wanted.

    Notes
    -----
    Boundaries as in :func:`damage_regime_code`.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.1.
    """
    return _out(np.asarray(REGIMES)[np.asarray(damage_regime_code(tgamma_n, rail_grade))])


# --------------------------------------------------------------------------------------------
# Wear
# --------------------------------------------------------------------------------------------
def usfd_wear_rate(tgamma_n, contact_area_m2, params: UsfdWearParameters | None = None):
    """Wear rate and mass loss per metre from Tγ/A (USFD wear function).

    Parameters
    ----------
    tgamma_n : array_like
        Tγ [N], >= 0.
    contact_area_m2 : array_like
        Contact patch area [m²], > 0.
    params : UsfdWearParameters, optional
        Coefficients; default ``data/damage/wear_usfd.toml``.

    Returns
    -------
    wear_rate_ug_m_mm2 : numpy.ndarray
        Wear rate [µg/(m·mm²)]: mass removed per metre rolled per mm² of contact.
    mass_loss_kg_m : numpy.ndarray
        Mass removed per metre rolled [kg/m] = rate × A[mm²] × 1e-9.

    Notes
    -----
    x = Tγ/A [N/mm²]. K = 5.3·x (x < 10.4); 55.0 (10.4 <= x <= 77.2); catastrophic
    55.0 + 61.9·(x − 77.2) (x > 77.2). The published catastrophic line 61.9·x − 4778.7 is 0 at
    x = 77.2 (a drop from 55 to 0, a different normalisation: the increment above the plateau);
    the continuous form is used by default, ``catastrophic_branch = "as_published"`` in the data
    file gives the published line. Not verified against Braghin et al. 2006 itself.

    References
    ----------
    Braghin F, Lewis R, Dwyer-Joyce RS, Bruni S (2006), Wear 261, 1253-1264; Lewis R, Olofsson U
    (2004), Wear 257, 721-729, doi:10.1016/j.wear.2004.03.019.
    """
    p = params if params is not None else load_usfd_parameters()
    tg = _tgamma(tgamma_n)
    area = check_finite("contact_area_m2", contact_area_m2)
    if np.any(area <= 0):
        idx = int(np.flatnonzero((area <= 0).ravel())[0])
        raise InputError(f"must be > 0, got {area.ravel()[idx]!r}",
                         row=idx + 1 if area.ndim else None, field="contact_area_m2")
    tg, area = np.broadcast_arrays(tg, area)
    area_mm2 = area * 1e6
    x = tg / area_mm2
    if p.catastrophic_branch == "continuous":
        k3 = p.k2_plateau + p.k3_slope * (x - p.severe_catastrophic_x)
    else:
        k3 = p.k3_slope * x - p.k3_intercept_published
    rate = np.where(x < p.mild_severe_x, p.k1_slope * x,
                    np.where(x <= p.severe_catastrophic_x, p.k2_plateau, k3))
    return _out(rate), _out(rate * area_mm2 * 1e-9)


# --------------------------------------------------------------------------------------------
# Averaging along chainage
# --------------------------------------------------------------------------------------------
def _chainage_values(chainage_m, values):
    x = check_finite("chainage_m", chainage_m)
    if x.ndim != 1 or x.size < 2:
        raise InputError("must be a 1-D array of at least 2 points", field="chainage_m")
    bad = np.flatnonzero(np.diff(x) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"must be strictly increasing; {x[i]!r} follows {x[i - 1]!r}",
                         row=i + 1, field="chainage_m")
    v = check_finite("values", values)
    if v.shape[:1] != x.shape:
        raise InputError(f"first dimension {v.shape[:1]} must match chainage_m {x.shape}",
                         field="values")
    return x, v


def _cumulative_integral(x, v):
    """Trapezoid integral of the piecewise-linear interpolant from x[0] to each x[i]."""
    dx = np.diff(x).reshape((-1,) + (1,) * (v.ndim - 1))
    seg = 0.5 * (v[1:] + v[:-1]) * dx
    return np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum(seg, axis=0)])


def _integral_at(x, v, cum, t):
    """Exact integral of the piecewise-linear interpolant of v from x[0] to t (t clipped)."""
    t = np.clip(t, x[0], x[-1])
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, x.size - 2)
    h = x[i + 1] - x[i]
    s = (t - x[i]).reshape((-1,) + (1,) * (v.ndim - 1))
    slope = (v[i + 1] - v[i]) / h.reshape(s.shape)
    return cum[i] + v[i] * s + 0.5 * slope * s**2


def moving_average_40m(chainage_m, values, window_m: float = 40.0):
    """Centred moving average over ``window_m`` of chainage, for non-uniform sampling.

    Parameters
    ----------
    chainage_m : array_like, shape (n,)
        Chainage [m], strictly increasing.
    values : array_like, shape (n,) or (n, k)
        Values at those chainages (e.g. RCF index per wheel); columns averaged independently.
    window_m : float
        Window length [m], > 0 (40 m, the paper's section 2.2).

    Returns
    -------
    numpy.ndarray, shape of ``values``
        Distance-weighted mean of the piecewise-linear interpolant over
        [s − w/2, s + w/2] ∩ [s_0, s_n] at each chainage s.

    Notes
    -----
    mean(s) = ∫ v dx / L over the window, with the integral exact for linear interpolation
    between samples (trapezoid rule). Near the ends the window is truncated to the data (mean over
    the covered length L < w): an approximation, no extrapolation beyond the data.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.2.
    """
    x, v = _chainage_values(chainage_m, values)
    w = float(check_finite("window_m", window_m))
    if w <= 0:
        raise InputError(f"must be > 0, got {w!r}", field="window_m")
    cum = _cumulative_integral(x, v)
    lo = np.clip(x - w / 2, x[0], x[-1])
    hi = np.clip(x + w / 2, x[0], x[-1])
    integral = _integral_at(x, v, cum, hi) - _integral_at(x, v, cum, lo)
    length = (hi - lo).reshape((-1,) + (1,) * (v.ndim - 1))
    return integral / length


def segment_means(chainage_m, values, segment_m: float = 40.0, start_m=None):
    """Means over fixed, consecutive segments of chainage (e.g. the 40 m segments of a scan).

    Parameters
    ----------
    chainage_m : array_like, shape (n,)
        Chainage [m], strictly increasing.
    values : array_like, shape (n,) or (n, k)
        Values at those chainages.
    segment_m : float
        Segment length [m], > 0.
    start_m : float, optional
        Start of the first segment [m]; default the first chainage. Must be <= chainage_m[-1].

    Returns
    -------
    start_m : numpy.ndarray, shape (m,)
        Segment starts [m].
    end_m : numpy.ndarray, shape (m,)
        Segment ends [m]; the last one is cut at the last chainage.
    mean : numpy.ndarray, shape (m,) or (m, k)
        Distance-weighted mean over the part of each segment covered by data.

    Notes
    -----
    mean_j = ∫_{a_j}^{b_j} v dx / (b_j − a_j) for the piecewise-linear interpolant (trapezoid),
    with [a_j, b_j] the segment clipped to [s_0, s_n]; segments without data are dropped.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.2.
    """
    x, v = _chainage_values(chainage_m, values)
    seg = float(check_finite("segment_m", segment_m))
    if seg <= 0:
        raise InputError(f"must be > 0, got {seg!r}", field="segment_m")
    s0 = x[0] if start_m is None else float(check_finite("start_m", start_m))
    if s0 >= x[-1]:
        raise InputError(f"must be below the last chainage {x[-1]!r}, got {s0!r}", field="start_m")
    n = int(np.ceil((x[-1] - s0) / seg - 1e-12))
    starts = s0 + seg * np.arange(n)
    ends = np.minimum(starts + seg, x[-1])
    a = np.clip(starts, x[0], x[-1])
    b = np.clip(ends, x[0], x[-1])
    keep = b > a
    starts, ends, a, b = starts[keep], ends[keep], a[keep], b[keep]
    cum = _cumulative_integral(x, v)
    integral = _integral_at(x, v, cum, b) - _integral_at(x, v, cum, a)
    mean = integral / (b - a).reshape((-1,) + (1,) * (v.ndim - 1))
    return starts, ends, mean


def wheel_chainage_m(centre_chainage_m, wheelset_offsets_m):
    """Chainage of each wheel from the vehicle centre's chainage [m].

    Parameters
    ----------
    centre_chainage_m : array_like, shape (n,)
        Chainage of the vehicle centre (the LTS's ``position_m``) [m].
    wheelset_offsets_m : array_like, shape (a,)
        Longitudinal offset of each wheelset ahead of the centre [m], in the order of the
        wheel names (for the locomotive :data:`physics.vehicle.WHEELSET_NAMES`: 11, 12, 13,
        21, 22, 23).

    Returns
    -------
    numpy.ndarray, shape (n, 2a)
        Chainage of each wheel, left then right wheel of each wheelset (the order of
        :data:`physics.WHEELS` for the locomotive) [m].

    Notes
    -----
    s_w = s_c + x_ws; for the paper's locomotive x_ws = ±6.85 ± 1.9 m or ±6.85 m (Table 2).
    """
    c = np.atleast_1d(np.asarray(centre_chainage_m, dtype=float))
    off = np.repeat(np.asarray(wheelset_offsets_m, dtype=float), 2)
    return c[:, None] + off[None, :]


def advancing_mask(chainage_m):
    """Mask of samples whose chainage exceeds every earlier one (drops standstill repeats).

    Parameters
    ----------
    chainage_m : array_like, shape (n,)
        Chainage of a moving point at successive times [m].

    Returns
    -------
    numpy.ndarray of bool, shape (n,)
        True for the first sample and for each sample beyond all earlier ones.
    """
    c = np.asarray(chainage_m, dtype=float)
    keep = np.ones(c.size, dtype=bool)
    if c.size > 1:
        keep[1:] = c[1:] > np.maximum.accumulate(c)[:-1]
    return keep


def clip_series(chainage_m, values, lo_m, hi_m):
    """A piecewise-linear series restricted to [lo, hi], with interpolated end points.

    Parameters
    ----------
    chainage_m : numpy.ndarray, shape (n,)
        Strictly increasing chainage [m], covering [lo_m, hi_m].
    values : numpy.ndarray, shape (n, k)
        Values at those chainages.
    lo_m, hi_m : float
        The stretch kept [m].

    Returns
    -------
    chainage_m, values : numpy.ndarray
        The samples strictly inside (lo, hi) with the interpolated values at lo and hi added.
    """
    inside = (chainage_m > lo_m) & (chainage_m < hi_m)
    ends = np.array([lo_m, hi_m])
    v_ends = np.stack([np.interp(ends, chainage_m, values[:, j])
                       for j in range(values.shape[1])], axis=1)
    ch = np.concatenate([ends[:1], chainage_m[inside], ends[1:]])
    v = np.concatenate([v_ends[:1], values[inside], v_ends[1:]])
    return ch, v


def segment_means_by_wheel(chainage_m, values, edges_m, *, wheel_offsets_m=None):
    """Distance-weighted mean of each wheel's series over each segment.

    Parameters
    ----------
    chainage_m : array_like, shape (n,)
        Chainage of the reference point (e.g. the vehicle centre) at each sample [m],
        strictly increasing.
    values : array_like, shape (n, k) or (n, k, q)
        Values of each of k wheels at those samples (q quantities per wheel, e.g. Tγ and the
        RCF index).
    edges_m : array_like, shape (m + 1,)
        Segment edges [m], strictly increasing (segment i is [edges_i, edges_i+1]).
    wheel_offsets_m : array_like, shape (k,), optional
        Wheel k is at ``chainage_m + wheel_offsets_m[k]`` (:func:`wheel_chainage_m`); default
        0 (the values are at ``chainage_m``).

    Returns
    -------
    numpy.ndarray, shape (m, k) or (m, k, q)
        Mean of each wheel's piecewise-linear interpolant over the part of each segment that
        its samples cover; NaN where a wheel's samples do not reach the segment.

    Notes
    -----
    mean_ik = ∫ v_k ds / (b − a) over [a, b] = [edges_i, edges_i+1] ∩ [s_0 + x_k, s_n + x_k],
    the integral exact for linear interpolation between samples (trapezoid rule), the
    definition of the 40 m averaging (Ahmad et al. 2023, section 2.2) for one wheel.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.2.
    """
    x, v = _chainage_values(chainage_m, values)
    if v.ndim < 2:
        raise InputError("needs one column per wheel: shape (n, k) or (n, k, q)",
                         field="values")
    k = v.shape[1]
    e = check_finite("edges_m", edges_m)
    if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
        raise InputError("must be a strictly increasing 1-D array of at least 2 edges",
                         field="edges_m")
    off = (np.zeros(k) if wheel_offsets_m is None
           else check_finite("wheel_offsets_m", wheel_offsets_m).reshape(-1))
    if off.shape != (k,):
        raise InputError(f"needs {k} offsets (one per wheel), got {off.size}",
                         field="wheel_offsets_m")
    m = e.size - 1
    out = np.empty((m,) + v.shape[1:])
    tail = (1,) * (v.ndim - 1)
    # the wheels at one offset share their segments; blocks of segments bound the
    # temporaries (a whole train's wheels side by side are a large array)
    for o in np.unique(off):
        cols = np.flatnonzero(off == o)
        cols = slice(None) if cols.size == k else cols
        # the edges in the reference point's chainage, clipped to the samples; a segment's
        # integral is the difference of the integrals from x[0] to its two edges
        t = np.clip(e - o, x[0], x[-1])
        length = np.diff(t)
        row = np.clip(np.searchsorted(x, t, side="right") - 1, 0, x.size - 2)
        width = int(np.prod(v[:1, cols].shape))
        block = max(16, _BLOCK_VALUES // max(width, 1))
        for a in range(0, m, block):
            b = min(a + block, m)
            r0, r1 = int(row[a]), int(row[b]) + 2
            xs, vs = x[r0:r1], v[r0:r1, cols]
            at_edges = _integral_at(xs, vs, _cumulative_integral(xs, vs), t[a:b + 1])
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.diff(at_edges, axis=0) / length[a:b].reshape((-1,) + tail)
            out[a:b, cols] = np.where((length[a:b] > 0).reshape((-1,) + tail), mean, np.nan)
    return out


#: Values per block of :func:`segment_means_by_wheel` (0.5 MB of float64 per temporary:
#: measured on the 1,000 km bench, 8 MB-sized temporaries made it 10x slower).
_BLOCK_VALUES = 1 << 16


def rcf_per_segment(wheel_chainage, tgamma_n, *, rail_grade="premium", segment_m=40.0,
                    route=None):
    r"""RCF damage per wheel pass and Tγ per segment and rail, mean over each rail's wheels.

    Parameters
    ----------
    wheel_chainage : array_like, shape (n, 12)
        Chainage of each wheel at each sample [m] (:func:`wheel_chainage_m`), increasing
        (standstill repeats are dropped).
    tgamma_n : array_like, shape (n, 12)
        Tγ of each wheel at those samples [N], wheels in the order of :data:`physics.WHEELS`.
    rail_grade : str
        Grade of :func:`rcf_damage` (``"premium"``: the paper's).
    segment_m : float
        Segment length [m] (40 m, the paper's section 2.2); segments are aligned to
        multiples of it.
    route : physics.track.Route, optional
        For the curvature and cant of each segment and the high/low rail.

    Returns
    -------
    pandas.DataFrame
        One row per segment and rail (``left`` then ``right``): ``start_m, end_m, rail,
        high_low`` (``"high"``/``"low"`` in a curve, ``""`` on tangent track),
        ``curvature_1_m, cant_m`` (mean over the segment), ``tgamma_n`` and ``rcf_damage``
        (mean of the rail's six wheels), ``tgamma_max_n`` and ``max_tgamma_wheel`` (the
        wheel with the largest segment-mean Tγ).

    Notes
    -----
    Each wheel's RCF index is computed from its own Tγ at its own chainage,
    D_w(s) = f(Tγ_w(s)); then its distance-weighted mean over a segment
    D̄_w = ∫ D_w ds / L (:func:`segment_means_by_wheel`), and the rail's value is the mean
    over its six wheels, (1/6) Σ_w D̄_w (the paper's Figure 10: "RCF values (average of 6
    wheels on left and right rails)"). Only the chainage covered by every wheel is used.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, sections 2.2 and 5.3.2.
    """
    ch = np.asarray(wheel_chainage, dtype=float)
    tg = np.asarray(tgamma_n, dtype=float)
    if ch.ndim != 2 or ch.shape[1] != len(WHEELS) or tg.shape != ch.shape:
        raise InputError(f"need arrays of shape (n, 12), got {ch.shape} and {tg.shape}",
                         field="tgamma_n")
    rcf = rcf_damage(tg, rail_grade)
    lo, hi = float(np.max(ch[0])), float(np.min(ch[-1]))
    if not hi > lo:
        raise InputError("the wheels do not cover a common stretch of track",
                         field="wheel_chainage")
    s0 = segment_m * np.floor(lo / segment_m)
    n = int(np.ceil((hi - s0) / segment_m - 1e-12))
    starts = s0 + segment_m * np.arange(n)
    ends = np.minimum(starts + segment_m, hi)
    keep = np.clip(ends, lo, hi) > np.clip(starts, lo, hi)
    starts, ends = starts[keep], ends[keep]
    edges = np.clip(np.append(starts, ends[-1]), lo, hi)
    means = np.empty((starts.size, len(WHEELS), 2))
    for j in range(len(WHEELS)):
        kept = advancing_mask(ch[:, j])
        series = np.stack([tg[kept, j], rcf[kept, j]], axis=1)[:, None, :]
        means[:, j, :] = segment_means_by_wheel(ch[kept, j], series, edges)[:, 0, :]
    mtg, mrcf = means[..., 0], means[..., 1]      # (segments, 12)
    if route is not None:
        grid = starts[:, None] + (ends - starts)[:, None] * np.linspace(0.0, 1.0, 9)[None, :]
        curv = np.asarray(route.curvature_1_m(grid)).mean(axis=1)
        cant = np.asarray(route.cant_m(grid)).mean(axis=1)
    else:
        curv = np.full(starts.shape, np.nan)
        cant = np.full(starts.shape, np.nan)
    names = np.array(WHEELS)
    parts = []
    for rail, col in (("left", 0), ("right", 1)):
        idx = np.arange(col, len(WHEELS), 2)
        high = (high_low_rail(curv, rail) if route is not None
                else np.full(starts.shape, ""))
        top = idx[np.argmax(mtg[:, idx], axis=1)]
        parts.append(pd.DataFrame({
            "start_m": starts, "end_m": ends, "rail": rail, "high_low": high,
            "curvature_1_m": curv, "cant_m": cant,
            "tgamma_n": mtg[:, idx].mean(axis=1), "rcf_damage": mrcf[:, idx].mean(axis=1),
            "tgamma_max_n": mtg[np.arange(len(starts)), top],
            "max_tgamma_wheel": names[top]}))
    out = pd.concat(parts, ignore_index=True)
    return out.sort_values(["start_m", "rail"], kind="stable").reset_index(drop=True)


#: Curvature below which a segment counts as tangent track for the high/low label [1/m].
TANGENT_CURVATURE_1_M = 1e-6


def high_low_rail(curvature_1_m, rail):
    """``"high"``, ``"low"`` or ``""`` (tangent) for a rail at a signed curvature.

    Parameters
    ----------
    curvature_1_m : array_like
        Signed curvature [1/m], + = right-hand in the direction of travel.
    rail : {"left", "right"}
        The rail, named in the direction of travel.

    Returns
    -------
    numpy.ndarray of str
        On a right-hand curve the left rail is the high (outer) rail; ``""`` where
        ``|curvature| < 1e-6 1/m`` (radius above 1000 km).
    """
    k = np.asarray(curvature_1_m, dtype=float)
    outer = k > 0 if rail == "left" else k < 0
    return np.where(np.abs(k) < TANGENT_CURVATURE_1_M, "", np.where(outer, "high", "low"))


# --------------------------------------------------------------------------------------------
# Accumulation, cycles and tonnage to failure
# --------------------------------------------------------------------------------------------
def cycles_to_failure(rcf_per_pass):
    """Loading cycles (wheel passes) to RCF failure, Nf = 1 / RCF (the paper's Eq. 2).

    Parameters
    ----------
    rcf_per_pass : array_like
        RCF damage index per wheel pass [-].

    Returns
    -------
    numpy.ndarray
        Nf [cycles]; ``inf`` where the index is <= 0 (no crack growth: wear regime or no damage).

    Notes
    -----
    Miner's rule with failure (visible crack) at a damage sum of 1: Nf = 1/RCF.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, Eq. 2; Burstow (2003).
    """
    d = check_finite("rcf_per_pass", rcf_per_pass)
    pos = d > 0
    nf = np.divide(1.0, d, out=np.full(d.shape, np.inf), where=pos)
    return _out(nf)


def mgt_to_failure(rcf_per_pass, tonnes_per_cycle):
    """Traffic to RCF failure [MGT] = Nf × tonnes per loading cycle / 1e6.

    Parameters
    ----------
    rcf_per_pass : array_like
        RCF damage index per wheel pass [-].
    tonnes_per_cycle : array_like
        Gross tonnes carried over the rail per loading cycle [t], > 0. For one cycle = one wheel
        pass on the rail, this is the axle load of that wheel's axle (each axle puts its axle load
        of gross tonnage over the track and one wheel on each rail), e.g. 136 t / 6 = 22.67 t for
        the paper's locomotive.

    Returns
    -------
    numpy.ndarray
        MGT to failure [10^6 t]; ``inf`` where the index is <= 0.

    Notes
    -----
    MGT_f = W / (RCF · 1e6). The paper's 0.374e-6 ↔ 6.08 MGT (section 6, Figure 11) is NOT
    reproduced by this with W = 22.67 t (that gives 60.6 MGT, ten times more); it corresponds
    to W ≈ 2.27 t per cycle, for which no basis was found in the paper. The general form is kept,
    with the tonnage per cycle explicit.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, Eq. 2 and section 6.
    """
    w = check_finite("tonnes_per_cycle", tonnes_per_cycle)
    if np.any(w <= 0):
        raise InputError("must be > 0", field="tonnes_per_cycle")
    return _out(np.asarray(cycles_to_failure(rcf_per_pass)) * w / 1e6)


def accumulate_rcf(rcf_per_pass, passes, grind_events=None, clip_at_zero: bool = True):
    """Miner sum of RCF damage along time steps, reset to zero at grinding.

    Parameters
    ----------
    rcf_per_pass : array_like, shape (t,) or (t, k), or broadcastable to ``passes``
        Damage index per wheel pass in each time step [-] (k locations as columns).
    passes : array_like, shape (t,) or (t, k)
        Wheel passes in each time step [-], >= 0.
    grind_events : array_like of bool, shape (t,) or (t, k), optional
        True where the rail is ground at the start of the step (before that step's traffic).
    clip_at_zero : bool
        If True (default), negative increments (wear) remove existing damage but the sum never
        goes below 0 (wear cannot remove cracks that do not exist). If False, plain signed sum.

    Returns
    -------
    numpy.ndarray, shape of the broadcast inputs
        Accumulated damage at the end of each step [-]; 1 = visible crack (Miner failure).

    Notes
    -----
    D_i = max(0, R_i · D_{i−1} + d_i · n_i) with R_i = 0 at a grinding step, else 1 (the paper:
    after grinding, RCF is set to zero, section 7).

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, Eq. 2 and section 7.
    """
    d = check_finite("rcf_per_pass", rcf_per_pass)
    n = check_non_negative("passes", passes)
    if grind_events is None:
        g = np.zeros(n.shape, dtype=bool)
    else:
        g = np.asarray(grind_events)
        if g.dtype != bool:
            raise InputError("must be an array of booleans", field="grind_events")
    try:
        d, n, g = np.broadcast_arrays(d, n, g)
    except ValueError:
        raise InputError(f"shapes {d.shape}, {n.shape}, {g.shape} do not broadcast",
                         field="grind_events") from None
    if d.ndim == 0:
        d, n, g = d.reshape(1), n.reshape(1), g.reshape(1)
    inc = d * n
    out = np.empty_like(inc)
    acc = np.zeros(inc.shape[1:])
    for i in range(inc.shape[0]):  # loop over time steps, vectorised over locations
        acc = np.where(g[i], 0.0, acc) + inc[i]
        if clip_at_zero:
            acc = np.maximum(acc, 0.0)
        out[i] = acc
    return out


# --------------------------------------------------------------------------------------------
# Predictive assessment (the paper's section 6, Table 1)
# --------------------------------------------------------------------------------------------
def rcf_per_100mgt(rcf, mgt):
    """RCF index equivalent to 100 MGT: rcf × 100 / mgt.

    Parameters
    ----------
    rcf : array_like
        Accumulated RCF damage index reached after ``mgt`` of traffic [-].
    mgt : array_like
        Traffic for that damage [10^6 t], > 0.

    Returns
    -------
    numpy.ndarray
        Index per 100 MGT [-].

    Notes
    -----
    Linear accumulation (Miner): RCF_100 = RCF · 100 / MGT; e.g. 0.374e-6 · 100 / 6.08 = 6.15e-6.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 6.
    """
    r = check_finite("rcf", rcf)
    m = check_finite("mgt", mgt)
    if np.any(m <= 0):
        raise InputError("must be > 0", field="mgt")
    return _out(r * 100.0 / m)


def wagon_corrected_mgt(mgt, wagon_fraction: float = 0.9):
    """MGT for the whole train when wagons do ``wagon_fraction`` of a locomotive's damage.

    Parameters
    ----------
    mgt : array_like
        Traffic for a damage level computed from the lead locomotive [10^6 t].
    wagon_fraction : float
        Damage of the train relative to locomotive-only damage, in (0, 1] (0.9: the paper, after
        Krishna et al. 2023, who found locomotives 2-5 times more damaging than wagons).

    Returns
    -------
    numpy.ndarray
        Corrected traffic [10^6 t] = mgt / wagon_fraction (e.g. 6.08 / 0.9 = 6.75).

    Notes
    -----
    MGT_train = MGT_loco / f: with damage per tonne f times the locomotive's, the same damage
    needs 1/f times the traffic.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 6.
    """
    m = check_finite("mgt", mgt)
    f = float(check_finite("wagon_fraction", wagon_fraction))
    if not 0 < f <= 1:
        raise InputError(f"must be in (0, 1], got {f!r}", field="wagon_fraction")
    return _out(m / f)


def severity_thresholds(rail_grade: str) -> dict:
    """Table 1 upper bounds per 100 MGT [-]: ``{"light": .., "medium": .., "heavy": ..}``.

    Values from ``data/damage/rcf_<grade>.toml`` (normal 2.5e-6 / 5e-6 / 15e-6; premium
    0.74e-6 / 1.485e-6 / 4.455e-6; the paper's Table 1, after INNOTRACK D4.1.5GL 2009).
    """
    fn = load_damage_function(rail_grade)
    return {"light": fn.severity_light_per_100mgt, "medium": fn.severity_medium_per_100mgt,
            "heavy": fn.severity_heavy_per_100mgt}


def severity_class(rcf_per_100mgt_value, rail_grade: str):
    """RCF severity class per the paper's Table 1 from the index per 100 MGT.

    Parameters
    ----------
    rcf_per_100mgt_value : array_like
        RCF index per 100 MGT [-] (e.g. from :func:`rcf_per_100mgt`).
    rail_grade : str
        Rail grade (thresholds from its data file).

    Returns
    -------
    numpy.ndarray of str
        "none" (<= 0), "light" (<= light), "medium" (<= medium), "heavy" (<= heavy), "severe".

    Notes
    -----
    Crack depth: light < 0.5 mm, medium <= 1 mm, heavy <= 3 mm, severe > 3 mm; thresholds =
    depth × index per mm (5e-6 normal, 1.485e-6 premium). A value equal to a bound belongs to the
    lower class.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, Table 1; INNOTRACK D4.1.5GL.
    """
    r = check_finite("rcf_per_100mgt_value", rcf_per_100mgt_value)
    t = severity_thresholds(rail_grade)
    edges = np.array([0.0, t["light"], t["medium"], t["heavy"]])
    idx = np.searchsorted(edges, r, side="left")
    return _out(np.asarray(SEVERITY_LEVELS)[idx])


def mgt_to_severity(rcf_per_100mgt_value, rail_grade: str,
                    convention: str = "threshold", initial_rcf=0.0):
    """Traffic at which a location reaches the light, medium and heavy levels [MGT].

    Parameters
    ----------
    rcf_per_100mgt_value : array_like
        RCF index per 100 MGT at the location [-].
    rail_grade : str
        Rail grade.
    convention : {"threshold", "class_entry"}
        ``"threshold"`` (default): MGT at which the accumulated index reaches the Table 1 value
        of that level, MGT_X = T_X · 100 / rate (the paper: "MGT for RCFs × equivalent RCF for
        100 MGT / RCF at track location"). ``"class_entry"``: MGT at which the location enters
        the class, i.e. passes the upper bound of the class below (light at 0 MGT, medium at
        T_light, heavy at T_medium).
    initial_rcf : array_like
        RCF index already accumulated at the start [-], >= 0 (default 0: a new or freshly
        ground rail); a level already reached gives 0 MGT.

    Returns
    -------
    mgt_to_light, mgt_to_medium, mgt_to_heavy : numpy.ndarray
        [10^6 t]; ``inf`` where the rate is <= 0.

    Notes
    -----
    Linear accumulation at the given rate from the initial index I_0:
    MGT_X = max(0, T_X − I_0) · 100 / rate. Check against the paper (section 6, Figure 12):
    with 6.15e-6 per 100 MGT (premium), "threshold" gives heavy at 72.4 MGT and medium at
    24.1 MGT; "class_entry" gives heavy at 24.1 MGT, which is the paper's "24 MGT to reach heavy
    RCF at about 6200 m". Its light/medium "about 4 and 8 MGT" fit neither at 6.15e-6 (they fit
    one rate of ~18.5e-6 with "threshold": 0.74/18.5·100 = 4.0, 1.485/18.5·100 = 8.0,
    4.455/18.5·100 = 24.1). The figure's convention is therefore not settled; both are offered.

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 6 and Table 1.
    """
    r = check_finite("rcf_per_100mgt_value", rcf_per_100mgt_value)
    t = severity_thresholds(rail_grade)
    if convention == "threshold":
        levels = (t["light"], t["medium"], t["heavy"])
    elif convention == "class_entry":
        levels = (0.0, t["light"], t["medium"])
    else:
        raise InputError(f"must be 'threshold' or 'class_entry', got {convention!r}",
                         field="convention")
    i0 = check_non_negative("initial_rcf", initial_rcf)
    r, i0 = np.broadcast_arrays(r, i0)
    pos = r > 0
    out = []
    for level in levels:
        m = np.divide(np.maximum(level - i0, 0.0) * 100.0, r, out=np.full(r.shape, np.inf),
                      where=pos)
        out.append(_out(m))
    return tuple(out)


def miner_levels(rail_grade: str) -> dict:
    """Miner sums at which the crack reaches the Table 1 bounds: ``{"light", "medium", "heavy"}``.

    Parameters
    ----------
    rail_grade : str
        Rail grade.

    Returns
    -------
    dict of str -> float
        Σ_X = T_X / visible_crack_index [-]: premium 0.249, 0.5, 1.5; normal 0.25, 0.5, 1.5
        (crack depths 2 mm × Σ_X: 0.5, 1 and 3 mm, Table 1's depth bounds).

    Notes
    -----
    The accumulated index is Σ × visible_crack_index, so reaching the Table 1 value T_X is
    reaching Σ_X (module docstring, "The route-scan accounting").

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, section 2.3 and Table 1.
    """
    fn = load_damage_function(rail_grade)
    return {k: v / fn.visible_crack_index for k, v in severity_thresholds(rail_grade).items()}


def crack_depth_mm(miner_sum, rail_grade: str):
    """Crack depth [mm] of a Miner damage sum: visible_crack_depth_mm (2 mm) × Σ.

    Parameters
    ----------
    miner_sum : array_like
        Miner damage sum [-] (1 = a visible crack).
    rail_grade : str
        Rail grade (its ``visible_crack_depth_mm``).

    Returns
    -------
    numpy.ndarray
        Depth [mm]; negative for a negative sum (wear removes more than the cracks grow).

    Notes
    -----
    Linear growth with the Miner sum (the accounting's assumption, module docstring).
    """
    fn = load_damage_function(rail_grade)
    return _out(check_finite("miner_sum", miner_sum) * fn.visible_crack_depth_mm)


def rail_damage_accounting(damage_per_pass, gross_mgt_per_pass, rail_grade: str,
                           initial_damage=0.0) -> dict:
    """The Table 1 quantities of a rail segment from the damage one train pass puts on it.

    Parameters
    ----------
    damage_per_pass : array_like
        Miner damage per train pass on the rail segment, Σ_v Σ_w d_vw over the wheels of
        every vehicle on that rail [-].
    gross_mgt_per_pass : array_like
        Gross mass of one train pass [10^6 t] (the paper's train: 15,264 t = 0.015264 MGT),
        > 0.
    rail_grade : str
        Rail grade.
    initial_damage : array_like
        Miner damage sum already on the rail at the start [-], >= 0 (e.g. accumulated since
        the last grinding).

    Returns
    -------
    dict of numpy.ndarray
        ``damage_per_mgt`` [1/MGT], ``rcf_per_100mgt`` [-], ``severity`` (Table 1 class),
        ``crack_growth_mm_per_100mgt`` [mm], ``mgt_to_light``, ``mgt_to_medium``,
        ``mgt_to_heavy`` [10^6 t] (``inf`` where damage_per_mgt <= 0).

    Notes
    -----
    damage_per_mgt = D_pass / M_pass; RCF_100 = D_pass · I_vis · 100 / M_pass
    (:func:`rcf_per_100mgt` of the index one pass accumulates, I_vis = visible_crack_index);
    MGT_X = max(0, Σ_X − Σ_0) / damage_per_mgt (:func:`mgt_to_severity` with
    I_0 = Σ_0 · I_vis). See the module docstring, "The route-scan accounting".

    References
    ----------
    Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, Eq. 2, section 6, Table 1.
    """
    fn = load_damage_function(rail_grade)
    d = check_finite("damage_per_pass", damage_per_pass)
    m = check_finite("gross_mgt_per_pass", gross_mgt_per_pass)
    if np.any(m <= 0):
        raise InputError("must be > 0", field="gross_mgt_per_pass")
    d0 = check_non_negative("initial_damage", initial_damage)
    per_mgt = d / m
    rate = np.asarray(rcf_per_100mgt(d * fn.visible_crack_index, m))
    light, medium, heavy = mgt_to_severity(rate, rail_grade,
                                           initial_rcf=d0 * fn.visible_crack_index)
    return {"damage_per_mgt": _out(per_mgt), "rcf_per_100mgt": _out(rate),
            "severity": severity_class(rate, rail_grade),
            "crack_growth_mm_per_100mgt": crack_depth_mm(100.0 * per_mgt, rail_grade),
            "mgt_to_light": light, "mgt_to_medium": medium, "mgt_to_heavy": heavy}
