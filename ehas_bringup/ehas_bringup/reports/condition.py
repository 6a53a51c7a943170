"""The condition monitor's verdicts for injected faults (issue 4; thesis sec. 4.6): what it flags and names.

For each controller, demand frequency and fault of :data:`FAULTS`, the offline simulator runs the rig
for ``cycles`` cycles with the fault stepped in at the start of cycle ``fault_cycle`` (one start-up
cycle and two baseline cycles come first, as the controller node's monitor needs), the monitor fed
every tick as the node feeds it. A healthy run is the control. No rclpy.
"""
from __future__ import annotations

import sys
from typing import Any

from ehas_control.monitoring.monitor import LEVEL_NAMES, ConditionMonitor
from ehas_plant.rig.description import Rig, load_rig, rig_from_dict
from ehas_plant.rig.schema import merge

from ..offline.simulator import simulate

__all__ = ['FAULTS', 'fault_verdicts', 'condition_table']

#: name -> rig.ageing step (applied from the fault time on); each the size used in docs/assumptions.md
FAULTS: dict[str, dict[str, float]] = {
    'healthy': {},
    'leakage x10': {'fault_leakage_factor': 10.0},
    'leakage x3': {'fault_leakage_factor': 3.0},
    'c_lc +1e-11': {'fault_piston_leakage': 1e-11},
    'c_lc +3e-11': {'fault_piston_leakage': 3e-11},
    'c_v x0.7': {'fault_valve_factor': 0.7},
    'friction x5': {'fault_friction_factor': 5.0},
}


def _rig(base: Rig, controller: str, frequency: float, cycles: int, fault: dict[str, float],
         fault_cycle: int) -> Rig:
    ageing = dict(fault, fault_time=fault_cycle / frequency) if fault else {}
    return rig_from_dict(merge(base.raw, {'demand': {'frequency': frequency, 'cycles': cycles},
                                          'controller': {'type': controller}, 'rig': {'ageing': ageing}}),
                         source=f'{base.name} + fault')


def fault_verdicts(base: Rig, controller: str, frequency: float, fault: dict[str, float], *,
                   cycles: int = 9, fault_cycle: int = 4) -> dict[str, Any]:
    """One run: the first flagged cycle, the cycles to WARN / ERROR after the onset, the last verdict."""
    statuses = simulate(_rig(base, controller, frequency, cycles, fault, fault_cycle),
                        monitor=ConditionMonitor()).meta['condition']
    mon = [s for s in statuses if s.state == 'monitor']
    first = {lv: next((s.cycle for s in mon if s.level >= lv), None) for lv in (1, 2)}
    last = mon[-1] if mon else None
    return {'controller': controller, 'frequency_hz': frequency, 'fault': fault, 'fault_cycle': fault_cycle,
            'first_warn_cycle': first[1], 'first_error_cycle': first[2],
            'worst_level': LEVEL_NAMES[max((s.level for s in mon), default=0)],
            'max_score': max((s.score for s in mon), default=0.0),
            'last': None if last is None else {
                'cycle': last.cycle, 'level': last.level_name, 'score': last.score,
                'offset_share': last.offset_share, 'reversal_share': last.reversal_share,
                'velocity_corr': last.velocity_corr, 'pressure_difference_pa': last.pressure_difference,
                'likely_cause': last.likely_cause}}


def _short(cause: str) -> str:
    return cause.split(':')[0] if cause else ''


def condition_table(rig_name: str = 'single_cylinder', controllers=('osffpi', 'cffpi', 'pi'),
                    freqs=(0.5, 1.0, 2.0), faults: dict[str, dict[str, float]] | None = None, *,
                    progress: bool = True) -> dict[str, Any]:
    """Every fault x controller x frequency; JSON rows and a text table (name of the last cycle's cause)."""
    base = load_rig(rig_name)
    faults = FAULTS if faults is None else faults
    rows = []
    total = len(controllers) * len(freqs) * len(faults)
    for c in controllers:
        for f in freqs:
            for name, fault in faults.items():
                if progress:
                    sys.stderr.write(f'\rcondition: {len(rows) + 1}/{total} {c} {f:g} Hz {name:14s}')
                    sys.stderr.flush()
                rows.append(dict(fault_verdicts(base, c, f, fault), fault_name=name))
    if progress:
        sys.stderr.write('\n')
    lines = [f'{rig_name}: fault at the start of cycle {rows[0]["fault_cycle"]}; per cell the WARN cycle and '
             'the last cycle\'s level and cause ("-": never flagged, max score)',
             '| controller, f | ' + ' | '.join(faults) + ' |', '|---' * (len(faults) + 1) + '|']
    for c in controllers:
        for f in freqs:
            cells = []
            for r in rows:
                if r['controller'] != c or r['frequency_hz'] != f:
                    continue
                if r['first_warn_cycle'] is None:
                    cells.append(f"- ({r['max_score']:.3f})")
                else:
                    cells.append(f"W{r['first_warn_cycle']} {r['last']['level']} {_short(r['last']['likely_cause'])}")
            lines.append(f'| {c.upper()} {f:g} Hz | ' + ' | '.join(cells) + ' |')
    return {'rig': rig_name, 'rows': rows, 'text': '\n'.join(lines)}
