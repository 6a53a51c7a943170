"""The ``ehas`` command line: argparse front end, one typed ``cmd_*`` function per verb.

Results go to stdout (``--json`` for machines), progress to stderr. Domain errors
(:class:`ehas_plant.errors.RigError`) become a one-line message and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from ehas_plant.errors import RigError

CONTROLLERS = ('pi', 'pid', 'cffpi', 'osffpi', 'osffpid')


def repo_root() -> Path:
    """The checkout's root (EHAS_ROOT from the ./ehas launcher, else derived from this file)."""
    env = os.environ.get('EHAS_ROOT')
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2]


def _emit(obj: Any, as_json: bool, text: str) -> None:
    if as_json:
        json.dump(obj, sys.stdout, indent=2, sort_keys=False)
        sys.stdout.write('\n')
    else:
        sys.stdout.write(text.rstrip('\n') + '\n')


def _add_run_options(p: argparse.ArgumentParser, *, cycles_default: float | None = None) -> None:
    p.add_argument('--rig', default='single_cylinder', help='rig name or YAML path (default single_cylinder)')
    p.add_argument('--controller', choices=CONTROLLERS, help='control law (default: the rig file\'s)')
    p.add_argument('--freq', type=float, help='demand frequency [Hz] (default: the rig file\'s)')
    p.add_argument('--plan', choices=('vertical', 'circle', 'heave', 'walk_representative', 'static_walk'),
                   help='task-space plan: the leg\'s foot plan (vertical, circle; spec manipulators 4.1) or the '
                        'quadruped\'s (heave, walk_representative, static_walk; spec 4.2-4.5); default: the rig '
                        'file\'s')
    p.add_argument('--cycles', type=float, default=cycles_default, help='cycles to run and score')
    p.add_argument('--amplitude', type=float, help='demand amplitude a [m] (default 0.02)')
    p.add_argument('--pump', choices=('vd', 'fd'), help='pump mode (default: the rig file\'s)')
    p.add_argument('--kp', type=float, help='proportional gain [V/m]')
    p.add_argument('--ki', type=float, help='integral gain [V/(m s)]')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', dest='overrides',
                   help='override one value of the rig description (YAML value, dotted key), e.g. '
                        'rig.ageing.fault_leakage_factor=10; repeatable')
    p.add_argument('--json', action='store_true', help='machine-readable result on stdout')


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """['a.b=1', ...] -> {'a.b': 1, ...}; the value is parsed as YAML (numbers, booleans, lists)."""
    from ehas_plant.errors import ConfigError
    from ehas_plant.rig.description import parse_yaml_value
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition('=')
        if not sep or not key.strip():
            raise ConfigError(f'--set {item!r}: expected KEY=VALUE, e.g. rig.ageing.fault_time=4.0')
        out[key.strip()] = parse_yaml_value(value)
    return out


def _rig_from_args(args: argparse.Namespace):
    from ehas_plant.rig.description import load_rig
    rig = load_rig(args.rig).with_overrides(parse_overrides(getattr(args, 'overrides', [])), label='--set')
    return rig.with_options(controller=args.controller, frequency=args.freq, cycles=args.cycles,
                            amplitude=args.amplitude, pump_mode=args.pump, kp=args.kp, ki=args.ki,
                            plan=getattr(args, 'plan', None))


def format_leg_result(res: dict[str, Any]) -> str:
    """Human-readable Table 4.1 indices of one leg run, in the thesis' units (mm, x10^3)."""
    i, f = res['indices'], res['foot']
    text = (f"{res['rig']} {res['controller']} {res['plan']} {res['frequency_hz']:g} Hz x {res['cycles']:g} cycles "
            f"(after a {res['settle_time_s']:g} s hold)\n"
            f"  IAE_f {i['IAE_f']:.3f}  RMSE_f {i['RMSE_f'] * 1e3:.3f} mm  (x {f['RMSE_fx'] * 1e3:.3f}, "
            f"z {f['RMSE_fz'] * 1e3:.3f} mm)\n")
    for k in ('l', 'u'):
        text += (f"  IAE_{k} x10^3 {i[f'IAE_{k}'] * 1e3:.2f}  RMSE_{k} {i[f'RMSE_{k}'] * 1e3:.3f} mm  "
                 f"CE_{k} x10^3 {i[f'CE_{k}'] * 1e3:.2f}  TV_{k} {i[f'TV_{k}']:.3f} V s\n")
    if 'RMSE_rho' in f:
        text += f"  radius error: RMSE {f['RMSE_rho'] * 1e3:.3f} mm, max {f['max_abs_rho'] * 1e3:.3f} mm\n"
    return text.rstrip('\n')


def format_result(res: dict[str, Any]) -> str:
    """Human-readable lines of one run's indices (mm, kW only here)."""
    if res.get('mechanism') == 'quadruped_body':
        from .reports.quadruped import format_quadruped_result
        return format_quadruped_result(res)
    if 'plan' in res:
        return format_leg_result(res)
    if 'indices_per_valve' in res:
        return (f"{res['rig']} {res['controller']} {res['frequency_hz']:g} Hz x {res['cycles']:g} cycles, "
                f"{res['valves']} valves: IAE " + ', '.join(f"{n} {v['IAE']:.4f}" for n, v in
                                                          res['indices_per_valve'].items()))
    i = res['indices']
    return (f"{res['rig']} {res['controller']} {res['frequency_hz']:g} Hz x {res['cycles']:g} cycles, "
            f"pump {res['pump_mode']}\n"
            f"  IAE {i['IAE']:.4f}  ISCE {i['ISCE']:.4f}  IADE {i['IADE']:.3f}  IADCE {i['IADCE']:.3f}\n"
            f"  mean |e| {i['IAE'] * 1000 * res.get('amplitude_m', 0.02):.3f} mm, max |e| "
            f"{res['max_abs_error_m'] * 1000:.3f} mm\n"
            f"  pump power {res['pump_power_w'] / 1000:.2f} kW (FD reference {res['fd_power_w'] / 1000:.2f} kW), "
            f"power saved {res['power_saved_w'] / 1000:.2f} kW")


