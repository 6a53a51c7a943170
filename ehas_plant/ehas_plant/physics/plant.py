"""A plant is actuators + mechanism + supply, stepped as one (architecture: "A layout for three rigs").

:func:`make_plant` builds the plant of any rig (:class:`ehas_plant.rig.description.Rig`)::

    plant = make_plant(rig)
    plant.advance(coil, dt)     # coil: one voltage per rig.actuators entry [V], held over dt [s]
    s = plant.outputs()         # PlantState: per-actuator arrays + pump + mechanism channels
    plant.reset(); plant.time; plant.names

Instances:

* **spring_mass** (the single-cylinder bench): the proportional valve kind, each actuator's
  rod carrying its own mass and spring, each actuator fed by its own pump (``pump_mode``
  vd/fd). Nothing couples the actuators, so the mechanism and the supply live inside
  each actuator's fused kernel (:mod:`ehas_plant.physics.cylinder_plant`, unchanged): the bench
  through ``make_plant`` gives bit for bit the numbers of :class:`CylinderPlant`.
* **leg_links** (the serial leg): zero-lap servo valves, the links' rigid-body dynamics
  coupling both strokes, one fixed-displacement pump with its relief shared by both
  valves. One compiled call per tick (:func:`ehas_plant.physics.stepper.advance_servo`)
  integrates the whole plant.

* **quadruped_body** (the quadruped): the same zero-lap servo valves, twelve of them, one
  pump; the mechanism is the body on its four legs and foot contacts
  (:mod:`ehas_plant.physics.mechanisms.quadruped_body`), another kind of the same coupled stepper
  whose body coordinates follow the actuators' in the state.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .ageing import apply_ageing_servo
from .cylinder_plant import CylinderPlant, advance_bank
from ..errors import ConfigError, SimulationError
from .actuator import A_AC, A_AR, A_CLC, A_SIGN, A_VMAX, N_AP, pack_servo_actuator, servo_port_flows
from .mechanisms.leg_links import LEG_CHANNELS, leg_accelerations, leg_outputs, pack_leg_mechanism
from .mechanisms.quadruped_body import (MP_HOSE, MP_SUSP, QUADRUPED_CHANNELS, HoseProfile, pack_quadruped_mechanism,
                                        quadruped_outputs, rest_pose)
from .stepper import MECH_LEG, MECH_QUADRUPED, advance_servo, servo_derivatives
from .supply import S_FLOW, S_GRADIENT, S_RELIEF, pack_fixed_supply

__all__ = ['PlantState', 'BenchPlant', 'CoupledPlant', 'make_plant']


class PlantState(NamedTuple):
    """True physical outputs of a plant at one instant (SI).

    Per-actuator arrays (order of ``plant.names``): ``position`` [m], ``velocity`` [m/s],
    ``cap_pressure``, ``rod_pressure`` [Pa], ``spool`` [V] (the spool position in command
    volts; the zero-lap servo valve's follows the held coil voltage), ``valve_flow``
    [m^3/s] (each valve's draw from the supply line). ``pump_pressure`` [Pa] and
    ``pump_flow`` [m^3/s] (what leaves the pump; for a fixed pump its delivery, the
    relief returns the rest). ``mechanism``: channel name -> value (SI).
    """

    position: np.ndarray
    velocity: np.ndarray
    cap_pressure: np.ndarray
    rod_pressure: np.ndarray
    spool: np.ndarray
    valve_flow: np.ndarray
    pump_pressure: float
    pump_flow: float
    mechanism: dict[str, float]


def _check_dt(dt: float, substep: float) -> int:
    n = int(round(dt / substep))
    if n < 0 or abs(n * substep - dt) > 1e-9 * max(dt, substep):
        raise ValueError(f'dt = {dt} s is not a whole number of plant substeps ({substep} s)')
    return n


class BenchPlant:
    """The spring_mass instance: independent proportional valve-cylinder-pump actuators (today's kernel)."""

    mechanism_type = 'spring_mass'

    def __init__(self, rig) -> None:
        self.rig = rig
        self.names = tuple(a.name for a in rig.actuators)
        self.substep = rig.timing.plant_substep
        #: one :class:`CylinderPlant` per actuator (the fused valve + spring-mass + pump kernel)
        self.actuators = [CylinderPlant(a.plant, a.effects, pump_mode=rig.pump_mode, substep=self.substep,
                                        ageing=a.ageing) for a in rig.actuators]
        # several actuators without ageing: stepped by one compiled call (advance_bank) over rows that are the
        # actuators' own state arrays; with ageing (its parameters rewritten each tick) one call each
        self._rows = None
        self._bind()

    @property
    def time(self) -> float:
        return self.actuators[0].time

    def _bind(self) -> None:
        """Make each actuator's state, parameters and outputs a row of one array each (their values kept)."""
        acts = self.actuators
        if len(acts) < 2 or any(a.ageing is not None for a in acts):
            self._rows = None
            return
        x, p, aux = (np.array([getattr(a, k) for a in acts]) for k in ('x', 'params', 'aux'))
        for i, a in enumerate(acts):
            a.x, a.params, a.aux = x[i], p[i], aux[i]
        self._rows = (x, p, aux, np.array([a.wiring for a in acts]))
        # load (or compile) the kernel now, not on the first tick: zero steps on copies change nothing here
        advance_bank(x.copy(), np.zeros(len(acts)), p.copy(), self.substep, 0, aux.copy())

    def reset(self) -> None:
        for a in self.actuators:
            a.reset()
        self._bind()

    def advance(self, coil, dt: float) -> None:
        acts = self.actuators
        if len(coil) != len(acts):
            raise ValueError(f'{len(coil)} coil voltages for the actuators {list(self.names)}')
        if self._rows is not None and any(a.x.base is not self._rows[0] for a in acts):
            self._bind()                      # an actuator was reset alone: its state is a new array
        rows = self._rows
        u = rows[3] * np.asarray(coil, dtype=float) if rows is not None else None   # CylinderPlant's wiring * coil
        if u is None or not np.isfinite(u).all():
            # ageing or one actuator: one call each; a non-finite coil: each actuator's own error, as ever
            for a, c in zip(acts, coil):
                a.advance(c, dt)
            return
        n = _check_dt(dt, self.substep)
        first_bad = advance_bank(rows[0], u, rows[1], self.substep, n, rows[2])
        step = n * self.substep
        for a in acts if first_bad < 0 else acts[:first_bad + 1]:
            a.time += step
        if first_bad >= 0:
            a = acts[first_bad]
            raise SimulationError(f'plant state became non-finite at t = {a.time:.6f} s: {a.x}')

    def outputs(self) -> PlantState:
        acts = self.actuators
        # one allocation: rows position, velocity, P_c, P_r, spool, valve flow (fresh arrays per call); the
        # same numbers as CylinderPlant.outputs(): state x = [y, v, P_c, P_r, x_s, x_s'], aux = [P_p, Q_draw, Q]
        m = np.empty((6, len(acts)))
        rows = self._rows
        if rows is not None and all(a.x.base is rows[0] for a in acts):    # the bound rows: two copies
            m[0:5] = rows[0][:, 0:5].T
            m[5] = rows[2][:, 1]
        else:
            for i, a in enumerate(acts):
                m[0:5, i] = a.x[0:5]
                m[5, i] = a.aux[1]
        aux = acts[0].aux
        # pump: each actuator has its own (one on the bench): report the first one's
        return PlantState(m[0], m[1], m[2], m[3], m[4], m[5], float(aux[0]), float(aux[2]), {})


class CoupledPlant:
    """Zero-lap servo actuators on one mechanism and one shared supply, stepped by one compiled call per tick.

    State layout and equations: :mod:`ehas_plant.physics.stepper`. Rest state: see
    :meth:`rest_state` (``holding_voltage`` the coil voltages that keep it).
    """

    def __init__(self, rig) -> None:
        self.rig = rig
        self.mechanism_type = rig.mechanism_type
        self.names = tuple(a.name for a in rig.actuators)
        self.substep = rig.timing.plant_substep
        self.step_limit = rig.timing.stiffness_step_limit
        n = len(rig.actuators)
        self.ap = np.empty((n, N_AP))
        for i, a in enumerate(rig.actuators):
            self.ap[i] = pack_servo_actuator(a.plant, a.effects)
        self.baseline = self.ap.copy()
        self.ageing = [None if a.ageing.healthy else a.ageing for a in rig.actuators]
        self._ageing_active = any(a is not None for a in self.ageing)
        self.sp = pack_fixed_supply(rig.supply)
        mech = rig.mechanism
        self._hose = None
        self._hoist = None
        if rig.mechanism_type == 'leg_links':
            self.kind = MECH_LEG
            # the floor [A] lies floor.clearance below the rest foot z_f0 (spec 8)
            self.mp = pack_leg_mechanism(mech.geometry.pack(), mech,
                                         mech.geometry.rest_foot()[1] - mech.floor.clearance)
            self.channels = LEG_CHANNELS
        elif rig.mechanism_type == 'quadruped_body':
            self.kind = MECH_QUADRUPED
            self.mp = pack_quadruped_mechanism(mech)
            self.channels = QUADRUPED_CHANNELS
            self._hose = HoseProfile(mech.hose) if mech.hose.enabled else None
            self._hoist = Hoist.of(rig, self.mp)
        else:
            raise ConfigError(f'mechanism {rig.mechanism_type!r} has no coupled-stepper kind')
        self._pts = np.empty((11, 2))
        self._mech = np.empty(len(self.channels))
        self._vmax = self.ap[:, A_VMAX].tolist()
        self.x0, self.holding_voltage, self.rest_pump_pressure = self.rest_state()
        self.x = self.x0.copy()
        self._x_tick = self.x0.copy()       # the state at the start of the last tick (for a failure's message)
        self.aux = np.zeros(3)
        self.draws = np.zeros(n)
        self.coil = np.zeros(n)
        self.time = 0.0
        self.reset()

    # --- rest ----------------------------------------------------------------------------
    def rest_forces(self, y: np.ndarray) -> np.ndarray:
        """Actuator forces [N] that hold the mechanism still at the strokes ``y`` (v = 0).

        At v = 0 the stroke accelerations are affine in the forces, acc = A F + b
        (:func:`leg_accelerations`): F solves A F = -b (the inverse statics of spec 2.7,
        taken through the plant's own mechanism).
        """
        n = len(y)
        v = np.zeros(n)
        acc = np.empty(n)
        f = np.zeros(n)
        leg_accelerations(self.mp, y, v, f, acc, self._pts)
        b = acc.copy()
        a = np.empty((n, n))
        for j in range(n):
            f[:] = 0.0
            f[j] = 1.0
            leg_accelerations(self.mp, y, v, f, acc, self._pts)
            a[:, j] = acc - b
        return np.linalg.solve(a, -b)

    def rest_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(x0, holding coil voltages, P_p) of the rest at the initial pose (spec 1.1).

        Strokes from the initial angles (``LegGeometry.rest_strokes``), zero velocity, and
        per actuator the chamber pressures and valve opening u_h for which the leg stays
        still: both chamber rates vanish at v = 0 (q_A = c_lc (P_c - P_r) = q_B, spec 3.2
        continuity) and P_c A_c - P_r A_r equals the force that holds the weight
        (:meth:`rest_forces`), with P_p balancing the supply. Solved by Newton on the
        3 n + 1 unknowns (scaled) from P_r = P_p/2; raises ConfigError if it does not converge.
        """
        from scipy.optimize import root
        n = len(self.names)
        if self.kind == MECH_QUADRUPED:
            hoist = self._hoist
            if hoist is not None:       # the rest on the hoist, the feet lift above the ground (spec 4.5)
                self.mp[MP_SUSP] = 1.0
            y0, force, x_mech = rest_pose(self.mp, self.rig.mechanism.geometry, n,
                                          hoist.lift if hoist is not None else 0.0)
        else:
            y0 = np.array(self.rig.mechanism.geometry.rest_strokes(), dtype=float)
            force = self.rest_forces(y0)
            x_mech = np.empty(0)
        ap, sp = self.ap, self.sp

        def residual(z):
            pp = z[3 * n] * 1e6
            res = np.empty(3 * n + 1)
            draw = 0.0
            for i in range(n):
                pc, pr, u = z[3 * i] * 1e6, z[3 * i + 1] * 1e6, z[3 * i + 2]
                qa, qb, qp = servo_port_flows(u, pp, pc, pr, ap[i])
                qlc = ap[i, A_CLC] * (pc - pr)
                res[3 * i] = (qa - qlc) * 1e6
                res[3 * i + 1] = (qb - qlc) * 1e6
                res[3 * i + 2] = (pc * ap[i, A_AC] - pr * ap[i, A_AR] - force[i]) / 100.0
                draw += qp
            relief = sp[S_GRADIENT] * max(pp - sp[S_RELIEF], 0.0)
            res[3 * n] = (draw + relief - sp[S_FLOW]) * 1e6
            return res

        z = np.empty(3 * n + 1)
        p_guess = sp[S_RELIEF]
        for i in range(n):
            pr = 0.5 * p_guess
            z[3 * i: 3 * i + 3] = ((force[i] + pr * ap[i, A_AR]) / ap[i, A_AC] / 1e6, pr / 1e6, 0.0)
        z[3 * n] = p_guess / 1e6
        sol = root(residual, z, method='hybr', options={'xtol': 1e-13})
        if not sol.success or np.max(np.abs(residual(sol.x))) > 1e-6:
            raise ConfigError(f'no rest equilibrium of the {self.rig.name} plant at its initial pose: {sol.message}')
        zs = sol.x
        x0 = np.empty(4 * n + x_mech.shape[0])
        x0[4 * n:] = x_mech
        x0[:n] = y0
        x0[n:2 * n] = 0.0
        x0[2 * n:3 * n] = zs[0:3 * n:3] * 1e6
        x0[3 * n:4 * n] = zs[1:3 * n:3] * 1e6
        coil = np.array([zs[3 * i + 2] / ap[i, A_SIGN] for i in range(n)])   # V = u / s_w
        return x0, coil, zs[3 * n] * 1e6

    # --- stepping ------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the rest state at t = 0 (coil at 0 V until the first advance)."""
        self.x[:] = self.x0
        self.time = 0.0
        self.ap[:] = self.baseline
        self.coil[:] = 0.0
        self.aux[0] = self.rest_pump_pressure
        if self._hoist is not None:
            self.mp[MP_SUSP] = 1.0
            self._hoist.reset()
        if self._hose is not None:
            self.mp[MP_HOSE:MP_HOSE + 3] = self._hose.force(0.0)
        advance_servo(self.x, self.coil, self.ap, self.sp, self.mp, self.kind, self.substep, 0, self.step_limit,
                      self.aux, self.draws)

    def advance(self, coil, dt: float) -> None:
        """Hold the coil voltages ``coil`` [V] (one per actuator) over ``dt`` [s] (whole substeps)."""
        nsteps = _check_dt(dt, self.substep)
        c = self.coil
        if len(coil) != c.shape[0]:
            raise ValueError(f'{len(coil)} coil voltages for the actuators {list(self.names)}')
        c[:] = coil
        if self._hose is not None:
            # the hose tension [A] (spec 1.2) at the tick's start, held over it like the coil voltages
            self.mp[MP_HOSE:MP_HOSE + 3] = self._hose.force(self.time)
        if self._hoist is not None and self._hoist.state != 'free':
            up = self._hoist.drive(self.x, self.mp, len(c), self.time, nsteps * self.substep)
            # the hoist's force at C on top of this tick's hose tension (or alone, the slot then being its own)
            self.mp[MP_HOSE + 2] = (self.mp[MP_HOSE + 2] if self._hose is not None else 0.0) + up
        if self._ageing_active:
            for i, prof in enumerate(self.ageing):
                if prof is not None:
                    apply_ageing_servo(self.ap[i], self.baseline[i], prof, self.time)
        self._x_tick[:] = self.x
        ok = advance_servo(self.x, c, self.ap, self.sp, self.mp, self.kind, self.substep, nsteps, self.step_limit,
                           self.aux, self.draws)
        if not ok:
            if not np.all(np.isfinite(c)):
                raise SimulationError(f'coil voltages {list(c)}')
            raise SimulationError(self._failure())
        self.time += nsteps * self.substep

    def _failure(self) -> str:
        """What a tick whose state became non-finite started from, in a line a user can act on."""
        n = len(self.names)
        x = self._x_tick
        where = f'plant state became non-finite in the tick from t = {self.time:.4f} s'
        strokes = ', '.join(f'{a} {1e3 * y:.1f}' for a, y in zip(self.names, x[:n]))
        if self.kind == MECH_QUADRUPED:
            b = x[4 * n:4 * n + 6]
            return (f'{where}; the body at its start: x {b[0]:.3f} m, y {b[1]:.3f} m, z {b[2]:.3f} m, roll '
                    f'{b[3]:.3f}, pitch {b[4]:.3f}, yaw {b[5]:.3f} rad (a fall: the robot left its stance; '
                    f'docs/quadruped_plant.md "Limits"); strokes [mm] {strokes}; pump {self.aux[0] / 1e6:.2f} MPa')
        return f'{where}; strokes at its start [mm] {strokes}; pump {self.aux[0] / 1e6:.2f} MPa'

    def derivatives(self, x: np.ndarray, coil) -> tuple[np.ndarray, float]:
        """(dx/dt, P_p) of the compiled right-hand side at state ``x`` (for checks)."""
        n = len(self.names)
        dx = np.empty_like(x)
        pp = servo_derivatives(np.asarray(x, dtype=float), np.asarray(coil, dtype=float), self.ap, self.sp, self.mp,
                               self.kind, self.aux[0], dx, np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                               np.empty((11, 2)))
        return dx, pp

    @property
    def last_substeps(self) -> int:
        """RK4 steps the last advance took (more than dt / plant_substep when the stiffness bound asked)."""
        return int(self.aux[2])

    def outputs(self) -> PlantState:
        n = len(self.names)
        x = self.x
        if self.kind == MECH_QUADRUPED:
            quadruped_outputs(self.mp, x, n, self._mech)
        else:
            leg_outputs(self.mp, x[:n], self._pts, self._mech)
        m = np.empty(6 * n)          # one allocation, fresh views per call
        m[:4 * n] = x[:4 * n]
        # the spool position in command volts: the opening u = s_w V limited to V_max, back in volts
        for i in range(n):
            c, vmax = self.coil[i], self._vmax[i]
            m[4 * n + i] = vmax if c > vmax else (-vmax if c < -vmax else c)
        m[5 * n:] = self.draws
        return PlantState(m[:n], m[n:2 * n], m[2 * n:3 * n], m[3 * n:4 * n], m[4 * n:5 * n], m[5 * n:],
                          float(self.aux[0]), float(self.aux[1]), dict(zip(self.channels, self._mech.tolist())))


class Hoist:
    """The crane of spec 4.5 [A] (``mechanism.follow_plan_suspension``, ``hoist_lift``).

    * Through the initialization ramp the body is held level at ``lift`` above the anchor height z_a (its
      standing height is z_a less the contacts' 0.23 mm sink; the kernel's ``suspended`` rows: u_b' = 0), the
      legs hanging, the feet clear of the ground.
    * Over the first half of the hold it is lowered on a half cosine to its standing height ("lowered onto the
      ground by hand"), arriving with zero velocity.
    * Over the second half the body is free on its feet and the hoist carries what they do not: a vertical
      force at C of (weight - the feet's load at the handover), ramped down linearly to 0 at the hold's end,
      so the legs' integrals take the weight over seconds, not in a tick.

    The lowering follows the profile at every tick boundary: the tick's vertical velocity is set to
    (z_h(t + dt) - z(t)) / dt and held (the suspended kernel integrates p' = R v_b with R = I); the force is
    held over each tick like the hose tension (the same slot at C)."""

    __slots__ = ('lift', 'lower_from', 'lowered', 'release', 'z_top', 'z_stand', 'weight', 'state', 'carried',
                 '_out', '_fz')

    def __init__(self, lift: float, lower_from: float, release: float, z_top: float, z_stand: float,
                 weight: float, n_channels: int, fz_index: list[int]) -> None:
        self.lift, self.lower_from, self.release = lift, lower_from, release
        self.lowered = lower_from + 0.5 * (release - lower_from)
        self.z_top, self.z_stand, self.weight = z_top, z_stand, weight
        self._out = np.empty(n_channels)
        self._fz = fz_index
        self.reset()

    @classmethod
    def of(cls, rig, mp: np.ndarray):
        """The hoist of ``rig`` (None: no suspended phases, or the mechanism does not follow them)."""
        mech, plan = rig.mechanism, rig.plan
        if mech.suspended or not mech.follow_plan_suspension or plan is None or \
                not getattr(plan, 'starts_suspended', False):
            return None
        saved = mp[MP_SUSP]
        mp[MP_SUSP] = 0.0
        n = len(rig.actuators)
        z_stand = rest_pose(mp, mech.geometry, n)[2][2]       # the standing rest's body height
        mp[MP_SUSP] = saved
        weight = mech.geometry.masses.total * mech.gravity
        fz = [QUADRUPED_CHANNELS.index(f'foot_{j}/fz') for j in range(1, 5)]
        return cls(mech.hoist_lift, plan.init_time, plan.init_time + plan.hold_time,
                   mech.geometry.anchor_height + mech.hoist_lift, z_stand, weight, len(QUADRUPED_CHANNELS), fz)

    def height(self, t: float) -> float:
        """z_h(t) [m] of the lowering: the top until the hold, then down to the standing height (half cosine)."""
        if t <= self.lower_from:
            return self.z_top
        s = min((t - self.lower_from) / (self.lowered - self.lower_from), 1.0)
        return self.z_stand + 0.5 * (self.z_top - self.z_stand) * (1.0 + math.cos(math.pi * s))

    def force(self, t: float) -> float:
        """The hoist's vertical force at C [N] while it unloads (0 before the handover and after the release)."""
        if self.state != 'unloading':
            return 0.0
        return self.carried * max(0.0, (self.release - t) / (self.release - self.lowered))

    def drive(self, x: np.ndarray, mp: np.ndarray, n: int, t: float, dt: float) -> float:
        """Before the tick [t, t + dt]: hold or lower the body, or hand it to its feet; returns the hoist's
        vertical force at C for the tick [N] (the caller adds it to the hose's); not called once free."""
        b = 4 * n
        if t >= self.release - 0.5 * dt:          # the tick that starts at the release (t is a sum of ticks)
            mp[MP_SUSP] = 0.0
            self.state = 'free'
            return 0.0
        if self.state == 'suspended' and t >= self.lowered - 0.5 * dt:
            quadruped_outputs(mp, x, n, self._out)
            self.carried = max(0.0, self.weight - sum(self._out[k] for k in self._fz))
            mp[MP_SUSP] = 0.0
            x[b + 6:b + 12] = 0.0
            self.state = 'unloading'
        if self.state == 'suspended':
            mp[MP_SUSP] = 1.0
            x[b + 6:b + 12] = 0.0
            x[b + 8] = (self.height(t + dt) - x[b + 2]) / dt
            return 0.0
        return self.force(t)

    def reset(self) -> None:
        self.state = 'suspended'
        self.carried = 0.0


def rest_holding_voltages(rig) -> np.ndarray:
    """The coil voltages [V] (rig actuator order) that hold a coupled rig at its rest (:meth:`CoupledPlant.rest_state`)."""
    if rig.mechanism_type == 'spring_mass':
        raise ConfigError('the single-cylinder bench has no rest holding voltage (its loop starts at 0 V)')
    key = repr((rig.actuators, rig.mechanism, rig.supply, rig.timing, rig.plan))   # all the plant's rest uses
    if key not in _HOLDING:     # one solve per description and process (twelve controllers in one container)
        _HOLDING.clear()
        _HOLDING[key] = CoupledPlant(rig).holding_voltage.copy()
    return _HOLDING[key].copy()


_HOLDING: dict[str, np.ndarray] = {}


def make_plant(rig):
    """The plant of ``rig``: :class:`BenchPlant` (spring_mass) or :class:`CoupledPlant` (leg_links, quadruped_body)."""
    if rig.mechanism_type == 'spring_mass':
        return BenchPlant(rig)
    return CoupledPlant(rig)
