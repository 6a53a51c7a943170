"""Thesis Table 4.1 and Figs. 4.5-4.11 reproduced on the emulated serial leg, and the gain-sensitivity runs
of thesis sec. 4.7.6 (spec manipulators 4.1, 5.1-5.4, 7 M1-M3).

``./ehas report --rig serial_leg`` runs both plans (vertical 4.9a, circle 4.9b) at 0.1, 0.2, 0.5 and 1 Hz
under PID and OSFFPID, each with the rig file's gains for that controller (``controller.gain_sets``: the
thesis' RCGA gains of the 0.5 Hz vertical tuning run, spec 3.5; one set for both valves), and sets the indices beside the thesis' Table 4.1.
``--gain-sensitivity`` runs the vertical plan at 0.2 Hz with only the upper valve's K_P scaled and names
the measured oscillation figure (:class:`OscillationThresholds`).
"""
from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from ehas_plant.rig.description import Rig, load_rig

from ..analysis.run import save_png
from .leg_holding import SMOOTHING_WINDOW, SPLIT_VARIANTS, holding_split, voltage_variation
from ..analysis.run_data import RunData, evaluate, scored
from ..offline.simulator import simulate
from .thesis_data import (RMSE_F_OFFSET_NOTE, RMSE_L_RATIO_0_5HZ, TABLE_4_1, TABLE_4_1_CONDITIONS, TABLE_4_1_DOUBTS,
                          TABLE_4_1_UNITS)

__all__ = ['LEG_CONTROLLERS', 'ORDERING_INDICES', 'INDEX_NAMES', 'leg_rig', 'sim_command',
           'table_4_1', 'pid_over_osffpid', 'ordering_check', 'OscillationThresholds', 'oscillation_figure',
           'gain_sensitivity', 'GAIN_RATIOS', 'is_leg_rig']

LEG_CONTROLLERS = ('osffpid', 'pid')
#: Table 4.1's indices, in its row order and with its names (``run_data.evaluate(run)["indices"]``)
INDEX_NAMES = tuple(TABLE_4_1)
#: the must-show of issue 8: OSFFPID below PID in these at all eight conditions
ORDERING_INDICES = ('IAE_f', 'RMSE_l', 'RMSE_u')
#: thesis 4.7.6 (spec 4.1 'Gain-sensitivity run'): the upper valve's K_P / K_P0
GAIN_RATIOS = (1.0, 2.0, 2.5)


def is_leg_rig(rig: Rig) -> bool:
    """A rig whose report is Table 4.1: a task-space plan over the leg's links."""
    return rig.plan is not None and rig.mechanism_type == 'leg_links'


def leg_rig(base: Rig, controller: str, plan: str, frequency: float, *, cycles: float | None = None,
            upper_kp_ratio: float | None = None, overrides: dict[str, Any] | None = None) -> Rig:
    """``base`` with ``overrides`` (e.g. from ``--set``), running ``controller`` on the plan options, with the
    gains the rig file gives that law (``controller.gain_sets``: the thesis' per-law gains of spec 3.5, both
    valves; a ``controller.gains`` override on top); ``upper_kp_ratio`` scales the upper valve's K_P alone
    (through the actuator's ``controller.gains`` override, :meth:`Rig.controller_for`), relative to the upper
    valve's K_P without it."""
    over: dict[str, Any] = dict(overrides or {})
    rig = base.with_overrides(over).with_options(controller=controller, plan=plan, frequency=frequency,
                                                 cycles=cycles)
    if upper_kp_ratio is None:
        return rig
    upper = next(a for a in rig.actuators if a.name == 'upper')
    kp = rig.controller_for(upper).gains.kp
    acts = [dict(a) for a in over.get('actuators', base.raw['actuators'])]
    for a in acts:
        if a['name'] == 'upper':
            a['controller'] = {'gains': {**(a.get('controller') or {}).get('gains', {}), 'kp': kp * upper_kp_ratio}}
    over['actuators'] = acts
    return base.with_overrides(over).with_options(controller=controller, plan=plan, frequency=frequency,
                                                  cycles=cycles)


