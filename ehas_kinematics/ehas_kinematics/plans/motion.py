"""The motion plan of any rig: per-actuator stroke demands and the task-space demand (no rclpy).

:func:`make_motion_plan` builds, from one rig description, what the ``motion_planner`` node
publishes and what the offline simulator feeds its controllers, so both run the same
arithmetic:

* the bench (no ``plan`` section): each actuator follows the sinusoid of section ``demand``
  (3.12a); there is no task space;
* the serial leg (``plan`` section, mechanism ``leg_links``): the foot plan of spec 4.1
  (4.9a/b) through the analytic IK (spec 2.1, thesis 4.1a-j) gives both strokes with
  y, y', y'', y''' (exact chain rule); the task space is the foot (x, z) in the leg frame;
* the quadruped (``plan`` section, mechanism ``quadruped_body``): the body and foot plans of spec
  4.2-4.5 (:mod:`ehas_kinematics.plans.body`) through the body-to-leg chain (spec 2.5) give the twelve
  strokes; the task space is the body centre, the feet in {W} and relative to their anchors, and the
  centre of mass (:class:`QuadrupedMotion`). Its phases carry the controller labels
  (:func:`controller_phases`, for :mod:`ehas_control.laws.phased`).

:func:`make_task_kinematics` is the other direction, for the ``forward_kinematics`` node and
the analysis: measured strokes to the measured foot (spec 2.2, thesis 4.8a-f); on the quadruped
the feet relative to their anchors, the body centre and the centre of mass (spec 1.2, 2.5).
"""
from __future__ import annotations

from typing import Protocol

import numpy as np
from ehas_plant.errors import ConfigError

from .demand import SinusoidDemand

__all__ = ['MotionPlan', 'BenchMotion', 'LegMotion', 'QuadrupedMotion', 'make_motion_plan', 'controller_phases',
           'foothold_registration', 'TaskKinematics', 'LegTaskKinematics', 'QuadrupedTaskKinematics',
           'make_task_kinematics',
           'TASK_DEMAND_FIELDS', 'QUADRUPED_TASK_EXTRA', 'QUADRUPED_TASK_MEASURED']

#: channels of the task-space demand on the leg (``/ehas/task/demand``): foot position and velocity
TASK_DEMAND_FIELDS = ('foot/x', 'foot/z', 'foot/dx', 'foot/dz')


#: the quadruped's task demand after the plan's TASK_CHANNELS (body, body velocity, feet in {W}): each foot
#: relative to its anchor (2.12a-c) and the centre of mass (spec 1.2) of the demanded strokes, in {W}
QUADRUPED_TASK_EXTRA = (tuple(f'foot{j}/{a}' for j in (1, 2, 3, 4) for a in ('rx', 'ry', 'rz'))
                        + ('com/x', 'com/y', 'com/z'))
#: the quadruped's measured task space (``forward_kinematics``): the body centre estimated from the
#: grounded feet, the centre of mass, each foot relative to its anchor [m]
QUADRUPED_TASK_MEASURED = (('body/x', 'body/y', 'body/z', 'com/x', 'com/y', 'com/z')
                           + tuple(f'foot{j}/{a}' for j in (1, 2, 3, 4) for a in ('rx', 'ry', 'rz')))


class MotionPlan(Protocol):
    """What a rig's planner produces at t: the actuators' demands and the task-space demand."""

    task_channels: tuple[str, ...]
    duration: float

    def sample(self, t: float) -> tuple[list[float], list[float]]:
        """(demand of every actuator, flat (y, y', y'', y''') per actuator [m...], task demand [SI])."""


class BenchMotion:
    """The bench: one sinusoid (3.12a) per actuator, no task space."""

    task_channels: tuple[str, ...] = ()

    def __init__(self, rig) -> None:
        self.demands = [SinusoidDemand.from_settings(rig.demand) for _ in rig.actuators]
        self.duration = rig.demand.duration

    def sample(self, t: float) -> tuple[list[float], list[float]]:
        out: list[float] = []
        for d in self.demands:
            out.extend(d.sample(t))
        return out, []


