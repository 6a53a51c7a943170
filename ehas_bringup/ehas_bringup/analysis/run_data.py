"""A run's per-tick signals (:class:`RunData`, keyed by :func:`column_names`) and their indices
(:func:`evaluate`: thesis 3.17a-e on the bench, Table 4.1's 4.12a-g on the leg, the quadruped's in
:mod:`ehas_bringup.reports.quadruped`).

The offline simulator fills a RunData tick by tick; :mod:`ehas_bringup.analysis.run` fills one from a
recording. Nothing here imports the plant or numba, so the analysis of a recorded run starts quickly.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ehas_plant.errors import RigError
from ehas_plant.rig.description import Rig

from .indices import leg_indices, power_saved, tracking_indices

__all__ = ['COLUMNS', 'SHARED_COLUMNS', 'ACTUATOR_COLUMNS', 'column_names', 'RunData', 'evaluate', 'scored',
           'evaluate_leg', 'evaluate_bank', 'LEG_SUFFIX']

COLUMNS = ('t', 'yd', 'yd1', 'yd2', 'yd3', 'y', 'p_pump', 'q_pump', 'voltage', 'coil', 'v_f0', 'v_fl',
           'v_fbeta', 'v_b', 'error', 'p_pump_est', 'p_cap_est', 'p_rod_est',
           'true_y', 'true_v', 'true_pc', 'true_pr', 'true_pp', 'true_qp', 'spool')
#: the columns shared by every actuator (time, the one pump's measured and true pressure and flow)
SHARED_COLUMNS = ('t', 'p_pump', 'q_pump', 'true_pp', 'true_qp')
#: the columns of one actuator; on a rig with several actuators they are keyed ``<actuator>/<column>``
ACTUATOR_COLUMNS = tuple(c for c in COLUMNS if c not in SHARED_COLUMNS)


def column_names(rig: Rig, task_channels: tuple[str, ...] = (), mechanism_channels: tuple[str, ...] = (),
                 measured_task: tuple[str, ...] = ()) -> list[str]:
    """Every column of a run of ``rig``: :data:`COLUMNS` on a one-actuator rig; on a rig with several, the
    shared columns, ``<actuator>/<column>`` for each actuator, then the task-space demand (``<ch>_d``), the
    task space measured through the forward kinematics and the true mechanism outputs (``true/<ch>``)."""
    names = [a.name for a in rig.actuators]
    if len(names) == 1 and not task_channels:
        return list(SHARED_COLUMNS) + list(ACTUATOR_COLUMNS)   # the names of COLUMNS, in the loop's row order
    cols = list(SHARED_COLUMNS) + [f'{n}/{c}' for n in names for c in ACTUATOR_COLUMNS]
    return cols + [f'{c}_d' for c in task_channels] + list(measured_task) + [f'true/{c}' for c in mechanism_channels]


@dataclass
class RunData:
    """Per-tick signals of a run (SI), keyed by :func:`column_names`, plus the run's settings."""

    columns: dict[str, np.ndarray]
    rig: Rig
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def __len__(self) -> int:
        return len(self.columns['t'])

    def actuator(self, name: str) -> dict[str, np.ndarray]:
        """One actuator's columns under the plain names of :data:`COLUMNS` (shared columns included)."""
        if f'{name}/y' not in self.columns:
            if name != self.rig.actuators[0].name:
                raise KeyError(f'no actuator {name!r} in this run')
            return self.columns
        out = {c: self.columns[c] for c in SHARED_COLUMNS}
        out.update({c: self.columns[f'{name}/{c}'] for c in ACTUATOR_COLUMNS})
        return out


def evaluate(run: RunData) -> dict[str, Any]:
    """Indices (3.17a-d) and power saved (3.17e) of a run, in the ``--json`` shape of ``ehas sim``;
    on the leg Table 4.1's indices (4.12a-g)."""
    rig = run.rig
    if rig.plan is not None and not scored(run).any():
        end = float(run['t'][-1]) if len(run) else 0.0
        raise RigError(f'the run ends at t = {end:.3f} s, before its scored plan starts at {rig.score_start:g} s '
                       f'(the settling hold plan.settle_time or the walk\'s initialization): no indices to give')
    if rig.mechanism_type == 'quadruped_body':
        from ..reports.quadruped import evaluate_quadruped
        return evaluate_quadruped(run)
    if rig.plan is not None:
        return evaluate_leg(run)
    if len(rig.actuators) > 1:
        return evaluate_bank(run)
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