def format_condition(cond: dict[str, Any], too_few: bool = False) -> str:
    """Lines of a condition trend (``analysis.condition_summary``); '' when no cycle was monitored
    (unless ``too_few``: then say so)."""
    if cond.get('cycles'):
        text = f"\n  condition: {cond['worst_level']} (worst); per cycle score " + ', '.join(
            f"{c['cycle']}:{c['score']:.3f}{'' if c['level'] == 'OK' else ' ' + c['level']}" for c in cond['cycles'])
        causes = {c['likely_cause'] for c in cond['cycles'] if c['likely_cause']}
        if causes:
            text += '\n  likely cause: ' + '; '.join(sorted(causes))
        return text
    if cond and too_few:
        return f"\n  condition: too few cycles to monitor ({cond['baseline_cycles']} baseline)"
    return ''


def cmd_sim(args: argparse.Namespace) -> int:
    """Offline simulation of one run; prints the thesis indices (3.17a-e)."""
    from .analysis.run import condition_summary, condition_trend, monitored
    from .analysis.run_data import evaluate
    from .offline.simulator import simulate
    rig = _rig_from_args(args)
    if args.threads is not None and args.threads < 1:
        raise RigError(f'--threads {args.threads}: must be at least 1')
    run = simulate(rig, progress=not args.json, threads=args.threads)
    res = evaluate(run)
    res['realtime_factor'] = run.meta['realtime_factor']
    res['threads'] = run.meta.get('threads', 1)
    if monitored(rig):       # the one-valve bench: its sinusoid's amplitude and condition monitor
        res['amplitude_m'] = rig.demand.amplitude
        res['condition'] = condition_summary(condition_trend(run))
    _emit(res, args.json, format_result(res) + f"\n  simulated {len(run) * rig.timing.tick:.2f} s at "
                                               f"{run.meta['realtime_factor']:.0f}x real time"
          + format_condition(res.get('condition', {})))
    return 0


class _ImportMeanwhile:
    """Import what the analysis of a run needs (the run data, pyplot and its first drawing) in a thread,
    started where it costs the run least (:func:`~ehas_bringup.bringup.run_graph`'s ``meanwhile``: beside the
    starting processes if they leave a core free, else once the ticks are over); :meth:`join` before use."""

    def __init__(self, plots: bool) -> None:
        self.plots = plots
        self.thread = None

    def _work(self) -> None:
        import importlib
        try:
            importlib.import_module('ehas_bringup.analysis.run')
            if self.plots:
                import matplotlib
                matplotlib.use('Agg')
                plt = importlib.import_module('matplotlib.pyplot')
                # the first drawing in a process finds the fonts and builds the mathtext parser (0.05-0.1 s):
                # done here, a run's own plot after it starts drawing at once
                fig = plt.figure(figsize=(1, 1))
                fig.text(0.1, 0.5, r'$V_{f0}$ [mm]')
                fig.canvas.draw()
                plt.close(fig)
        except Exception:  # noqa: BLE001 - the analysis' own import, after the run, says what is wrong
            pass

    def start(self) -> None:
        import threading
        if self.thread is None:
            self.thread = threading.Thread(target=self._work, name='ehas-import', daemon=True)
            self.thread.start()

    def join(self) -> None:
        if self.thread is not None:
            self.thread.join()


def cmd_run(args: argparse.Namespace) -> int:
    """Bring up the rig's node graph (ros2 run), record it to MCAP, then analyse the recording."""
    from .bringup import run_graph
    rig = _rig_from_args(args)
    importing = _ImportMeanwhile(not args.no_plots)
    try:
        return _run_and_analyze(args, rig, run_graph, importing)
    finally:
        importing.join()


def _run_and_analyze(args: argparse.Namespace, rig, run_graph, importing) -> int:
    record = Path(args.record).resolve() if args.record else None
    from .hosts import parse_hosts
    placement = parse_hosts(args.hosts)
    # a split runs a process per node (a container cannot be split): the default then, whatever the rig's
    args.arrangement = args.arrangement or ('process-per-node' if placement is not None else rig.graph.arrangement)
    if placement is not None and args.arrangement != 'process-per-node':
        raise RigError('--hosts needs --arrangement process-per-node (a composed container cannot be split)')
    options = dict(mode=args.mode, record=record, run_root=Path(args.runs_dir).resolve(), duration=args.duration,
                   progress=not args.json, arrangement=args.arrangement, message_path=args.message_path,
                   transport=args.transport, intra_process=not args.no_intra_process, meanwhile=importing.start)
    if placement is not None:
        with placement:
            if not args.json:
                sys.stderr.write(f'run: --hosts {args.hosts}: {placement.describe()}\n')
            res = run_graph(rig, placement=placement, **options)
    else:
        res = run_graph(rig, **options)
    if record is not None:
        import shutil
        shutil.copy(res.run_dir / 'params.yaml', res.mcap.with_suffix('.params.yaml'))
    out: dict[str, Any] = {'run_dir': str(res.run_dir), 'mcap': str(res.mcap), 'mode': args.mode,
                           'arrangement': args.arrangement, 'intra_process': not args.no_intra_process,
                           'message_path': args.message_path,
                           'transport': args.transport, 'hosts': args.hosts,
                           'ros_domain_id': res.domain_id, 'exit_codes': res.exit_codes, 'problems': res.problems,
                           'wall_time_s': res.wall_time_s, 'ticks_planned': res.ticks,
                           'cpu_cores_per_node': res.cpu_per_node, 'start_cpu_s': res.start_cpu_s,
                           'cpu_cores_total': sum(res.cpu_per_node.values()) if res.cpu_per_node else None,
                           'clocked_wall_s': res.clocked_wall_s}
    text = [f'run {res.run_dir.name}: {res.ticks} ticks in {res.wall_time_s:.1f} s wall; recording {res.mcap}']
    if res.mcap.exists():
        from .recording.mcap_reader import is_complete
        if not is_complete(res.mcap):
            res.problems.append(f'the recording was not closed (no summary): ./ehas repair {res.mcap}')
        try:
            importing.join()
            from .analysis.run import analyze, load_run
            loaded = load_run(res.mcap)          # read once, for the analysis and the plots
            ana = analyze(res.mcap, loaded)
            out['analysis'] = ana
            text.append(format_result(ana) + format_condition(ana.get('condition', {})))
            tm = ana['timing']
            text.append(f"  recorded {ana['ticks']} ticks; " + ', '.join(
                f'{k} {v:.3f}' if isinstance(v, float) else f'{k} {v}' for k, v in tm.items()))
            from .recording.mcap_reader import run_complete
            done = run_complete(res.mcap)   # the plant's own figure: its ticks over their wall time
            if done is not None:
                out['realtime_factor'] = done['realtime_factor']
                out['tick_wall_time_s'] = done['wall_time_s']
                text.append(f"  {args.mode}: {done['ticks']} ticks in {done['wall_time_s']:.3f} s "
                            f"({done['ticks'] / done['wall_time_s']:.1f} ticks/s, {done['realtime_factor']:.3f}x "
                            f"real time; first tick to last, as the plant's log)")
            if res.cpu_per_node:
                text.append('  CPU [cores]: ' + ', '.join(f'{n} {c:.2f}' for n, c in res.cpu_per_node.items())
                            + f' (total {sum(res.cpu_per_node.values()):.2f})')
            if not args.no_plots:
                from .analysis.run import plot_run
                out['plots'] = plot_run(loaded[0], res.run_dir)
                text.append('  plots: ' + ', '.join(out['plots']))
        except RigError as exc:
            res.problems.append(f'analysis failed: {exc}')
    for p in res.problems:
        text.append(f'PROBLEM: {p}')
    _emit(out, args.json, '\n'.join(text))
    return 1 if res.problems else 0