class LegMotion:
    """The serial leg: the foot plan (4.9a/b) and, through the IK (4.1a-j), both stroke demands."""

    task_channels = TASK_DEMAND_FIELDS

    def __init__(self, rig) -> None:
        from ..leg import ik
        from .foot import foot_plan
        self.geometry = rig.mechanism.geometry
        self.plan = foot_plan(rig.plan, self.geometry)
        self.settle = rig.plan.settle_time        # [A] the rest pose held first (plans.FootPlanSettings)
        self.duration = self.settle + self.plan.duration
        self._ik = ik
        names = [a.name for a in rig.actuators]
        if names != ['lower', 'upper']:
            raise ConfigError(f"a leg_links rig's actuators are ['lower', 'upper'] in that order, got {names}")

    def check(self, dt: float) -> None:
        """Every tick of the plan inside the reach, the branch and the strokes (ConfigError naming the first)."""
        self.plan.check(self.geometry, dt)

    def sample(self, t: float) -> tuple[list[float], list[float]]:
        f = self.plan.sample(t - self.settle)   # before its start a plan holds its start point at rest
        r = self._ik(self.geometry, *f)
        return ([r.y_l, r.dy_l, r.ddy_l, r.dddy_l, r.y_u, r.dy_u, r.ddy_u, r.dddy_u],
                [f[0], f[1], f[2], f[3]])


class QuadrupedMotion:
    """The quadruped (spec 4.2-4.5): :func:`ehas_kinematics.plans.body.quadruped_plan` of section ``plan``
    on the mechanism's geometry; the twelve stroke demands in the rig's actuator order (leg-major,
    ACTUATOR_NAMES) and the task demand: the plan's TASK_CHANNELS, then :data:`QUADRUPED_TASK_EXTRA`.

    The initialization ramp (5.8a) starts from the rest rectangle's strokes, where the plant starts
    too ([A] body_plans; a graph started from other strokes rebuilds the plan ``with_start_strokes``).
    """

    def __init__(self, rig) -> None:
        from .body import TASK_CHANNELS, quadruped_plan
        from ..quadruped import ACTUATOR_NAMES
        from ..quadruped_task import pack_task, task_point
        names = tuple(a.name for a in rig.actuators)
        if names != ACTUATOR_NAMES:
            raise ConfigError(f"a quadruped_body rig's actuators are {list(ACTUATOR_NAMES)} in that order, "
                              f"got {list(names)}")
        self.geometry = geo = rig.mechanism.geometry
        self.plan = quadruped_plan(rig.plan, geo)
        self.duration = self.plan.duration
        self.phases = self.plan.phases
        self.task_channels = TASK_CHANNELS + QUADRUPED_TASK_EXTRA
        self._pack = pack_task(geo)
        self._task_point = task_point
        self._off = [geo.anchor_offset(j) for j in (1, 2, 3, 4)]
        self._y = np.empty(12)
        self._r = np.empty((4, 3))
        self._c = np.empty(3)
        _warm_task_point(self)
        self.checked = None
        self._times: np.ndarray | None = None    # the checked ticks, and their demands (check)
        self._flat = self._task = np.empty((0, 0))
        self._dt = 0.0
        from .footholds import FootholdRegistration
        #: the registered footholds (plan.foothold_registration); :meth:`observe` feeds it
        self.registration = FootholdRegistration(self.plan, rig.timing.tick, self._pack, task_point)

    def check(self, dt: float):
        """The plan checks of spec 2.6, 4.4 at every tick (body_plans.QuadrupedPlan.check): a failing plan is
        refused (PlanRefused, a ConfigError naming the time and the leg) before anything starts.

        The check computes the twelve stroke demands of every tick (one vectorised IK); they are kept, with the
        body and feet demands of the same ticks, as the table :meth:`sample` reads at those ticks: a scalar IK
        a tick cost the planner ~0.2 ms of every 1 ms period in the quadruped's container (docs/timing.md)."""
        self.checked = c = self.plan.check(dt)
        body, feet = self.plan.demand_array(c.t)
        n = c.t.size
        self._flat = c.strokes.reshape(n, -1)          # per actuator its 4 derivatives, as plan.sample's
        self._task = np.concatenate([body[:, 0], body[:, 1], feet[:, :, 0].reshape(n, -1)], axis=1)
        self._times, self._dt = c.t, dt
        return c

    def observe(self, k: int, positions) -> bool:
        """The measured strokes of tick k, after the demand of tick k (the foothold registration,
        :mod:`ehas_kinematics.plans.footholds`); True when a foothold moved."""
        return self.registration.observe(k, positions)

    def sample(self, t: float) -> tuple[list[float], list[float]]:
        times = self._times
        k = int(t / self._dt + 0.5) if times is not None else -1
        if self.registration.offsets.any():
            flat, task = self.plan.sample(t, self.registration.offsets)
        elif times is not None and 0 <= k < times.size and times[k] == t:
            # a checked tick (t_k = k dt, as the node and the simulator compute it): the check's demands
            flat, task = self._flat[k].tolist(), self._task[k].tolist()
        else:
            flat, task = self.plan.sample(t)
        y = self._y
        y[:] = flat[0::4]
        self._task_point(self._pack, y, self._r, self._c)
        bx, by, bz = task[0], task[1], task[2]
        extra = []
        for j in range(4):                       # F_j - a_j, a_j = C + (a_j - C)   (2.12a-c, 5.5)
            ox, oy, oz = self._off[j]
            f = task[6 + 3 * j:9 + 3 * j]
            extra += [f[0] - bx - ox, f[1] - by - oy, f[2] - bz - oz]
        c = self._c
        return flat, task + extra + [bx + float(c[0]), by + float(c[1]), bz + float(c[2])]