def sim_command(rig_name: str, controller: str, plan: str, frequency: float,
                overrides: dict[str, Any] | None = None) -> str:
    """The ``./ehas sim`` command that gives one row of the table (the rig file's gains of ``controller``; the
    report's overrides passed by --set)."""
    sets = ''.join(f' --set {k}={json.dumps(v) if not isinstance(v, (int, float)) else format(v, "g")}'
                   for k, v in (overrides or {}).items())
    return f'./ehas sim --rig {rig_name} --plan {plan} --controller {controller} --freq {frequency:g}{sets} --json'


def pid_over_osffpid(rows: list[dict[str, Any]], plan: str, frequency: float, index: str) -> float:
    """PID / OSFFPID of one index at one condition (> 1: OSFFPID lower, the thesis' 'reduction factor')."""
    val = {r['controller']: r['indices'][index] for r in rows
           if r['plan'] == plan and abs(r['frequency_hz'] - frequency) < 1e-9}
    return val['pid'] / val['osffpid']


def _thesis_ratio(plan: str, frequency: float, index: str) -> float:
    j = TABLE_4_1_CONDITIONS.index((plan, frequency))
    return TABLE_4_1[index]['pid'][j] / TABLE_4_1[index]['osffpid'][j]


def ordering_check(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Whether OSFFPID is below PID in every :data:`ORDERING_INDICES` at every condition of ``rows``,
    and where it is not."""
    conds = sorted({(r['plan'], r['frequency_hz']) for r in rows}, key=lambda c: (c[0] != 'vertical', c[1]))
    fails = []
    for plan, f in conds:
        for idx in ORDERING_INDICES:
            ratio = pid_over_osffpid(rows, plan, f, idx)
            if not ratio > 1.0:
                fails.append({'plan': plan, 'frequency_hz': f, 'index': idx, 'pid_over_osffpid': ratio})
    return {'indices': list(ORDERING_INDICES), 'conditions': len(conds), 'holds': not fails, 'failures': fails}


def table_4_1(rig_name: str, out: Path, *, plans: tuple[str, ...] = ('vertical', 'circle'),
              freqs: tuple[float, ...] = (0.1, 0.2, 0.5, 1.0), overrides: dict[str, Any] | None = None,
              progress: bool = True, plots: bool = True) -> dict[str, Any]:
    """Simulate PID and OSFFPID at every (plan, frequency); indices beside the thesis, ratios, the
    ordering check, the RMSE_f note; JSON, text and PNG plots in ``out``."""
    base = load_rig(rig_name)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    runs: dict[tuple[str, float, str], RunData] = {}
    splits: dict[str, Any] = {}
    total = len(plans) * len(freqs) * len(LEG_CONTROLLERS)
    for plan in plans:
        for f in freqs:
            for c in LEG_CONTROLLERS:
                if progress:
                    sys.stderr.write(f'\rreport: {len(rows) + 1}/{total} {plan:8s} {f:4g} Hz {c:7s}   ')
                    sys.stderr.flush()
                rig = leg_rig(base, c, plan, f, overrides=overrides)
                run = simulate(rig)
                res = evaluate(run)
                res['gains'] = {a.name: asdict(rig.controller_for(a).gains) for a in rig.actuators}
                res['command'] = sim_command(rig_name, c, plan, f, overrides)
                res['voltages'] = voltage_variation(run)
                if (plan, f) in TABLE_4_1_CONDITIONS:
                    j = TABLE_4_1_CONDITIONS.index((plan, f))
                    # the thesis' values in the SI units of 'indices' (printed value / unit factor)
                    res['thesis'] = {k: TABLE_4_1[k][c][j] / TABLE_4_1_UNITS[k][0] for k in INDEX_NAMES}
                    res['thesis_doubts'] = {k: note for (k, cc, p, ff), note in TABLE_4_1_DOUBTS.items()
                                            if cc == c and p == plan and ff == f}
                rows.append(res)
                runs[(plan, f, c)] = run
            splits[f'{plan} {f:g}'] = holding_split(leg_rig(base, 'osffpid', plan, f, overrides=overrides))
    if progress:
        sys.stderr.write('\n')
    ratios = []
    for plan in plans:
        for f in freqs:
            entry: dict[str, Any] = {'plan': plan, 'frequency_hz': f}
            for idx in ORDERING_INDICES:
                entry[idx] = pid_over_osffpid(rows, plan, f, idx)
                if (plan, f) in TABLE_4_1_CONDITIONS:
                    entry[f'{idx}_thesis'] = _thesis_ratio(plan, f, idx)
            ratios.append(entry)
    rmse_l_05 = {p: {'emulator': pid_over_osffpid(rows, p, 0.5, 'RMSE_l'), 'thesis': RMSE_L_RATIO_0_5HZ[p]}
                 for p in plans if 0.5 in freqs}
    result: dict[str, Any] = {
        'rig': base.name, 'plans': list(plans), 'frequencies_hz': list(freqs), 'controllers': list(LEG_CONTROLLERS),
        'overrides': dict(overrides or {}), 'settle_time_s': rows[0]['settle_time_s'], 'cycles': rows[0]['cycles'],
        'index_units': {k: {'factor': v[0], 'unit': v[1]} for k, v in TABLE_4_1_UNITS.items()},
        'rows': rows,
        'ratio_definition': 'PID / OSFFPID (> 1: OSFFPID lower; the thesis\' reduction factors of spec 5.2)',
        'ratios': ratios, 'rmse_l_ratio_0_5hz': rmse_l_05,
        'ordering': ordering_check(rows), 'rmse_f_note': RMSE_F_OFFSET_NOTE, 'out': str(out),
        'holding_split': splits,
    }
    result['text'] = _format(result)
    if plots:
        result['plots'] = _plots(runs, plans, freqs, out)
        result['text'] += '\nplots: ' + ', '.join(result['plots'])
    (out / 'table_4_1.json').write_text(json.dumps({k: v for k, v in result.items() if k != 'text'}, indent=2))
    (out / 'table_4_1.txt').write_text(result['text'] + '\n')
    return result


def _format(res: dict[str, Any]) -> str:
    rows = res['rows']
    conds = [(p, f) for p in res['plans'] for f in res['frequencies_hz']]
    head = ''.join(f'{p[:4]} {f:g}'.rjust(15) for p, f in conds)
    lines = [f"Table 4.1 on the emulated leg (emulator | thesis), {res['cycles']:g} cycles scored after a "
             f"{res['settle_time_s']:g} s hold; gains K_P/K_I/K_D " + ', '.join(
                 f"{c.upper()} " + ' '.join(f"{a} {g['kp']:g}/{g['ki']:g}/{g['kd']:g}" for a, g in next(
                     r['gains'] for r in rows if r['controller'] == c).items()) for c in res['controllers'])
             + (f"; overrides {res['overrides']}" if res['overrides'] else ''), '',
             f'{"index":16s}{"ctrl":8s}' + head]
    doubts = []
    for idx in INDEX_NAMES:
        fac, unit = TABLE_4_1_UNITS[idx]
        for c in res['controllers']:
            cells = []
            for p, f in conds:
                r = next(r for r in rows if r['plan'] == p and r['frequency_hz'] == f and r['controller'] == c)
                th = r.get('thesis', {}).get(idx)
                mark = '?' if idx in r.get('thesis_doubts', {}) else ''
                if mark:
                    doubts.append(f'{idx} {c.upper()} {p} {f:g} Hz: {r["thesis_doubts"][idx]}')
                cells.append(f'{r["indices"][idx] * fac:.3g} | ' + (f'{th * fac:.3g}{mark}' if th is not None else '-'))
            label = f'{idx} [{unit}]' if unit else idx
            lines.append(f'{label:16s}{c.upper():8s}' + ''.join(s.rjust(15) for s in cells))
    if doubts:
        lines.append('? OCR doubt: ' + '; '.join(doubts))
    lines.append('')
    lines.append(f"ratios {res['ratio_definition']}, emulator | thesis:")
    lines.append(f'{"":22s}' + ''.join(f'{i:>16s}' for i in ORDERING_INDICES))
    for e in res['ratios']:
        lines.append(f"{e['plan']:8s} {e['frequency_hz']:4g} Hz    " + ''.join(
            (f"{e[i]:.2f} | {e[i + '_thesis']:.2f}" if i + '_thesis' in e else f'{e[i]:.2f}').rjust(16)
            for i in ORDERING_INDICES))
    for p, v in res['rmse_l_ratio_0_5hz'].items():
        lines.append(f"RMSE_l ratio PID/OSFFPID at 0.5 Hz, {p}: {v['emulator']:.2f} (thesis {v['thesis']:.2f})")
    o = res['ordering']
    lines.append(f"check: OSFFPID below PID in {', '.join(o['indices'])} at all {o['conditions']} conditions: "
                 + ('HOLDS' if o['holds'] else f"DOES NOT HOLD ({len(o['failures'])} of "
                                                f"{o['conditions'] * len(o['indices'])} comparisons fail: " + '; '.join(
                     f"{x['plan']} {x['frequency_hz']:g} Hz {x['index']} {x['pid_over_osffpid']:.2f}"
                     for x in o['failures']) + ')'))
    lines.append(f"note (RMSE_f): {res['rmse_f_note']}")
    lines += _format_voltages(res)
    return '\n'.join(lines)


def _format_voltages(res: dict[str, Any]) -> list[str]:
    """The measured feedback voltage's variation per run and the steady split of what the OSFFPID's feedback
    must supply (:mod:`.leg_holding`), in mV."""
    lines = ['', 'feedback voltage v_b over the scored cycles, measured [mV]: mean / std / peak-to-peak of its '
             f"{SMOOTHING_WINDOW * 1e3:g} ms moving average (lower | upper)"]
    for r in res['rows']:
        v = r['voltages']
        lines.append(f"{r['plan']:8s} {r['frequency_hz']:4g} Hz {r['controller'].upper():8s}" + ' | '.join(
            '{:6.1f} /{:5.1f} /{:5.1f}'.format(*(v[a]['feedback'][k] * 1e3 for k in ('mean_v', 'std_v', 'ptp_smoothed_v')))
            for a in ('lower', 'upper')))
    names = list(SPLIT_VARIANTS)[:-1]
    lines.append('')
    lines.append("steady account (leg_holding.holding_split): peak-to-peak [mV] of the feedback the OSFFPID must supply, "
                 "V_need - V_ff, with one cause removed at a time; 'posture' = holding voltage change along the plan, "
                 "'motion' = V_need(y') - V_need(0) - V_ff")
    lines.append(f'{"":24s}' + ''.join(f'{n:>15s}' for n in names) + f'{"posture":>10s}{"motion":>10s}')
    for key, sp in res['holding_split'].items():
        for a, e in sp['actuators'].items():
            lines.append(f'{key + " Hz " + a:24s}' + ''.join(f"{e[n]['osffpid_feedback']['ptp_v'] * 1e3:15.1f}"
                                                            for n in names)
                         + f"{e['posture_part']['ptp_v'] * 1e3:10.1f}{e['motion_part']['ptp_v'] * 1e3:10.1f}")
    first = next(iter(res['holding_split'].values()), None)
    if first:
        lines.append('holding voltage at rest and its slope in the rod force: ' + '; '.join(
            f"{a} {e['v_hold_rest_v'] * 1e3:.1f} mV at {e['rest_force_n']:.1f} N, {e['dv_hold_df_v_per_n'] * 1e3:.3f} "
            f"mV/N ({e['dv_hold_df_no_piston_leak_v_per_n'] * 1e3:.3f} with c_lc = 0)"
            for a, e in first['actuators'].items()))
    return lines


# ----------------------------------------------------------------------------------------------- plots

def _mm(a: np.ndarray) -> np.ndarray:
    return np.asarray(a) * 1e3


CTRL_STYLE = {'osffpid': {'color': 'tab:blue', 'label': 'OSFFPID'},
              'pid': {'color': 'tab:red', 'label': 'PID'}}


def _plots(runs: dict[tuple[str, float, str], RunData], plans, freqs, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []
    # foot path in x-z: demand against response, both controllers, per frequency
    fig, axes = plt.subplots(len(plans), len(freqs), figsize=(3.2 * len(freqs), 3.6 * len(plans)), squeeze=False)
    for i, plan in enumerate(plans):
        for j, f in enumerate(freqs):
            ax = axes[i, j]
            for c in LEG_CONTROLLERS:
                run = runs.get((plan, f, c))
                if run is None:
                    continue
                m = scored(run)
                if c == LEG_CONTROLLERS[0]:
                    ax.plot(_mm(run['foot/x_d'][m]), _mm(run['foot/z_d'][m]), 'k--', lw=1.2, label='demand')
                ax.plot(_mm(run['foot/x'][m]), _mm(run['foot/z'][m]), lw=0.9, **CTRL_STYLE[c])
            ax.set_title(f'{plan}, {f:g} Hz', fontsize=10)
            ax.set_aspect('equal', adjustable='datalim')
            ax.grid(True, alpha=0.3)
            ax.set_xlabel('foot x [mm]')
            if j == 0:
                ax.set_ylabel('foot z [mm]')
    axes[0, 0].legend(fontsize=8, loc='best')
    fig.suptitle('Foot path in the leg frame, scored cycles (measured strokes through the FK; cf. thesis '
                 'Figs. 4.5-4.10)', fontsize=10)
    fig.tight_layout()
    files.append(save_png(fig, out / 'fig_4_5_foot_paths.png'))

    # actuator errors and voltages over time, one figure per condition
    for plan in plans:
        for f in freqs:
            pair = {c: runs[(plan, f, c)] for c in LEG_CONTROLLERS if (plan, f, c) in runs}
            if not pair:
                continue
            fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
            for c, run in pair.items():
                m = scored(run)
                t = run['t'][m] - run.rig.score_start
                st = CTRL_STYLE[c]
                ax[0, 0].plot(t, _mm(run['foot/x_d'][m] - run['foot/x'][m]), lw=0.9, **st)
                ax[0, 1].plot(t, _mm(run['foot/z_d'][m] - run['foot/z'][m]), lw=0.9, **st)
                for k, a in enumerate(('lower', 'upper')):
                    ax[1, k].plot(t, _mm(run[f'{a}/error'][m]), lw=0.9, **st)
                    ax[2, k].plot(t, run[f'{a}/coil'][m], lw=0.9, **st)
            ax[0, 0].set_ylabel('foot e_x [mm]')
            ax[0, 1].set_ylabel('foot e_z [mm]')
            for k, a in enumerate(('lower', 'upper')):
                ax[1, k].set_ylabel(f'{a} error e = y_d - y [mm]')
                ax[2, k].set_ylabel(f'{a} valve voltage [V]')
                ax[2, k].set_xlabel('t - t_settle [s]')
            for a in ax.flat:
                a.grid(True, alpha=0.3)
                a.axhline(0.0, color='grey', lw=0.6)
            ax[0, 0].legend(fontsize=8)
            fig.suptitle(f'{plan}, {f:g} Hz: foot and actuation errors, valve voltages (cf. thesis Figs. 4.5-4.10)',
                         fontsize=10)
            fig.tight_layout()
            files.append(save_png(fig, out / f'fig_4_errors_{plan}_{f:g}hz.png'))

    # OSFFPID voltage composition (Fig. 4.11 style)
    comps = (('v_f0', 'motive V_f0'), ('v_fl', 'leakage v_l'), ('v_fbeta', 'friction v_f'), ('v_b', 'feedback v_b'),
             ('voltage', 'total'))
    for plan in plans:
        have = [f for f in freqs if (plan, f, 'osffpid') in runs]
        if not have:
            continue
        fig, ax = plt.subplots(len(have), 2, figsize=(11, 2.4 * len(have) + 0.8), squeeze=False)
        for i, f in enumerate(have):
            run = runs[(plan, f, 'osffpid')]
            m = scored(run)
            t = run['t'][m] - run.rig.score_start
            for k, a in enumerate(('lower', 'upper')):
                for col, label in comps:
                    ax[i, k].plot(t, run[f'{a}/{col}'][m], lw=1.4 if col == 'voltage' else 0.9, label=label,
                                  color='k' if col == 'voltage' else None)
                ax[i, k].set_title(f'{a}, {f:g} Hz', fontsize=9)
                ax[i, k].set_ylabel('V')
                ax[i, k].grid(True, alpha=0.3)
            ax[i, 0].set_xlim(t[0], t[-1])
            ax[i, 1].set_xlim(t[0], t[-1])
        for k in range(2):
            ax[-1, k].set_xlabel('t - t_settle [s]')
        handles, labels = ax[0, 0].get_legend_handles_labels()
        ctl = runs[(plan, have[0], 'osffpid')].rig.controller
        fig.suptitle(f'OSFFPID voltage composition, {plan}: V = V_f0 + v_l + v_f + v_b (cf. thesis Fig. 4.11; '
                     f'leak_ff_mode {ctl.leak_ff_mode}, friction_ff {"on" if ctl.friction_ff else "off: v_f = 0"})',
                     fontsize=10)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.55 / fig.get_figheight()))
        fig.legend(handles, labels, loc='upper center', ncol=len(comps), fontsize=8, frameon=False,
                   bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()))
        path = out / f'fig_4_11_osffpid_voltages_{plan}.png'
        fig.savefig(path, dpi=110)     # not save_png: its tight_layout would pull the axes over the legend
        plt.close(fig)
        files.append(str(path))
    return files


# ----------------------------------------------------------------------------------- gain sensitivity

@dataclass(frozen=True)
class OscillationThresholds:
    """The measured oscillation figure of the gain-sensitivity runs (thesis 4.7.6) and its verdict.

    Figure: the RMS of the upper valve's voltage band-passed to ``[band_low_factor x f, band_high]``
    (4th-order Butterworth, zero phase), over the scored cycles: the hunting the thesis describes, above
    the plan's own frequency content (its fundamental and first harmonics, which the IK's nonlinearity puts
    into every voltage) and below the band where the LVDT noise through K_D dominates.
    """

    #: lower band edge as a multiple of the plan frequency f (harmonics 1-4 of the plan excluded)
    band_low_factor: float = 5.0
    #: upper band edge [Hz] (hydraulic-mechanical modes of the leg are below it; LVDT noise through K_D above)
    band_high: float = 20.0
    #: a run oscillates when the band RMS of its upper voltage exceeds this [V]: 10 mV, about 5 % of the upper
    #: valve's weight-holding level (~0.18 V, spec 5.3) and several times the noise floor of the x1 runs
    voltage_rms_limit: float = 0.010


DEFAULT_OSCILLATION = OscillationThresholds()


def _band(x: np.ndarray, dt: float, lo: float, hi: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt
    nyq = 0.5 / dt
    sos = butter(4, [lo / nyq, min(hi, 0.95 * nyq) / nyq], btype='band', output='sos')
    return sosfiltfilt(sos, x - np.mean(x))


def oscillation_figure(run: RunData, actuator: str = 'upper',
                       thresholds: OscillationThresholds = DEFAULT_OSCILLATION) -> dict[str, Any]:
    """The oscillation figure (:class:`OscillationThresholds`) of one actuator over the scored cycles, with
    the band RMS of its error and the error's zero crossings per second, for reading the figure."""
    m = scored(run)
    dt = run.rig.timing.tick
    f = run.rig.frequency
    lo, hi = thresholds.band_low_factor * f, thresholds.band_high
    v = run[f'{actuator}/coil'][m]
    e = run[f'{actuator}/error'][m]
    vb, eb = _band(v, dt, lo, hi), _band(e, dt, lo, hi)
    crossings = int(np.count_nonzero(np.diff(np.signbit(e)))) / (e.size * dt)
    rms = float(np.sqrt(np.mean(vb ** 2)))
    return {'actuator': actuator, 'band_hz': [lo, hi], 'voltage_band_rms_v': rms,
            'error_band_rms_m': float(np.sqrt(np.mean(eb ** 2))), 'error_zero_crossings_per_s': crossings,
            'voltage_max_abs_v': float(np.max(np.abs(v))),
            'oscillates': rms > thresholds.voltage_rms_limit}