def cmd_analyze(args: argparse.Namespace) -> int:
    """Indices, timing figures and plots from a recorded run."""
    from .analysis.run import analyze, load_run, plot_run
    loaded = load_run(args.mcap)
    res = analyze(args.mcap, loaded)
    text = format_result(res) + '\n  timing: ' + ', '.join(
        f'{k} {v:.3f}' if isinstance(v, float) else f'{k} {v}' for k, v in res['timing'].items())
    text += format_condition(res.get('condition', {}), too_few=True)
    if not args.no_plots:
        out = Path(args.out) if args.out else Path(args.mcap).resolve().parent
        res['plots'] = plot_run(loaded[0], out)
        text += '\n  plots: ' + ', '.join(res['plots'])
    _emit(res, args.json, text)
    return 0


def cmd_repair(args: argparse.Namespace) -> int:
    """Rebuild the summary and index of a recording whose writer was killed (ehas_bringup.recording.mcap_repair)."""
    from .recording.mcap_repair import format_result, repair
    res = repair(args.mcap, args.out, force=args.force)
    _emit(res.to_json(), args.json, format_result(res))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Thesis Table 3.4 reproduced on the emulated rig, with Fig. 3.10 and 3.17 style plots; on a leg rig
    Table 4.1 with Figs. 4.5-4.11 style plots, or the gain sensitivity of sec. 4.7.6
    (ehas_bringup.reports.serial_leg)."""
    from ehas_plant.errors import ConfigError
    from ehas_plant.rig.description import load_rig

    from .reports.serial_leg import is_leg_rig, report_from_args
    if load_rig(args.rig).mechanism_type == 'quadruped_body':
        from .reports.quadruped import quadruped_report
        out = Path(args.out) if args.out else repo_root() / 'reports' / 'quadruped'
        res = quadruped_report(args.rig, out, overrides=parse_overrides(args.overrides), plots=not args.no_plots)
        _emit({k: v for k, v in res.items() if k != 'text'}, args.json, res['text'])
        return 0
    if is_leg_rig(load_rig(args.rig)):
        res = report_from_args(args, repo_root() / 'reports')
        _emit(res, args.json, res['text'])
        return 0
    if args.plan or args.gain_sensitivity or args.overrides or args.cycles is not None:
        raise ConfigError(f'rig {args.rig!r}: --plan, --gain-sensitivity, --cycles and --set belong to the leg report '
                          f'(a rig with a task-space plan)')
    from .reports.single_cylinder import table_3_4
    out = Path(args.out) if args.out else repo_root() / 'reports' / 'table_3_4'
    res = table_3_4(args.rig, out, freqs=args.freqs, progress=True, plots=not args.no_plots)
    _emit(res, args.json, res['text'])
    return 0


def cmd_condition(args: argparse.Namespace) -> int:
    """The condition monitor's verdicts for injected faults, per controller and frequency (thesis sec. 4.6)."""
    from .reports.condition import condition_table
    res = condition_table(args.rig, tuple(args.controllers), tuple(args.freqs), progress=not args.json)
    _emit(res, args.json, res['text'])
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Speed figures of this machine (offline simulation; later the ROS graph)."""
    if args.soak:
        import tempfile
        from .checks.soak import format_soak, soak
        from ehas_plant.rig.description import load_rig
        root = Path(args.soak_dir) if args.soak_dir else Path(tempfile.mkdtemp(prefix='ehas-soak-'))
        rep = soak(load_rig(args.rig), args.soak, root)
        _emit(rep.as_dict(), args.json, format_soak(rep) + f'\n(recording under {root})')
        return 0 if rep.verdict == 'ok' else 1
    if args.inspection:
        import tempfile
        from .checks.inspection import inspection_bench
        from ehas_plant.rig.description import load_rig
        root = Path(tempfile.mkdtemp(prefix='ehas-inspection-'))
        res = inspection_bench(load_rig(args.rig), float(args.graph_seconds), root, repeats=args.inspection_repeats,
                               progress=not args.json, transport=args.transport, arrangement=args.arrangement)
        _emit(res, args.json, res['text'] + f'\n(recordings under {root})')
        return 0
    if args.machine:
        from .checks.machine import machine_bench
        res = machine_bench(float(args.graph_seconds), progress=not args.json)
        _emit(res, args.json, res['text'])
        return 0
    if args.message_costs:
        from .checks.message_costs import message_costs
        lines: list[str] = []
        res = message_costs(lines)
        res['text'] = '\n'.join(lines).strip()
        _emit(res, args.json, res['text'])
        return 0
    if args.stress_starts:
        from .checks.stress import run_stress
        res = run_stress(args.stress_starts, rig_name=args.rig, duration=args.stress_duration,
                         progress=not args.json)
        _emit(res, args.json, res['text'])
        return 1 if res['node_deaths'] or res['failed_starts'] else 0
    from .checks.bench import run_bench
    res = run_bench(args)
    _emit(res, args.json, res['text'])
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Sweep the rig's uncalibrated effects (spool bandwidth, overlap) against thesis Table 3.4 IAE."""
    from .analysis.calibration import sweep
    res = sweep(args.rig, args.bandwidths, args.overlaps)
    _emit(res, args.json, res['text'])
    return 0


