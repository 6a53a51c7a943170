"""The serial leg's K_D threshold (thesis 4.10a-g, spec manipulators 3.6) beside closed-loop runs of the leg.

:func:`leg_threshold` evaluates :func:`ehas_control.stability.servo.servo_error_dynamics` for each valve
along the demand cycle of a foot plan: the demanded stroke velocities y_d' come from the plan through the
inverse kinematics (``FootPlan.stroke_demand_array``), the valve model is the controllers' (the rig file's
``identified.osff``: the model the feedforward and the thesis' analysis use), F_eff and the solve's guard are
the rig's ``controller.servo_load_force`` and ``pressure_margin``. It reports per actuator and branch
(extension y_d' >= 0, retraction) the plant gain g = dy'/du and the K_D where a2 changes sign, -sigma/g,
for both readings of spec 3.6:

* ``clean`` (default): a2 = 1 + g K_D > 0 for every K_D >= 0 -- no threshold (K_D* = 0). It is the
  default because it is what the linearisation gives (g > 0 on both branches) and because the thesis'
  experiments ran stable with K_D = 0.14-0.22 V s/m, far below the printed reading's threshold;
* ``thesis``: the printed (4.10f), a2 = sgn(y_d') + g K_D, needs K_D > 1/g on retraction (K_D* = the
  largest 1/g over the retraction samples).

:func:`leg_closed_loop` runs the same gains on the emulated leg (:func:`.simulator.simulate`) and classifies
each actuator with the single cylinder's measures (:mod:`.stability_check`: :class:`Thresholds`,
:func:`oscillation_metrics`) adapted to a leg run:

* the amplitude a of an actuator is half the range of its stroke demand over the plan;
* the rest pose held first (``plan.settle_time``: the plant starts with 0 V on the coils and sags until the
  PID builds the holding voltage) is not scored; the bounds are taken from the plan's start on, the
  oscillation, saturation and RMS error over the plan after ``settle_cycles`` (the extension/retraction split
  of the period-count test is by half plan cycles, not by each actuator's own stroke direction);
* bounded: max |e| <= ``error_bound_fraction`` x a over the plan, no end-stop contact (true stroke at 0 or
  the stroke), chamber pressures <= :data:`PRESSURE_LIMIT_FACTOR` x the relief setting [A];
* sustained oscillation and saturating as on the bench.

A run is unstable when any actuator is unbounded or oscillates; :func:`.stability_check.agreement` compares
it with the reading's verdict (agree / conservative / optimistic). SI units; no ROS.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ehas_control.stability.servo import servo_error_dynamics
from ehas_plant.errors import ConfigError, SimulationError

from ..analysis.indices import tracking_indices
from ..offline.simulator import simulate
from .stability_check import DEFAULT_THRESHOLDS, Thresholds, agreement, oscillation_metrics

__all__ = ['PRESSURE_LIMIT_FACTOR', 'LEG_THRESHOLDS', 'demand_velocities', 'leg_threshold', 'LegClosedLoop',
           'leg_closed_loop', 'kd_sweep_values', 'LEG_LAWS', 'thesis_gains']

#: a chamber above this multiple of the relief setting counts as a pressure excursion [A] (the rod side of a
#: 25/12 mm cylinder intensifies the supply by A_c/A_r = 1.3 when the cap side is blocked)
PRESSURE_LIMIT_FACTOR = 2.0
#: the bench's thresholds; the leg scores its plan after half a cycle (the plan starts from the held rest pose,
#: its start-up transient is shorter than the bench's start on the stop), so 2-cycle runs keep 1.5 scored cycles
LEG_THRESHOLDS = dataclasses.replace(DEFAULT_THRESHOLDS, settle_cycles=0.5)
#: the leg's control laws with a thesis gain set (spec 3.5)
LEG_LAWS = ('pid', 'osffpid')


def thesis_gains(rig, law: str) -> tuple[float, float, float]:
    """(K_P, K_I, K_D) of ``law`` from the rig's ``controller.gain_sets`` (spec 3.5: the thesis' RCGA gains for
    both valves, 70 mm vertical at 0.5 Hz), the one description of them."""
    sets = rig.controller.gain_sets
    g = getattr(sets, law, None) if sets is not None else None
    if g is None:
        raise ConfigError(f'rig {rig.name!r}: controller.gain_sets has no set for {law!r}')
    return (g.kp, g.ki, g.kd)


def _plan_rig(rig, controller: str | None, plan: str | None, frequency: float | None, cycles: float | None,
              gains: tuple[float, float, float] | None = None, settle_time: float | None = None):
    over: dict[str, Any] = {}
    if gains is not None:
        over.update({'controller.gains.kp': float(gains[0]), 'controller.gains.ki': float(gains[1]),
                     'controller.gains.kd': float(gains[2])})
    if settle_time is not None:
        over['plan.settle_time'] = float(settle_time)
    r = rig.with_overrides(over) if over else rig
    return r.with_options(controller=controller, plan=plan, frequency=frequency, cycles=cycles)


def demand_velocities(rig, points_per_cycle: int = 400) -> dict[str, np.ndarray]:
    """Per actuator the demanded stroke velocity y_d' [m/s] at ``points_per_cycle`` samples of each plan cycle
    (the plan's own time, from its start), through the inverse kinematics."""
    from ehas_kinematics.plans.foot import foot_plan
    if rig.plan is None:
        raise ConfigError(f'rig {rig.name!r} has no foot plan: its stability check is `ehas stability` of the bench')
    fp = foot_plan(rig.plan, rig.mechanism.geometry)
    n = max(8, int(round(points_per_cycle * rig.plan.cycles)))
    t = np.arange(n) * (rig.plan.cycles / rig.plan.frequency) / n
    d = fp.stroke_demand_array(t)
    return {a.name: d[:, i, 1].copy() for i, a in enumerate(rig.actuators)}


def leg_threshold(rig, kp: float, ki: float, kd: float, *, reading: str = 'clean', gain_source: str = 'feedforward',
                  points_per_cycle: int = 400) -> dict[str, Any]:
    """The error-dynamics coefficients (4.10a-g) of each valve along the rig's plan: JSON-ready per actuator
    and branch g, 1/g, the threshold K_D* and the verdict at ``kd``; ``dynamics`` the ServoErrorDynamics."""
    vel = demand_velocities(rig, points_per_cycle)
    per: dict[str, Any] = {}
    dyn = {}
    for a in rig.actuators:
        model = rig.controller_model(a, 'osffpid')
        d = servo_error_dynamics(model, vel[a.name], kp, ki, kd, reading=reading, gain_source=gain_source,
                                 load_force=rig.controller.servo_load_force,
                                 pressure_margin=rig.controller.pressure_margin)
        dyn[a.name] = d
        branches = {}
        for label, mask in (('extension', d.extension), ('retraction', ~d.extension)):
            if not np.any(mask):
                continue
            g = d.gain[mask]
            thr = d.kd_threshold[mask]
            branches[label] = {'samples': int(mask.sum()), 'gain_min': float(g.min()), 'gain_max': float(g.max()),
                               'inverse_gain_max': float((1.0 / g).max()), 'kd_threshold_max': float(thr.max()),
                               'stable_fraction': float(np.mean(d.stable_samples[mask]))}
        per[a.name] = {'kd_required': d.kd_required, 'stable': d.stable, 'branches': branches,
                       'velocity_range': [float(vel[a.name].min()), float(vel[a.name].max())]}
    kd_star = max(v['kd_required'] for v in per.values())
    return {'reading': reading, 'gain_source': gain_source, 'kp': kp, 'ki': ki, 'kd': kd,
            'kd_required': kd_star, 'stable': all(v['stable'] for v in per.values()), 'actuators': per,
            'dynamics': dyn}


@dataclass
class LegClosedLoop:
    """One closed-loop run of the leg and its classification per actuator (module docstring). ``unstable``,
    ``bounded``, ``oscillating``, ``saturating`` are over the actuators (what :func:`agreement` reads)."""

    controller: str
    kp: float
    ki: float
    kd: float
    plan: str
    frequency: float
    cycles: float
    scored_cycles: float
    actuators: dict[str, dict[str, Any]]
    failure: str | None
    wall_time: float
    t: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    errors: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def bounded(self) -> bool:
        return self.failure is None and all(a['bounded'] for a in self.actuators.values())

    @property
    def oscillating(self) -> bool:
        return any(a['oscillating'] for a in self.actuators.values())

    @property
    def saturating(self) -> bool:
        return any(a['saturating'] for a in self.actuators.values())

    @property
    def unstable(self) -> bool:
        return (not self.bounded) or self.oscillating

    @property
    def verdict(self) -> str:
        base = 'unbounded' if not self.bounded else ('bounded, sustained oscillation' if self.oscillating
                                                     else 'bounded')
        return base + (', saturating' if self.saturating else '')

    def describe(self) -> str:
        if self.failure:
            return f'{self.verdict}: simulation stopped: {self.failure}'
        parts = []
        for name, a in self.actuators.items():
            dom = f"{a['dominant_frequency']:.1f} Hz" if a['dominant_frequency'] is not None else '-'
            parts.append(f"{name}: max|e| {a['max_abs_error'] * 1e3:.2f} mm of a {a['amplitude'] * 1e3:.1f} mm, "
                         f"RMSE {a['rmse'] * 1e3:.2f} mm, error power >= {a['cutoff_frequency']:.3g} Hz "
                         f"{100 * a['hf_power_fraction']:.1f} % (peak {dom}), V at limit {100 * a['saturation']:.1f} %")
        return f'{self.verdict}; ' + '; '.join(parts)

    def to_json(self) -> dict[str, Any]:
        def fin(v):
            if isinstance(v, dict):
                return {k: fin(x) for k, x in v.items()}
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v
        out = {f.name: fin(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name not in ('t', 'errors')}
        out['verdict'] = self.verdict
        return out


def _classify_actuator(run, rig, name: str, k0: int, th: Thresholds) -> dict[str, Any]:
    a = run.actuator(name)
    act = next(x for x in rig.actuators if x.name == name)
    dt = rig.timing.tick
    freq = rig.plan.frequency
    e_plan = np.asarray(a['error'])[k0:]
    yd = np.asarray(a['yd'])[k0:]
    amp = 0.5 * float(yd.max() - yd.min())
    if not amp > 0.0:
        raise ConfigError(f'actuator {name}: its stroke demand does not move over the plan')
    skip = int(round(th.settle_cycles / freq / dt))
    e = e_plan[skip:]
    v = np.asarray(a['voltage'])[k0 + skip:]
    vmax = act.plant.valve.max_voltage
    y = np.asarray(a['true_y'])[k0:]
    stroke = act.plant.cylinder.stroke
    contact = int(np.sum((y <= 0.0) | (y >= stroke)))
    pmax = float(max(np.max(a['true_pc'][k0:]), np.max(a['true_pr'][k0:])))
    plimit = th.pressure_limit if th.pressure_limit is not None else PRESSURE_LIMIT_FACTOR * rig.supply.relief_pressure
    max_e = float(np.max(np.abs(e_plan)))
    bounded = bool(math.isfinite(max_e) and max_e <= th.error_bound_fraction * amp and contact == 0 and pmax <= plimit)
    osc = oscillation_metrics(e, dt, freq, amp, th, phase0=(skip * dt * freq) % 1.0)
    sat = float(np.mean(np.abs(v) >= vmax * (1.0 - 1e-9)))
    idx = tracking_indices(e, np.asarray(a['coil'])[k0 + skip:], dt, amp, vmax)
    return {'amplitude': amp, 'bounded': bounded, 'oscillating': bool(osc['oscillating']),
            'saturating': bool(sat >= th.saturation_fraction), 'max_abs_error': max_e, 'rmse': float(idx['RMSE']),
            'stop_contact_ticks': contact, 'max_chamber_pressure': pmax, 'pressure_limit': float(plimit),
            'saturation': sat, 'hf_power_fraction': float(osc['hf_power_fraction']),
            'cutoff_frequency': float(osc['cutoff_frequency']), 'hf_rms': float(osc['hf_rms']),
            'dominant_frequency': osc['dominant_frequency'], 'oscillation_test': osc['test'],
            'periods_above': osc['periods_above']}


def leg_closed_loop(rig, controller: str, kp: float, ki: float, kd: float, *, plan: str | None = None,
                    frequency: float | None = None, cycles: float | None = None, settle_time: float | None = None,
                    thresholds: Thresholds = LEG_THRESHOLDS) -> LegClosedLoop:
    """Simulate the leg with ``controller`` and the gains (both valves) on the plan and classify each actuator."""
    r = _plan_rig(rig, controller, plan, frequency, cycles, (kp, ki, kd), settle_time)
    dt = r.timing.tick
    k0 = int(round(r.plan.settle_time / dt))
    if thresholds.settle_cycles >= r.plan.cycles:
        raise ConfigError(f'closed-loop check: {r.plan.cycles:g} plan cycles leave nothing after '
                          f'{thresholds.settle_cycles:g} settle cycles')
    started = time.perf_counter()
    base = dict(controller=controller, kp=float(kp), ki=float(ki), kd=float(kd), plan=r.plan.type,
                frequency=float(r.plan.frequency), cycles=float(r.plan.cycles),
                scored_cycles=float(r.plan.cycles - thresholds.settle_cycles))
    try:
        run = simulate(r)
    except SimulationError as exc:
        return LegClosedLoop(**base, actuators={a.name: {'bounded': False, 'oscillating': False, 'saturating': False}
                                                for a in r.actuators},
                             failure=str(exc), wall_time=time.perf_counter() - started)
    per = {a.name: _classify_actuator(run, r, a.name, k0, thresholds) for a in r.actuators}
    return LegClosedLoop(**base, actuators=per, failure=None, wall_time=time.perf_counter() - started,
                         t=np.asarray(run['t']), errors={a.name: np.asarray(run.actuator(a.name)['error'])
                                                         for a in r.actuators})


def kd_sweep_values(kd_star: float, kd_thesis: float) -> list[float]:
    """K_D values across a predicted threshold K_D*: 0, the thesis' K_D, 0.5, 0.9, 1.1, 2 x K_D* (sorted,
    unique); without a threshold (K_D* = 0): 0, the thesis' K_D and 5x, 20x it."""
    if kd_star > 0.0:
        vals = [0.0, kd_thesis, 0.5 * kd_star, 0.9 * kd_star, 1.1 * kd_star, 2.0 * kd_star]
    else:
        vals = [0.0, kd_thesis, 5.0 * kd_thesis, 20.0 * kd_thesis]
    return sorted({round(v, 6) for v in vals})


def check_gains(rig, controller: str, gains: Sequence[tuple[float, float, float]], *, reading: str = 'clean',
                gain_source: str = 'feedforward', closed_loop: bool = True, settle_time: float | None = None,
                progress=None) -> list[dict[str, Any]]:
    """For each (K_P, K_I, K_D): the threshold of both readings at those gains, the closed-loop run and the
    agreement of ``reading``'s verdict with it (and of the other reading's)."""
    rows = []
    for i, (kp, ki, kd) in enumerate(gains):
        th = {rd: leg_threshold(rig, kp, ki, kd, reading=rd, gain_source=gain_source) for rd in ('clean', 'thesis')}
        row: dict[str, Any] = {'controller': controller, 'kp': kp, 'ki': ki, 'kd': kd,
                               'criterion': {rd: {k: v for k, v in t.items() if k != 'dynamics'}
                                             for rd, t in th.items()}}
        if closed_loop:
            if progress is not None:
                progress(i, len(gains), kd)
            cl = leg_closed_loop(rig, controller, kp, ki, kd, settle_time=settle_time)
            row['closed_loop'] = cl.to_json()
            row['agreement'] = {rd: agreement(th[rd]['stable'], cl) for rd in th}
            row['_result'] = cl
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------- `ehas stability --rig <leg>`

def _fmt_criterion(c: dict[str, Any]) -> str:
    parts = []
    for name, a in c['actuators'].items():
        br = ', '.join(f"{b} g {v['gain_min']:.3f}..{v['gain_max']:.3f} m/(s V), K_D* {v['kd_threshold_max']:+.3f}"
                       for b, v in a['branches'].items())
        parts.append(f'{name}: {br}')
    return '; '.join(parts)


def stability_report(rig, *, controllers: Sequence[str], gains: dict[str, tuple[float, float, float]],
                     reading: str = 'clean', gain_source: str = 'feedforward', closed_loop: bool = True,
                     sweep: bool = True, settle_time: float | None = None, progress: bool = True
                     ) -> tuple[dict[str, Any], list[str]]:
    """What ``ehas stability --rig serial_leg`` prints: the threshold of both readings per branch for the
    controllers' gains (and a K_D sweep of the first controller across the thesis reading's threshold),
    beside the closed-loop verdicts and their agreement."""
    import sys
    other = 'thesis' if reading == 'clean' else 'clean'
    sets: list[tuple[str, str, tuple[float, float, float]]] = [(c, 'gains', gains[c]) for c in controllers]
    if sweep:
        c0 = controllers[0]
        kp, ki, kd = gains[c0]
        kd_star = leg_threshold(rig, kp, ki, kd, reading='thesis', gain_source=gain_source)['kd_required']
        sets += [(c0, 'K_D sweep', (kp, ki, k)) for k in kd_sweep_values(kd_star, kd) if k != kd]

    def prog(i: int, n: int, kd: float) -> None:
        if progress:
            sys.stderr.write(f'\rstability: closed-loop run {len(rows) + 1}/{len(sets)} (K_D {kd:g})   ')
            sys.stderr.flush()
    rows: list[dict[str, Any]] = []
    for c, role, g in sets:
        row = check_gains(rig, c, [g], reading=reading, gain_source=gain_source, closed_loop=closed_loop,
                          settle_time=settle_time, progress=prog)[0]
        row['role'] = role
        rows.append(row)
    if progress and closed_loop:
        sys.stderr.write('\n')
    plan = rig.plan
    lines = [f'{rig.name}: linearised error dynamics (4.10a-g, spec 3.6) of each valve along the {plan.type} plan at '
             f'{plan.frequency:g} Hz (servo_error_dynamics, {gain_source} gain, the controllers\' valve model); '
             f'default reading {reading!r}']
    first = rows[0]['criterion']
    for rd in (reading, other):
        lines.append(f"  {rd:6s} reading: K_D* = {first[rd]['kd_required']:.3f} V s/m  ({_fmt_criterion(first[rd])})")
    lines.append("  'clean' (default): a2 = 1 + g K_D > 0 for every K_D >= 0; 'thesis': the printed (4.10f) needs "
                 "K_D > 1/g on retraction. The clean reading is the default: it is what the linearisation gives, and "
                 "the thesis' own experiments ran stable at K_D 0.14-0.22 V s/m.")
    verdicts = {reading: [], other: []}
    for row in rows:
        kp, ki, kd = row['kp'], row['ki'], row['kd']
        crit = ', '.join(f"{rd} {'stable' if row['criterion'][rd]['stable'] else 'UNSTABLE'}" for rd in (reading, other))
        line = f"  {row['controller']:7s} {row['role']:9s} K_P {kp:g} K_I {ki:g} K_D {kd:g}: criterion {crit}"
        if 'closed_loop' in row:
            cl = row.pop('_result')
            ag = row['agreement']
            for rd in verdicts:
                verdicts[rd].append(ag[rd]['verdict'])
            line += (f"\n      closed loop ({cl.plan} {cl.frequency:g} Hz, {cl.cycles:g} cycles): {cl.describe()}"
                     f"\n      -> {reading}: {ag[reading]['verdict']}; {other}: {ag[other]['verdict']}")
        lines.append(line)
    out = {'rig': rig.name, 'plan': plan.type, 'frequency_hz': plan.frequency, 'reading': reading,
           'gain_source': gain_source, 'thresholds': dataclasses.asdict(LEG_THRESHOLDS),
           'pressure_limit_factor': PRESSURE_LIMIT_FACTOR,
           'settle_time_s': plan.settle_time if settle_time is None else settle_time, 'rows': rows}
    if closed_loop:
        summary = {}
        for rd, vs in verdicts.items():
            summary[rd] = {'agree': all(v.startswith('agree') for v in vs),
                           'conservative': sum(v == 'conservative' for v in vs),
                           'optimistic': sum(v == 'optimistic' for v in vs), 'runs': len(vs)}
            lines.append(f"  {rd} reading vs closed loop: {len(vs) - summary[rd]['conservative'] - summary[rd]['optimistic']} "
                         f"agree, {summary[rd]['conservative']} conservative, {summary[rd]['optimistic']} optimistic "
                         f"of {len(vs)} runs")
        out['agreement'] = summary
    return out, lines


def run_cli(args, rig) -> tuple[dict[str, Any], str]:
    """``ehas stability`` on a leg rig (called by ``cli.cmd_stability``): options controller (pid | osffpid,
    default both), kp/ki/kd (default the thesis' per controller, spec 3.5), plan, freq (one value; default the
    thesis' tuning plan, vertical 0.5 Hz), reading, no_closed_loop, no_sweep, settle."""
    if args.controller is not None and args.controller not in LEG_LAWS:
        raise ConfigError(f'--controller {args.controller!r}: a leg rig runs {list(LEG_LAWS)}')
    controllers = [args.controller] if args.controller else ['pid', 'osffpid']
    gains = {}
    for c in controllers:
        kp, ki, kd = thesis_gains(rig, c)
        gains[c] = (args.kp if args.kp is not None else kp, args.ki if args.ki is not None else ki,
                    args.kd if args.kd is not None else kd)
    freq = None
    if args.freq is not None:
        try:
            freq = float(args.freq)
        except ValueError:
            raise ConfigError(f'--freq {args.freq!r}: a leg rig takes one plan frequency [Hz]') from None
    r = rig.with_options(plan=args.plan or 'vertical', frequency=freq if freq is not None else 0.5,
                         cycles=args.sim_cycles if args.sim_cycles is not None else 2.0)
    out, lines = stability_report(r, controllers=controllers, gains=gains, reading=args.reading,
                                  closed_loop=not args.no_closed_loop, sweep=not args.no_sweep,
                                  settle_time=args.settle, progress=not args.json)
    return out, '\n'.join(lines)