def _warm_task_point(owner) -> None:
    """Compile (or load from numba's cache) the per-tick kernel :func:`~ehas_kinematics.quadruped_task.task_point`
    at construction, on the plan's strokes at t = 0, not at a node's first tick: with a cold cache (any source
    edit) that first call took ~1 s, and a realtime run's first command came 0.85 s late with one 848 ms gap."""
    owner._y[:] = [r[0] for r in owner.plan.stroke_demand(0.0)]
    owner._task_point(owner._pack, owner._y, owner._r, owner._c)


def foothold_registration(motion):
    """The motion's foothold registration when it registers any foothold (the quadruped with
    ``plan.foothold_registration: touchdown``, :mod:`ehas_kinematics.plans.footholds`), else None."""
    registration = getattr(motion, 'registration', None)
    return registration if registration is not None and registration.active else None


def controller_phases(rig) -> list[tuple[float, str]]:
    """The plan's controller labels as (t0 [s], 'pid' | 'selected') in time order (body_plans.Phase);
    [(0, 'selected')] for a rig whose plan has no phases. For :func:`ehas_control.laws.phased.make_valve_controller`."""
    if rig.mechanism_type != 'quadruped_body' or rig.plan is None:
        return [(0.0, 'selected')]
    from .body import quadruped_plan
    return [(p.t0, p.controller) for p in quadruped_plan(rig.plan, rig.mechanism.geometry).phases]


def make_motion_plan(rig, *, check: bool = True) -> MotionPlan:
    """The rig's motion plan; a task-space plan is checked at every tick first (``check``), so a demand
    outside the reach, branch or stroke is refused before anything starts (spec 2.6)."""
    if rig.plan is None:
        return BenchMotion(rig)
    if rig.mechanism_type == 'leg_links':
        motion = LegMotion(rig)
        if check:
            motion.check(rig.timing.tick)
        return motion
    if rig.mechanism_type == 'quadruped_body':
        motion = QuadrupedMotion(rig)
        if check:
            motion.check(rig.timing.tick)
        return motion
    raise ConfigError(f'no motion plan for mechanism {rig.mechanism_type!r}')