def _freq_range(text: str) -> list[float]:
    """'0.1..3' -> the thesis' frequencies in that range (0.1, 0.5, 1, 2, 3); '1,2' -> [1, 2]; '2' -> [2]."""
    if '..' in text:
        lo, hi = (float(x) for x in text.split('..'))
        grid = [0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 7.0, 9.0]
        return [f for f in grid if lo - 1e-9 <= f <= hi + 1e-9] or [lo, hi]
    return [float(x) for x in text.split(',')]


def _effect_overrides(items: list[str] | None) -> dict[str, float]:
    """['spool_bandwidth=200', 'overlap_voltage=0'] -> {'spool_bandwidth': 200.0, 'overlap_voltage': 0.0}."""
    from ehas_plant.errors import ConfigError
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition('=')
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ''
        if not sep or not name.strip():
            raise ConfigError(f'--effect {item!r}: expected NAME=NUMBER, e.g. spool_bandwidth=200')
    return out


def cmd_stability(args: argparse.Namespace) -> int:
    """Extended Routh criterion (3.15f) of the linearised error dynamics (3.14a) along demand cycles,
    set beside closed-loop simulations of the same gains on the emulated rig (unless --no-closed-loop)."""
    from ehas_control.stability.routh import plot_coefficients, plot_routh, sweep, to_json
    from ehas_plant.rig.description import load_rig
    rig = load_rig(args.rig)
    if rig.mechanism_type == 'leg_links':            # the servo valves' K_D threshold (spec 3.6): leg_stability
        from .reports.leg_stability import run_cli
        out, text = run_cli(args, rig)
        _emit(out, args.json, text)
        return 0
    from ehas_plant.errors import ConfigError
    if args.controller not in (None, 'osffpi', 'cffpi'):
        raise ConfigError(f'--controller {args.controller!r}: the bench\'s criterion (3.15f) is for osffpi, cffpi')
    args.controller = args.controller or 'osffpi'
    args.kp = 180.0 if args.kp is None else args.kp
    args.ki = 100.0 if args.ki is None else args.ki
    args.freq = args.freq or '0.1..3'
    args.sim_cycles = 3.0 if args.sim_cycles is None else args.sim_cycles
    act = rig.actuators[0]
    model = rig.controller_model(act, args.controller)
    freqs = _freq_range(args.freq)
    effects = _effect_overrides(args.effect)
    if effects:
        from .reports.stability_check import with_effects
        with_effects(rig, effects)          # reject bad overrides before any work
    results = sweep(model, rig.controller, args.controller, args.kp, args.ki, rig.demand.amplitude, freqs,
                    points=args.points)
    rows = [to_json(r) for r in results]
    stable = all(r['stable'] for r in rows)
    out = {'controller': args.controller, 'kp': args.kp, 'ki': args.ki, 'frequencies_hz': freqs,
           'stable': stable, 'per_frequency': rows}
    closed = []
    if not args.no_closed_loop:
        from dataclasses import asdict
        from .reports.stability_check import DEFAULT_THRESHOLDS, agreement, closed_loop_check, overall_agreement
        for f, r in zip(freqs, rows):
            if not args.json:
                sys.stderr.write(f'\rstability: closed-loop simulation at {f:g} Hz ({args.sim_cycles:g} cycles)   ')
                sys.stderr.flush()
            cl = closed_loop_check(rig, args.controller, args.kp, args.ki, f, args.sim_cycles, effects=effects)
            closed.append(cl)
            r['closed_loop'] = dict(cl.to_json(), agreement=agreement(r['stable'], cl))
        if not args.json:
            sys.stderr.write('\n')
        out['agreement'] = overall_agreement(freqs, [r['closed_loop']['agreement'] for r in rows])
        out['closed_loop_settings'] = {'cycles': args.sim_cycles, 'rig_effects': effects,
                                       'thresholds': asdict(DEFAULT_THRESHOLDS)}
    lines = [f'{args.controller.upper()} K_P {args.kp:g} V/m, K_I {args.ki:g} V/(m s), a = '
             f'{rig.demand.amplitude * 1e3:g} mm: criterion (3.15f) {"HOLDS" if stable else "FAILS"}']
    for i, r in enumerate(rows):
        s = r['summary']
        lines.append(f"  {r['frequency']:4g} Hz {'stable  ' if r['stable'] else 'UNSTABLE'} "
                     f"a2 {s['a2']['min']:.3g}..{s['a2']['max']:.3g}  a0 {s['a0']['min']:.3g}..{s['a0']['max']:.3g}  "
                     f"r31 min {s['r31']['min']:.3g}  r41 min {s['r41']['min']:.3g}"
                     + ''.join(f"\n      {f['text']}" for f in r['failures']))
        if closed:
            lines.append(f"      closed loop: {closed[i].describe()}\n"
                         f"      -> {r['closed_loop']['agreement']['verdict']}")
    if closed:
        ag = out['agreement']
        eff = (' with rig effects ' + ', '.join(f'{k}={v:g}' for k, v in effects.items())) if effects else ''
        lines.append(f'  closed loop{eff} ({args.sim_cycles:g} cycles, first skipped): '
                     + ('criterion and simulation agree at every frequency' if ag['agree'] else
                        'criterion conservative at ' + (', '.join(f'{f:g}' for f in ag['conservative_at_hz']) or '-')
                        + ' Hz; optimistic at ' + (', '.join(f'{f:g}' for f in ag['optimistic_at_hz']) or '-')
                        + ' Hz'))
    if not args.no_plots:
        outdir = Path(args.out)
        outdir.mkdir(parents=True, exist_ok=True)
        tag = f'{args.controller}_kp{args.kp:g}_ki{args.ki:g}'
        out['plots'] = [plot_coefficients(results, outdir / f'coefficients_{tag}.png'),
                        plot_routh(results, outdir / f'routh_{tag}.png')]
        if closed:
            from .reports.stability_check import plot_closed_loop
            out['plots'].append(plot_closed_loop(closed, outdir / f'closed_loop_{tag}.png'))
        lines.append('  plots: ' + ', '.join(out['plots']))
    _emit(out, args.json, '\n'.join(lines))
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    """RCGA (or DE) identification (thesis sec. 3.5) of the OSFF or CFF model from a recorded PI run: the
    mean/SD table (3.12f,g), the bias vs the rig's true values with the bounds the estimates sit at, and
    with ``--validate`` the identified model's open-loop prediction (Is (3.12d), IAE (3.17a)) of the
    identification recording (in-sample) and of held-out recordings, beside the catalogue model's.

    ``--condition`` (thesis sec. 4.6 step 2): the condition set (c_v, c_l, c_lc, F_c, sigma_v) on RUN.mcap
    and, with ``--baseline``, on the baseline recording with the same seeds and settings: per parameter the
    two estimates, the change, whether it exceeds the runs' spread and the thesis' reading.
    The results and their text are built in :mod:`ehas_bringup.reports.identification`."""
    from ehas_plant.errors import ConfigError

    from .reports import identification as report

    method = args.method or ('de' if args.condition else 'ga')
    runs = args.runs if args.runs is not None else (5 if args.condition and method == 'de' else 50)
    if runs < 1:
        raise ConfigError(f'--runs {runs}: at least 1')
    if args.generations is not None and args.generations < 1:
        raise ConfigError(f'--generations {args.generations}: at least 1')
    if not args.condition and (args.baseline or args.fixed):
        raise ConfigError('--baseline and --fixed belong to --condition')
    if args.condition:
        if args.model != 'osff':
            raise ConfigError('--condition re-identifies the OSFF model (orifice leakage c_lA, 2.3c,d), '
                              'not --model cff')
        if args.validate:
            raise ConfigError('--validate is not available with --condition')
        out, text = report.condition_report(args, method, runs)
        _emit(out, args.json, '\n'.join(text))
        return 0

    leg = {'sharing': args.friction, 'loads': args.loads}
    rig, problem = report.problem_of(args.mcap, args.model, leg=leg)
    if report.is_leg(rig):
        if args.validate:
            raise ConfigError('--validate is for the single-cylinder bench; a leg recording identifies friction only')
        runs = args.runs if args.runs is not None else report.LEG_DEFAULT_RUNS
    out, text, identified = report.fit_report(args, method, runs, rig, problem)
    if args.validate:
        out['validation'], more = report.validation_report(args, rig, problem, identified)
        text += more
    _emit(out, args.json, '\n'.join(text))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Republish a recording on its own topics (QoS, timing, /clock), or check a controller against it."""
    from .recording.replay import (ReplayError, check_controller, check_controller_offline, format_check, format_replay,
                                   replay)
    rate = 0.0 if args.fast else args.rate
    if args.check_controller or args.offline:
        if args.topics or args.loop:
            raise ReplayError('--check-controller replays /clock, /ehas/demand and /ehas/measurements once; '
                              'it takes no --topics or --loop')
        overrides = parse_overrides(args.overrides)
        res = check_controller_offline(args.mcap, overrides) if args.offline else \
            check_controller(args.mcap, overrides, progress=not args.json)
        _emit(res, args.json, format_check(res))
        return 0
    if args.overrides:
        raise ReplayError('--set changes the controller of --check-controller; a plain replay republishes the '
                          'recording as it is')
    res = replay(args.mcap, rate=rate, topics=args.topics, loops=None if args.loop else 1,
                 wait_readers=args.wait_readers, timeout=args.wait_timeout, progress=not args.json)
    _emit(res.to_json(), args.json, format_replay(res))
    return 0


def cmd_topics(args: argparse.Namespace) -> int:
    """``ros2 topic list|echo|hz`` on rclpy's graph API, for machines without the ROS 2 command line."""
    from .topics_cli import run
    return run(args)


