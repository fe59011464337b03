"""A smooth analytic stand-in for physics.tgamma, used only to test the machinery.

The real-physics tests (tests/surrogate/test_train.py) use physics.tgamma itself.
"""

import numpy as np
import pandas as pd

from physics.conditions import TGAMMA_COLUMNS

#: A friction value that makes the analytic physics raise (failure recording).
POISON_FRICTION = 0.1234


def analytic_tgamma(conditions: pd.DataFrame) -> pd.DataFrame:
    """Tγ-like smooth function of the condition [N]; raises on POISON_FRICTION rows."""
    mu = conditions["friction_coefficient"].to_numpy(dtype=float)
    if np.any(np.isclose(mu, POISON_FRICTION)):
        raise ValueError("poisoned friction coefficient")
    v = conditions["speed_m_s"].to_numpy(dtype=float)
    n = conditions["notch"].to_numpy(dtype=float)
    k = conditions["curvature_1_m"].to_numpy(dtype=float)
    c = conditions["cant_m"].to_numpy(dtype=float)
    f = conditions["coupler_force_n"].to_numpy(dtype=float)
    out = {}
    for j, col in enumerate(TGAMMA_COLUMNS):
        side = 1.0 if col.endswith("l") else -1.0
        out[col] = (20.0 + 5.0 * n ** 2 * mu + 4e3 * side * k * (1 + j / 12)
                    + 0.3 * v + 50.0 * c + 2e-5 * f + 10 * np.sin(v / 5.0))
    return pd.DataFrame(out, index=conditions.index)


def constant_balance(*, speed_m_s, notch, curvature_1_m):
    """A simple lead-locomotive balance stand-in [N]: 50 kN per notch, fading with speed."""
    return 5e4 * np.asarray(notch, dtype=float) / (1.0 + np.asarray(speed_m_s) / 20.0)


#: The ore wagon's 8 wheels (physics.vehicle.WagonModel.wheel_names).
WAGON_COLUMNS = tuple(f"tgamma_{b}{a}{s}" for b in (1, 2) for a in (1, 2) for s in ("l", "r"))


def analytic_wagon_tgamma(conditions: pd.DataFrame) -> pd.DataFrame:
    """A wagon-like stand-in [N]: the 8 wheels, mirror-symmetric (wheel l on curvature -k is
    wheel r on +k), positive, no notch; raises on POISON_FRICTION rows and on a notch other
    than 0."""
    mu = conditions["friction_coefficient"].to_numpy(dtype=float)
    if np.any(np.isclose(mu, POISON_FRICTION)):
        raise ValueError("poisoned friction coefficient")
    if np.any(conditions["notch"].to_numpy() != 0):
        raise ValueError("a wagon has no traction")
    v = conditions["speed_m_s"].to_numpy(dtype=float)
    k = conditions["curvature_1_m"].to_numpy(dtype=float)
    c = conditions["cant_m"].to_numpy(dtype=float)
    f = conditions["coupler_force_n"].to_numpy(dtype=float)
    out = {}
    for j, col in enumerate(WAGON_COLUMNS):
        side = 1.0 if col.endswith("l") else -1.0
        axle = j // 2
        out[col] = (15.0 + 2e3 * side * k * (1 + axle / 4) + 8e3 * np.abs(k) * mu
                    + 0.2 * v + 40.0 * c + 1e-5 * f + 5 * np.sin(v / 5.0))
    return pd.DataFrame(out, index=conditions.index)
