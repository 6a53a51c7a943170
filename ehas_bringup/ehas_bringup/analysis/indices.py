"""Performance indices of the thesis (3.17a-e), computed from sampled signals.

All inputs are per-tick samples over the scored run (n cycles, period dt):
integrals become sums times dt, total variations sums of absolute differences.
"""
from __future__ import annotations

import numpy as np

__all__ = ['tracking_indices', 'power_saved', 'fd_reference_power']


def tracking_indices(error: np.ndarray, voltage: np.ndarray, dt: float, amplitude: float,
                     max_voltage: float) -> dict[str, float]:
    """IAE, ISCE, IADE, IADCE (3.17a-d) and the RMS error.

    IAE   = int |e| dt / (a n T)            (3.17a)
    ISCE  = int V^2 dt / (V_max^2 n T)      (3.17b)
    IADE  = int |de/dt| dt / a              (3.17c)
    IADCE = int |dV/dt| dt / V_max          (3.17d)
    """
    e = np.asarray(error, dtype=float)
    v = np.asarray(voltage, dtype=float)
    if e.shape != v.shape or e.ndim != 1 or e.size < 2:
        raise ValueError(f'error and voltage must be equal-length 1-D arrays, got {e.shape} and {v.shape}')
    duration = e.size * dt
    return {
        'IAE': float(np.sum(np.abs(e)) * dt / (amplitude * duration)),
        'ISCE': float(np.sum(v * v) * dt / (max_voltage ** 2 * duration)),
        'IADE': float(np.sum(np.abs(np.diff(e))) / amplitude),
        'IADCE': float(np.sum(np.abs(np.diff(v))) / max_voltage),
        'RMSE': float(np.sqrt(np.mean(e * e))),
    }


def fd_reference_power(nominal_flow: float, relief_pressure: float) -> float:
    """Hydraulic power of the fixed-displacement pump at its relief setting, Q_p0 P_rv [W] (3.17e)."""
    return nominal_flow * relief_pressure


def power_saved(pump_pressure: np.ndarray, pump_flow: np.ndarray, nominal_flow: float,
                relief_pressure: float) -> dict[str, float]:
    """Average power saved by the VD pump over FD: Q_p0 P_rv - mean(Q_p P_p) (3.17e) [W]."""
    p = np.asarray(pump_pressure, dtype=float)
    q = np.asarray(pump_flow, dtype=float)
    drawn = float(np.mean(p * q))
    ref = fd_reference_power(nominal_flow, relief_pressure)
    return {'power_saved_w': ref - drawn, 'pump_power_w': drawn, 'fd_power_w': ref}


#: V_max of the manipulators' control-effort index CE (4.12f; spec manipulators 5.1: 2 V)
CE_REFERENCE_VOLTAGE = 2.0


def leg_indices(err: dict[str, np.ndarray], volts: dict[str, np.ndarray], foot_error: np.ndarray, dt: float,
                amplitude: float, radius_error: np.ndarray | None = None) -> dict[str, float]:
    """Table 4.1's indices (4.12a-g; spec manipulators 5.1) over the scored n T.

    ``err``/``volts``: per actuator suffix (``'l'``, ``'u'``) its tracking error e_i = y_di - y_i [m] and
    its valve voltage [V]; ``foot_error``: e_f = |f_d - f| [m] (always >= 0); ``amplitude``: the plan's
    a (35 mm vertical, 40 mm circle).

    IAE_i  = int |e_i| dt / (a n T)          RMSE_i = sqrt(int e_i^2 dt / (n T))     (4.12a-d)
    CE_i   = int V_i^2 dt / (V_max^2 n T), V_max = 2 V                               (4.12f)
    TV_i   = int |V_i| dt  [V s]                                                     (4.12g)
    and, for the circle, the radius error e_frho = |f_d - c| - |f - c| (IAE_rho, RMSE_rho, max).
    """
    duration = foot_error.size * dt
    out: dict[str, float] = {}

    def track(key: str, e: np.ndarray) -> None:
        out[f'IAE_{key}'] = float(np.sum(np.abs(e)) * dt / (amplitude * duration))
        out[f'RMSE_{key}'] = float(np.sqrt(np.mean(e * e)))

    track('f', foot_error)
    for key in err:
        track(key, err[key])
    for key, v in volts.items():
        out[f'CE_{key}'] = float(np.sum(v * v) * dt / (CE_REFERENCE_VOLTAGE ** 2 * duration))
        out[f'TV_{key}'] = float(np.sum(np.abs(v)) * dt)
    if radius_error is not None:
        track('rho', radius_error)
        out['max_abs_rho'] = float(np.max(np.abs(radius_error)))
    return out
