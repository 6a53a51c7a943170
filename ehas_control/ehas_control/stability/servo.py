"""Linearised stability of the servo-valve OSFFPID loop along a demand cycle (thesis 4.10a-g, spec 3.6).

Canonical call::

    dyn = servo_error_dynamics(rig.controller_model(act), velocities, kp=9.5, ki=3.8, kd=0.14)
    dyn.stable, dyn.kd_required, dyn.a2

Derivation (inertia dropped, thesis 4.10a-d). About the feedforward point (u_ff, P_cf, P_rf)
a feedback opening u_b = PID(e) changes the velocity by dy' = g u_b, g = dy'/du of the steady
servo law; with e = y_d - y, de/dt = -g u_b, so (the clean equivalent of spec 3.6)::

    (1 + g K_D) e' + g K_P e + g K_I int(e) = 0
    <=>  e_I'' + a1 e_I' + a0 e_I = 0,  e_I = int(e dt),
         a2 = sigma + g K_D,  a1 = g K_P / a2,  a0 = g K_I / a2            (4.10d,e)

Linearising the leak-free port laws and the force balance with viscous friction
(alpha_v dy') gives the thesis' structure g = F_x / D_x with::

    F_x = A_c (P_p - P_cf) + A_r P_rf             D_x = 0.5 alpha_v |V_f0| + sqrt(P_p - P_cf) A_c^2/c_vA
                                                        + sqrt(P_rf) A_r^2/c_vB                  (y_d' >= 0)
    F_x = A_c P_cf + A_r (P_p - P_rf)             D_x = 0.5 alpha_v |V_f0| + sqrt(P_cf) A_c^2/c_vA
                                                        + sqrt(P_p - P_rf) A_r^2/c_vB            (y_d' < 0)
                                                                                   (4.10f,g rebuilt)

and a2 D_x = K_D F_x + sigma D_x is the thesis' a2 of (4.10f). Readings (``reading``):

* ``'clean'`` (default): sigma = +1 on both branches, as the derivation above gives
  (g > 0 on both branches of a valve whose opening raises the velocity). a2 > 0 for every
  K_D >= 0, and the K_D threshold -1/g is negative: no derivative gain is needed.
* ``'thesis'``: sigma = sgn(y_d') (+1 at y_d' = 0), i.e. the printed (4.10f) with the
  pressure/area and friction terms negative on the retraction branch, so a2 > 0 needs
  K_D > 1/g there (spec 3.6). Kept to reproduce the thesis' statement; with set N
  (1/g = 4.27 V s/m) it would call the experimental K_D = 0.14-0.22 V s/m unstable,
  which the stable experiments contradict. That is why 'clean' is the default.

Gain source (``gain_source``): ``'feedforward'`` g = F_x/D_x above (the thesis' leak-free
model at the spec 3.4 pressures); ``'plant'`` g from the full steady law of spec 3.2 with
leakage c_lA, c_lB, c_lc and friction (:func:`~ehas_control.laws.servo_steady.steady_gain` at the
opening that holds y_d' against F_eff + F_c sgn(y_d') + alpha_v y_d'). Leak-free and
friction-free the two agree and g = 1/K_x, K_x the motive gain |V_f0/y_d'| (4.7a).

The loop is stable at a sample when a2 > 0, a1 > 0 and a0 >= 0 (a0 = 0 only for K_I = 0,
when e itself still decays); samples where the plant solve has no root count as failures.
SI units. Pure functions, no rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ehas_plant.errors import ConfigError
from ehas_plant.physics.jit import compiled_law

from ..laws.feedback import validate_gains
from ..laws.osff_servo import ServoValveModel, feedforward_pressures, motive_gains
from ..laws.servo_steady import steady_gain, steady_opening

__all__ = ['ServoErrorDynamics', 'servo_error_dynamics', 'READINGS', 'GAIN_SOURCES',
           'feedforward_loop_terms']

#: values of ``reading``
READINGS = ('clean', 'thesis')
#: values of ``gain_source``
GAIN_SOURCES = ('feedforward', 'plant')


@dataclass(frozen=True)
class ServoErrorDynamics:
    """Coefficients of e_I'' + a1 e_I' + a0 e_I = 0 at each demand sample (module docstring).

    Attributes
    ----------
    velocity : ndarray
        y_d' [m/s] of each sample; ``extension`` is y_d' >= 0.
    gain : ndarray
        g = dy'/du [m/(s V)].
    thrust, damping : ndarray
        F_x [N] and D_x [N s V/m] of (4.10f,g) at the feedforward pressures.
    a2 : ndarray
        sigma + g K_D [1]; ``a1`` = g K_P/a2 [1/s], ``a0`` = g K_I/a2 [1/s^2].
    kd_threshold : ndarray
        -sigma/g [V s/m]: the K_D where a2 changes sign.
    kp, ki, kd : float
        Gains [V/m, V/(m s), V s/m]; ``reading`` and ``gain_source`` as called.
    """

    velocity: np.ndarray
    extension: np.ndarray
    gain: np.ndarray
    thrust: np.ndarray
    damping: np.ndarray
    a2: np.ndarray
    a1: np.ndarray
    a0: np.ndarray
    kd_threshold: np.ndarray
    kp: float
    ki: float
    kd: float
    reading: str
    gain_source: str

    @property
    def stable_samples(self) -> np.ndarray:
        """a2 > 0, a1 > 0, a0 >= 0 at each sample (False where a coefficient is not finite)."""
        with np.errstate(invalid='ignore'):
            return (self.a2 > 0.0) & (self.a1 > 0.0) & (self.a0 >= 0.0)

    @property
    def stable(self) -> bool:
        """Every sample of the cycle stable."""
        return bool(np.all(self.stable_samples))

    @property
    def kd_required(self) -> float:
        """The smallest K_D >= 0 making a2 > 0 over the whole cycle [V s/m] (0 if none is needed;
        nan if g is unknown at some sample). a2 = 0 exactly at this K_D where it binds."""
        t = self.kd_threshold
        if not np.all(np.isfinite(t)):
            return math.nan
        return float(max(0.0, np.max(t)))

    def summary(self) -> dict[str, Any]:
        """Plain-number digest (JSON-ready): verdict, K_D needed, coefficient minima and g per branch."""
        def rng(x: np.ndarray) -> list[float | None]:
            x = x[np.isfinite(x)]
            return [float(x.min()), float(x.max())] if x.size else [None, None]
        ok = self.stable_samples
        return {'reading': self.reading, 'gain_source': self.gain_source, 'kp': self.kp, 'ki': self.ki,
                'kd': self.kd, 'stable': self.stable, 'stable_fraction': float(np.mean(ok)),
                'kd_required': None if math.isnan(self.kd_required) else self.kd_required,
                'a2': rng(self.a2), 'a1': rng(self.a1), 'a0': rng(self.a0),
                'gain_extension': rng(self.gain[self.extension]), 'gain_retraction': rng(self.gain[~self.extension])}


def feedforward_loop_terms(model: ServoValveModel, velocity: float,
                           load_force: float = 0.0) -> tuple[float, float]:
    """(F_x [N], D_x [N s V/m]) of (4.10f,g) at y_d' (module docstring), feedforward pressures of spec 3.4."""
    (pce, pre), (pcr, prr) = feedforward_pressures(model, load_force)
    ke, kr = motive_gains(model, load_force)
    pp, ac, ar = model.supply_pressure, model.cap_area, model.rod_area
    cva, cvb, av = model.valve_coefficient_a, model.valve_coefficient_b, model.viscous
    if velocity >= 0.0:
        thrust = ac * (pp - pce) + ar * pre
        damping = 0.5 * av * ke * velocity + math.sqrt(pp - pce) * ac ** 2 / cva + math.sqrt(pre) * ar ** 2 / cvb
    else:
        thrust = ac * pcr + ar * (pp - prr)
        damping = 0.5 * av * kr * -velocity + math.sqrt(pcr) * ac ** 2 / cva + math.sqrt(pp - prr) * ar ** 2 / cvb
    return thrust, damping


