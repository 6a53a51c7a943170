"""Calibration of the rig effects the thesis does not quantify, against its Table 3.4 IAE.

The emulated rig's spool bandwidth and overlap are assumptions [A] (spec 5.6).
This sweep scores each pair by the mean squared log-ratio of emulated to thesis
IAE for PI and OSFFPI at the Table 3.4 frequencies (0.5-4 Hz by default), the
errors the issue asks the emulator to come near; ``ehas calibrate`` prints the
grid so the chosen values in the rig file can be checked and re-derived.
"""
from __future__ import annotations

import math
import sys
from typing import Any

from ehas_plant.rig.description import Rig, load_rig

from ..offline.simulator import simulate
from ..reports.thesis_data import TABLE_3_4, TABLE_3_4_FREQS
from .run_data import evaluate

__all__ = ['score', 'sweep']


def score(rig: Rig, freqs: tuple[float, ...], controllers: tuple[str, ...] = ('pi', 'osffpi')) -> dict[str, Any]:
    """Mean squared log10 ratio of emulated to thesis IAE, and the IAE values themselves."""
    iae: dict[str, list[float]] = {}
    total, count = 0.0, 0
    for c in controllers:
        iae[c] = []
        for f in freqs:
            res = evaluate(simulate(rig.with_options(controller=c, frequency=f, cycles=3)))
            val = res['indices']['IAE']
            iae[c].append(val)
            ref = TABLE_3_4['IAE'][c][TABLE_3_4_FREQS.index(f)]
            total += math.log10(val / ref) ** 2
            count += 1
    return {'score': total / count, 'iae': iae}


def sweep(rig_name: str, bandwidths: list[float], overlaps: list[float],
          freqs: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0)) -> dict[str, Any]:
    """Score every (spool bandwidth, overlap) pair; the best first."""
    base = load_rig(rig_name)
    rows = []
    for bw in bandwidths:
        for ov in overlaps:
            sys.stderr.write(f'\rcalibrate: spool {bw:g} Hz, overlap {ov:g} V   ')
            sys.stderr.flush()
            s = score(base.with_effects(spool_bandwidth=bw, overlap_voltage=ov), freqs)
            rows.append({'spool_bandwidth_hz': bw, 'overlap_voltage': ov, **s})
    sys.stderr.write('\n')
    rows.sort(key=lambda r: r['score'])
    lines = [f'calibration of {rig_name} against thesis Table 3.4 IAE (PI, OSFFPI at '
             f'{", ".join(f"{f:g}" for f in freqs)} Hz); score = mean (log10 emulated/thesis)^2',
             f'{"spool Hz":>9s} {"overlap V":>9s} {"score":>8s}   IAE PI | IAE OSFFPI']
    for r in rows:
        lines.append(f'{r["spool_bandwidth_hz"]:9g} {r["overlap_voltage"]:9g} {r["score"]:8.4f}   '
                     + ' '.join(f'{v:.3f}' for v in r['iae']['pi']) + ' | '
                     + ' '.join(f'{v:.3f}' for v in r['iae']['osffpi']))
    lines.append('thesis                        ' + ' '.join(
        f'{TABLE_3_4["IAE"]["pi"][TABLE_3_4_FREQS.index(f)]:.3f}' for f in freqs) + ' | ' + ' '.join(
        f'{TABLE_3_4["IAE"]["osffpi"][TABLE_3_4_FREQS.index(f)]:.3f}' for f in freqs))
    return {'rows': rows, 'text': '\n'.join(lines)}
