"""Foothold registration: the quadruped's planner closes one loop at each touchdown (no rclpy) [A].

The thesis plans open loop (spec 4.4, 4.5): each foot's stance demand is the planned foothold, wherever the
foot landed. A swing foot that lands off its planned foothold (it leads or lags its X demand through the
swing) then has stance legs that hold strokes computed for the planned footholds and fight each other through
the ground: internal tangential forces that make a lightly loaded stance foot slide (docs/quadruped.md,
"Static walk").

With ``plan.foothold_registration: touchdown`` the foot that ends a swing phase is registered at that tick
k_td (t = the phase's t1, the plan's touchdown): its measured position relative to its anchor r_j (the
forward kinematics of the measured strokes, :func:`ehas_kinematics.quadruped_task.task_point`) replaces the
plan's in X and Y from then on,

    o_j = r_j(k_td) - (F_j - C - (a_j - C))(t_td)        (X, Y; Z stays the plan's: the ground)

and every later demand of foot j is F_j(t) + o_j (the stance legs hold the foothold where it is), |o_j| at
most ``plan.foothold_registration_limit`` (a foot further off: a gait that failed). The
offsets of the ticks before k only enter the demand of tick k, in the simulator and in the graph alike (the
``motion_planner`` waits for the measurement of k_td before it publishes the demand of k_td + 1).
"""
from __future__ import annotations

import math

import numpy as np

from ehas_plant.errors import ConfigError

__all__ = ['REGISTRATIONS', 'FootholdRegistration']

#: the choices of ``plan.foothold_registration``
REGISTRATIONS = ('off', 'touchdown')


class FootholdRegistration:
    """The offsets o_j (4, 3) [m] of the registered footholds (module doc) of one plan at tick ``dt``.

    :meth:`observe` takes the measured strokes of tick k in order; :attr:`offsets` then holds the offsets
    of every registration tick <= k, the ones the demand of tick k + 1 uses."""

    def __init__(self, plan, dt: float, task_pack: np.ndarray, task_point) -> None:
        mode = plan.settings.foothold_registration
        if mode not in REGISTRATIONS:
            raise ConfigError(f'plan.foothold_registration = {mode!r}; valid choices are {list(REGISTRATIONS)}')
        self.plan = plan
        self.dt = dt
        #: registration tick -> the leg that touches down there
        self.ticks: dict[int, int] = ({int(round(p.t1 / dt)): p.swing_leg for p in plan.phases if p.swing_leg}
                                      if mode == 'touchdown' else {})
        self.offsets = np.zeros((4, 3))
        self.limit = float(plan.settings.foothold_registration_limit)
        self.last_tick = -1           # the newest tick observed
        self._pack, self._task_point = task_pack, task_point
        self._anchor = [plan.geometry.anchor_offset(j) for j in (1, 2, 3, 4)]
        self._y, self._r, self._c = np.empty(12), np.empty((4, 3)), np.empty(3)

    @property
    def active(self) -> bool:
        """Whether any foothold is registered in this plan."""
        return bool(self.ticks)

    def needs(self, k: int) -> int | None:
        """The registration tick the demand of tick ``k`` waits for (its measurement not yet observed), or None."""
        for r in self.ticks:
            if r < k and r > self.last_tick:
                return r
        return None

    def observe(self, k: int, positions) -> bool:
        """The measured strokes of tick ``k`` (order ACTUATOR_NAMES); at a registration tick the landed foot's
        offset is set. True when an offset changed."""
        self.last_tick = max(self.last_tick, k)
        j = self.ticks.get(k)
        if j is None:
            return False
        self._y[:] = positions[:12]
        self._task_point(self._pack, self._y, self._r, self._c)
        body, feet = self.plan.demand(k * self.dt)
        ox, oy, _ = self._anchor[j - 1]
        f, c = feet[j - 1][0], body[0]
        dx = float(self._r[j - 1, 0]) - (f[0] - c[0] - ox)
        dy = float(self._r[j - 1, 1]) - (f[1] - c[1] - oy)
        size = math.hypot(dx, dy)
        if size > self.limit:                      # plan.foothold_registration_limit [A]
            dx, dy = dx * self.limit / size, dy * self.limit / size
        self.offsets[j - 1, 0], self.offsets[j - 1, 1] = dx, dy
        return True

    def observe_latest(self, k: int, positions) -> bool:
        """Realtime: the newest measured strokes at the planner's own tick ``k`` register every pending tick
        before k (the measurement's own tick is not known on the wall clock)."""
        changed = False
        while (r := self.needs(k)) is not None:
            self.last_tick = r - 1
            changed |= self.observe(r, positions)
        return changed