def _plant_gain(m: ServoValveModel, v: float, load_force: float, margin: float) -> float:
    s = 1.0 if v >= 0.0 else -1.0
    force = load_force + m.coulomb * s + m.viscous * v
    args = (m.supply_pressure, m.cap_area, m.rod_area, m.valve_coefficient_a, m.valve_coefficient_b,
            m.leakage_coefficient_a, m.leakage_coefficient_b, m.piston_leakage)
    u, pc, pr, ok = compiled_law(steady_opening)(v, force, *args, margin)   # a bisection: compiled
    if not ok:
        return math.nan
    return steady_gain(u, pc, pr, *args, m.viscous)


def servo_error_dynamics(model, velocity, kp: float, ki: float, kd: float, *, reading: str = 'clean',
                         gain_source: str = 'feedforward', load_force: float = 0.0,
                         pressure_margin: float = 1e4) -> ServoErrorDynamics:
    """Error-dynamics coefficients of the servo OSFFPID loop along the demand velocities (4.10a-g).

    Parameters
    ----------
    model : HydraulicModel or ServoValveModel
        The controller's model of the valve (converted by ``ServoValveModel.from_hydraulic_model``).
    velocity : array_like
        Demanded velocities y_d' [m/s] along the cycle (e.g. from the leg's inverse kinematics).
    kp, ki, kd : float
        PID gains [V/m, V/(m s), V s/m], finite and >= 0.
    reading : {'clean', 'thesis'}
        Sign sigma of the pressure/area terms (module docstring).
    gain_source : {'feedforward', 'plant'}
        Where g comes from (module docstring).
    load_force : float
        F_eff [N] (``ControllerSettings.servo_load_force``).
    pressure_margin : float
        Guard of the plant solve [Pa] (``ControllerSettings.pressure_margin``).

    Raises
    ------
    ConfigError
        Unknown reading or gain source, bad gains, velocities not a finite 1-D array.
    """
    if reading not in READINGS:
        raise ConfigError(f'reading = {reading!r}; valid choices are {list(READINGS)}')
    if gain_source not in GAIN_SOURCES:
        raise ConfigError(f'gain_source = {gain_source!r}; valid choices are {list(GAIN_SOURCES)}')
    kp, ki, kd = validate_gains(kp, ki, kd)
    v = np.asarray(velocity, dtype=float)
    if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
        raise ConfigError(f'Parameter `velocity`: expected a non-empty finite 1-D array, got shape {v.shape}')
    m = model if isinstance(model, ServoValveModel) else ServoValveModel.from_hydraulic_model(model)
    ext = v >= 0.0
    terms = np.array([feedforward_loop_terms(m, float(x), load_force) for x in v])
    thrust, damping = terms[:, 0], terms[:, 1]
    if gain_source == 'feedforward':
        g = thrust / damping
    else:
        g = np.array([_plant_gain(m, float(x), load_force, pressure_margin) for x in v])
    sigma = np.ones_like(v) if reading == 'clean' else np.where(ext, 1.0, -1.0)
    a2 = sigma + g * kd
    with np.errstate(divide='ignore', invalid='ignore'):
        a1 = g * kp / a2
        a0 = g * ki / a2
    return ServoErrorDynamics(velocity=v, extension=ext, gain=g, thrust=thrust, damping=damping, a2=a2, a1=a1,
                              a0=a0, kd_threshold=-sigma / g, kp=kp, ki=ki, kd=kd, reading=reading,
                              gain_source=gain_source)