def gain_sensitivity(rig_name: str, out: Path | None = None, *, ratios: tuple[float, ...] = GAIN_RATIOS,
                     controllers: tuple[str, ...] = ('pid', 'osffpid'), frequency: float = 0.2,
                     cycles: float | None = None, overrides: dict[str, Any] | None = None,
                     thresholds: OscillationThresholds = DEFAULT_OSCILLATION, progress: bool = True,
                     plots: bool = True) -> dict[str, Any]:
    """Thesis 4.7.6: the vertical plan at ``frequency`` with only the upper valve's K_P scaled by each
    ratio, under each controller (the rig's gains of that law otherwise); the oscillation figure of both valves."""
    base = load_rig(rig_name)
    rows, runs = [], {}
    total = len(ratios) * len(controllers)
    for c in controllers:
        for ratio in ratios:
            if progress:
                sys.stderr.write(f'\rgain sensitivity: {len(rows) + 1}/{total} {c:7s} upper K_P x{ratio:g}   ')
                sys.stderr.flush()
            rig = leg_rig(base, c, 'vertical', frequency, cycles=cycles, upper_kp_ratio=ratio, overrides=overrides)
            run = simulate(rig)
            res = evaluate(run)
            gains = {a.name: asdict(rig.controller_for(a).gains) for a in rig.actuators}
            rows.append({'controller': c, 'upper_kp_ratio': ratio, 'gains': gains, 'indices': res['indices'],
                         'cycles': res['cycles'], 'settle_time_s': res['settle_time_s'],
                         'oscillation': {a: oscillation_figure(run, a, thresholds) for a in ('upper', 'lower')}})
            runs[(c, ratio)] = run
    if progress:
        sys.stderr.write('\n')
    result: dict[str, Any] = {
        'rig': base.name, 'plan': 'vertical', 'frequency_hz': frequency, 'cycles': rows[0]['cycles'],
        'settle_time_s': rows[0]['settle_time_s'],
        'figure': ('RMS of the upper valve voltage band-passed to [%g x f, %g Hz] over the scored cycles; '
                   'oscillates above %g V' % (thresholds.band_low_factor, thresholds.band_high,
                                                  thresholds.voltage_rms_limit)),
        'thresholds': asdict(thresholds), 'rows': rows,
        'thesis_expectation': 'PID oscillates at x2.5, not at x1 and x2; OSFFPID smooth at every ratio '
                              '(thesis 4.7.6, spec 5.4)',
    }
    verdict = {(r['controller'], r['upper_kp_ratio']): r['oscillation']['upper']['oscillates'] for r in rows}
    expected = {(c, k): (c == 'pid' and k >= 2.5) for c, k in verdict}
    result['matches_thesis'] = all(verdict[k] == expected[k] for k in verdict)
    result['text'] = _format_gs(result)
    if plots and out is not None:
        out.mkdir(parents=True, exist_ok=True)
        result['plots'] = [_plot_gs(runs, out)]
        result['text'] += '\nplots: ' + ', '.join(result['plots'])
        (out / 'gain_sensitivity.json').write_text(json.dumps({k: v for k, v in result.items() if k != 'text'},
                                                              indent=2))
        (out / 'gain_sensitivity.txt').write_text(result['text'] + '\n')
    return result