#: the leg's actuators and the index suffixes of Table 4.1
LEG_SUFFIX = {'lower': 'l', 'upper': 'u'}


def scored(run: RunData) -> np.ndarray:
    """Mask of the scored ticks: the plan's n T after its settling hold (every tick on the bench)."""
    t = run['t']
    start = run.rig.score_start
    return (t >= start - 1e-9) & (t < start + run.rig.plan.duration - 1e-9) if run.rig.plan is not None \
        else np.ones(t.size, dtype=bool)


def evaluate_leg(run: RunData) -> dict[str, Any]:
    """Table 4.1 (4.12a-g) of a leg run over its scored n T, in the ``--json`` shape of ``ehas sim``."""
    rig = run.rig
    plan = rig.plan
    m = scored(run)
    xd, zd, x, z = (run[c][m] for c in ('foot/x_d', 'foot/z_d', 'foot/x', 'foot/z'))
    foot_error = np.hypot(xd - x, zd - z)
    amplitude = plan.vertical_stroke / 2 if plan.type == 'vertical' else plan.circle_radius
    rho = None
    if plan.type == 'circle':
        from ehas_kinematics.plans.foot import foot_plan
        fp = foot_plan(plan, rig.mechanism.geometry)
        cx, cz = fp.sample(0.0)[0], fp.z_c
        rho = np.hypot(xd - cx, zd - cz) - np.hypot(x - cx, z - cz)
    err = {LEG_SUFFIX[a.name]: run[f'{a.name}/error'][m] for a in rig.actuators}
    volts = {LEG_SUFFIX[a.name]: run[f'{a.name}/coil'][m] for a in rig.actuators}
    idx = leg_indices(err, volts, foot_error, rig.timing.tick, amplitude, rho)
    return {
        'rig': rig.name, 'controller': rig.controller.type, 'plan': plan.type, 'frequency_hz': plan.frequency,
        'cycles': plan.cycles, 'amplitude_m': amplitude, 'settle_time_s': plan.settle_time,
        'indices': {k: idx[k] for k in ('IAE_f', 'RMSE_f', 'IAE_l', 'RMSE_l', 'IAE_u', 'RMSE_u', 'CE_l', 'CE_u',
                                        'TV_l', 'TV_u')},
        'foot': {'RMSE_fx': float(np.sqrt(np.mean((xd - x) ** 2))), 'RMSE_fz': float(np.sqrt(np.mean((zd - z) ** 2))),
                 **({k: idx[k] for k in ('IAE_rho', 'RMSE_rho', 'max_abs_rho')} if rho is not None else {})},
        'max_abs_error_m': {a.name: float(np.max(np.abs(run[f'{a.name}/error'][m]))) for a in rig.actuators},
        'ticks': len(run), 'scored_ticks': int(m.sum()),
    }


def evaluate_bank(run: RunData) -> dict[str, Any]:
    """A bank of independent benches (``bench_bank``): the indices (3.17a-d) of every valve, and the worst IAE."""
    rig = run.rig
    per = {}
    for a in rig.actuators:
        c = run.actuator(a.name)
        idx = tracking_indices(c['error'], c['coil'], rig.timing.tick, rig.demand.amplitude, a.plant.valve.max_voltage)
        per[a.name] = {k: idx[k] for k in ('IAE', 'ISCE', 'IADE', 'IADCE')}
    return {'rig': rig.name, 'controller': rig.controller.type, 'frequency_hz': rig.demand.frequency,
            'cycles': rig.demand.cycles, 'valves': len(rig.actuators), 'indices_per_valve': per,
            'indices': {'IAE_max': max(v['IAE'] for v in per.values())}, 'ticks': len(run)}
