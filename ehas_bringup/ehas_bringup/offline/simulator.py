"""Offline simulator: the graph's tick sequence on the same core objects, without ROS.

One tick k (t_k = k dt), exactly as the lockstep graph runs it:

1. plant       sensor voltages sampled at t_k (LVDT, pump pressure, pump flow)   -> /ehas/sensors
2. io_module   A/D + scaling to SI                                               -> /ehas/measurements
3. planner     demand (y_d, y_d', y_d'', y_d''') at t_k                         -> /ehas/demand
4. controller  voltage command and its components                               -> /ehas/<valve>/command
5. io_module   clamp + D/A                                                       -> /ehas/coil
6. plant       holds the coil voltage over [t_k, t_k+1) and advances; t_{k+1}   -> /clock

Because every stage is the same object doing the same arithmetic in the same
order, a lockstep run of the graph reproduces this simulator sample for sample.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from ehas_control.laws.controllers import make_controller
from ehas_control.monitoring.monitor import ConditionMonitor, demand_phase
from ehas_kinematics.plans.demand import SinusoidDemand
from ehas_control.laws.phased import PhasedController, make_valve_controller
from ehas_kinematics.plans.motion import (controller_phases, foothold_registration, make_motion_plan,
                                          make_task_kinematics)
from ehas_plant.physics.cylinder_plant import CylinderPlant
from ehas_plant.io.crio import IOModule, RigIO
from ehas_plant.physics.plant import make_plant
from ehas_plant.rig.description import Actuator, Rig
from ehas_plant.io.sensors import RigSensors, SensorBank

from ..analysis.run_data import COLUMNS, RunData, column_names

__all__ = ['RigStages', 'build_stages', 'simulate', 'RigLoop', 'build_loop', 'tick_count']


@dataclass
class RigStages:
    """The core objects of one actuator's loop, as the nodes build them."""

    actuator: Actuator
    plant: CylinderPlant
    sensors: SensorBank
    io: IOModule
    controller: Any
    demand: SinusoidDemand
    dt: float


def build_stages(rig: Rig, actuator_index: int = 0) -> RigStages:
    """Build plant, sensors, I/O, controller and demand of one actuator of a bench rig."""
    act = rig.actuators[actuator_index]
    dt = rig.timing.tick
    plant = CylinderPlant(act.plant, act.effects, pump_mode=rig.pump_mode, substep=rig.timing.plant_substep,
                          ageing=act.ageing)
    sensors = SensorBank(act.sensors, seed_offset=actuator_index)
    io = IOModule(rig.io, act.sensors, act.plant.valve.max_voltage)
    model = rig.controller_model(act)
    controller = make_controller(rig.controller, model, dt)
    demand = SinusoidDemand.from_settings(rig.demand)
    return RigStages(act, plant, sensors, io, controller, demand, dt)


@dataclass
class RigLoop:
    """The core objects of a whole rig's loop, as the nodes build them: plant (actuators + mechanism +
    supply), sensors, the I/O module, one controller per valve, the motion plan and the task-space
    forward kinematics (None on the bench)."""

    rig: Rig
    plant: Any
    sensors: RigSensors
    io: RigIO
    controllers: list[Any]
    motion: Any
    task: Any
    dt: float


def build_loop(rig: Rig) -> RigLoop:
    """Build every stage of ``rig``'s loop (the motion plan is checked at every tick first)."""
    dt = rig.timing.tick
    phases = controller_phases(rig)       # the plan's per-phase laws (the quadruped; ehas_control.laws.phased)
    plant = make_plant(rig)
    holding = getattr(plant, 'holding_voltage', None)
    controllers = [make_valve_controller(rig, a, phases, dt, holding) for a in rig.actuators]
    return RigLoop(rig, plant, RigSensors(rig.actuators), RigIO(rig.io, rig.actuators), controllers,
                   make_motion_plan(rig), make_task_kinematics(rig), dt)


def tick_count(rig: Rig) -> int:
    """Number of ticks in a run of the rig's cycles."""
    return int(round(rig.duration / rig.timing.tick))


def simulate(rig: Rig, *, progress: bool = False, monitor: ConditionMonitor | None = None,
             compiled: bool = True, threads: int | None = None) -> RunData:
    """Run the rig's loop offline for its cycles from rest.

    ``monitor``: a :class:`~ehas_control.monitoring.monitor.ConditionMonitor` fed every tick as the
    controller node feeds it (one-actuator rigs); its per-cycle statuses land in ``meta['condition']``.
    ``compiled``: run the ticks in one compiled loop (:mod:`ehas_bringup.offline.compiled_loop`, the same columns
    bit for bit) where it supports the rig and no monitor is given; ``False``: the Python loop (the reference).
    ``threads``: of the compiled loop of a rig of independent benches (None: one per actuator up to the usable
    cores; the same numbers with any count; :func:`~ehas_bringup.offline.compiled_loop.run_columns`).
    """
    if compiled:
        from .compiled_loop import compiled_support, simulate_compiled
        if compiled_support(rig, monitor) is None:
            return simulate_compiled(rig, progress=progress, threads=threads)
    if len(rig.actuators) == 1 and rig.plan is None:
        return _simulate_bench(rig, progress=progress, monitor=monitor)
    if monitor is not None:
        raise ValueError('the condition monitor runs on one-actuator rigs only')
    return _simulate_rig(rig, progress=progress)


