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
  spec 5.1; :func:`ehas_bringup.analysis.indices.leg_indices`);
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

from ..analysis.indices import leg_indices

__all__ = ['evaluate_quadruped', 'format_quadruped_result', 'index_amplitude', 'support_margin_run',
           'foot_slip', 'REPORT_RUNS', 'REPORT_RUN_OPTIONS', 'claims', 'quadruped_report']

LEGS = (1, 2, 3, 4)


def index_amplitude(plan) -> float:
    """The a of the IAE normalisation [m] (module doc) [A]."""
    return 0.5 * plan.heave_length if plan.type == 'heave' else 0.5 * plan.stride


def _plan(run):
    from ehas_kinematics.plans.body import quadruped_plan
    rig = run.rig
    return quadruped_plan(rig.plan, rig.mechanism.geometry)


def _true_strokes(run) -> np.ndarray:
    return np.column_stack([run[f'{a.name}/true_y'] for a in run.rig.actuators])


def support_margin_run(run, plan=None) -> tuple[np.ndarray, np.ndarray, str]:
    """(t, margin [m], source) over the run: NaN where the plan has fewer than three grounded feet or the robot is
    suspended (module doc for the point and the polygon)."""
    from ehas_kinematics.plans.body import _polygon_margin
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
    from ..analysis.run_data import scored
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


# ---------------------------------------------------------------- the report (./ehas report --rig quadruped)

#: the report's runs: (key, plan, controller, heave frequency or None)
REPORT_RUNS = (('heave_0.1_pid', 'heave', 'pid', 0.1), ('heave_0.1_osffpid', 'heave', 'osffpid', 0.1),
               ('heave_0.2_pid', 'heave', 'pid', 0.2), ('heave_0.2_osffpid', 'heave', 'osffpid', 0.2),
               ('walk_pid', 'walk_representative', 'pid', None), ('walk_osffpid', 'walk_representative', 'osffpid', None),
               ('static_walk_osffpid', 'static_walk', 'osffpid', None),
               ('static_walk_pid_registered', 'static_walk', 'pid', None))
#: the plan options [A] of a report run beyond its plan and law: the static walk that meets the issue's
#: support and slip criteria, with body sway and the footholds registered at touchdown (docs/quadruped.md)
REPORT_RUN_OPTIONS = {'static_walk_pid_registered': {'plan.static_walk_sway': 0.08,
                                                     'plan.foothold_registration': 'touchdown'}}


def _claim(text: str, ok: bool | None, figure: str, shown: str) -> dict[str, Any]:
    return {'claim': text, 'verdict': 'not decided' if ok is None else ('holds' if ok else 'does not hold'),
            'figure': figure, 'emulation': shown}


