"""Discrete PI/PID feedback of the FFPI controllers (3.1a, 3.1c).

    e   = y_d - y                                   (3.1a)
    v_b = K_P e + K_I int(e dt) [+ K_D de/dt]       (3.1c; K_D only on the PID rigs)

Discretisation (the thesis gives the continuous law only), at tick k of period dt::

    e_k        = y_d,k - y_k
    integral_k = integral_{k-1} + e_k dt            (forward rectangle, includes e_k; integral_{-1} = 0)
    de_k       = (e_k - e_{k-1}) / dt               (backward difference; de_0 = 0 on the first tick)
    v_b,k      = K_P e_k + K_I integral_k + K_D de_k

No anti-windup (the thesis mentions none, spec 2.1 [A]). SI units: m, s, V.

:class:`FilteredPIDFeedback` is the leg/quadruped form (manipulators spec 3.5 [A],
``ControllerSettings.feedback_form = 'filtered'``)::

    integral_k = clamp(integral_{k-1} + e_k dt, +-I_max),  I_max = V_I,max / K_I   (backward Euler, clamp)
    d_k        = (tau d_{k-1} + e_k - e_{k-1}) / (tau + dt)                        (backward Euler of
                                                             tau d' + d = de/dt; d_0 = 0 on the first tick)
    v_b,k      = K_P e_k + K_I integral_k + K_D d_k

with tau = ``derivative_filter_time`` (5 ms; tau = 0 gives the plain backward difference) and
V_I,max = ``integrator_clamp`` (2 V). Both return PID(e); the valve sign (spec 0.2) is applied
by the controller (``ControllerSettings.valve_polarity``).
"""
from __future__ import annotations

import math

from ehas_plant.physics.jit import scalar_law

from ehas_plant.errors import ConfigError

__all__ = ['PIDFeedback', 'FilteredPIDFeedback', 'make_feedback', 'validate_gains', 'validate_period',
           'pid_kernel']


def validate_gains(kp: float, ki: float = 0.0, kd: float = 0.0) -> tuple[float, float, float]:
    """Check K_P [V/m], K_I [V/(m s)], K_D [V s/m] are finite and >= 0; return them as floats.

    Raises
    ------
    ConfigError
        Naming the first offending gain.
    """
    out = []
    for name, unit, value in (('kp', 'V/m', kp), ('ki', 'V/(m s)', ki), ('kd', 'V s/m', kd)):
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f'gain {name!r} = {value!r} is not a number') from None
        if not math.isfinite(x) or x < 0.0:
            raise ConfigError(f'gain {name!r} = {value!r} {unit} must be finite and >= 0')
        out.append(x)
    return out[0], out[1], out[2]


def validate_period(dt: float) -> float:
    """Check a tick period dt [s] is finite and > 0; return it as a float (ConfigError otherwise)."""
    try:
        x = float(dt)
    except (TypeError, ValueError):
        raise ConfigError(f'controller period dt = {dt!r} is not a number') from None
    if not math.isfinite(x) or x <= 0.0:
        raise ConfigError(f'controller period dt = {dt!r} s must be finite and > 0')
    return x


@scalar_law
def pid_kernel(y_demand, y_measured, error, integral, derivative, first, kp, ki, kd, dt, filtered, tau, clamp):
    """One tick of v_b (3.1a, 3.1c) in either discrete form of the module docstring.

    The one copy of the feedback law: :class:`PIDFeedback`, :class:`FilteredPIDFeedback` and the
    compiled offline loop (``ehas_bringup.offline.compiled_loop``) all call it.

    Parameters
    ----------
    error, integral, derivative : float
        e_{k-1}, integral_{k-1}, de_{k-1} (or d_{k-1}) of the previous tick.
    first : bool
        True on the first tick after a reset (de_0 = d_0 = 0).
    filtered : bool
        False: 'plain' (spec 2.1, backward difference, no clamp); True: 'filtered' (spec 3.5,
        derivative filter ``tau`` [s], integrator clamp |K_I integral| <= ``clamp`` [V]).

    Returns
    -------
    tuple of float
        (v_b,k = PID(e_k) [V], e_k, integral_k, de_k or d_k); the last three are the next tick's state.
    """
    e = y_demand - y_measured
    if filtered:
        integral = integral + e * dt
        if ki > 0.0:
            bound = clamp / ki
            integral = bound if integral > bound else (-bound if integral < -bound else integral)
        if first:
            d = 0.0
        else:
            d = (tau * derivative + e - error) / (tau + dt)
    else:
        integral += e * dt
        if first:
            d = 0.0
        else:
            d = (e - error) / dt
    return kp * e + ki * integral + kd * d, e, integral, d


#: the classes run the law interpreted (a scalar law, ehas_plant.physics.jit); the compiled loop inlines it
_pid_step = pid_kernel


