"""The offline loop as compiled ticks (issue 9): sensors, I/O, controllers and plant of a whole run in one numba call.

Tick k (t_k = k dt) is the tick of :mod:`ehas_bringup.offline.simulator` (and of the lockstep graph), stage for
stage and operation for operation, so the columns are bit for bit those of ``simulate(rig, compiled=False)``
(``tests/test_compiled_loop.py`` checks every column of every controller type):

1. plant outputs at t_k: the bench's state ``x = [y, v, P_c, P_r, x_s, x_s']`` and ``aux = [P_p, Q_draw, Q]``
   (:mod:`ehas_plant.physics.cylinder_plant`), or the coupled leg's flat state, pump and mechanism channels
   (:class:`ehas_plant.physics.plant.CoupledPlant`, :func:`~ehas_plant.physics.mechanisms.leg_links.leg_outputs`);
2. sensor voltages (:mod:`ehas_plant.io.sensors`): LVDT v = V_min + (V_max - V_min) (y + sigma_y n_0) / range,
   pump channels 10 V (P_p + sigma_P n_1) / P_range, 10 V (Q + sigma_Q n_2) / Q_range. The normals n are
   drawn beforehand with the very generator calls of :class:`~ehas_plant.io.sensors.SensorBank` (one
   ``default_rng(seed + i)`` per actuator, three normals per sample: ``standard_normal((n, 3))`` gives the
   same numbers as n calls of ``standard_normal(3)``);
3. A/D and scaling (:mod:`ehas_plant.io.crio`): nearest code of a two's-complement converter (round half
   to even, as Python's ``round``), saturating, then the inverse sensor scalings;
4. demand: precomputed per tick (bench: (3.12a) with numpy's sin/cos, verified against
   :meth:`~ehas_kinematics.plans.demand.SinusoidDemand.sample` and replaced by it if any sample differs; leg: the
   scalar IK of :meth:`~ehas_kinematics.plans.motion.LegMotion.sample`, once per tick in Python);
5. controller: the existing kernels, called from here exactly as the classes call them -
   :func:`~ehas_control.laws.cff.cff_kernel` (3.2r-u, 3.4a-c, 3.5a-c), :func:`~ehas_control.laws.osff.osff_kernel`
   (3.6a-3.11b), :func:`~ehas_control.laws.osff_servo.servo_osff_kernel` (4.4, 4.7a, 4.7l-o, 5.7b,c),
   :func:`~ehas_control.laws.feedback.pid_kernel` (3.1a, 3.1c; spec 3.5) and
   :func:`~ehas_control.laws.controllers.finish_kernel` (V = s_V u, sat, 3.1b,d); their state packed in arrays;
6. clamp to +-V_max and D/A (:meth:`~ehas_plant.io.crio.IOModule.output`);
7. plant advance over [t_k, t_k+1) with the coil held: :func:`ehas_plant.physics.cylinder_plant.advance` per bench
   actuator (ageing: the per-tick parameter vectors of :func:`~ehas_plant.physics.ageing.apply_ageing`, tabulated
   beforehand at the plant's own accumulated time), :func:`ehas_plant.physics.stepper.advance_servo` for the leg.

Every value is written into a preallocated array; the task-space measurement of the leg (forward
kinematics of the measured strokes, output only) is computed afterwards by the same
:meth:`~ehas_kinematics.plans.motion.LegTaskKinematics.forward` the Python loop calls. The condition monitor
(``monitor=``) stays on the Python loop. Failures the Python loop raises (non-finite sensor voltage,
controller input or output, plant state) stop the compiled loop at the same tick and raise the same
:class:`~ehas_plant.errors.SimulationError` type.
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext

import numpy as np
from ehas_plant.physics.jit import compiled

from ehas_control.laws.cff import ConventionalFeedforward, cff_kernel
from ehas_control.laws.controllers import PI, finish_kernel
from ehas_control.laws.feedback import pid_kernel
from ehas_control.laws.osff import OrderSeparatedFeedforward, osff_kernel
from ehas_control.laws.osff_servo import ServoFeedforward, servo_osff_kernel
from ehas_plant.physics.ageing import apply_ageing, apply_ageing_servo
from ehas_plant.physics.cylinder_plant import CylinderPlant, advance
from ehas_plant.errors import SimulationError
from ehas_plant.physics.mechanisms.leg_links import leg_outputs
from ehas_plant.physics.plant import BenchPlant, CoupledPlant
from ehas_plant.physics.stepper import advance_servo
from ehas_plant.io.sensors import FULL_SCALE
from ehas_plant.machine import usable_cores

__all__ = ['CTL_FEEDBACK', 'CTL_CFF', 'CTL_OSFF', 'CTL_SERVO', 'pack_controller', 'compiled_support',
           'simulate_compiled', 'quantize_kernel', 'bench_demand_table', 'run_columns']

#: controller kinds of the compiled loop (what feedforward kernel runs before the feedback)
CTL_FEEDBACK, CTL_CFF, CTL_OSFF, CTL_SERVO = 0, 1, 2, 3
#: width of a packed feedforward parameter row (the longest kernel, OSFF, takes 27)
FF_WIDTH = 32
#: controller state row: e, integral, de (or d), first (1/0), then the CFF's P_cf, P_rf, dP_cf/dt, dP_rf/dt
CS_WIDTH = 8
#: sensor row: V_min, V_max, range of the LVDT, sigma_y, P range, sigma_P, Q range, sigma_Q
SENS_WIDTH = 8
#: per-actuator output row, in the order of ``run_data.ACTUATOR_COLUMNS``
N_ACT_COLS = 20
#: shared output row: t, measured P_p, Q_p, true P_p, Q_p (``run_data.SHARED_COLUMNS``)
N_SHARED_COLS = 5
#: failure codes of the compiled loop
OK, BAD_SENSOR, BAD_INPUT, BAD_OUTPUT, BAD_PLANT = 0, 1, 2, 3, 4


# --------------------------------------------------------------------------------------------- packing
def pack_controller(ctl) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, bool, float]:
    """(kind, feedback row, feedforward row, state row, negate, V_max) of a controller object, in its current state.

    The rows hold exactly the arguments the class passes to its kernels (``feedback.packed()``, the
    feedforward's ``_params``), so the compiled loop calls the kernels with the same numbers.
    """
    fb = ctl.feedback
    fbp = np.array(fb.packed(), dtype=np.float64)
    ffp = np.zeros(FF_WIDTH)
    cs = np.zeros(CS_WIDTH)
    cs[0:4] = (fb.error, fb.integral, fb.derivative, 1.0 if fb._first else 0.0)
    ff = getattr(ctl, 'feedforward', None)
    if ff is None:
        if not isinstance(ctl, PI):
            raise TypeError(f'no compiled form of controller {type(ctl).__name__}')
        kind = CTL_FEEDBACK
    elif isinstance(ff, ConventionalFeedforward):
        kind = CTL_CFF
        cs[4:8] = ff.state
    elif isinstance(ff, OrderSeparatedFeedforward):
        kind = CTL_OSFF
    elif isinstance(ff, ServoFeedforward):
        kind = CTL_SERVO
    else:
        raise TypeError(f'no compiled form of feedforward {type(ff).__name__}')
    if ff is not None:
        params = [float(v) for v in ff._params]
        ffp[:len(params)] = params
    return kind, fbp, ffp, cs, bool(ctl._negate), float(ctl.max_voltage)


def unpack_controller_state(ctl, cs: np.ndarray) -> None:
    """Write a state row back into the controller object (so it continues as if it had run the ticks)."""
    fb = ctl.feedback
    fb.error, fb.integral, fb.derivative = float(cs[0]), float(cs[1]), float(cs[2])
    fb._first = bool(cs[3] != 0.0)
    ff = getattr(ctl, 'feedforward', None)
    if isinstance(ff, ConventionalFeedforward):
        ff._state = (float(cs[4]), float(cs[5]), float(cs[6]), float(cs[7]))


# --------------------------------------------------------------------------------------------- stages
@compiled
def quantize_kernel(voltage: float, lsb: float, top: float) -> float:
    """:func:`ehas_plant.io.crio.quantize` with ``lsb = 2 range / 2^bits`` and ``top = 2^(bits-1) - 1``.

    Nearest code, ties to even (``np.rint``, as Python's ``round``), saturated to [-top - 1, top];
    ``+ 0.0`` turns a -0 code into the +0 that Python's integer code gives.
    """
    code = np.rint(voltage / lsb) + 0.0
    if code > top:
        code = top
    elif code < -top - 1.0:
        code = -top - 1.0
    return code * lsb


@compiled
def _controller(kind, fbp, ffp, cs, negate, vmax, yd, yd1, yd2, yd3, y, out):
    """One controller tick as ``ValveController.update`` (controllers.py); ``out`` = the 10 command fields.

    Returns a failure code (BAD_INPUT / BAD_OUTPUT) or OK.
    """
    s = yd + yd1 + yd2 + yd3 + y
    if s - s != 0.0:
        return BAD_INPUT
    vf0 = 0.0
    vfl = 0.0
    vfb = 0.0
    pp = 0.0
    pc = 0.0
    pr = 0.0
    if kind == CTL_CFF:
        vf0, pp, pc, pr, dpc, dpr = cff_kernel(
            yd, yd1, yd2, yd3, cs[4], cs[5], cs[6], cs[7],
            ffp[0], ffp[1], ffp[2], ffp[3], ffp[4], ffp[5], ffp[6], ffp[7], ffp[8], ffp[9], ffp[10], ffp[11],
            ffp[12], ffp[13], ffp[14], ffp[15], ffp[16], ffp[17], ffp[18], ffp[19], ffp[20], ffp[21], ffp[22],
            ffp[23], ffp[24])
        cs[4] = pc
        cs[5] = pr
        cs[6] = dpc
        cs[7] = dpr
    elif kind == CTL_OSFF:
        vf0, vfl, vfb, pp, pc, pr = osff_kernel(
            yd, yd1, yd2, yd3,
            ffp[0], ffp[1], ffp[2], ffp[3], ffp[4], ffp[5], ffp[6], ffp[7], ffp[8], ffp[9], ffp[10], ffp[11],
            ffp[12], ffp[13], ffp[14], ffp[15], ffp[16], ffp[17], ffp[18], ffp[19], ffp[20], ffp[21], ffp[22],
            ffp[23], ffp[24], ffp[25], ffp[26])
    elif kind == CTL_SERVO:
        vf0, vfl, vfb, pp, pc, pr = servo_osff_kernel(
            yd1, ffp[0], ffp[1], ffp[2], ffp[3], ffp[4], ffp[5], ffp[6], ffp[7], ffp[8], ffp[9] != 0.0, ffp[10],
            ffp[11], ffp[12], ffp[13], ffp[14] != 0.0, ffp[15], ffp[16], ffp[17], ffp[18], ffp[19], ffp[20],
            ffp[21], ffp[22], ffp[23])
    vb, e, integral, d = pid_kernel(yd, y, cs[0], cs[1], cs[2], cs[3] != 0.0, fbp[0], fbp[1], fbp[2], fbp[3],
                                    fbp[4] != 0.0, fbp[5], fbp[6])
    cs[0] = e
    cs[1] = integral
    cs[2] = d
    cs[3] = 0.0
    if kind == CTL_FEEDBACK:
        u = vb
    elif kind == CTL_CFF:
        u = vf0 + vb
    else:
        u = vf0 + vfl + vfb + vb
    if u - u != 0.0:
        return BAD_OUTPUT
    v, uu, a0, a1, a2, ab = finish_kernel(u, vf0, vfl, vfb, vb, negate, vmax)
    out[0] = v
    out[1] = uu
    out[2] = a0
    out[3] = a1
    out[4] = a2
    out[5] = ab
    out[6] = e
    out[7] = pp
    out[8] = pc
    out[9] = pr
    return OK


@compiled
def _io_output(command, vmax, dac_lsb, dac_top):
    """``IOModule.output``: NaN -> 0 V, clamp to +-V_max as ``min(vmax, max(-vmax, c))``, then D/A."""
    if command - command != 0.0:
        return 0.0
    c = command if command > -vmax else -vmax
    c = c if c < vmax else vmax
    return quantize_kernel(c, dac_lsb, dac_top)


@compiled
def _sense_and_control(k, dt, i0, i1, pos, pp_true, qp_true, noise, sens, io, dem, kinds, fbp, ffp, cs, negate,
                       vmax, coil, S, A, cmd, status):
    """Stages 2-6 of tick k for the actuators i0 <= i < i1 (module docstring); fills A[k] except the truth, and
    S[k] with the pump channels where i0 = 0. Returns a code (``status[2]`` the actuator, -1 the pump channels)."""
    na = sens.shape[0]
    adc_lsb, adc_top, dac_lsb, dac_top = io[0], io[1], io[2], io[3]
    if i0 == 0:
        # 2. sensor voltages: every bank draws its three normals; the pump channels come from bank 0
        s0 = sens[0]
        vp = FULL_SCALE * (pp_true + s0[5] * noise[0, k, 1]) / s0[4]
        vq = FULL_SCALE * (qp_true + s0[7] * noise[0, k, 2]) / s0[6]
        if vp - vp != 0.0 or vq - vq != 0.0:
            status[2] = -1
            return BAD_SENSOR
        # 3. A/D: the pump channels scaled by the last actuator's sensor parameters (RigIO)
        sl = sens[na - 1]
        qv = quantize_kernel(vp, adc_lsb, adc_top)
        S[k, 0] = k * dt
        S[k, 1] = qv * sl[4] / FULL_SCALE
        S[k, 2] = quantize_kernel(vq, adc_lsb, adc_top) * sl[6] / FULL_SCALE
        S[k, 3] = pp_true
        S[k, 4] = qp_true
    for i in range(i0, i1):
        status[2] = i
        s = sens[i]
        lv = s[0] + (s[1] - s[0]) * (pos[i] + s[3] * noise[i, k, 0]) / s[2]
        if lv - lv != 0.0:
            return BAD_SENSOR
        y = (quantize_kernel(lv, adc_lsb, adc_top) - s[0]) * s[2] / (s[1] - s[0])
        row = A[k, i]
        d = dem[k, i]
        # 5. controller, 6. clamp + D/A
        code = _controller(kinds[i], fbp[i], ffp[i], cs[i], negate[i], vmax[i], d[0], d[1], d[2], d[3], y, cmd)
        if code != OK:
            return code
        c = _io_output(cmd[0], vmax[i], dac_lsb, dac_top)
        coil[i] = c
        row[0] = d[0]
        row[1] = d[1]
        row[2] = d[2]
        row[3] = d[3]
        row[4] = y
        row[5] = cmd[0]
        row[6] = c
        row[7] = cmd[2]
        row[8] = cmd[3]
        row[9] = cmd[4]
        row[10] = cmd[5]
        row[11] = cmd[6]
        row[12] = cmd[7]
        row[13] = cmd[8]
        row[14] = cmd[9]
    return OK


@compiled
def bench_loop(k0, k1, i0, i1, dt, X, P, AUX, h, nsub, wiring, aged, AGE, noise, sens, io, dem, kinds, fbp, ffp, cs,
               negate, vmax, S, A, status):
    """Ticks k0 <= k < k1 of the independent proportional valve-cylinder-pump actuators i0 <= i < i1
    (``BenchPlant``; the shared columns ``S`` where i0 = 0).

    ``X`` (na, 6), ``P`` (na, 41), ``AUX`` (na, 3): each :class:`~ehas_plant.physics.cylinder_plant.CylinderPlant`'s
    state, parameters and outputs, in place; ``AGE[i, k]`` the parameters of tick k where ``aged[i]``.
    ``status`` receives (code, tick, actuator) on a failure; returns the ticks run. The actuators of a
    ``BenchPlant`` share nothing but the record of actuator 0's pump, so disjoint ranges may run at once
    (:func:`run_columns`' threads) with the numbers of one call over all of them.
    """
    na = X.shape[0]
    pos = np.empty(na)
    coil = np.empty(na)
    cmd = np.empty(10)
    for k in range(k0, k1):
        # 1. plant outputs at t_k (pump: actuator 0's, as BenchPlant.outputs)
        for i in range(i0, i1):
            pos[i] = X[i, 0]
        code = _sense_and_control(k, dt, i0, i1, pos, AUX[0, 0], AUX[0, 2], noise, sens, io, dem, kinds, fbp, ffp,
                                  cs, negate, vmax, coil, S, A, cmd, status)
        if code != OK:
            status[0] = code
            status[1] = k
            return k - k0
        for i in range(i0, i1):
            row = A[k, i]
            row[15] = X[i, 0]
            row[16] = X[i, 1]
            row[17] = X[i, 2]
            row[18] = X[i, 3]
            row[19] = X[i, 4]
        # 7. plant advance, the coil held over the tick
        for i in range(i0, i1):
            if aged[i]:
                P[i, :] = AGE[i, k]
            if not advance(X[i], wiring[i] * coil[i], P[i], h, nsub, AUX[i]):
                status[0] = BAD_PLANT
                status[1] = k
                status[2] = i
                return k - k0 + 1
    return k1 - k0


@compiled
def leg_loop(k0, k1, dt, x, pcoil, ap, sp, mp, mkind, h, nsteps, step_limit, paux, draws, aged, AGE, noise, sens,
             io, dem, kinds, fbp, ffp, cs, negate, vmax, S, A, M, status):
    """Ticks k0 <= k < k1 of the coupled plant (``CoupledPlant``: servo actuators on one mechanism and supply).

    ``x``, ``pcoil`` (the plant's held coil voltages), ``ap``, ``paux``, ``draws``: the plant's arrays, in
    place; ``M[k]`` the mechanism channels at t_k. Returns the ticks run; ``status`` as :func:`bench_loop`.
    """
    na = ap.shape[0]
    coil = np.empty(na)
    cmd = np.empty(10)
    pts = np.empty((11, 2))
    mech = np.empty(M.shape[1])
    for k in range(k0, k1):
        code = _sense_and_control(k, dt, 0, na, x[:na], paux[0], paux[1], noise, sens, io, dem, kinds, fbp, ffp, cs,
                                  negate, vmax, coil, S, A, cmd, status)
        if code != OK:
            status[0] = code
            status[1] = k
            return k - k0
        for i in range(na):
            row = A[k, i]
            row[15] = x[i]
            row[16] = x[na + i]
            row[17] = x[2 * na + i]
            row[18] = x[3 * na + i]
            c = pcoil[i]
            vm = ap[i, 14]
            row[19] = vm if c > vm else (-vm if c < -vm else c)
        leg_outputs(mp, x[:na], pts, mech)
        M[k, :] = mech
        for i in range(na):
            pcoil[i] = coil[i]
            if aged[i]:
                ap[i, :] = AGE[i, k]
        if not advance_servo(x, pcoil, ap, sp, mp, mkind, h, nsteps, step_limit, paux, draws):
            status[0] = BAD_PLANT
            status[1] = k
            return k - k0 + 1
    return k1 - k0


# --------------------------------------------------------------------------------------------- driver
def compiled_support(rig, monitor=None) -> str | None:
    """None if ``simulate`` can run ``rig`` compiled, else the reason it runs the Python loop."""
    if monitor is not None:
        return 'the condition monitor runs on the Python loop'
    if rig.mechanism_type not in ('spring_mass', 'leg_links'):
        return f'no compiled loop for mechanism {rig.mechanism_type!r}'
    return None


def bench_demand_table(rig, n: int, dt: float) -> np.ndarray:
    """(n, 4) demand of the bench's sinusoid (3.12a) at t_k = k dt, equal to ``SinusoidDemand.sample(t_k)``.

    Vectorised with numpy's sin/cos (the libm functions on this platform); every 61st row and the last are
    checked against the scalar path, and on any difference the whole table is built by it.
    """
    from ehas_kinematics.plans.demand import SinusoidDemand
    dem = SinusoidDemand.from_settings(rig.demand)
    t = np.arange(n) * dt
    wt = dem.angular_frequency * t
    s, c = np.sin(wt), np.cos(wt)
    a, aw = dem.amplitude, dem.peak_velocity
    table = np.empty((n, 4))
    table[:, 0] = a * (1.0 - c)
    table[:, 1] = aw * s
    table[:, 2] = dem._aw2 * c
    table[:, 3] = -dem._aw3 * s
    probe = list(range(0, n, 61)) + ([n - 1] if n else [])
    for k in probe:
        if tuple(table[k]) != dem.sample(k * dt):
            return dem.sample_array(np.array([k * dt for k in range(n)]))
    return table


def _sensor_rows(rig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(noise (na, n, 3) drawn as SensorBank draws it, sensor rows (na, 8))."""
    na = len(rig.actuators)
    noise = np.empty((na, n, 3))
    sens = np.empty((na, SENS_WIDTH))
    for i, a in enumerate(rig.actuators):
        s = a.sensors
        noise[i] = np.random.default_rng(s.noise_seed + i).standard_normal((n, 3))
        sens[i] = (s.lvdt_voltage_min, s.lvdt_voltage_max, s.lvdt_range, s.lvdt_noise, s.pressure_range,
                   s.pressure_noise, s.flow_range, s.flow_noise)
    return noise, sens


def _io_row(io) -> np.ndarray:
    return np.array([2.0 * io.adc_range / (1 << io.adc_bits), (1 << (io.adc_bits - 1)) - 1,
                     2.0 * io.dac_range / (1 << io.dac_bits), (1 << (io.dac_bits - 1)) - 1], dtype=np.float64)


def _controller_rows(controllers):
    packs = [pack_controller(c) for c in controllers]
    kinds = np.array([p[0] for p in packs], dtype=np.int64)
    fbp = np.array([p[1] for p in packs])
    ffp = np.array([p[2] for p in packs])
    cs = np.array([p[3] for p in packs])
    negate = np.array([p[4] for p in packs], dtype=np.bool_)
    vmax = np.array([p[5] for p in packs])
    return kinds, fbp, ffp, cs, negate, vmax


@compiled
def accumulated_time(t: float, step: float, n: int) -> float:
    """``t`` after ``n`` additions of ``step``: the plant's clock as ``n`` calls of its ``advance`` leave it."""
    for _ in range(n):
        t += step
    return t


def _bench_ageing(plants: list[CylinderPlant], n: int, nsub: int) -> tuple[np.ndarray, np.ndarray]:
    """(aged flags, per-tick parameter vectors) at each plant's accumulated time, as ``CylinderPlant.advance``."""
    aged = np.array([p.ageing is not None for p in plants], dtype=np.bool_)
    age = np.zeros((len(plants), n if aged.any() else 0, plants[0].params.size))
    for i, p in enumerate(plants):
        if not aged[i]:
            continue
        params, t = p.params.copy(), p.time
        for k in range(n):
            apply_ageing(params, p.baseline, p.ageing, t)
            age[i, k] = params
            t += nsub * p.substep
    return aged, age


def _leg_ageing(plant: CoupledPlant, n: int, nsteps: int) -> tuple[np.ndarray, np.ndarray]:
    aged = np.array([a is not None for a in plant.ageing], dtype=np.bool_)
    age = np.zeros((len(plant.ageing), n if aged.any() else 0, plant.ap.shape[1]))
    for i, prof in enumerate(plant.ageing):
        if prof is None:
            continue
        row, t = plant.ap[i].copy(), plant.time
        for k in range(n):
            apply_ageing_servo(row, plant.baseline[i], prof, t)
            age[i, k] = row
            t += nsteps * plant.substep
    return aged, age


def _raise(status: np.ndarray, rig, lp, k_fail: int) -> None:
    code, k, i = (int(v) for v in status)
    if code == BAD_SENSOR:
        raise SimulationError(f'sensor voltage is not finite at tick {k}')
    if code == BAD_INPUT:
        raise SimulationError(f'controller input is not finite at tick {k}')
    if code == BAD_OUTPUT:
        raise SimulationError(f'{rig.controller.type} controller produced a non-finite voltage at tick {k}')
    raise SimulationError(f'plant state became non-finite at t = {(k + 1) * lp.dt:.6f} s (actuator {i})')


def loop_threads(lp, threads: int | None) -> int:
    """Threads the compiled loop of ``lp`` (a :class:`~ehas_bringup.offline.simulator.RigLoop`) runs in: a bench
    rig's ``threads`` (None: :func:`~ehas_plant.machine.usable_cores`) up to one per actuator; a coupled plant one."""
    if not isinstance(lp.plant, BenchPlant):
        return 1
    return max(1, min(len(lp.controllers), usable_cores() if threads is None else threads))


def bench_groups(actuators: int, threads: int) -> list[tuple[int, int]]:
    """``threads`` (at most one per actuator) contiguous ranges [i0, i1) covering the actuators, as even as may be."""
    m = max(1, min(threads, actuators))
    edges = [round(j * actuators / m) for j in range(m + 1)]
    return [(edges[j], edges[j + 1]) for j in range(m)]


def run_columns(rig, *, progress: bool = False, threads: int | None = None):
    """Run ``rig`` compiled; return (column names, array (n, columns), wall seconds, the loop objects).

    ``threads``: a bench rig's independent actuators split into that many ranges, each run through every tick
    by its own thread (the kernels release the GIL); the numbers are those of one thread. None: one per
    actuator up to the usable cores (:func:`~ehas_plant.machine.usable_cores`). The coupled leg and quadruped run in one."""
    from ..analysis.run_data import COLUMNS, column_names
    from .simulator import build_loop, tick_count
    lp = build_loop(rig)
    plant, dt = lp.plant, lp.dt
    n = tick_count(rig)
    na = len(rig.actuators)
    started = time.perf_counter()
    noise, sens = _sensor_rows(rig, n)
    io = _io_row(rig.io)
    kinds, fbp, ffp, cs, negate, vmax = _controller_rows(lp.controllers)
    # column-major, so that every recorded column is a contiguous view (no copy per column)
    S = np.empty((n, N_SHARED_COLS), order='F')
    A = np.empty((n, na, N_ACT_COLS), order='F')
    status = np.zeros(3, dtype=np.int64)
    chunk = 1000 if progress else max(n, 1)
    if isinstance(plant, BenchPlant):
        dem = np.empty((n, na, 4))
        table = bench_demand_table(rig, n, dt)
        for i in range(na):
            dem[:, i, :] = table
        acts = plant.actuators
        nsub = int(round(dt / plant.substep))
        X = np.array([a.x for a in acts])
        P = np.array([a.params for a in acts])
        AUX = np.array([a.aux for a in acts])
        aged, age = _bench_ageing(acts, n, nsub)
        wiring = np.array([a.wiring for a in acts])
        groups = bench_groups(na, loop_threads(lp, threads))
        statuses = [np.zeros(3, dtype=np.int64) for _ in groups]

        def ticks(j: int, k0: int, k1: int) -> int:
            i0, i1 = groups[j]
            return bench_loop(k0, k1, i0, i1, dt, X, P, AUX, acts[0].substep, nsub, wiring, aged, age, noise, sens,
                              io, dem, kinds, fbp, ffp, cs, negate, vmax, S, A, statuses[j])

        with ThreadPoolExecutor(len(groups)) if len(groups) > 1 else nullcontext() as pool:
            for k0 in range(0, n, chunk):
                k1 = min(n, k0 + chunk)
                if pool is None:
                    ticks(0, k0, k1)
                else:
                    list(pool.map(ticks, range(len(groups)), [k0] * len(groups), [k1] * len(groups)))
                failed = [st for st in statuses if st[0] != OK]
                if failed:
                    # the first failure a single pass would meet: the earliest tick, sensing and control before
                    # the plant step, then actuator order
                    first = min(failed, key=lambda st: (int(st[1]), int(st[0] == BAD_PLANT), int(st[2])))
                    _raise(first, rig, lp, int(first[1]))
                if progress:
                    sys.stderr.write(f'\rsim {rig.name} {rig.controller.type} {rig.frequency:g} Hz (compiled): '
                                     f'{k1 * dt:.1f}/{n * dt:.1f} s')
        for i, a in enumerate(acts):   # the objects end where the Python loop leaves them
            a.x[:], a.params[:], a.aux[:] = X[i], P[i], AUX[i]
            a.time = accumulated_time(a.time, nsub * a.substep, n)
        M = np.empty((n, 0), order='F')
        tdem = np.empty((n, 0), order='F')
        mech_ch: tuple[str, ...] = ()
    else:
        motion = lp.motion
        dem = np.empty((n, na, 4))
        tdem = np.empty((n, len(motion.task_channels)), order='F')
        for k in range(n):
            d, td = motion.sample(k * dt)
            dem[k] = np.reshape(d, (na, 4))
            tdem[k] = td
        mech_ch = tuple(plant.channels)
        M = np.empty((n, len(mech_ch)), order='F')
        nsteps = int(round(dt / plant.substep))
        aged, age = _leg_ageing(plant, n, nsteps)
        for k0 in range(0, n, chunk):
            k1 = min(n, k0 + chunk)
            ran = leg_loop(k0, k1, dt, plant.x, plant.coil, plant.ap, plant.sp, plant.mp, plant.kind, plant.substep,
                           nsteps, plant.step_limit, plant.aux, plant.draws, aged, age, noise, sens, io, dem, kinds,
                           fbp, ffp, cs, negate, vmax, S, A, M, status)
            if status[0] != OK:
                _raise(status, rig, lp, k0 + ran)
            if progress:
                sys.stderr.write(f'\rsim {rig.name} {rig.controller.type} (compiled): {k1 * dt:.1f}/{n * dt:.1f} s')
        plant.time = accumulated_time(plant.time, nsteps * plant.substep, n)
    if progress:
        sys.stderr.write('\n')
    for c, row in zip(lp.controllers, cs):
        unpack_controller_state(c, row)
    task = lp.task
    task_meas = task.channels if task is not None else ()
    task_channels = lp.motion.task_channels
    if na == 1 and not task_channels:
        names = list(COLUMNS)
        shared = dict(zip(('t', 'p_pump', 'q_pump', 'true_pp', 'true_qp'), S.T))
        from ..analysis.run_data import ACTUATOR_COLUMNS
        per = dict(zip(ACTUATOR_COLUMNS, A[:, 0, :].T))
        cols = {c: np.ascontiguousarray(shared[c] if c in shared else per[c]) for c in names}
    else:
        names = column_names(rig, task_channels, mech_ch, task_meas)
        series = [S[:, j] for j in range(N_SHARED_COLS)]
        series += [A[:, i, j] for i in range(na) for j in range(N_ACT_COLS)]
        series += [tdem[:, j] for j in range(tdem.shape[1])]
        if task is not None:
            y = A[:, :, 4]
            fk = np.asfortranarray(np.array([task.forward(y[k]) for k in range(n)]).reshape(n, len(task_meas)))
            series += [fk[:, j] for j in range(fk.shape[1])]
        series += [M[:, j] for j in range(M.shape[1])]
        cols = dict(zip(names, series, strict=True))
    wall = time.perf_counter() - started
    return cols, wall, lp


def simulate_compiled(rig, *, progress: bool = False, threads: int | None = None):
    """:func:`ehas_bringup.offline.simulator.simulate` through the compiled loop (a :class:`RunData`, the same columns;
    ``threads`` as :func:`run_columns`)."""
    from ..analysis.run_data import RunData
    from .simulator import tick_count
    cols, wall, lp = run_columns(rig, progress=progress, threads=threads)
    n = tick_count(rig)
    meta = {'wall_time_s': wall, 'realtime_factor': n * rig.timing.tick / wall if wall > 0 else float('inf'),
            'loop': 'compiled', 'threads': loop_threads(lp, threads)}
    return RunData(cols, rig, meta)