def claims(res: dict[str, dict[str, Any]], runs: dict[str, Any]) -> list[dict[str, Any]]:
    """The spec 5.5 claims (and the issue's must-shows) beside what the runs show; a claim whose runs are
    missing is 'not decided'."""
    out = []

    def i(key, name):
        return res[key]['indices'][name] if key in res else None

    for f in ('0.1', '0.2'):
        a, b = i(f'heave_{f}_osffpid', 'IAE_com_z'), i(f'heave_{f}_pid', 'IAE_com_z')
        out.append(_claim(f'heave {f} Hz: OSFFPID tracks the COM height better than PID', None if a is None or b is None
                          else a < b, 'heave_tracking.png', f'IAE_com_z OSFFPID {a!r} vs PID {b!r}'))
    for law in ('pid', 'osffpid'):
        a, b = i(f'heave_0.1_{law}', 'IAE_com_z'), i(f'heave_0.2_{law}', 'IAE_com_z')
        out.append(_claim(f'heave: errors grow with frequency ({law.upper()})', None if a is None or b is None
                          else b > a, 'heave_tracking.png', f'IAE_com_z 0.1 Hz {a!r}, 0.2 Hz {b!r}'))
    for k in ('IAE_com_x', 'IAE_com_z', 'IAE_foot_x', 'IAE_foot_z'):
        a, b = i('walk_osffpid', k), i('walk_pid', k)
        out.append(_claim(f'walk: OSFFPID below PID in {k}', None if a is None or b is None else a < b, 'walk.png',
                          f'{k} OSFFPID {a!r} vs PID {b!r}'))
    for law in ('pid', 'osffpid'):
        key = f'walk_{law}'
        if key in res:
            c = res[key]['indices']['IAE_com_x'] + res[key]['indices']['IAE_com_z']
            f_ = res[key]['indices']['IAE_foot_x'] + res[key]['indices']['IAE_foot_z']
            out.append(_claim(f'walk ({law.upper()}): the COM tracks slightly better than the foot', c < f_,
                              'walk.png', f'IAE_com x+z {c:.4g} vs IAE_foot x+z {f_:.4g}'))
    if 'walk_osffpid' in runs and 'walk_pid' in runs:
        tail = {}
        for law in ('pid', 'osffpid'):
            r = runs[f'walk_{law}']
            t, e = r['t'], np.abs(r['com/z_d'] - r['com/z'])
            end = r.rig.score_start + r.rig.plan.duration
            tail[law] = (float(np.mean(e[(t >= r.rig.score_start) & (t < r.rig.score_start + 1.0)])),
                         float(np.mean(e[(t >= end - 1.0) & (t < end)])))
        ok = tail['osffpid'][1] < 0.5 * tail['osffpid'][0] and tail['pid'][1] > 0.5 * tail['pid'][0]
        out.append(_claim('walk: the COM height error dies out under OSFFPID, PID leaves a residual', ok, 'walk.png',
                          'mean |e_com_z| first / last second [m]: ' + ', '.join(
                              f'{k.upper()} {v[0]:.3g} / {v[1]:.3g}' for k, v in tail.items())))
    if 'walk_osffpid' in runs:
        r = runs['walk_osffpid']
        t = r['t']
        sw = (t >= r.rig.score_start + r.rig.plan.phase_time + r.rig.plan.dwell)
        sd = {n: float(np.std(r[f'{n}/error'][sw])) for n in (a.name for a in r.rig.actuators)}
        leg4 = max(sd['lower_4'], sd['upper_4'])
        others = max(v for n, v in sd.items() if not n.endswith('_4') and not n.startswith('transverse'))
        out.append(_claim("walk: leg 4's actuator errors vary during its swing, the others' stay nearly constant",
                          leg4 > 2.0 * others, 'voltages.png', f'std of e in the swing: leg 4 {leg4:.3g} m, '
                                                               f'others max {others:.3g} m'))
        k = int(round(r.rig.plan.init_time / r.rig.timing.tick))
        worst = max(abs(float(r[f'{a.name}/error'][k])) for a in r.rig.actuators)
        out.append(_claim('initialization: all pistons reach their ramp targets within T_i', worst < 1e-3, 'walk.png',
                          f'largest |e| at t = T_i: {worst * 1e3:.3f} mm'))
    if 'static_walk_osffpid' in res:
        s = res['static_walk_osffpid']['indices']
        m, slip = s.get('support_margin_min'), s.get('foot_slip_max')
        out.append(_claim('static walk: the support margin stays positive throughout', None if m is None else m > 0.0,
                          'support.png', f'support_margin_min {m!r} m'))
        out.append(_claim('static walk: no stance foot slips more than 1 mm', None if slip is None else slip <= 1e-3,
                          'support.png', f'foot_slip_max {slip!r} m'))
    if 'static_walk_pid_registered' in res:
        s = res['static_walk_pid_registered']['indices']
        m, slip = s.get('support_margin_min'), s.get('foot_slip_max')
        opts = ', '.join(f'{k}={v}' for k, v in REPORT_RUN_OPTIONS['static_walk_pid_registered'].items())
        ok = None if m is None or slip is None else (m > 0.0 and slip <= 1e-3)
        out.append(_claim(f'static walk under PID with {opts} [A]: the support margin stays positive and no stance '
                          f'foot slips more than 1 mm', ok, 'quadruped_report.json',
                          f'support_margin_min {m!r} m, foot_slip_max {slip!r} m'))
    return out