def cmd_config(args: argparse.Namespace) -> int:
    """``config show``: the resolved rig description as a commented, valid rig file (or JSON)."""
    from .config_show import resolved_description, show
    rig = _rig_from_args(args)
    if args.json:
        _emit({'rig': rig.name, 'source': rig.source, 'description': resolved_description(rig)}, True, '')
    else:
        sys.stdout.write(show(rig, 'ehas ' + ' '.join(sys.argv[1:])))
    return 0


def cmd_faults(args: argparse.Namespace) -> int:
    """Every default fault (a node killed or stalled, per mode) on the rig; the table of what it did."""
    import tempfile
    from .checks.faults import DEFAULT_FAULTS, fault_table, format_table
    rig = _rig_from_args(args)
    faults = [f for f in DEFAULT_FAULTS if not args.mode or f[2] == args.mode]
    with tempfile.TemporaryDirectory(prefix='ehas-faults-') as tmp:
        rows = fault_table(rig, Path(tmp), faults, progress=not args.json)
    _emit({'rig': rig.name, 'faults': [r.as_dict() for r in rows]}, args.json, format_table(rows))
    return 0


def cmd_test(args: argparse.Namespace) -> int:
    """Run the test suite (pytest) with the bootstrapped environment.

    Bare ``./ehas test``: two passes. The tests that start no ROS node, on every core (pytest-xdist, one
    module per worker; ``EHAS_TEST_WORKERS`` sets how many, 1 for none), then the ``graph`` tests
    (tests/conftest.py) one at a time, alone on the machine. With pytest arguments: one pass, as given."""
    import os
    extra = list(args.pytest_args)
    # the suite unless a test path is named (an option's value such as '-k name' is not a path)
    named = any(not a.startswith('-') and (repo_root() / a.split('::')[0]).exists() for a in extra)
    targets = [] if named else [str(repo_root() / 'tests')]
    quiet = [] if any(a.startswith(('-q', '-v')) for a in extra) else ['-q']
    pytest = [sys.executable, '-m', 'pytest', *quiet, *targets]
    if extra:
        return subprocess.call(pytest + extra, cwd=repo_root())
    workers = int(os.environ.get('EHAS_TEST_WORKERS', str(min(2, os.cpu_count() or 1))))
    par = ['-n', str(workers), '--dist', 'loadfile'] if workers > 1 else []
    codes = []
    for label, cmd in (('tests without ROS nodes' + (f', {workers} workers' if par else ''),
                        pytest + par + ['-m', 'not graph']),
                       ('graph tests, one at a time', pytest + ['-m', 'graph'])):
        sys.stderr.write(f'ehas test: {label}\n')
        sys.stderr.flush()
        codes.append(subprocess.call(cmd, cwd=repo_root()))
    # pytest exit 5: nothing collected in a pass (e.g. -m graph in a checkout without graph tests)
    return next((c for c in codes if c not in (0, 5)), 0)