def _format_gs(res: dict[str, Any]) -> str:
    lines = [f"Gain sensitivity (thesis 4.7.6): vertical {res['frequency_hz']:g} Hz, {res['cycles']:g} cycles after a "
             f"{res['settle_time_s']:g} s hold, upper valve K_P scaled",
             f"figure: {res['figure']}",
             f'{"ctrl":8s}{"ratio":>6s}{"upper K_P":>10s}{"V_band u [mV]":>15s}{"V_band l [mV]":>15s}'
             f'{"e_band u [um]":>15s}{"e_u zero cross. [1/s]":>23s}{"RMSE_u [mm]":>12s}'
             f'{"max|V_u| [V]":>13s}  verdict']
    for r in res['rows']:
        ou, ol = r['oscillation']['upper'], r['oscillation']['lower']
        lines.append(f"{r['controller'].upper():8s}{r['upper_kp_ratio']:>6g}{r['gains']['upper']['kp']:>10.4g}"
                     f"{ou['voltage_band_rms_v'] * 1e3:>15.2f}{ol['voltage_band_rms_v'] * 1e3:>15.2f}"
                     f"{ou['error_band_rms_m'] * 1e6:>15.2f}"
                     f"{ou['error_zero_crossings_per_s']:>23.1f}{r['indices']['RMSE_u'] * 1e3:>12.3f}"
                     f"{ou['voltage_max_abs_v']:>13.3f}  {'OSCILLATES' if ou['oscillates'] else 'smooth'}")
    lines.append(f"thesis: {res['thesis_expectation']}; emulator "
                 + ('agrees' if res['matches_thesis'] else 'DISAGREES'))
    return '\n'.join(lines)