def _progress(rig: Rig, k: int, n: int, dt: float) -> None:
    sys.stderr.write(f'\rsim {rig.name} {rig.controller.type} {rig.frequency:g} Hz: {(k + 1) * dt:.1f}/{n * dt:.1f} s')


def _simulate_rig(rig: Rig, *, progress: bool = False) -> RunData:
    """Any rig: the sensors, I/O, controllers, plan and plant of :func:`build_loop`, one tick at a time."""
    lp = build_loop(rig)
    names = [a.name for a in rig.actuators]
    na = len(names)
    plant, sensors, io, ctls, motion, task, dt = lp.plant, lp.sensors, lp.io, lp.controllers, lp.motion, lp.task, lp.dt
    task_meas = task.channels if task is not None else ()
    mech_ch = tuple(plant.outputs().mechanism)
    cols = column_names(rig, motion.task_channels, mech_ch, task_meas)
    n = tick_count(rig)
    out = np.empty((n, len(cols)))
    started = time.perf_counter()
    coil = np.zeros(na)
    phased = [c for c in ctls if isinstance(c, PhasedController)]   # told the tick first (lockstep: stamp // tick)
    observe = motion.observe if foothold_registration(motion) is not None else None
    for k in range(n):
        t = k * dt
        truth = plant.outputs()
        meas = io.measure(sensors.sample(truth.position, truth.pump_pressure, truth.pump_flow))
        dem, tdem = motion.sample(t)
        row = [t, meas[-2], meas[-1], truth.pump_pressure, truth.pump_flow]
        for c in phased:
            c.select(k)
        for i in range(na):
            d = dem[4 * i:4 * i + 4]
            cmd = ctls[i].update((d[0], d[1], d[2], d[3]), meas[i])
            coil[i] = io.modules[i].output(cmd.voltage)
            row += [d[0], d[1], d[2], d[3], meas[i], cmd.voltage, coil[i], cmd.v_f0, cmd.v_fl, cmd.v_fbeta, cmd.v_b,
                    cmd.error, cmd.p_pump_est, cmd.p_cap_est, cmd.p_rod_est, truth.position[i], truth.velocity[i],
                    truth.cap_pressure[i], truth.rod_pressure[i], truth.spool[i]]
        row += tdem
        if observe is not None:
            observe(k, meas)             # the planner's foothold registration: for the demands after tick k
        if task is not None:
            row += task.forward(meas, k)
        row += [truth.mechanism[c] for c in mech_ch]
        out[k] = row
        plant.advance(coil, dt)
        if progress and (k + 1) % 1000 == 0:
            _progress(rig, k, n, dt)
    if progress:
        sys.stderr.write('\n')
    wall = time.perf_counter() - started
    meta = {'wall_time_s': wall, 'realtime_factor': n * dt / wall if wall > 0 else float('inf')}
    return RunData({c: out[:, j].copy() for j, c in enumerate(cols)}, rig, meta)


def _simulate_bench(rig: Rig, *, progress: bool = False, monitor: ConditionMonitor | None = None) -> RunData:
    """The one-actuator bench (its compiled kernel called directly: the figures of the issue-2 bench)."""
    st = build_stages(rig)
    conditions = []
    amp, freq = rig.demand.amplitude, rig.demand.frequency
    n = tick_count(rig)
    out = {c: np.empty(n) for c in COLUMNS}
    plant, sensors, io, ctl, dem, dt = st.plant, st.sensors, st.io, st.controller, st.demand, st.dt
    started = time.perf_counter()
    t = 0.0
    for k in range(n):
        t = k * dt
        truth = plant.outputs()
        meas = io.measure(sensors.sample(truth.position, truth.pump_pressure, truth.pump_flow))
        d = dem.sample(t)
        cmd = ctl.update(d, meas.position)
        coil = io.output(cmd.voltage)
        if monitor is not None:
            status = monitor.update(t, demand_phase(d, amp, freq), cmd)
            if status is not None:
                conditions.append(status)
        row = (t, d[0], d[1], d[2], d[3], meas.position, meas.pump_pressure, meas.pump_flow, cmd.voltage, coil,
               cmd.v_f0, cmd.v_fl, cmd.v_fbeta, cmd.v_b, cmd.error, cmd.p_pump_est, cmd.p_cap_est, cmd.p_rod_est,
               truth.position, truth.velocity,
               truth.cap_pressure, truth.rod_pressure, truth.pump_pressure, truth.pump_flow, truth.spool)
        for c, v in zip(COLUMNS, row):
            out[c][k] = v
        plant.advance(coil, dt)
        if progress and (k + 1) % 1000 == 0:
            _progress(rig, k, n, dt)
    if progress:
        sys.stderr.write('\n')
    wall = time.perf_counter() - started
    meta = {'wall_time_s': wall, 'realtime_factor': n * dt / wall if wall > 0 else float('inf')}
    if monitor is not None:
        last = monitor.finish(t)
        if last is not None:
            conditions.append(last)
        meta['condition'] = conditions
    return RunData(out, rig, meta)
