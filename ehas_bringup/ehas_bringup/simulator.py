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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ehas_control.controllers import make_controller
from ehas_control.monitoring import ConditionMonitor, demand_phase
from ehas_kinematics.demand import SinusoidDemand
from ehas_plant.cylinder_plant import CylinderPlant
from ehas_plant.io_module import IOModule
from ehas_plant.rig import Actuator, Rig
from ehas_plant.sensors import SensorBank

from .indices import power_saved, tracking_indices

__all__ = ['RigStages', 'build_stages', 'simulate', 'RunData', 'evaluate', 'COLUMNS']

COLUMNS = ('t', 'yd', 'yd1', 'yd2', 'yd3', 'y', 'p_pump', 'q_pump', 'voltage', 'coil', 'v_f0', 'v_fl',
           'v_fbeta', 'v_b', 'error', 'p_pump_est', 'p_cap_est', 'p_rod_est',
           'true_y', 'true_v', 'true_pc', 'true_pr', 'true_pp', 'true_qp', 'spool')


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
    """Build plant, sensors, I/O, controller and demand of one actuator from the rig."""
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
class RunData:
    """Per-tick signals of a run (SI), keyed by :data:`COLUMNS`, plus the run's settings."""

    columns: dict[str, np.ndarray]
    rig: Rig
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def __len__(self) -> int:
        return len(self.columns['t'])


def tick_count(rig: Rig) -> int:
    """Number of ticks in a run of ``rig.demand.cycles`` cycles."""
    return int(round(rig.demand.duration / rig.timing.tick))


def simulate(rig: Rig, *, progress: bool = False, monitor: ConditionMonitor | None = None) -> RunData:
    """Run the rig's loop offline for ``rig.demand.cycles`` cycles from rest.

    ``monitor``: a :class:`~ehas_control.monitoring.ConditionMonitor` fed every tick as the
    controller node feeds it; its per-cycle statuses land in ``meta['condition']``.
    """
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
            sys.stderr.write(f'\rsim {rig.name} {rig.controller.type} {rig.demand.frequency:g} Hz: '
                             f'{(k + 1) * dt:.1f}/{n * dt:.1f} s')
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


def evaluate(run: RunData) -> dict[str, Any]:
    """Indices (3.17a-d) and power saved (3.17e) of a run, in the ``--json`` shape of ``ehas sim``."""
    rig = run.rig
    act = rig.actuators[0]
    idx = tracking_indices(run['error'], run['coil'], rig.timing.tick, rig.demand.amplitude,
                           act.plant.valve.max_voltage)
    pw = power_saved(run['p_pump'], run['q_pump'], act.plant.pump.nominal_flow, act.plant.pump.relief_pressure)
    return {
        'rig': rig.name, 'controller': rig.controller.type, 'frequency_hz': rig.demand.frequency,
        'cycles': rig.demand.cycles, 'pump_mode': rig.pump_mode,
        'indices': {k: idx[k] for k in ('IAE', 'ISCE', 'IADE', 'IADCE')},
        'rmse_m': idx['RMSE'],
        'max_abs_error_m': float(np.max(np.abs(run['error']))),
        'power_saved_w': pw['power_saved_w'], 'pump_power_w': pw['pump_power_w'], 'fd_power_w': pw['fd_power_w'],
        'ticks': len(run),
    }
