"""Valve controllers of the thesis: PI, CFFPI, OSFFPI (ch. 3) and PID, OSFFPID (leg, quadruped).

Every controller maps the demand (y_d, y_d', y_d'', y_d''') and the measured
position y to a saturated valve voltage (3.1a-d, 3.6a)::

    PI      : V = sat( v_b )
    CFFPI   : V = sat( V_f + v_b )                          (3.1b), V_f from the CFF (3.4a)
    OSFFPI  : V = sat( V_f0 + v_fl + v_fbeta + v_b )        (3.1d, 3.6a)
    PID, OSFFPID: as PI, OSFFPI with the derivative term in v_b
    v_b = K_P e + K_I int(e dt) [+ K_D de/dt],  e = y_d - y   (3.1a, 3.1c)
    sat(x) = min(max(x, -V_max), V_max)

The discretisation of v_b is that of :mod:`ehas_control.laws.feedback`, chosen by
``settings.feedback_form`` ('plain': spec 2.1; 'filtered': filtered derivative and
integrator clamp of manipulators spec 3.5). The PI-family types ('pi', 'cffpi',
'osffpi') use K_D = 0 whatever ``gains.kd`` says (the thesis law 3.1c has no D term);
'pid' and 'osffpid' use it.

Valve sign (``settings.valve_polarity``, manipulators spec 0.2). Every law is computed
in the opening u, extension-positive: u = u_ff + PID(e). The voltage is V = s_V u with
s_V = +1 for 'positive_extends' (the Ch. 3 proportional valve: positive V extends, so
v_b = +PID(e)) and s_V = -1 for 'negative_extends' (the leg and quadruped wiring:
negative V extends, v_b = -PID(e), V_ff = -sgn(y_d')(|V_f0| + v_l* + v_f*)). Every
voltage field of the command carries the factor s_V, so the parts add up to V.

Feedforward family (``settings.feedforward``) of 'osffpi'/'osffpid': 'proportional'
(:class:`OSFFPI`, :class:`OSFFPID`: the Ch. 3 OSFF with the pump curve) or 'servo'
(:class:`ServoOSFFPI`, :class:`ServoOSFFPID`: the zero-lap servo-valve OSFF of
:mod:`ehas_control.laws.osff_servo`, thesis 4.4, 4.7a-o, 5.7a-c). 'cffpi' has no servo form.

Build with :func:`make_controller`. ``update()`` is called once per tick (period
``dt``); it raises :class:`~ehas_plant.errors.SimulationError` on a NaN/inf input
(before touching any state) or output, never returning a non-finite voltage.
SI units: m, s, V, Pa. No rclpy.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from ehas_plant.physics.jit import scalar_law

from ehas_plant.errors import ConfigError, SimulationError

from .cff import ConventionalFeedforward
from .feedback import make_feedback, validate_gains, validate_period
from .osff import OrderSeparatedFeedforward
from .osff_servo import ServoFeedforward

__all__ = ['VoltageCommand', 'ValveController', 'PI', 'PID', 'CFFPI', 'OSFFPI', 'OSFFPID', 'ServoOSFFPI',
           'ServoOSFFPID', 'CONTROLLER_CLASSES', 'SERVO_CONTROLLER_CLASSES', 'VALVE_POLARITIES',
           'polarity_sign', 'make_controller', 'finish_kernel']

#: ``ControllerSettings.valve_polarity`` -> s_V, V = s_V u (manipulators spec 0.2)
VALVE_POLARITIES = {'positive_extends': 1.0, 'negative_extends': -1.0}

_INPUT_NAMES = ('demand[0] (y_d)', 'demand[1] (y_d\')', 'demand[2] (y_d\'\')', 'demand[3] (y_d\'\'\')')


class VoltageCommand(NamedTuple):
    """One controller tick.

    Attributes
    ----------
    voltage : float
        Valve command V = sat(unsaturated) [V], |V| <= V_max (3.1b,d).
    unsaturated : float
        V_f0 + v_fl + v_fbeta + v_b before saturation [V].
    v_f0, v_fl, v_fbeta : float
        Feedforward parts [V]: OSFF motive (3.9a,b), leakage (3.10a,b) and
        compressibility (3.11a,b) voltages; CFF puts its whole V_f (3.4a) in
        v_f0 and zeros in the others; PI/PID give zeros. Servo OSFF: motive
        V_f0 (4.7a), leakage v_l (5.7b,c or the consistent inverse) and, in
        ``v_fbeta``, the friction-compensating voltage v_f (4.7l-o; the servo
        law has no compressibility term, spec 3.1).
    v_b : float
        Feedback voltage (3.1c, 4.3) [V], s_V PID(e).
    error : float
        e = y_d - y (3.1a) [m].
    p_pump_est, p_cap_est, p_rod_est : float
        Feedforward estimates P_pf, P_cf, P_rf [Pa] (0 for PI/PID; servo: P_p = the
        relief setting and the spec 3.4 P_cf, P_rf).
    """

    voltage: float
    unsaturated: float
    v_f0: float
    v_fl: float
    v_fbeta: float
    v_b: float
    error: float
    p_pump_est: float
    p_cap_est: float
    p_rod_est: float


_new = tuple.__new__


@scalar_law
def finish_kernel(u, vf0, vfl, vfb, vb, negate, vmax):
    """Opening-sense parts -> voltage parts: V = s_V u, then sat(V) = min(max(V, -V_max), V_max) (3.1b,d).

    The one copy of the output stage of every law: :meth:`ValveController._finish` and the compiled
    offline loop (``ehas_bringup.offline.compiled_loop``) call it. ``negate``: s_V = -1.

    Returns
    -------
    tuple of float
        (V, unsaturated s_V u, s_V v_f0, s_V v_fl, s_V v_fbeta, s_V v_b) [V].
    """
    if negate:
        u, vf0, vfl, vfb, vb = -u, -vf0, -vfl, -vfb, -vb
    v = vmax if u > vmax else (-vmax if u < -vmax else u)
    return v, u, vf0, vfl, vfb, vb


#: the classes run it interpreted (a scalar law, ehas_plant.physics.jit); the compiled loop inlines it
_finish_parts = finish_kernel


def _raise_nonfinite(demand, y_measured) -> None:
    for name, x in zip(_INPUT_NAMES, demand):
        if x - x != 0.0:
            raise SimulationError(f'controller input {name} = {x!r} is not finite')
    if y_measured - y_measured != 0.0:
        raise SimulationError(f'controller input y_measured = {y_measured!r} is not finite')
    raise SimulationError(f'controller inputs overflow: demand = {tuple(demand)!r}, y_measured = {y_measured!r}')


def _raise_output(kind: str, u: float, parts) -> None:
    raise SimulationError(f'{kind} controller produced a non-finite voltage {u!r} from {parts!r}; '
                          f'call reset() before continuing')


class ValveController:
    """Base class: the feedback (3.1c), saturation and the common bookkeeping.

    Parameters
    ----------
    settings : ControllerSettings
        Gains, feedback form, valve polarity and, for the feedforward types, sign
        conventions and guards.
    model : HydraulicModel
        The controller's model (``rig.controller_model(actuator, type)``);
        ``model.valve.max_voltage`` is the saturation limit V_max.
    dt : float
        Tick period [s].
    """

    #: controller type name as in ``ControllerSettings.type``
    type: str = ''
    #: whether the law has a derivative term
    derivative: bool = False

    def __init__(self, settings, model, dt: float) -> None:
        if settings.gains is None:
            raise ConfigError("missing parameter 'controller.gains'")
        self._dt = validate_period(dt)
        g = settings.gains
        kp, ki, kd = validate_gains(g.kp, g.ki, g.kd)
        self.feedback = make_feedback(settings, kp, ki, kd if self.derivative else 0.0, self._dt)
        self._fb_step = self.feedback.step
        self.polarity = polarity_sign(settings.valve_polarity)
        self._negate = self.polarity < 0.0
        self.max_voltage = float(model.valve.max_voltage)
        self.settings = settings
        self.model = model

    @property
    def dt(self) -> float:
        """Tick period [s]."""
        return self._dt

    @property
    def gains(self) -> tuple[float, float, float]:
        """(K_P, K_I, K_D) in use."""
        return self.feedback.gains

    def set_gains(self, kp: float, ki: float, kd: float = 0.0) -> None:
        """Replace the gains atomically (ConfigError leaves them unchanged); K_D ignored by PI types."""
        kp, ki, kd = validate_gains(kp, ki, kd)
        self.feedback.set_gains(kp, ki, kd if self.derivative else 0.0)

    def reset(self) -> None:
        """Zero the integrator and the difference memories; feedforward back to its initial state."""
        self.feedback.reset()

    def update(self, demand: tuple[float, float, float, float], y_measured: float) -> VoltageCommand:
        """One tick: demand (y_d, y_d', y_d'', y_d''') [m, m/s, m/s^2, m/s^3] and measured y [m]."""
        raise NotImplementedError

    def _feedforward_at_rest(self) -> float:
        """The law's feedforward opening [V, opening sense] for a demand at rest (y_d' = 0)."""
        return 0.0

    def start_holding(self, voltage: float) -> None:
        """Start (and :meth:`reset` to) the loop holding ``voltage`` [V] at rest with no error.

        The integral a reset starts from is set so that at e = 0 and a demand at rest the command
        is ``voltage``: s_V (u_ff(0) + K_I I_0) = V, so I_0 = (s_V V - u_ff(0)) / K_I (3.1c, spec 0.2). For a rig
        that starts standing under control (``ControllerSettings.integral_start = 'holding'`` [A]).
        """
        ki = self.feedback.gains[1]
        if not ki > 0.0:
            raise ConfigError(f"controller.integral_start = 'holding' needs K_I > 0 ({self.type} has K_I = {ki:g})")
        v = float(voltage)
        if not math.isfinite(v) or abs(v) > self.max_voltage:
            raise ConfigError(f'holding voltage {voltage!r} V is not finite or beyond V_max = {self.max_voltage:g} V')
        start = (self.polarity * v - self._feedforward_at_rest()) / ki
        clamp = getattr(self.feedback, 'integrator_clamp', None)
        if clamp is not None and abs(ki * start) > clamp:
            raise ConfigError(f'holding voltage {v:g} V needs |K_I I| = {abs(ki * start):g} V, beyond the '
                              f'integrator clamp controller.integrator_clamp = {clamp:g} V')
        self.feedback.integral_start = start
        self.reset()

    def _finish(self, u, vf0, vfl, vfb, vb, pp, pc, pr) -> VoltageCommand:
        """Opening-sense parts -> command: V = s_V u, saturated (module docstring)."""
        if u - u != 0.0:
            _raise_output(self.type, u, (vf0, vfl, vfb, vb))
        return _new(VoltageCommand, _finish_parts(u, vf0, vfl, vfb, vb, self._negate, self.max_voltage)
                    + (self.feedback.error, pp, pc, pr))


class PI(ValveController):
    """PI alone: V = sat(K_P e + K_I int e) (3.1a, 3.1c)."""

    type = 'pi'

    def update(self, demand, y_measured):
        """One tick; see :class:`VoltageCommand` for the fields (feedforward parts are 0)."""
        yd, yd1, yd2, yd3 = demand
        s = yd + yd1 + yd2 + yd3 + y_measured
        if s - s != 0.0:
            _raise_nonfinite(demand, y_measured)
        vb = self._fb_step(yd, y_measured)
        return self._finish(vb, 0.0, 0.0, 0.0, vb, 0.0, 0.0, 0.0)


class PID(PI):
    """PID alone: V = sat(K_P e + K_I int e + K_D de/dt) (3.1c with K_D)."""

    type = 'pid'
    derivative = True


class CFFPI(ValveController):
    """CFF + PI: V = sat(V_f + v_b) (3.1b), V_f by :class:`~ehas_control.laws.cff.ConventionalFeedforward`."""

    type = 'cffpi'

    def _feedforward_at_rest(self) -> float:
        raise ConfigError("controller.integral_start = 'holding' is for the servo-valve rigs (pi, pid, servo osffpi/"
                          "osffpid); the Ch. 3 feedforward laws start from 0 V")

    def __init__(self, settings, model, dt):
        super().__init__(settings, model, dt)
        self.feedforward = ConventionalFeedforward(model, settings, self._dt)
        self._ff_step = self.feedforward.step_raw

    def reset(self):
        """Reset the PI and the CFF ("no load" state, 3.5a)."""
        self.feedback.reset()
        self.feedforward.reset()

    def update(self, demand, y_measured):
        """One tick; V_f in ``v_f0``, P_pf/P_cf/P_rf estimates of (3.2r, 3.4b,c)."""
        yd, yd1, yd2, yd3 = demand
        s = yd + yd1 + yd2 + yd3 + y_measured
        if s - s != 0.0:
            _raise_nonfinite(demand, y_measured)
        vf, pp, pc, pr = self._ff_step(yd, yd1, yd2, yd3)
        vb = self._fb_step(yd, y_measured)
        return self._finish(vf + vb, vf, 0.0, 0.0, vb, pp, pc, pr)


class OSFFPI(ValveController):
    """OSFF + PI: V = sat(V_f0 + v_fl + v_fbeta + v_b) (3.1d, 3.6a).

    The feedforward is :class:`~ehas_control.laws.osff.OrderSeparatedFeedforward`.
    """

    type = 'osffpi'
    _feedforward_at_rest = CFFPI._feedforward_at_rest

    def __init__(self, settings, model, dt):
        super().__init__(settings, model, dt)
        self.feedforward = OrderSeparatedFeedforward(model, settings)
        self._ff_step = self.feedforward.step_raw

    def update(self, demand, y_measured):
        """One tick; OSFF parts and P_pf/P_cf/P_rf estimates of (3.7f, 3.9c-f)."""
        yd, yd1, yd2, yd3 = demand
        s = yd + yd1 + yd2 + yd3 + y_measured
        if s - s != 0.0:
            _raise_nonfinite(demand, y_measured)
        vf0, vfl, vfb, pp, pc, pr = self._ff_step(yd, yd1, yd2, yd3)
        vb = self._fb_step(yd, y_measured)
        return self._finish(vf0 + vfl + vfb + vb, vf0, vfl, vfb, vb, pp, pc, pr)


class OSFFPID(OSFFPI):
    """OSFF + PID: as :class:`OSFFPI` with the K_D term in v_b."""

    type = 'osffpid'
    derivative = True


class ServoOSFFPI(ValveController):
    """Servo-valve OSFF + PI: V = sat(s_V (u_f0 + u_l + u_f + PI(e))) (4.3, 4.4, spec 3.4, 3.5).

    The feedforward is :class:`~ehas_control.laws.osff_servo.ServoFeedforward`, driven by
    y_d' only; ``v_fbeta`` carries the friction-compensating voltage.
    """

    type = 'osffpi'

    def __init__(self, settings, model, dt):
        super().__init__(settings, model, dt)
        self.feedforward = ServoFeedforward(model, settings)
        self._ff_step = self.feedforward.step_raw

    def update(self, demand, y_measured):
        """One tick; servo OSFF parts, P_p and the spec 3.4 P_cf, P_rf."""
        yd, yd1, yd2, yd3 = demand
        s = yd + yd1 + yd2 + yd3 + y_measured
        if s - s != 0.0:
            _raise_nonfinite(demand, y_measured)
        u0, ul, uf, pp, pc, pr = self._ff_step(yd1)
        ub = self._fb_step(yd, y_measured)
        return self._finish(u0 + ul + uf + ub, u0, ul, uf, ub, pp, pc, pr)

    def _feedforward_at_rest(self) -> float:
        u0, ul, uf = self._ff_step(0.0)[:3]
        return u0 + ul + uf


class ServoOSFFPID(ServoOSFFPI):
    """Servo-valve OSFF + PID (OSFFPID of thesis 4.3, 4.4): as :class:`ServoOSFFPI` with K_D."""

    type = 'osffpid'
    derivative = True


#: controller type name -> class
CONTROLLER_CLASSES: dict[str, type[ValveController]] = {
    c.type: c for c in (PI, PID, CFFPI, OSFFPI, OSFFPID)}

#: controller type name -> class when ``settings.feedforward == 'servo'`` (PI/PID have no feedforward)
SERVO_CONTROLLER_CLASSES: dict[str, type[ValveController]] = {
    c.type: c for c in (PI, PID, ServoOSFFPI, ServoOSFFPID)}


def polarity_sign(polarity: str) -> float:
    """s_V of ``ControllerSettings.valve_polarity`` (V = s_V u, manipulators spec 0.2)."""
    try:
        return VALVE_POLARITIES[polarity]
    except KeyError:
        raise ConfigError(f'controller.valve_polarity = {polarity!r}; valid choices are '
                          f'{sorted(VALVE_POLARITIES)}') from None


def make_controller(settings, model, dt: float) -> ValveController:
    """Build the controller named by ``settings.type`` (and ``settings.feedforward``).

    ``feedforward = 'proportional'``: :data:`CONTROLLER_CLASSES` (the Ch. 3 laws);
    ``'servo'``: :data:`SERVO_CONTROLLER_CLASSES` ('osffpi'/'osffpid' become
    :class:`ServoOSFFPI`/:class:`ServoOSFFPID`; 'cffpi' is refused).

    Parameters
    ----------
    settings : ControllerSettings
    model : HydraulicModel
        Use ``rig.controller_model(actuator, settings.type)`` (the 'cff' set for
        CFFPI, 'osff' otherwise).
    dt : float
        Tick period [s] (``rig.timing.tick``).

    Raises
    ------
    ConfigError
        Unknown type, bad gains or period, or a model unfit for the type.
    """
    family = settings.feedforward
    if family == 'proportional':
        classes = CONTROLLER_CLASSES
    elif family == 'servo':
        classes = SERVO_CONTROLLER_CLASSES
    else:
        raise ConfigError(f"controller.feedforward = {family!r}; valid choices are ['proportional', 'servo']")
    try:
        cls = classes[settings.type]
    except KeyError:
        raise ConfigError(f'controller.type = {settings.type!r} with feedforward {family!r}; valid choices are '
                          f'{sorted(classes)}') from None
    return cls(settings, model, dt)
