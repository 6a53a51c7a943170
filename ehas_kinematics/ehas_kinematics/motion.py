"""The motion plan of any rig: per-actuator stroke demands and the task-space demand (no rclpy).

:func:`make_motion_plan` builds, from one rig description, what the ``motion_planner`` node
publishes and what the offline simulator feeds its controllers, so both run the same
arithmetic:

* the bench (no ``plan`` section): each actuator follows the sinusoid of section ``demand``
  (3.12a); there is no task space;
* the serial leg (``plan`` section, mechanism ``leg_links``): the foot plan of spec 4.1
  (4.9a/b) through the analytic IK (spec 2.1, thesis 4.1a-j) gives both strokes with
  y, y', y'', y''' (exact chain rule); the task space is the foot (x, z) in the leg frame.

:func:`make_task_kinematics` is the other direction, for the ``forward_kinematics`` node and
the analysis: measured strokes to the measured foot (spec 2.2, thesis 4.8a-f).
"""
from __future__ import annotations

from typing import Protocol

from ehas_plant.errors import ConfigError

from .demand import SinusoidDemand

__all__ = ['MotionPlan', 'BenchMotion', 'LegMotion', 'make_motion_plan', 'TaskKinematics', 'LegTaskKinematics',
           'make_task_kinematics', 'TASK_DEMAND_FIELDS']

#: channels of the task-space demand on the leg (``/ehas/task/demand``): foot position and velocity
TASK_DEMAND_FIELDS = ('foot/x', 'foot/z', 'foot/dx', 'foot/dz')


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
        from .leg import ik
        from .plans import foot_plan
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
    raise ConfigError(f'no motion plan for mechanism {rig.mechanism_type!r}')


class TaskKinematics(Protocol):
    """Measured actuator positions -> the measured task-space point."""

    channels: tuple[str, ...]

    def forward(self, positions) -> list[float]:
        """Task-space values [SI] of the measured positions (one per actuator)."""


class LegTaskKinematics:
    """The leg's forward kinematics (spec 2.2, thesis 4.8a-f): strokes -> foot (x, z) in the leg frame."""

    channels = ('foot/x', 'foot/z')

    def __init__(self, rig) -> None:
        from .leg import fk
        self.geometry = rig.mechanism.geometry
        self._fk = fk

    def forward(self, positions) -> list[float]:
        r = self._fk(self.geometry, float(positions[0]), float(positions[1]))
        return [float(r.x_f), float(r.z_f)]


def make_task_kinematics(rig) -> TaskKinematics | None:
    """The rig's forward kinematics to its task space, or None (the bench has none)."""
    if rig.mechanism_type == 'leg_links':
        return LegTaskKinematics(rig)
    return None