def build_parser() -> argparse.ArgumentParser:
    from .bringup import ARRANGEMENTS, DEFAULT_ARRANGEMENT, DEFAULT_TRANSPORT, MESSAGE_PATHS, TRANSPORTS
    ap = argparse.ArgumentParser(prog='ehas', description='Emulated electrohydraulic rigs of the OSFF thesis.')
    sub = ap.add_subparsers(dest='verb', required=True, metavar='VERB')

    p = sub.add_parser('run', help='bring up the ROS 2 graph of a rig (ros2 run), record MCAP, analyse')
    _add_run_options(p)
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--arrangement', choices=ARRANGEMENTS, default=None,
                   help='a process per node, the rig\'s nodes composed in one rig_container process (the '
                        'recorder its own: composed), every node in it (composed-all), or every node but the '
                        'plant in it and the plant its own process (plant-apart); default: the rig '
                        f'file\'s graph.arrangement, else {DEFAULT_ARRANGEMENT} (the quadruped and the serial leg: '
                        'composed-all; with --hosts: process-per-node; README, "Arrangements")')
    p.add_argument('--no-intra-process', action='store_true',
                   help='composed-all, plant-apart: the messages between the hosted nodes through DDS too (the '
                        'baseline; by default they are handed over in process while no reader outside has matched)')
    p.add_argument('--transport', choices=TRANSPORTS, default=DEFAULT_TRANSPORT,
                   help="the rig's Fast DDS transports on this host: loopback UDPv4 (default) or rmw_fastrtps' own "
                        "shared memory + UDP (README, \"Transports\"); --hosts sets its own")
    p.add_argument('--message-path', choices=MESSAGE_PATHS, default=MESSAGE_PATHS[0],
                   help="how the rig's nodes read and write their topics: serialized CDR (default) or typed "
                        "sensor_msgs/JointState objects (the baseline; the same bytes on the topics)")
    p.add_argument('--hosts', metavar='SPLIT',
                   help='split the graph across two hosts the DDS way: local-split[:ADDR/P,ADDR/P] = two network '
                        'namespaces on this machine (root; plant, io_module, recorder on one; controllers, planner '
                        'on the other); two real machines: docs/reliability.md, "Two hosts"')
    p.add_argument('--record', help='MCAP path (default RUNS_DIR/<run>/run.mcap)')
    p.add_argument('--duration', type=float, help='run length [s] (default: cycles / freq)')
    p.add_argument('--runs-dir', default=str(repo_root() / 'runs'), help='where run directories go')
    p.add_argument('--no-plots', action='store_true')
    p.set_defaults(func=cmd_run)

    p = sub.add_parser('analyze', help='indices, timing and plots from a recorded MCAP')
    p.add_argument('mcap')
    p.add_argument('--out', help='plot directory (default: beside the MCAP)')
    p.add_argument('--no-plots', action='store_true')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser('repair', help='rebuild the summary and index of a recording whose writer was killed')
    p.add_argument('mcap', help='the .mcap file (or a run folder holding one)')
    p.add_argument('--out', help='write the repaired file here and leave the original untouched (default: in '
                                 'place, the original renamed RUN.mcap.orig)')
    p.add_argument('--force', action='store_true', help='rebuild even a file that has its summary and footer')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_repair)

    p = sub.add_parser('sim', help='offline simulation on the same tick sequence as the graph')
    _add_run_options(p)
    p.add_argument('--threads', type=int, help='threads of the compiled loop of a rig of independent benches '
                                               '(bench_bank; default one per actuator up to the usable cores; '
                                               'the same numbers with any count)')
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser('report', help='thesis Table 3.4 on the emulated rig (a leg rig: Table 4.1), with plots')
    p.add_argument('--rig', default='single_cylinder')
    p.add_argument('--out', help='output directory (default reports/table_3_4; leg: reports/table_4_1, '
                                 'reports/gain_sensitivity)')
    p.add_argument('--freqs', type=float, nargs='+',
                   help='frequencies [Hz] (default: the thesis table\'s, 0.1 0.5 1 2 3 4 5 7; leg 0.1 0.2 0.5 1)')
    p.add_argument('--plan', choices=('vertical', 'circle'), help='leg: only this foot plan (default both)')
    p.add_argument('--gain-sensitivity', action='store_true',
                   help='leg: thesis sec. 4.7.6 instead of Table 4.1 (vertical 0.2 Hz, upper K_P x1, x2, x2.5)')
    p.add_argument('--cycles', type=float, help='leg: plan cycles (default the rig file\'s, 2)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', dest='overrides',
                   help='leg: override one value of the rig description for every run (as for sim)')
    p.add_argument('--no-plots', action='store_true')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_report)

    p = sub.add_parser('condition', help='condition monitor verdicts for injected faults (thesis sec. 4.6)')
    p.add_argument('--rig', default='single_cylinder')
    p.add_argument('--controllers', nargs='+', choices=('pi', 'cffpi', 'osffpi'), default=['osffpi', 'cffpi', 'pi'])
    p.add_argument('--freqs', type=float, nargs='+', default=[0.5, 1.0, 2.0])
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_condition)

    p = sub.add_parser('bench', help='speed benchmarks with same-run baselines')
    p.add_argument('--rig', default='single_cylinder')
    p.add_argument('--seconds', type=float, default=3.0, help='simulated seconds per offline measurement')
    p.add_argument('--graph-seconds', type=float, default=10.0, help='wall seconds of the graph measurements')
    p.add_argument('--offline-only', action='store_true', help='skip the ROS graph measurements')
    p.add_argument('--stress-starts', type=int, metavar='N',
                   help='instead: start the realtime graph N times in a row and count node deaths (issue 11)')
    p.add_argument('--stress-duration', type=float, default=2.0, help='seconds per stress start (2)')
    p.add_argument('--soak', type=float, metavar='MINUTES',
                   help='instead: one realtime run of MINUTES with recording; memory per node and the recording '
                        'every minute, missed ticks and max gap per minute (issue 12)')
    p.add_argument('--soak-dir', help='where the soak run goes (default: a temporary folder, kept)')
    p.add_argument('--inspection', action='store_true',
                   help='instead: realtime runs (--graph-seconds) without and with the genuine `ros2 topic hz` and '
                        '`ros2 topic echo` on the 1 kHz topics; max gap and missed ticks of each loop (issue 11)')
    p.add_argument('--machine', action='store_true',
                   help='instead: what this machine\'s scheduler does to a 1 kHz SCHED_FIFO loop apart from the rig: '
                        'the kernel\'s reserve for starved normal tasks, and the loop alone, beside a busy process on '
                        'its own CPU and beside one on every CPU (lateness, steal time; --graph-seconds each; issue 11)')
    p.add_argument('--message-costs', action='store_true',
                   help='instead: what one message costs in this process and to another (publish to 1 / 12 readers, '
                        'to a remote one), an MCAP write, twelve controllers per tick (issue 9)')
    p.add_argument('--inspection-repeats', type=int, default=2, help='--inspection: runs each way (2)')
    p.add_argument('--scaling', metavar='N,N,...',
                   help='only the graph scaling table: bench_bank with these valve counts (e.g. 1,2,4,8,12), '
                        'realtime (--graph-seconds) and lockstep (--lockstep-seconds) in each arrangement')
    p.add_argument('--lockstep-seconds', type=float, default=1.0, help='--scaling: rig seconds per lockstep run')
    p.add_argument('--arrangement', choices=ARRANGEMENTS,
                   help=f'the graph measurements\' arrangement (default {DEFAULT_ARRANGEMENT}; --scaling: every one)')
    p.add_argument('--transport', choices=TRANSPORTS, default=DEFAULT_TRANSPORT,
                   help="--inspection: the rig's Fast DDS transports (default udp; shm is the baseline)")
    p.add_argument('--message-path', choices=(*MESSAGE_PATHS, 'both'), default='both',
                   help="the graph measurements' message path: the nodes' serialized CDR, the typed JointState "
                        "baseline, or both one after the other (default; with the ratio)")
    p.add_argument('--plot', nargs='?', const=str(repo_root() / 'reports' / 'bench_scaling.png'), metavar='PNG',
                   help='--scaling: write a PNG of cost against N (default reports/bench_scaling.png)')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser('calibrate', help='sweep spool bandwidth and overlap against thesis Table 3.4 IAE')
    p.add_argument('--rig', default='single_cylinder')
    p.add_argument('--bandwidths', type=float, nargs='+', default=[15, 20, 25, 30, 40])
    p.add_argument('--overlaps', type=float, nargs='+', default=[0.0, 0.4, 0.8, 1.2])
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser('stability', help='extended Routh criterion along the demand cycle (thesis sec. 3.6)')
    p.add_argument('--rig', default='single_cylinder')
    p.add_argument('--controller', choices=('osffpi', 'cffpi', 'pid', 'osffpid'),
                   help='bench: osffpi (default) or cffpi; leg: pid or osffpid (default both)')
    p.add_argument('--kp', type=float, help='K_P [V/m] (bench default 180; leg: the thesis\' per controller)')
    p.add_argument('--ki', type=float, help='K_I [V/(m s)] (bench default 100; leg: the thesis\')')
    p.add_argument('--kd', type=float, help='leg: K_D [V s/m] (default the thesis\': PID 0.22, OSFFPID 0.14)')
    p.add_argument('--freq', help="frequencies: '0.1..3' (bench default), '1,2' or '2' [Hz]; leg: one plan "
                                  "frequency (default 0.5)")
    p.add_argument('--plan', choices=('vertical', 'circle'), help='leg: foot plan (default vertical, the '
                                                                   'thesis\' gain tuning plan)')
    p.add_argument('--reading', choices=('clean', 'thesis'), default='clean',
                   help='leg: the reading of (4.10f) whose verdict is compared (spec 3.6; default clean)')
    p.add_argument('--no-sweep', action='store_true', help='leg: skip the K_D sweep across the threshold')
    p.add_argument('--settle', type=float,
                   help="leg: rest-pose hold before the plan in the closed-loop runs [s] (default the rig file's, "
                        "10 s: OSFFPID's low gains need ~5-10 s to lift the leg back after its 0 V start)")
    p.add_argument('--points', type=int, default=400)
    p.add_argument('--no-closed-loop', action='store_true',
                   help='skip the closed-loop simulations of the same gains (docs/stability.md)')
    p.add_argument('--sim-cycles', type=float,
                   help='demand cycles per closed-loop simulation; the first is skipped as start-up (default 3; '
                        'leg: plan cycles, default 2, the first half skipped)')
    p.add_argument('--effect', action='append', metavar='NAME=VALUE',
                   help='override a rig effect for the simulations only (SI units, repeatable), '
                        'e.g. --effect spool_bandwidth=200 --effect overlap_voltage=0')
    p.add_argument('--out', default=str(repo_root() / 'reports' / 'stability'))
    p.add_argument('--no-plots', action='store_true')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_stability)

    p = sub.add_parser('identify', help='RCGA identification of the OSFF/CFF model from a recorded PI run')
    p.add_argument('mcap')
    p.add_argument('--model', choices=('osff', 'cff'), default='osff')
    p.add_argument('--condition', action='store_true',
                   help='identify the condition set (the wear parameters c_vA, c_lA, c_lc, F_c, sigma_v of the '
                        'OSFF model, thesis sec. 4.6 step 2) instead of the model\'s decision vector (3.12b,c)')
    p.add_argument('--baseline', metavar='HEALTHY.mcap',
                   help='--condition: also identify this earlier recording (same seeds and settings) and '
                        'report the change of every parameter from it, with the thesis\' reading')
    p.add_argument('--fixed', choices=('identified', 'catalogue'),
                   help="--condition: the values of the other parameters: 'identified' = the model-set "
                        "identification of the baseline recording (default with --baseline), 'catalogue' = "
                        "the rig file's (default without)")
    p.add_argument('--runs', type=int,
                   help='independent runs (default 50; 5 for --condition with DE; 10 on a leg recording)')
    p.add_argument('--method', choices=('ga', 'de'),
                   help='RCGA (default) or differential evolution (default for --condition)')
    p.add_argument('--generations', type=int,
                   help='maximum generations per run (default: RCGA 100; DE 100, 300 for --condition)')
    p.add_argument('--significance', type=float, default=2.0,
                   help='--baseline: a change is significant above this many SDs of the runs of either '
                        'identification (default 2)')
    p.add_argument('--min-change', type=float, default=0.10,
                   help='--baseline: ... and at least this relative change (default 0.10)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--friction', choices=('shared', 'per_actuator'), default='shared',
                   help='leg recordings: one (F_c, alpha_v) for both cylinders (default, as the thesis reports) '
                        'or one pair per actuator')
    p.add_argument('--loads', choices=('dynamic', 'static', 'none'), default='dynamic',
                   help="leg recordings: the rod loads of the actuator model, the links' inverse dynamics along "
                        "the recorded strokes (default), their weights only, or none")
    p.add_argument('--validate', nargs='+', metavar='HELD.mcap',
                   help='held-out recordings: open-loop prediction (Is, IAE) by the identified model, the '
                        'catalogue model and the rig\'s true values, and the same on RUN.mcap (in-sample)')
    p.add_argument('--no-plots', action='store_true')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser('replay', help='republish a recording on its own topics (recorded QoS, timing, /clock), '
                                      'or --check-controller: its demand and measurements into a fresh controller')
    p.add_argument('mcap', help='the .mcap file (or a run folder holding one)')
    p.add_argument('--rate', type=float, default=1.0,
                   help='playback speed: 1 real time by the recorded log times, X scaled, 0 as fast as the '
                        'readers take it (default 1)')
    p.add_argument('--fast', action='store_true', help='the same as --rate 0')
    p.add_argument('--topics', nargs='+', metavar='TOPIC',
                   help='replay only these topics (default every recorded one; /clock is always published)')
    p.add_argument('--loop', action='store_true', help='start again at the end, until Ctrl-C')
    p.add_argument('--wait-readers', type=int, default=0, metavar='N',
                   help='before the first message, wait until every topic has N matched readers (default 0)')
    p.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                   help='how long --wait-readers waits before giving up (default 30 s)')
    p.add_argument('--check-controller', action='store_true',
                   help='replay the recorded demand and measurements lockstep into a fresh valve_controller per '
                        'valve and compare its commands with the recorded ones')
    p.add_argument('--offline', action='store_true',
                   help='the controller check without ROS (the recorded columns into the controller directly)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', dest='overrides',
                   help='--check-controller: override one value of the recording\'s rig description, e.g. '
                        'controller.gains.kp=250; repeatable')
    p.add_argument('--json', action='store_true')
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser('topics', help="the graph's topics: list, echo TOPIC, hz TOPIC (ros2 topic's answers)")
    from .topics_cli import add_arguments as add_topics_arguments
    add_topics_arguments(p)
    p.set_defaults(func=cmd_topics)

    p = sub.add_parser('config', help='the resolved rig description: every value with its unit, range and '
                                      'document string (a valid rig file)')
    p.add_argument('action', choices=('show',), help='show: print the resolved description')
    _add_run_options(p)
    p.set_defaults(func=cmd_config)

    p = sub.add_parser('faults', help='kill or stall each node of a running rig and tabulate what the rig did '
                                      '(watchdog, ticks to 0 V, what the bringup said, what the recording kept)')
    _add_run_options(p)
    p.add_argument('--mode', choices=('realtime', 'lockstep'), help='only this timing mode (default both)')
    p.set_defaults(func=cmd_faults)

    p = sub.add_parser('test', help='run the test suite')
    p.add_argument('pytest_args', nargs=argparse.REMAINDER, help='extra pytest arguments')
    p.set_defaults(func=cmd_test)
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['test']:
        # everything after 'test' is pytest's, options first included (argparse's REMAINDER refuses
        # a leading option such as '-q' or '-k')
        args = argparse.Namespace(verb='test', func=cmd_test, pytest_args=argv[1:])
    else:
        args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except RigError as exc:
        sys.stderr.write(f'ehas {args.verb}: error: {exc}\n')
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f'ehas {args.verb}: interrupted\n')
        return 130


if __name__ == '__main__':
    code = main()
    # the interpreter's last cyclic collection walks every object the verb left (pyplot's above all): 0.2-0.3 s
    # at the end of every `./ehas run`, 0.02 s with the objects frozen (docs/timing.md, "Session 19")
    import gc
    gc.freeze()
    sys.exit(code)