def _plot_gs(runs: dict[tuple[str, float], RunData], out: Path) -> str:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ctrls = sorted({c for c, _ in runs}, key=lambda c: LEG_CONTROLLERS.index(c))
    fig, ax = plt.subplots(3, len(ctrls), figsize=(6 * len(ctrls), 8), sharex=True, squeeze=False)
    for j, c in enumerate(ctrls):
        for (cc, ratio), run in sorted(runs.items()):
            if cc != c:
                continue
            m = scored(run)
            t = run['t'][m] - run.rig.score_start
            lab = f'K_P,u x{ratio:g}'
            ax[0, j].plot(t, _mm(run['upper/error'][m]), lw=0.9, label=lab)
            ax[1, j].plot(t, run['upper/coil'][m], lw=0.9, label=lab)
            ax[2, j].plot(t, run['lower/coil'][m], lw=0.9, label=lab)
        ax[0, j].set_title(f'{c.upper()}', fontsize=10)
        ax[0, j].set_ylabel('upper error [mm]')
        ax[1, j].set_ylabel('upper voltage [V]')
        ax[2, j].set_ylabel('lower voltage [V]')
        ax[2, j].set_xlabel('t - t_settle [s]')
        ax[0, j].legend(fontsize=8)
        for a in ax[:, j]:
            a.grid(True, alpha=0.3)
    fig.suptitle('Upper-valve K_P sensitivity, vertical plan (cf. thesis sec. 4.7.6)', fontsize=10)
    fig.tight_layout()
    return save_png(fig, out / 'gain_sensitivity.png')


