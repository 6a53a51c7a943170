"""Quadruped motion plans and their checks (spec 4.2-4.5; thesis 2.7.1, 2.7.2, 5.2, 5.4.1).

Plans (``QuadrupedPlanSettings.type``), as time functions of the body centre C and the four
feet in {W} (:mod:`ehas_kinematics.quadruped` for the frames), and through the kinematics the
twelve stroke demands with their derivatives:

* ``heave`` (5.6, spec 4.2): after the settling hold, Z_C = z_a - (l_com/2)(1 - cos(2 pi (t - t_s)/T)),
  X_C = 0, the feet on the rest rectangle (5.1), all four grounded.
* ``walk_representative`` (5.1-5.5, 5.8a,b; spec 4.5; 26 s): initialization with the robot
  suspended (each stroke ramps (y)_D = y(0) + m t, m = (y_d - y(0))/T_i, 5.8a,b, to the IK of the
  parallelogram), hold tau_h (lowered by hand), phase 1 body +s_f/2 (5.2a), dwell, phase 2 foot 4
  swings +s_f with lift s_z (5.3b-f, a_f s_f prefactor, spec 7 K4).
* ``static_walk`` (spec 4.4, Fig. 2.15): from the parallelogram, per cycle six phases of one motion
  each: body +s_f/2, foot 4, foot 1, body +s_f/2, foot 2, foot 3 (each foot +s_f); started by the
  initialization and hold of spec 4.5 or from standing (``static_walk_start``).

Phases (:class:`Phase`) label every time: which legs are in stance, the swinging leg, whether
the robot is suspended, and the controller: 'pid' in the initialization ramp and the hold
(spec 4.5: the ramp runs on PID), 'selected' (PID or OSFFPID) after; the transverse valves are
on PID throughout (spec 4.5, not a plan matter). :attr:`QuadrupedPlan.mode_switch_times` lists
the switches. In the initialization and hold the task-space demand is the target pose (zero
derivatives); the strokes follow the ramp.

Checks before start (:meth:`QuadrupedPlan.check`): every tick inside the kinematics (spec 2.6),
every stroke inside [margin, stroke - margin] outside the ramp (``stroke_margin`` [A]; the ramp
starts from measured strokes and is a convex path to a checked target), and in every grounded
phase the ground projection of the centre of mass inside the support polygon by more than
``required_support_margin`` [A] (spec 4.4; in swing phases the support triangle). A failing plan
raises :class:`PlanRefused` (a ConfigError) naming the first failing time and leg.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import choice, param

from .gait import MATH, NUMPY, Move
from ..quadruped import (ACTUATOR_NAMES, LEG_NUMBERS, N_ACTUATORS, QuadrupedGeometry, centre_of_mass, ik,
                         ik_array_unchecked, leg_name)
from ..quadruped import _failure as _ik_failure

__all__ = ['QuadrupedPlanSettings', 'Phase', 'QuadrupedPlan', 'PlanRefused', 'SupportMargin', 'QuadrupedPlanCheck',
           'support_margin', 'quadruped_plan', 'TASK_CHANNELS', 'plan_figures']

#: the task-space channels of :meth:`QuadrupedPlan.sample`: body C and its velocity, then each foot
TASK_CHANNELS = (('body/x', 'body/y', 'body/z', 'body/dx', 'body/dy', 'body/dz')
                 + tuple(f'foot{j}/{a}' for j in LEG_NUMBERS for a in ('x', 'y', 'z')))


@dataclass(frozen=True, kw_only=True)
class QuadrupedPlanSettings:
    """The quadruped's plan (spec 4.2-4.5) and its checks."""

    type: str = choice('heave', choices=('heave', 'walk_representative', 'static_walk'),
                       doc='plan: body heave (5.6), the representative serial-parallel experiment (5.1-5.5) or '
                           'the full static walk (Fig. 2.15)', ref='spec 4.2, 4.4, 4.5')
    heave_length: float = param(0.040, unit='m', doc='l_com, heave peak to peak (the body goes down l_com and back) '
                                '[T]', ref='(5.6), spec 4.2, 7 M4', minimum=0)
    frequency: float = param(0.1, unit='Hz', doc='heave frequency 1/T (thesis 0.1 and 0.2 Hz) [T]',
                             ref='spec 4.2', minimum=0, exclusive_minimum=True)
    cycles: float = param(3.0, unit='1', doc='heave periods run [A] (not stated)', ref='spec 4.2, 7 K5',
                          minimum=0, exclusive_minimum=True)
    stride: float = param(0.160, unit='m', doc='s_f, horizontal stride of a foot (the body moves s_f/2 per body '
                          'phase) [T]', ref='spec 4.5', minimum=0)
    lift: float = param(0.070, unit='m', doc='s_z, vertical lift of a swinging foot [T]', ref='spec 4.5', minimum=0)
    phase_time: float = param(5.0, unit='s', doc='T, duration of one motion phase (T_SW/6 in the static walk) [T]',
                              ref='spec 4.4, 4.5', minimum=0, exclusive_minimum=True)
    swing_blend: float = param(0.25, unit='1', doc='a_f of the swing-foot x profile (2.11c-e) [A] (not given)',
                               ref='spec 4.3, 4.5, 7 K5', minimum=0, maximum=0.5)
    body_blend: float = param(0.5, unit='1', doc='a_f of the body X profile; 0.5 = purely sinusoidal (5.2a) [T]',
                              ref='spec 4.3', minimum=0, maximum=0.5)
    lift_profile: str = choice('sine', choices=('sine', 'triangle'),
                               doc="swing-foot z: 'sine' (2.11h, the one used) or 'triangle' (2.11f,g)",
                               ref='spec 4.3')
    dwell: float = param(1.0, unit='s', doc='dwell between phase 1 and phase 2 of the representative experiment '
                         '[T]', ref='spec 4.5', minimum=0)
    init_time: float = param(10.0, unit='s', doc='T_i = tau_R, initialization ramp with the robot suspended [T]',
                             ref='(5.8a,b), spec 4.5, 7 K5', minimum=0, exclusive_minimum=True)
    hold_time: float = param(5.0, unit='s', doc='tau_h, hold after the ramp (the robot lowered by hand) [T]',
                             ref='spec 4.5', minimum=0)
    init_mode: str = choice('literal', choices=('literal', 'centred'),
                            doc="initialization target: 'literal' feet 2, 3 at +s_f/2 and 1, 4 at 0 relative to "
                                "their anchors (spec 4.5); 'centred' all feet at -+s_f/4 (7 K3)",
                            ref='spec 4.5, 7 K3')
    gait_cycles: int = param(1, unit='1', doc='static-walk cycles (six phases each) [A]', ref='spec 4.4', minimum=1)
    static_walk_start: str = choice('initialization', choices=('initialization', 'standing'),
                                    doc="static walk start: 'initialization' ramp and hold of spec 4.5 (the only "
                                        "documented way into the parallelogram) [A], or 'standing' in it after "
                                        "settle_time", ref='spec 4.4, 4.5')
    static_walk_dwell: float = param(0.0, unit='s', doc='dwell after each static-walk phase (none in Fig. 2.15)',
                                     ref='spec 4.4', minimum=0)
    static_walk_sway: float = param(0.0, unit='m', doc='lateral body shift of the static walk [A] (spec 4.4: no '
                                    'sway): each body phase also moves Y_C to this distance away from the side of '
                                    'the next two swinging feet, widening the support margin', ref='spec 4.4',
                                    minimum=0)
    foothold_registration: str = choice('off', choices=('off', 'touchdown'),
                                        doc="'touchdown': each swing foot's measured foothold (X, Y) replaces the "
                                            "planned one at its touchdown, so the stance legs stop fighting "
                                            "through the ground [A] (the thesis plans open loop: 'off')",
                                        ref='spec 4.4, 4.5; ehas_kinematics.plans.footholds')
    foothold_registration_limit: float = param(0.02, unit='m', doc='largest horizontal offset a registration '
                                               'gives a foothold [A]: a foot further off its plan (a gait that '
                                               'failed) is registered this far towards where it is',
                                               minimum=0)
    settle_time: float = param(10.0, unit='s', doc='hold of the start pose, all feet grounded, before a plan that '
                               'does not start with the initialization [A] (as the leg\'s settle_time)', minimum=0)
    stroke_margin: float = param(0.002, unit='m', doc='every planned stroke at least this far from both ends of '
                                 'its range [A] (end cushions, LVDT noise)', ref='spec 2.6', minimum=0)
    required_support_margin: float = param(0.0, unit='m', doc='the support margin must exceed this in every '
                                           'grounded phase [A]; 0: strictly inside (spec 4.4)', ref='spec 4.4')
    support_margin_kind: str = choice('body_line_x', choices=('body_line_x', 'edge_distance'),
                                      doc="support margin: 'body_line_x' along X on the line through the COM "
                                          "parallel to X (spec 4.4 [D]); 'edge_distance' the signed distance to the "
                                          "nearest polygon edge [A]", ref='spec 4.4')
    support_com: str = choice('estimate', choices=('estimate', 'body_centre'),
                              doc="point projected for the support check: 'estimate' the COM of body and links "
                                  "(spec 1.2) [A]; 'body_centre' C (thesis 2.7.1: the mass at C)",
                              ref='spec 1.2, 4.4, thesis 2.7.1')

    # ---- the timeline (the rig's run length and scored part; equal to QuadrupedPlan.phases, tested)

    @property
    def starts_suspended(self) -> bool:
        """Whether the plan starts with the initialization ramp and hold, the robot suspended (spec 4.5)."""
        return self.type == 'walk_representative' or (self.type == 'static_walk'
                                                       and self.static_walk_start == 'initialization')

    @property
    def score_start(self) -> float:
        """Start of the scored part [s]: after the settling hold, or after the initialization ramp and the
        hold (spec 4.5: the thesis compares the controllers over phases 1 and 2)."""
        return self.init_time + self.hold_time if self.starts_suspended else self.settle_time

    @property
    def duration(self) -> float:
        """Length of the scored part [s]: the heave's cycles / f, the representative experiment's phase 1,
        dwell and phase 2, the static walk's gait_cycles x six phases (each with its dwell)."""
        if self.type == 'heave':
            return self.cycles / self.frequency
        if self.type == 'walk_representative':
            return 2.0 * self.phase_time + self.dwell
        return self.gait_cycles * 6 * (self.phase_time + self.static_walk_dwell)

    @property
    def run_duration(self) -> float:
        """Run length [s]: the lead-in (settling, or initialization and hold) and the scored part."""
        return self.score_start + self.duration