def plot_quadruped_run(run, out) -> str:
    """PNG of one quadruped run (``./ehas run``/``analyze``): COM x and z, demand against the FK of the LVDTs, and
    every valve's stroke error and coil voltage, lower / upper / transverse in their own rows."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from ..analysis.run import save_png
    t = run['t']
    fig, ax = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    for a, c in zip(ax[:2], ('x', 'z')):
        a.plot(t, run[f'com/{c}_d'] * 1e3, 'k:', lw=1.2, label='demand')
        a.plot(t, run[f'com/{c}'] * 1e3, lw=0.9, label='measured (FK of the LVDTs)')
        a.set_ylabel(f'COM {c} [mm]')
        a.legend(fontsize=8)
    kinds = ('lower', 'upper', 'transverse')
    for a in run.rig.actuators:
        kind = a.name.rsplit('_', 1)[0]
        row = ax[2] if kind in ('lower', 'upper') else ax[3]
        col = run.actuator(a.name)
        row.plot(t, col['error'] * 1e3, lw=0.7, label=a.name)
        ax[4].plot(t, col['coil'], lw=0.7, ls='-' if kind == kinds[0] else ('--' if kind == kinds[1] else ':'),
                   label=a.name)
    ax[2].set_ylabel('lower, upper error [mm]')
    ax[3].set_ylabel('transverse error [mm]')
    ax[4].set_ylabel('coil voltage [V]')
    ax[4].set_xlabel('t [s] (dotted: the scored plan starts)')
    for a in ax:
        a.grid(True, alpha=0.3)
        a.axvline(run.rig.score_start, color='0.5', ls=':', lw=0.8)
    for a in ax[2:]:
        a.legend(fontsize=6, ncol=6)
    rg = run.rig
    freq = f' {rg.plan.frequency:g} Hz' if rg.plan.type == 'heave' else ''
    fig.suptitle(f'{rg.name} {rg.controller.type.upper()} {rg.plan.type}{freq}')
    return save_png(fig, out / 'run.png')


def _plots(runs: dict[str, Any], out, plan_of) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from ..analysis.run import save_png
    files = []
    heave = [k for k in runs if k.startswith('heave_')]
    if heave:
        fig, ax = plt.subplots(2, 2, figsize=(11, 6), sharex='col')
        for col, f in enumerate(('0.1', '0.2')):
            for law, style in (('pid', '-'), ('osffpid', '--')):
                r = runs.get(f'heave_{f}_{law}')
                if r is None:
                    continue
                t = r['t']
                ax[0, col].plot(t, r['com/z'] * 1e3, style, label=f'{law.upper()} measured')
                ax[1, col].plot(t, (r['com/z_d'] - r['com/z']) * 1e3, style, label=law.upper())
            r0 = runs.get(f'heave_{f}_pid') or runs.get(f'heave_{f}_osffpid')
            if r0 is not None:
                ax[0, col].plot(r0['t'], r0['com/z_d'] * 1e3, 'k:', label='demand')
            ax[0, col].set_title(f'heave {f} Hz: COM height [mm]')
            ax[1, col].set_ylabel('e_com_z [mm]')
            ax[1, col].set_xlabel('t [s]')
            ax[0, col].legend(fontsize=7)
            ax[1, col].legend(fontsize=7)
        files.append(save_png(fig, out / 'heave_tracking.png'))
        plt.close(fig)
    walk = [k for k in ('walk_pid', 'walk_osffpid') if k in runs]
    if walk:
        fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
        for k in walk:
            r = runs[k]
            t = r['t']
            for a, (c, lab) in enumerate((('com/x', 'COM x'), ('com/z', 'COM z'), ('foot4/rx', 'foot 4 x - anchor'),
                                          ('foot4/rz', 'foot 4 z - anchor'))):
                ax[a].plot(t, r[c] * 1e3, label=f'{k.split("_")[1].upper()}')
                if k == walk[0]:
                    ax[a].plot(t, r[f'{c}_d'] * 1e3, 'k:', label='demand')
                ax[a].set_ylabel(f'{lab} [mm]')
        ax[0].legend(fontsize=7)
        ax[-1].set_xlabel('t [s]')
        fig.suptitle('representative serial-parallel experiment (spec 4.5)')
        files.append(save_png(fig, out / 'walk.png'))
        plt.close(fig)
        r = runs[walk[-1]]
        fig, ax = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
        for a, n in enumerate(('lower_4', 'upper_4', 'lower_1', 'upper_1')):
            t = r['t']
            for c in ('voltage', 'v_f0', 'v_fl', 'v_fbeta', 'v_b'):
                ax[a].plot(t, r[f'{n}/{c}'], label=c, lw=0.8)
            ax[a].set_ylabel(f'{n} [V]')
        ax[0].legend(fontsize=7, ncol=5)
        ax[-1].set_xlabel('t [s]')
        fig.suptitle(f'valve voltages and their composition ({walk[-1]})')
        files.append(save_png(fig, out / 'voltages.png'))
        plt.close(fig)
    sw = runs.get('static_walk_osffpid')
    if sw is not None:
        plan = plan_of(sw)
        t = sw['t']
        fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        st = plan.stance_array(t)
        for j in LEGS:
            ax[0].fill_between(t, j - 0.4, j + 0.4, where=st[:, j - 1], step='post', color='C0', alpha=0.6)
            if f'true/foot_{j}/contact' in sw.columns:
                ax[0].plot(t, j - 0.4 + 0.8 * (sw[f'true/foot_{j}/contact'] > 0), 'k', lw=0.5)
        ax[0].set_yticks(list(LEGS))
        ax[0].set_ylabel('foot (bar: planned stance; line: plant contact)')
        _, margin, source = support_margin_run(sw, plan)
        ax[1].plot(t, margin * 1e3)
        ax[1].axhline(0.0, color='r', lw=0.5)
        ax[1].set_ylabel('support margin [mm]')
        ax[1].set_xlabel(f't [s] ({source})')
        fig.suptitle('static walk: gait diagram and support margin (spec 4.4)')
        files.append(save_png(fig, out / 'support.png'))
        plt.close(fig)
    return files


def quadruped_report(rig_name: str, out, *, overrides: dict[str, Any] | None = None, keys=None,
                     progress: bool = True, plots: bool = True) -> dict[str, Any]:
    """Run :data:`REPORT_RUNS` (or the ``keys`` among them) offline, score them, plot and list the claims."""
    import json
    from pathlib import Path

    from ehas_plant.rig.description import load_rig

    from ..offline.simulator import simulate
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = load_rig(rig_name).with_overrides(overrides or {}, label='--set')
    runs, res = {}, {}
    for key, plan, law, freq in REPORT_RUNS:
        if keys is not None and key not in keys:
            continue
        rig = base.with_overrides(REPORT_RUN_OPTIONS[key], label='report') if key in REPORT_RUN_OPTIONS else base
        rig = rig.with_options(plan=plan, controller=law, frequency=freq)
        runs[key] = simulate(rig, progress=progress)
        res[key] = evaluate_quadruped(runs[key])
    result = {'rig': base.name, 'runs': res, 'claims': claims(res, runs)}
    if plots:
        result['plots'] = _plots(runs, out, _plan)
    (out / 'quadruped_report.json').write_text(json.dumps(result, indent=1, default=float))
    lines = [f'quadruped report ({base.name}), {len(res)} runs -> {out}']
    for key, r in res.items():
        i = r['indices']
        lines.append(f"  {key:26s} IAE_com_x {i['IAE_com_x']:.4g}  IAE_com_z {i['IAE_com_z']:.4g}  "
                     f"IAE_foot_x {i['IAE_foot_x']:.4g}  IAE_foot_z {i['IAE_foot_z']:.4g}  "
                     f"support_min {i.get('support_margin_min', float('nan')) * 1e3:.2f} mm  "
                     f"slip_max {i.get('foot_slip_max', float('nan')) * 1e3:.3f} mm")
    lines.append('  spec 5.5 claims:')
    for c in result['claims']:
        lines.append(f"    [{c['verdict']}] {c['claim']} ({c['figure']}): {c['emulation']}")
    result['text'] = '\n'.join(lines)
    return result