def report_from_args(args: Any, reports_dir: Path) -> dict[str, Any]:
    """``./ehas report --rig <leg>``: Table 4.1 (``reports/table_4_1``) or, with ``--gain-sensitivity``,
    thesis 4.7.6 (``reports/gain_sensitivity``); ``--plan``, ``--freqs``, ``--cycles``, ``--set`` narrow or
    change every run; progress on stderr."""
    from ..cli import parse_overrides
    overrides = parse_overrides(args.overrides)
    plots = not args.no_plots
    if args.gain_sensitivity:
        if args.plan not in (None, 'vertical'):
            from ehas_plant.errors import ConfigError
            raise ConfigError('--gain-sensitivity runs the vertical plan (thesis 4.7.6)')
        freqs = args.freqs or [0.2]
        if len(freqs) != 1:
            from ehas_plant.errors import ConfigError
            raise ConfigError('--gain-sensitivity takes one frequency (--freqs 0.2)')
        out = Path(args.out) if args.out else reports_dir / 'gain_sensitivity'
        return gain_sensitivity(args.rig, out, frequency=freqs[0], cycles=args.cycles, overrides=overrides,
                                plots=plots)
    if args.cycles is not None:
        overrides = {**overrides, 'plan.cycles': args.cycles}
    out = Path(args.out) if args.out else reports_dir / 'table_4_1'
    plans = (args.plan,) if args.plan else ('vertical', 'circle')
    freqs = tuple(args.freqs) if args.freqs else (0.1, 0.2, 0.5, 1.0)
    return table_4_1(args.rig, out, plans=plans, freqs=freqs, overrides=overrides, plots=plots)
