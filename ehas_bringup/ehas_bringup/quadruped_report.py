"""The quadruped's indices and report (issue 10; spec manipulators 4.2-4.5, 5.1, 5.5). No rclpy.

:func:`evaluate_quadruped` scores a run (``ehas sim --rig quadruped``, or a recording through
``analysis.analyze``) over its scored part (after the settling hold, or after the initialization ramp and
the hold: ``QuadrupedPlanSettings.score_start``), in the ``--json`` shape under ``indices``:

* ``IAE_com_x``, ``IAE_com_z``, ``RMSE_com_z``: the centre of mass, demand (the body plan C_d plus the
  COM offset of the demanded strokes, spec 1.2) minus measured (``forward_kinematics``: C from the
  grounded feet plus the COM offset of the measured strokes);
* ``IAE_foot_x``, ``IAE_foot_z``: a foot relative to its moving anchor, r_j = F_j - a_j (2.12a-c; the
  thesis reports the feet this way), demand minus measured; the foot is the swinging one when the plan
  swings exactly one leg (the representative experiment: leg 4), else the worst of the four by
  IAE_x + IAE_z (``foot_leg`` says which); every foot's pair is under ``feet``;
* per valve ``IAE_<valve>`` (e = y_d - y), ``CE_<valve>``, ``TV_<valve>`` with V_max = 2 V (4.12a-g,
  spec 5.1; :func:`ehas_bringup.indices.leg_indices`);
* ``support_margin_min`` [m]: the margin of the COM's ground projection in the polygon of the grounded
  feet (spec 4.4, the plan's ``support_margin_kind``) over the grounded scored ticks: from the plant's
  true body position and foot positions when the run has them (the COM offset of the true strokes added,
  the body's small roll and pitch neglected [A]), else from the measured COM and the planned feet;
* ``foot_slip_max`` [m]: the largest horizontal displacement of a grounded foot from where it stood at the
  start of its stance interval (the plan's stance, within the scored part), from the plant's true foot
  positions; left out (with a note) when the run has none.

IAE normalisation [A] (the thesis gives no quadruped table): IAE_i = int |e_i| dt / (a n T) with a the
plan's amplitude: l_com/2 for the heave (the body's and every leg's reciprocation amplitude), s_f/2 for
the walks (the body's travel per body phase); n T the scored length.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .indices import leg_indices

__all__ = ['evaluate_quadruped', 'format_quadruped_result', 'index_amplitude', 'support_margin_run',
           'foot_slip']

LEGS = (1, 2, 3, 4)


def index_amplitude(plan) -> float:
    """The a of the IAE normalisation [m] (module doc) [A]."""
    return 0.5 * plan.heave_length if plan.type == 'heave' else 0.5 * plan.stride


def _plan(run):
    from ehas_kinematics.body_plans import quadruped_plan
    rig = run.rig
    return quadruped_plan(rig.plan, rig.mechanism.geometry)


def _true_strokes(run) -> np.ndarray:
    return np.column_stack([run[f'{a.name}/true_y'] for a in run.rig.actuators])


def support_margin_run(run, plan=None) -> tuple[np.ndarray, np.ndarray, str]:
    """(t, margin [m], source) over the run: NaN where the plan has fewer than three grounded feet or the robot is
    suspended (module doc for the point and the polygon)."""
    from ehas_kinematics.body_plans import _polygon_margin
    from ehas_kinematics.quadruped import centre_of_mass
    plan = plan or _plan(run)
    rig = run.rig
    t = run['t']
    cols = run.columns
    if 'true/body/x' in cols and 'true/foot_1/x' in cols:
        body = np.column_stack([run[f'true/body/{a}'] for a in 'xyz'])
        com = centre_of_mass(rig.mechanism.geometry, _true_strokes(run), body=body)
        feet = np.stack([np.column_stack([run[f'true/foot_{j}/{a}'] for a in 'xy']) for j in LEGS], axis=1)
        source = 'plant truth (body, feet) + COM offset of the true strokes'
    else:
        com = np.column_stack([run[f'com/{a}'] for a in 'xyz'])
        _, fd = plan.demand_array(t)
        feet = fd[:, :, 0, :2]
        source = 'measured COM, planned feet'
    margin = np.full(t.size, np.nan)
    idx = plan.phase_index_array(t)
    kind = rig.plan.support_margin_kind
    for i, ph in enumerate(plan.phases):
        legs = [j - 1 for j in LEGS if ph.stance[j - 1]]
        sel = idx == i
        if ph.suspended or len(legs) < 3 or not sel.any():
            continue
        margin[sel] = _polygon_margin(feet[sel][:, legs], com[sel, :2], kind)
    return t, margin, source


def foot_slip(run, mask: np.ndarray, plan=None) -> dict[int, np.ndarray] | None:
    """Per foot the horizontal slip [m] over the ticks of ``mask``: |xy(t) - xy(start of its stance interval)|
    while the plan grounds it (0 elsewhere); None when the run has no true foot positions."""
    if 'true/foot_1/x' not in run.columns:
        return None
    plan = plan or _plan(run)
    t = run['t']
    stance = plan.stance_array(t) & mask[:, None]
    susp = np.array([p.suspended for p in plan.phases])[plan.phase_index_array(t)]
    stance &= ~susp[:, None]
    out = {}
    for j in LEGS:
        x, y = run[f'true/foot_{j}/x'], run[f'true/foot_{j}/y']
        s = stance[:, j - 1]
        slip = np.zeros(t.size)
        start = np.flatnonzero(s & ~np.r_[False, s[:-1]])
        for k0 in start:
            k1 = k0 + int(np.argmin(s[k0:])) if not s[k0:].all() else t.size
            slip[k0:k1] = np.hypot(x[k0:k1] - x[k0], y[k0:k1] - y[k0])
        out[j] = slip
    return out


def evaluate_quadruped(run) -> dict[str, Any]:
    """The quadruped's indices (module doc) in the ``--json`` shape of ``ehas sim``."""
    from .simulator import scored
    rig = run.rig
    pl = rig.plan
    plan = _plan(run)
    m = scored(run)
    dt = rig.timing.tick
    a = index_amplitude(pl)
    err = {'com_x': run['com/x_d'][m] - run['com/x'][m], 'com_z': run['com/z_d'][m] - run['com/z'][m]}
    feet = {}
    for j in LEGS:
        ex = run[f'foot{j}/rx_d'][m] - run[f'foot{j}/rx'][m]
        ez = run[f'foot{j}/rz_d'][m] - run[f'foot{j}/rz'][m]
        feet[j] = (ex, ez)
    swinging = sorted({p.swing_leg for p in plan.phases if p.swing_leg})
    if len(swinging) == 1:
        leg, why = swinging[0], 'the swinging leg'
    else:
        leg = max(LEGS, key=lambda j: np.sum(np.abs(feet[j][0])) + np.sum(np.abs(feet[j][1])))
        why = 'the worst foot (IAE_x + IAE_z)'
    err['foot_x'], err['foot_z'] = feet[leg]
    names = [act.name for act in rig.actuators]
    for n in names:
        err[n] = run[f'{n}/error'][m]
    volts = {n: run[f'{n}/coil'][m] for n in names}
    idx = leg_indices(err, volts, np.abs(err['com_z']), dt, a)
    keys = ['IAE_com_x', 'IAE_com_z', 'RMSE_com_z', 'IAE_foot_x', 'IAE_foot_z']
    indices = {k: idx[k] for k in keys}
    t, margin, msource = support_margin_run(run, plan)
    mm = margin[m]
    if np.any(np.isfinite(mm)):
        kmin = int(np.nanargmin(mm))
        indices['support_margin_min'] = float(mm[kmin])
        support = {'t_min_s': float(t[m][kmin]), 'kind': pl.support_margin_kind, 'source': msource}
    else:
        support = {'note': 'no grounded phase with three or more feet in the scored part'}
    notes = []
    slip = foot_slip(run, m, plan)
    if slip is not None:
        indices['foot_slip_max'] = float(max(np.max(s) for s in slip.values()))
        slip_per = {f'foot_{j}': float(np.max(s)) for j, s in slip.items()}
    else:
        slip_per = {}
        notes.append('foot_slip_max left out: the run has no true foot positions (plant channels true/foot_j/*)')
    for n in names:
        indices[f'IAE_{n}'] = idx[f'IAE_{n}']
        indices[f'CE_{n}'] = idx[f'CE_{n}']
        indices[f'TV_{n}'] = idx[f'TV_{n}']
    out = {
        'rig': rig.name, 'mechanism': rig.mechanism_type, 'controller': rig.controller.type, 'plan': pl.type,
        'frequency_hz': pl.frequency if pl.type == 'heave' else None,
        'cycles': pl.cycles if pl.type == 'heave' else pl.gait_cycles if pl.type == 'static_walk' else 1,
        'phase_time_s': pl.phase_time if pl.type != 'heave' else None,
        'score_start_s': rig.score_start, 'scored_s': float(m.sum() * dt), 'amplitude_m': a,
        'foot_leg': leg, 'foot_leg_is': why,
        'indices': indices,
        'feet': {f'foot_{j}': {'IAE_x': idx_of(e[0], dt, a), 'IAE_z': idx_of(e[1], dt, a)} for j, e in feet.items()},
        'RMSE_com_x': idx['RMSE_com_x'], 'RMSE_foot_x': idx['RMSE_foot_x'], 'RMSE_foot_z': idx['RMSE_foot_z'],
        'support': support, 'foot_slip_per_foot_m': slip_per,
        'max_abs_error_m': {n: float(np.max(np.abs(err[n]))) for n in names},
        'ticks': len(run), 'scored_ticks': int(m.sum()),
    }
    if notes:
        out['notes'] = notes
    return out


