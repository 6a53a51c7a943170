"""Thesis Table 3.4 and Figs. 3.10 / 3.17 reproduced on the emulated single-cylinder rig."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from ehas_plant.rig.description import load_rig

from ..analysis.run import save_png
from ..analysis.run_data import RunData, evaluate
from ..offline.simulator import simulate
from .thesis_data import TABLE_3_4, TABLE_3_4_FREQS

__all__ = ['frequency_response', 'table_3_4']

REPORT_CONTROLLERS = ('pi', 'cffpi', 'osffpi')


def frequency_response(run: RunData) -> tuple[float, float]:
    """Amplitude ratio [dB] and phase lag [deg] of the measured response's fundamental (Fig. 3.10).

    The fundamental at the demand frequency is taken over the whole run by a
    discrete Fourier projection of y and y_d (mean removed).
    """
    t, y, yd = run['t'], run['y'], run['yd']
    w = 2 * np.pi * run.rig.demand.frequency
    basis = np.exp(-1j * w * t)
    cy = np.sum((y - y.mean()) * basis)
    cd = np.sum((yd - yd.mean()) * basis)
    ratio = abs(cy) / abs(cd)
    phase = float(np.degrees(np.angle(cy / cd)))
    return float(20 * np.log10(ratio)), -phase


def table_3_4(rig_name: str, out: Path, *, freqs: list[float] | None = None, progress: bool = True,
              plots: bool = True) -> dict[str, Any]:
    """Simulate PI, CFFPI, OSFFPI at the Table 3.4 frequencies; write JSON, text and PNG plots."""
    freqs = list(freqs or TABLE_3_4_FREQS)
    base = load_rig(rig_name)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    runs_1hz: dict[str, RunData] = {}
    for f in freqs:
        for c in REPORT_CONTROLLERS:
            if progress:
                sys.stderr.write(f'\rreport: {c:7s} {f:4g} Hz   ')
                sys.stderr.flush()
            rig = base.with_options(controller=c, frequency=f, cycles=3)
            run = simulate(rig)
            res = evaluate(run)
            res['amplitude_db'], res['phase_lag_deg'] = frequency_response(run)
            if f in TABLE_3_4_FREQS:
                j = TABLE_3_4_FREQS.index(f)
                res['thesis'] = {k: TABLE_3_4[k][c][j] for k in TABLE_3_4}
            rows.append(res)
            if f == 1.0:
                runs_1hz[c] = run
    if progress:
        sys.stderr.write('\n')
    fd_runs = {}
    if plots and 1.0 in freqs:
        for c in ('cffpi', 'osffpi'):
            fd_runs[c] = simulate(base.with_options(controller=c, frequency=1.0, cycles=3, pump_mode='fd'))
    text = _format(rows)
    result = {'rig': base.name, 'rows': rows, 'text': text, 'out': str(out)}
    if plots:
        result['plots'] = _plots(rows, runs_1hz, fd_runs, out)
        result['text'] += '\nplots: ' + ', '.join(result['plots'])
    (out / 'table_3_4.json').write_text(json.dumps({k: v for k, v in result.items() if k != 'text'}, indent=2))
    (out / 'table_3_4.txt').write_text(result['text'] + '\n')
    return result


def _format(rows: list[dict[str, Any]]) -> str:
    lines = ['Table 3.4 on the emulated rig (emulator | thesis), a = 20 mm, 3 cycles, VD pump']
    for idx, fmt in (('IAE', '.3f'), ('ISCE', '.4f'), ('IADE', '.2f'), ('IADCE', '.2f')):
        lines.append(f'\n{idx:6s} ' + ''.join(f'{c.upper():>20s}' for c in REPORT_CONTROLLERS))
        for f in sorted({r['frequency_hz'] for r in rows}):
            cells = []
            for c in REPORT_CONTROLLERS:
                r = next(r for r in rows if r['frequency_hz'] == f and r['controller'] == c)
                th = r.get('thesis', {}).get(idx)
                cells.append(f'{r["indices"][idx]:{fmt}} | ' + (f'{th:{fmt}}' if th is not None else '-'))
            lines.append(f'{f:4g} Hz' + ''.join(f'{s:>20s}' for s in cells))
    lines.append('\npower saved by VD over FD [kW] (3.17e): ' + ', '.join(
        f'{r["frequency_hz"]:g} Hz {r["power_saved_w"] / 1000:.2f}' for r in rows if r['controller'] == 'osffpi'))
    return '\n'.join(lines)


def _plots(rows: list[dict[str, Any]], runs_1hz: dict[str, RunData], fd_runs: dict[str, RunData],
           out: Path) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for c in REPORT_CONTROLLERS:
        rr = sorted((r for r in rows if r['controller'] == c), key=lambda r: r['frequency_hz'])
        f = [r['frequency_hz'] for r in rr]
        ax[0].plot(f, [r['amplitude_db'] for r in rr], 'o-', label=c.upper())
        ax[1].plot(f, [r['phase_lag_deg'] for r in rr], 'o-', label=c.upper())
    ax[0].set_ylabel('amplitude deviation [dB]')
    ax[1].set_ylabel('phase lag [deg]')
    ax[1].set_xlabel('demand frequency [Hz]')
    ax[0].axhline(-3, color='grey', lw=0.8, ls='--')
    ax[0].legend()
    ax[0].set_title('Frequency response on the emulated rig (cf. thesis Fig. 3.10)')
    for a in ax:
        a.grid(True, alpha=0.3)
    files.append(save_png(fig, out / 'fig_3_10_frequency_response.png'))

    if runs_1hz:
        fig, ax = plt.subplots(2, 2, figsize=(10, 6))
        for c, run in runs_1hz.items():
            if c == 'pi':
                continue
            ax[0, 0].plot(run['t'], run['p_pump'] / 1e6, label=f'{c.upper()} VD')
            ax[1, 0].plot(run['t'], run['q_pump'] * 6e4, label=f'{c.upper()} VD')
        for c, run in fd_runs.items():
            ax[0, 0].plot(run['t'], run['p_pump'] / 1e6, '--', label=f'{c.upper()} FD')
            ax[1, 0].plot(run['t'], run['q_pump'] * 6e4, '--', label=f'{c.upper()} FD')
        ax[0, 0].set_ylabel('pump pressure [MPa]')
        ax[1, 0].set_ylabel('pump flow [L/min]')
        ax[1, 0].set_xlabel('t [s]')
        ax[0, 0].legend(fontsize=8)
        ax[0, 0].set_title('1 Hz (cf. Fig. 3.17a)')
        for c in ('cffpi', 'osffpi'):
            rr = sorted((r for r in rows if r['controller'] == c), key=lambda r: r['frequency_hz'])
            ax[0, 1].plot([r['frequency_hz'] for r in rr], [r['power_saved_w'] / 1e3 for r in rr], 'o-',
                          label=c.upper())
        ax[0, 1].set_ylabel('power saved [kW]')
        ax[0, 1].set_xlabel('demand frequency [Hz]')
        ax[0, 1].set_title('VD vs FD (cf. Fig. 3.17b)')
        ax[0, 1].legend()
        run = runs_1hz.get('osffpi')
        if run is not None:
            ax[1, 1].plot(run['t'], run['yd'] * 1e3, label='demand')
            ax[1, 1].plot(run['t'], run['y'] * 1e3, label='OSFFPI')
            if 'pi' in runs_1hz:
                ax[1, 1].plot(runs_1hz['pi']['t'], runs_1hz['pi']['y'] * 1e3, label='PI')
            ax[1, 1].set_ylabel('position [mm]')
            ax[1, 1].set_xlabel('t [s]')
            ax[1, 1].legend(fontsize=8)
        for a in ax.flat:
            a.grid(True, alpha=0.3)
        files.append(save_png(fig, out / 'fig_3_17_pump.png'))
    return files