class Phase(NamedTuple):
    """One phase of a plan on [t0, t1).

    ``stance[j - 1]``: foot j grounded; ``swing_leg``: the leg in swing (0: none); ``controller``:
    'pid' (forced: the initialization ramp and the hold, spec 4.5) or 'selected'.
    """

    name: str
    t0: float
    t1: float
    stance: tuple[bool, bool, bool, bool]
    swing_leg: int
    suspended: bool
    ramp: bool
    controller: str


class PlanRefused(ConfigError):
    """A plan that fails its check: ``time`` [s], ``leg`` (1..4, 0 if none), ``actuator`` ('' if none)."""

    def __init__(self, message: str, time: float, leg: int = 0, actuator: str = '') -> None:
        super().__init__(message)
        self.time = time
        self.leg = leg
        self.actuator = actuator


class SupportMargin(NamedTuple):
    """Support margin over time [m] (NaN where the robot is suspended); its minimum, time and swinging leg."""

    t: np.ndarray
    margin: np.ndarray
    kind: str
    minimum: float
    t_min: float
    swing_leg_at_min: int


class QuadrupedPlanCheck(NamedTuple):
    """A checked plan: ticks, stroke demands (n, 12, 4), per actuator the smallest distance to a range end
    outside the ramp [m] and its time, and the support margin."""

    t: np.ndarray
    strokes: np.ndarray
    stroke_margin: np.ndarray
    stroke_margin_time: np.ndarray
    support: SupportMargin