class TaskKinematics(Protocol):
    """Measured actuator positions -> the measured task-space point."""

    channels: tuple[str, ...]

    def forward(self, positions, k: int = 0) -> list[float]:
        """Task-space values [SI] of the measured positions (one per actuator) of tick ``k``."""


class LegTaskKinematics:
    """The leg's forward kinematics (spec 2.2, thesis 4.8a-f): strokes -> foot (x, z) in the leg frame."""

    channels = ('foot/x', 'foot/z')

    def __init__(self, rig) -> None:
        from ..leg import fk
        self.geometry = rig.mechanism.geometry
        self._fk = fk

    def forward(self, positions, k: int = 0) -> list[float]:
        r = self._fk(self.geometry, float(positions[0]), float(positions[1]))
        return [float(r.x_f), float(r.z_f)]


class QuadrupedTaskKinematics:
    """The quadruped's forward kinematics (spec 2.2, 2.4, 2.5; thesis 4.8a-f, 2.13c, 2.14a-c): the twelve
    measured strokes of tick k -> :data:`QUADRUPED_TASK_MEASURED`.

    * Feet relative to their anchors r_j = F_j - a_j and the COM relative to C (spec 1.2): one compiled
      call (:func:`ehas_kinematics.quadruped_task.task_point`).
    * The body centre C from the grounded feet (spec 2.5 backwards, as ``quadruped.body_from_stance``):
      C = mean over the legs in stance of (F_j - (a_j - C) - r_j), with F_j the plan's foot positions at
      t_k = k dt [A] (a stance foot stays where it was planned, or registered at its touchdown:
      :mod:`ehas_kinematics.plans.footholds`; the strokes alone cannot see it slip);
      while the robot is suspended (spec 4.5) C is the plan's [A] (held in the air).
    * COM in {W} = C + the COM relative to C.
    """

    channels = QUADRUPED_TASK_MEASURED

    def __init__(self, rig) -> None:
        from .body import quadruped_plan
        from ..quadruped_task import pack_task, task_point
        self.geometry = geo = rig.mechanism.geometry
        self.plan = quadruped_plan(rig.plan, geo)
        self.dt = rig.timing.tick
        self._pack = pack_task(geo)
        self._task_point = task_point
        self._off = [geo.anchor_offset(j) for j in (1, 2, 3, 4)]
        self._y = np.empty(12)
        self._r = np.empty((4, 3))
        self._c = np.empty(3)
        _warm_task_point(self)
        from .footholds import FootholdRegistration
        #: the planner's foothold registration, repeated here on the same measurements (the feet F_j)
        self.registration = FootholdRegistration(self.plan, self.dt, self._pack, task_point)

    def forward(self, positions, k: int = 0) -> list[float]:
        y = self._y
        y[:] = positions[:12]
        self._task_point(self._pack, y, self._r, self._c)
        t = k * self.dt
        ph = self.plan.phase_at(t)
        off = self.registration.offsets
        body, feet = self.plan.demand(t, off if off.any() else None)
        r = self._r
        if any(ph.stance) and not ph.suspended:
            acc = [0.0, 0.0, 0.0]
            n = 0
            for j in range(4):
                if ph.stance[j]:
                    f = feet[j][0]
                    for a in range(3):
                        acc[a] += f[a] - self._off[j][a] - float(r[j, a])
                    n += 1
            cx, cy, cz = acc[0] / n, acc[1] / n, acc[2] / n
        else:
            cx, cy, cz = body[0]
        c = self._c
        out = [cx, cy, cz, cx + float(c[0]), cy + float(c[1]), cz + float(c[2])] + [float(v) for v in r.ravel()]
        if self.registration.active:
            self.registration.observe(k, positions)      # after tick k's estimate, as the planner's
        return out


def make_task_kinematics(rig) -> TaskKinematics | None:
    """The rig's forward kinematics to its task space, or None (the bench has none)."""
    if rig.mechanism_type == 'leg_links':
        return LegTaskKinematics(rig)
    if rig.mechanism_type == 'quadruped_body':
        return QuadrupedTaskKinematics(rig)
    return None