def idx_of(e: np.ndarray, dt: float, a: float) -> float:
    """IAE = sum |e| dt / (a n T) (4.12a) of one error series."""
    return float(np.sum(np.abs(e)) * dt / (a * e.size * dt))


def format_quadruped_result(res: dict[str, Any]) -> str:
    """Human-readable lines of :func:`evaluate_quadruped` (mm, x10^3 as the leg's Table 4.1)."""
    i = res['indices']
    head = (f"{res['rig']} {res['controller']} {res['plan']}"
            + (f" {res['frequency_hz']:g} Hz x {res['cycles']:g} cycles" if res['frequency_hz'] else
               f" T = {res['phase_time_s']:g} s per phase")
            + f" (scored {res['scored_s']:g} s from {res['score_start_s']:g} s; a = {res['amplitude_m'] * 1e3:g} mm)")
    lines = [head,
             f"  COM: IAE_x x10^3 {i['IAE_com_x'] * 1e3:.2f}  IAE_z x10^3 {i['IAE_com_z'] * 1e3:.2f}  "
             f"RMSE_z {i['RMSE_com_z'] * 1e3:.3f} mm",
             f"  foot {res['foot_leg']} ({res['foot_leg_is']}): IAE_x x10^3 {i['IAE_foot_x'] * 1e3:.2f}  "
             f"IAE_z x10^3 {i['IAE_foot_z'] * 1e3:.2f}"]
    if 'support_margin_min' in i:
        lines.append(f"  support margin min {i['support_margin_min'] * 1e3:.2f} mm at {res['support']['t_min_s']:.3f} s"
                     f" ({res['support']['kind']})")
    if 'foot_slip_max' in i:
        lines.append(f"  foot slip max {i['foot_slip_max'] * 1e3:.3f} mm")
    valves = [k[4:] for k in i if k.startswith('IAE_') and k[4:].split('_')[0] in ('lower', 'upper', 'transverse')]
    for v in valves:
        lines.append(f"  {v:13s} IAE x10^3 {i[f'IAE_{v}'] * 1e3:7.2f}  CE x10^3 {i[f'CE_{v}'] * 1e3:8.2f}  "
                     f"TV {i[f'TV_{v}']:.3f} V s")
    for n in res.get('notes', []):
        lines.append(f'  note: {n}')
    return '\n'.join(lines)