class PIDFeedback:
    """PI/PID feedback v_b (3.1c) with the discretisation of the module docstring.

    Parameters
    ----------
    kp, ki, kd : float
        Gains K_P [V/m], K_I [V/(m s)], K_D [V s/m]; finite and >= 0.
    dt : float
        Tick period [s] (> 0).

    Attributes
    ----------
    error, integral, derivative : float
        e_k, integral_k and de_k of the last :meth:`step` (after :meth:`reset`: 0, :attr:`integral_start`, 0).
    integral_start : float
        The integral a :meth:`reset` starts from [m s] (0 unless the rig starts its loops holding a load:
        ``ControllerSettings.integral_start``, :meth:`ehas_control.laws.controllers.ValveController.start_holding`).
    """

    __slots__ = ('_kp', '_ki', '_kd', '_dt', 'error', 'integral', 'derivative', '_first', 'integral_start')

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, *, dt: float) -> None:
        self._kp, self._ki, self._kd = validate_gains(kp, ki, kd)
        self._dt = validate_period(dt)
        self.integral_start = 0.0
        self.reset()

    @property
    def gains(self) -> tuple[float, float, float]:
        """(K_P, K_I, K_D)."""
        return self._kp, self._ki, self._kd

    @property
    def dt(self) -> float:
        """Tick period [s]."""
        return self._dt

    def set_gains(self, kp: float, ki: float = 0.0, kd: float = 0.0) -> None:
        """Replace all three gains atomically: on a ConfigError none is changed. State is kept."""
        self._kp, self._ki, self._kd = validate_gains(kp, ki, kd)

    def reset(self) -> None:
        """Integral back to :attr:`integral_start` (0 by default); forget the previous error (next de is 0)."""
        self.error = 0.0
        self.integral = self.integral_start
        self.derivative = 0.0
        self._first = True

    def step(self, y_demand: float, y_measured: float) -> float:
        """Advance one tick; return v_b,k [V] (3.1a, 3.1c). Inputs must be finite (caller checks)."""
        vb, self.error, self.integral, self.derivative = _pid_step(
            y_demand, y_measured, self.error, self.integral, self.derivative, self._first, self._kp, self._ki,
            self._kd, self._dt, False, 0.0, 1.0)
        self._first = False
        return vb

    def packed(self) -> tuple[float, ...]:
        """(K_P, K_I, K_D, dt, filtered, tau, clamp) as :func:`pid_kernel` takes them (filtered 0/1)."""
        return self._kp, self._ki, self._kd, self._dt, 0.0, 0.0, 1.0


class FilteredPIDFeedback(PIDFeedback):
    """PID feedback of manipulators spec 3.5 [A]: filtered derivative and clamped integrator.

    Parameters
    ----------
    kp, ki, kd : float
        Gains K_P [V/m], K_I [V/(m s)], K_D [V s/m]; finite and >= 0.
    dt : float
        Tick period [s] (> 0).
    filter_time : float
        Derivative filter time constant tau [s] (>= 0; 0 = unfiltered).
    integrator_clamp : float
        Bound V_I,max of |K_I integral| [V] (> 0); no bound while K_I = 0.

    Attributes
    ----------
    error, integral, derivative : float
        e_k, the clamped integral_k and the filtered d_k of the last :meth:`step`.
    """

    __slots__ = ('_tau', '_clamp')

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, *, dt: float, filter_time: float,
                 integrator_clamp: float) -> None:
        tau, clamp = float(filter_time), float(integrator_clamp)
        if not math.isfinite(tau) or tau < 0.0:
            raise ConfigError(f'derivative_filter_time = {filter_time!r} s must be finite and >= 0')
        if not math.isfinite(clamp) or clamp <= 0.0:
            raise ConfigError(f'integrator_clamp = {integrator_clamp!r} V must be finite and > 0')
        self._tau, self._clamp = tau, clamp
        super().__init__(kp, ki, kd, dt=dt)

    @property
    def filter_time(self) -> float:
        """Derivative filter time constant tau [s]."""
        return self._tau

    @property
    def integrator_clamp(self) -> float:
        """Bound of |K_I integral| [V]."""
        return self._clamp

    def step(self, y_demand: float, y_measured: float) -> float:
        """Advance one tick; return PID(e_k) [V] (spec 3.5 discrete form). Inputs must be finite (caller checks)."""
        vb, self.error, self.integral, self.derivative = _pid_step(
            y_demand, y_measured, self.error, self.integral, self.derivative, self._first, self._kp, self._ki,
            self._kd, self._dt, True, self._tau, self._clamp)
        self._first = False
        return vb

    def packed(self) -> tuple[float, ...]:
        """(K_P, K_I, K_D, dt, filtered, tau, clamp) as :func:`pid_kernel` takes them (filtered 0/1)."""
        return self._kp, self._ki, self._kd, self._dt, 1.0, self._tau, self._clamp


def make_feedback(settings, kp: float, ki: float, kd: float, dt: float) -> PIDFeedback:
    """The feedback of ``settings.feedback_form``: 'plain' :class:`PIDFeedback` (spec 2.1) or
    'filtered' :class:`FilteredPIDFeedback` (manipulators spec 3.5)."""
    form = settings.feedback_form
    if form == 'plain':
        return PIDFeedback(kp, ki, kd, dt=dt)
    if form == 'filtered':
        return FilteredPIDFeedback(kp, ki, kd, dt=dt, filter_time=settings.derivative_filter_time,
                                   integrator_clamp=settings.integrator_clamp)
    raise ConfigError(f"controller.feedback_form = {form!r}; valid choices are ['filtered', 'plain']")