_ALL = (True, True, True, True)
_NONE = (False, False, False, False)


def _stance_without(j: int) -> tuple[bool, bool, bool, bool]:
    return tuple(k != j for k in LEG_NUMBERS)


class QuadrupedPlan:
    """A plan of :class:`QuadrupedPlanSettings` on a :class:`QuadrupedGeometry`.

    Parameters
    ----------
    start_strokes : sequence of 12 floats, optional
        The measured strokes y_ij(0) the initialization ramp starts from (5.8a) [m], order
        ACTUATOR_NAMES; default the rest rectangle's strokes (5.1) [A].
    """

    task_channels = TASK_CHANNELS

    def __init__(self, settings: QuadrupedPlanSettings, geometry: QuadrupedGeometry, start_strokes=None) -> None:
        self.settings = s = settings
        self.geometry = geo = geometry
        self.moves: list[Move] = []
        self.phases: list[Phase] = []
        self._body0 = list(geo.rest_body())
        self._feet0 = [list(f) for f in geo.rest_feet()]
        self._ramp: tuple[float, float] | None = None
        lift = 'lift_sine' if s.lift_profile == 'sine' else 'lift_triangle'
        if s.type == 'heave':
            t = self._add('settle', 0.0, s.settle_time, _ALL)
            period = 1.0 / s.frequency
            self.moves.append(Move(('body', 2), 'heave', t, period, s.heave_length, cycles=s.cycles))
            self._add('heave', t, t + period * s.cycles, _ALL)
        elif s.type in ('walk_representative', 'static_walk'):
            self._parallelogram()
            if s.type == 'walk_representative' or s.static_walk_start == 'initialization':
                t = self._add('initialization', 0.0, s.init_time, _NONE, suspended=True, ramp=True, controller='pid')
                t = self._add('hold', t, t + s.hold_time, _NONE, suspended=True, controller='pid')
                self._ramp = (0.0, s.init_time)
            else:
                t = self._add('settle', 0.0, s.settle_time, _ALL)
            if s.type == 'walk_representative':
                t = self._body_phase(t)
                t = self._add('dwell', t, t + s.dwell, _ALL)
                self._swing_phase(t, 4, lift)
            else:
                sway_y = 0.0
                for _ in range(s.gait_cycles):
                    for n, j in enumerate((0, 4, 1, 0, 2, 3)):            # spec 4.4: body, 4, 1, body, 2, 3
                        if j == 0:
                            # [A] static_walk_sway: away from the side of the next swinging feet (4, 1 / 2, 3)
                            side = math.copysign(1.0, self._feet0[(4 if n == 0 else 2) - 1][1])
                            t = self._body_phase(t, -side * s.static_walk_sway - sway_y)
                            sway_y = -side * s.static_walk_sway
                        else:
                            t = self._swing_phase(t, j, lift)
                        if s.static_walk_dwell > 0.0:
                            t = self._add('dwell', t, t + s.static_walk_dwell, _ALL)
        else:
            raise ConfigError(f"quadruped plan type = {s.type!r}; valid choices are "
                              f"['heave', 'walk_representative', 'static_walk']")
        self.duration = self.phases[-1].t1
        self._t0s = [p.t0 for p in self.phases]
        self.mode_switch_times = tuple(b.t0 for a, b in zip(self.phases, self.phases[1:])
                                       if a.controller != b.controller)
        #: each move with its held start and end values (the scalar path evaluates only the running ones)
        self._held = [(mv, mv.evaluate(MATH, mv.t0 - 1.0)[0], mv.evaluate(MATH, mv.t1 + 1.0)[0]) for mv in self.moves]
        self._target = self._start_pose_strokes()
        self._start = self._validated_start(start_strokes)

    # ---------------------------------------------------------------- construction

    def _add(self, name, t0, t1, stance, swing_leg=0, suspended=False, ramp=False, controller='selected') -> float:
        if t1 > t0:
            self.phases.append(Phase(name, float(t0), float(t1), tuple(stance), swing_leg, suspended, ramp,
                                     controller))
        return t1

    def _parallelogram(self) -> None:
        """Start pose of the walks: feet 2, 3 s_f/2 ahead of 4, 1 (spec 4.4, 4.5; 'centred', 7 K3)."""
        sf = self.settings.stride
        shift = {1: 0.0, 4: 0.0, 2: 0.5 * sf, 3: 0.5 * sf} if self.settings.init_mode == 'literal' else \
            {1: -0.25 * sf, 4: -0.25 * sf, 2: 0.25 * sf, 3: 0.25 * sf}
        for j in LEG_NUMBERS:
            self._feet0[j - 1][0] += shift[j]

    def _body_phase(self, t: float, sway: float = 0.0) -> float:
        """Body +s_f/2 in X (spec 4.4), and ``sway`` in Y [A] with the same profile."""
        s = self.settings
        self.moves.append(Move(('body', 0), 'sine_line_sine', t, s.phase_time, 0.5 * s.stride, a_f=s.body_blend))
        if sway != 0.0:
            self.moves.append(Move(('body', 1), 'sine_line_sine', t, s.phase_time, sway, a_f=s.body_blend))
        return self._add('body', t, t + s.phase_time, _ALL)

    def _swing_phase(self, t: float, j: int, lift: str) -> float:
        s = self.settings
        self.moves.append(Move(('foot', j, 0), 'sine_line_sine', t, s.phase_time, s.stride, a_f=s.swing_blend))
        self.moves.append(Move(('foot', j, 2), lift, t, s.phase_time, s.lift))
        return self._add(f'swing_{j}', t, t + s.phase_time, _stance_without(j), swing_leg=j)

    def _start_pose_strokes(self) -> tuple[float, ...]:
        body, feet = self._static_pose()
        try:
            return tuple(r[0] for r in ik(self.geometry, body, feet).strokes())
        except SimulationError as err:
            raise PlanRefused(f'quadruped plan start pose at t = 0.000 s: {err}', 0.0) from None

    def _static_pose(self):
        z = (0.0, 0.0, 0.0)
        return ((tuple(self._body0), z, z, z), tuple((tuple(f), z, z, z) for f in self._feet0))

    def _validated_start(self, start_strokes) -> tuple[float, ...]:
        if start_strokes is None:
            return self.geometry.rest_strokes()
        y0 = tuple(float(v) for v in start_strokes)
        if len(y0) != N_ACTUATORS:
            raise ConfigError(f'start_strokes: {N_ACTUATORS} values expected (order {ACTUATOR_NAMES}), got {len(y0)}')
        for name, y in zip(ACTUATOR_NAMES, y0):
            stroke = self.geometry.transverse.stroke if name.startswith('transverse') else self.geometry.leg.stroke
            if not (math.isfinite(y) and 0.0 <= y <= stroke):
                raise ConfigError(f'start_strokes: {name} = {y!r} m outside 0..{stroke:g} m')
        return y0

    def with_start_strokes(self, start_strokes) -> 'QuadrupedPlan':
        """The same plan with the initialization ramp starting from measured strokes (5.8a)."""
        return QuadrupedPlan(self.settings, self.geometry, start_strokes)

    # ---------------------------------------------------------------- time functions

    def phase_at(self, t: float) -> Phase:
        """The phase at t [s] (phases are [t0, t1); before 0 the first, after the end the last)."""
        i = bisect.bisect_right(self._t0s, t) - 1
        return self.phases[min(max(i, 0), len(self.phases) - 1)]

    def phase_index_array(self, t) -> np.ndarray:
        """Index into :attr:`phases` of each time (vectorised :meth:`phase_at`)."""
        i = np.searchsorted(np.asarray(self._t0s), np.asarray(t, dtype=float), side='right') - 1
        return np.clip(i, 0, len(self.phases) - 1)

    def stance_array(self, t) -> np.ndarray:
        """(n, 4) bool: feet grounded at each time."""
        st = np.array([p.stance for p in self.phases], dtype=bool)
        return st[self.phase_index_array(t)]

    def demand(self, t: float, foot_offsets=None):
        """Body and feet demand at t (plain ``math``): (body[n] = (X, Y, Z)^(n), feet[j-1][n] = (X, Y, Z)^(n)),
        n = 0..3 [m, m/s^n]. Before 0 and after the end the start / end pose is held. ``foot_offsets`` (4, 3)
        [m]: added to each foot's position (the registered footholds, :mod:`ehas_kinematics.plans.footholds`)."""
        if t - t != 0.0:
            raise SimulationError(f'quadruped plan time t = {t!r} s is not finite')
        body = [list(self._body0), [0.0] * 3, [0.0] * 3, [0.0] * 3]
        feet = [[list(f), [0.0] * 3, [0.0] * 3, [0.0] * 3] for f in self._feet0]
        for mv, start, end in self._held:
            dest = body if mv.target[0] == 'body' else feet[mv.target[1] - 1]
            k = mv.target[-1]
            if t < mv.t0:                                  # not started: its start value (held, no derivative)
                dest[0][k] += start
            elif t > mv.t1:                                # done: its end value
                dest[0][k] += end
            else:
                out = mv.evaluate(MATH, t)
                for n in range(4):
                    dest[n][k] += out[n]
        if foot_offsets is not None:
            for f, off in zip(feet, foot_offsets):
                f[0] = [v + float(o) for v, o in zip(f[0], off)]
        return (tuple(tuple(r) for r in body), tuple(tuple(tuple(r) for r in f) for f in feet))

    def demand_array(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`demand`: body (n, 4, 3), feet (n, 4, 4, 3) [sample, (leg,) order, axis]."""
        tt = np.asarray(t, dtype=float).ravel()
        if not np.all(np.isfinite(tt)):
            raise SimulationError('quadruped plan times must be finite')
        body = np.zeros((tt.size, 4, 3))
        feet = np.zeros((tt.size, 4, 4, 3))
        body[:, 0] = self._body0
        feet[:, :, 0] = self._feet0
        for mv in self.moves:
            out = np.stack(np.broadcast_arrays(*mv.evaluate(NUMPY, tt)), axis=-1)      # (n, 4)
            if mv.target[0] == 'body':
                body[:, :, mv.target[1]] += out
            else:
                feet[:, mv.target[1] - 1, :, mv.target[2]] += out
        return body, feet

    def _ramp_strokes(self, t: float):
        """(5.8a,b): y(0) + m t during the ramp, the target after (derivatives: m, 0, 0)."""
        t0, t1 = self._ramp
        tau = min(max(t - t0, 0.0), t1 - t0)
        inside = t0 <= t <= t1
        return tuple((y0 + (yd - y0) * tau / (t1 - t0), ((yd - y0) / (t1 - t0)) if inside else 0.0, 0.0, 0.0)
                     for y0, yd in zip(self._start, self._target))

    def stroke_demand(self, t: float) -> tuple[tuple[float, float, float, float], ...]:
        """The twelve (y, y', y'', y''') at t (order ACTUATOR_NAMES), one scalar IK per tick; the ramp in the
        initialization and the frozen target in the hold.

        Raises
        ------
        SimulationError
            If the demand is infeasible (cannot happen for a plan that passed :meth:`check`).
        """
        if self._ramp is not None and t < self._stroke_space_end:
            return self._ramp_strokes(t)
        return ik(self.geometry, *self.demand(t)).strokes()

    @property
    def _stroke_space_end(self) -> float:
        """End of the initialization and hold (the stroke-space part), or 0."""
        return max((p.t1 for p in self.phases if p.suspended), default=0.0)

    def stroke_demand_array(self, t) -> np.ndarray:
        """Vectorised :meth:`stroke_demand`: (n, 12, 4).

        Raises
        ------
        ConfigError
            At the first infeasible time, naming it and the leg.
        """
        tt = np.asarray(t, dtype=float).ravel()
        q, ok = ik_array_unchecked(self.geometry, *self.demand_array(tt))
        out = q.strokes()
        if self._ramp is not None:
            stroke_space = tt < self._stroke_space_end
            ok = ok | stroke_space[:, None]
            for i in np.flatnonzero(stroke_space):
                out[i] = self._ramp_strokes(float(tt[i]))
        if not np.all(ok):
            i = int(np.argmax((~ok).any(axis=1)))
            j = int(np.argmax(~ok[i])) + 1
            raise PlanRefused(f'quadruped demand at t = {tt[i]:.3f} s, {leg_name(j)}: '
                              f'{_ik_failure(self.geometry, q, i, j)}',
                              float(tt[i]), j)
        return out

    def sample(self, t: float, foot_offsets=None) -> tuple[list[float], list[float]]:
        """The motion-plan protocol of :mod:`ehas_kinematics.plans.motion`: (flat (y, y', y'', y''') of the twelve
        actuators in ACTUATOR_NAMES order, task demand in TASK_CHANNELS order [SI]). ``foot_offsets`` (4, 3) [m]:
        added to each foot's position (:meth:`demand`)."""
        body, feet = self.demand(t, foot_offsets)
        if self._ramp is not None and t < self._stroke_space_end:
            strokes = self._ramp_strokes(t)
        else:
            strokes = ik(self.geometry, body, feet).strokes()
        flat = [v for r in strokes for v in r]
        return flat, [*body[0], *body[1], *(v for f in feet for v in f[0])]

    def ticks(self, dt: float) -> np.ndarray:
        """t_k = k dt over [0, duration], the end included."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f'plan check tick dt = {dt!r} s must be finite and > 0')
        n = math.ceil(self.duration / dt - 1e-9)
        return np.minimum(dt * np.arange(n + 1), self.duration)

    def check(self, dt: float) -> QuadrupedPlanCheck:
        """Check every tick (module doc) and return the figures; raises :class:`PlanRefused` at the first
        failing time, naming the leg (and actuator)."""
        t = self.ticks(dt)
        strokes = self.stroke_demand_array(t)
        s = self.settings
        failures: list[PlanRefused] = []
        planned = t >= self._stroke_space_end if self._ramp is not None else np.ones(t.size, dtype=bool)
        margins = np.full(N_ACTUATORS, np.inf)
        when = np.full(N_ACTUATORS, np.nan)
        for a, name in enumerate(ACTUATOR_NAMES):
            stroke = self.geometry.transverse.stroke if name.startswith('transverse') else self.geometry.leg.stroke
            y = strokes[:, a, 0]
            dist = np.where(planned, np.minimum(y, stroke - y), np.inf)
            k = int(np.argmin(dist))
            margins[a], when[a] = dist[k], t[k]
            bad = dist < s.stroke_margin
            if bad.any():
                i = int(np.argmax(bad))
                failures.append(PlanRefused(
                    f'quadruped plan at t = {t[i]:.3f} s, {leg_name(a // 3 + 1)}: {name} stroke {y[i] * 1e3:.2f} mm '
                    f'within the stroke margin {s.stroke_margin * 1e3:g} mm of its range 0..{stroke * 1e3:g} mm',
                    float(t[i]), a // 3 + 1, name))
        sup = support_margin(self, t)
        bad = ~np.isnan(sup.margin) & ~(sup.margin > s.required_support_margin)
        if bad.any():
            i = int(np.argmax(bad))
            ph = self.phases[int(self.phase_index_array(t[i]))]
            legs = ', '.join(str(j) for j in LEG_NUMBERS if ph.stance[j - 1])
            who = f'{leg_name(ph.swing_leg)} in swing' if ph.swing_leg else 'all feet grounded'
            failures.append(PlanRefused(
                f'quadruped plan at t = {t[i]:.3f} s ({who}): support margin ({sup.kind}) {sup.margin[i] * 1e3:.2f} mm '
                f'not above the required {s.required_support_margin * 1e3:g} mm: the centre of mass ({s.support_com}) '
                f'projection is not inside the support polygon of legs {legs}', float(t[i]), ph.swing_leg))
        if failures:
            raise min(failures, key=lambda e: (e.time, e.leg))
        return QuadrupedPlanCheck(t, strokes, margins, when, sup)


# ---------------------------------------------------------------- support polygon


def _polygon_margin(points: np.ndarray, c: np.ndarray, kind: str) -> np.ndarray:
    """Margin of points c (n, 2) in the convex polygon of points (n, k, 2) (k = 3, 4), positive inside.

    'edge_distance': min over the edges of the signed distance to the edge's line;
    'body_line_x': min(c_x - x_left, x_right - c_x) of the polygon's chord on the line y = c_y
    (the edge distance, negative, where the line misses the polygon).
    """
    centre = points.mean(axis=1, keepdims=True)
    order = np.argsort(np.arctan2(points[..., 1] - centre[..., 1], points[..., 0] - centre[..., 0]), axis=1)
    p = np.take_along_axis(points, order[..., None], axis=1)              # counter-clockwise
    q = np.roll(p, -1, axis=1)
    e = q - p
    rel = c[:, None, :] - p
    dist = (e[..., 0] * rel[..., 1] - e[..., 1] * rel[..., 0]) / np.hypot(e[..., 0], e[..., 1])
    edge = dist.min(axis=1)
    if kind == 'edge_distance':
        return edge
    y = c[:, 1:2]
    lo, hi = np.minimum(p[..., 1], q[..., 1]), np.maximum(p[..., 1], q[..., 1])
    crosses = (lo <= y) & (y <= hi) & (hi > lo)
    with np.errstate(invalid='ignore', divide='ignore'):
        x = p[..., 0] + (y - p[..., 1]) * e[..., 0] / e[..., 1]
    left = np.where(crosses, x, np.inf).min(axis=1)
    right = np.where(crosses, x, -np.inf).max(axis=1)
    chord = np.minimum(c[:, 0] - left, right - c[:, 0])
    return np.where(np.isfinite(left) & np.isfinite(right), chord, np.minimum(edge, 0.0))


def support_margin(plan: QuadrupedPlan, t, *, kind: str | None = None, com: str | None = None) -> SupportMargin:
    """Support margin over time [m] (spec 4.4): the ground projection of the COM (``com``: 'estimate' or
    'body_centre', default the settings') in the polygon of the grounded feet; NaN while suspended.

    ``kind`` 'body_line_x' or 'edge_distance' (default the settings'). The minimum is over the
    grounded times (in swing phases the support triangle).
    """
    s = plan.settings
    kind = kind or s.support_margin_kind
    com = com or s.support_com
    if kind not in ('body_line_x', 'edge_distance') or com not in ('estimate', 'body_centre'):
        raise ConfigError(f'support margin kind = {kind!r} / com = {com!r}: valid are body_line_x, edge_distance / '
                          f'estimate, body_centre')
    tt = np.asarray(t, dtype=float).ravel()
    body, feet = plan.demand_array(tt)
    if com == 'estimate':
        q, _ = ik_array_unchecked(plan.geometry, body, feet)
        point = centre_of_mass(plan.geometry, q.strokes()[:, :, 0], body=body[:, 0])
    else:
        point = body[:, 0]
    margin = np.full(tt.size, np.nan)
    idx = plan.phase_index_array(tt)
    for i, ph in enumerate(plan.phases):
        sel = (idx == i) & (not ph.suspended)
        legs = [j - 1 for j in LEG_NUMBERS if ph.stance[j - 1]]
        if not sel.any() or len(legs) < 3:
            continue
        margin[sel] = _polygon_margin(feet[sel][:, legs, 0, :2], point[sel, :2], kind)
    if np.all(np.isnan(margin)):
        return SupportMargin(tt, margin, kind, math.nan, math.nan, 0)
    k = int(np.nanargmin(margin))
    return SupportMargin(tt, margin, kind, float(margin[k]), float(tt[k]), plan.phases[int(idx[k])].swing_leg)


def quadruped_plan(settings: QuadrupedPlanSettings, geometry: QuadrupedGeometry, start_strokes=None) -> QuadrupedPlan:
    """Build the plan of ``settings`` (spec 4.2-4.5)."""
    return QuadrupedPlan(settings, geometry, start_strokes)


def plan_figures(dt: float = 1e-3) -> list[dict]:
    """The plan-check figures of docs/quadruped.md for the default geometry: per plan the minimum support
    margin (both kinds, both COM points) and the smallest stroke margin (``python -m
    ehas_kinematics.plans.body``)."""
    geo = QuadrupedGeometry()
    rows = []
    for name, kw in (('heave 0.1 Hz', dict(type='heave', frequency=0.1)),
                     ('heave 0.2 Hz', dict(type='heave', frequency=0.2)),
                     ('walk_representative', dict(type='walk_representative')),
                     ('static_walk', dict(type='static_walk'))):
        plan = quadruped_plan(QuadrupedPlanSettings(**kw), geo)
        c = plan.check(dt)
        row = {'plan': name, 'duration_s': plan.duration}
        for kind in ('body_line_x', 'edge_distance'):
            for com in ('estimate', 'body_centre'):
                m = support_margin(plan, c.t, kind=kind, com=com)
                swing = ~np.isnan(m.margin) & (plan.stance_array(c.t).sum(axis=1) == 3)
                row[f'support_min_{kind}_{com}_mm'] = m.minimum * 1e3
                row[f'support_min_swing_{kind}_{com}_mm'] = (float(np.min(m.margin[swing])) * 1e3
                                                             if swing.any() else math.nan)
                row[f't_min_{kind}_{com}_s'] = m.t_min
        a = int(np.argmin(c.stroke_margin))
        row['stroke_margin_min_mm'] = float(c.stroke_margin[a]) * 1e3
        row['stroke_margin_min_actuator'] = ACTUATOR_NAMES[a]
        row['stroke_margin_min_t_s'] = float(c.stroke_margin_time[a])
        y = c.strokes[:, :, 0] * 1e3
        row['stroke_range_mm'] = {n: (round(float(y[:, i].min()), 2), round(float(y[:, i].max()), 2))
                                  for i, n in enumerate(ACTUATOR_NAMES)}
        rows.append(row)
    return rows


if __name__ == '__main__':
    import json
    print(json.dumps(plan_figures(), indent=1))
