"""``ehas bench``: speed figures, each beside a baseline measured in the same run.

Offline simulation: simulated seconds per wall second of the single-cylinder rig
with every rig effect on, (a) the plant alone (numba RK4 at the rig's substep),
(b) the whole closed loop (``simulator.simulate``), against the baseline (c): the
very same plant code run interpreted (numba's ``njit`` replaced by the identity)
and integrated by a plain explicit-Euler Python loop at 10 us steps.

Identification (issue 4, thesis sec. 3.5): 50 RCGA runs of the OSFF model on the
identification recording (PI, 20 mm, 1.5 Hz, K_P 180, K_I 100, 3 cycles) produced
offline by the simulator (the lockstep graph records the same samples bit for bit),
against the target of 60 s on this 2-core machine; the 1-minute load average at the
start is printed beside it, since the batched kernel uses every core.
"""
from __future__ import annotations

import importlib
import math
import sys
import time
import types
from pathlib import Path
from typing import Any

import numpy as np
from ehas_plant.rig import load_rig

__all__ = ['interpreted_plant_module', 'run_bench']


def interpreted_plant_module() -> types.ModuleType:
    """Load ``ehas_plant.cylinder_plant`` afresh with numba's ``njit`` as the identity (pure Python)."""
    import ehas_plant
    import numba as real_numba
    pkg_name = '_ehas_plant_interpreted'
    if pkg_name + '.cylinder_plant' in sys.modules:
        return sys.modules[pkg_name + '.cylinder_plant']
    pkg = types.ModuleType(pkg_name)
    pkg.__path__ = [str(Path(ehas_plant.__file__).parent)]
    sys.modules[pkg_name] = pkg
    fake = types.ModuleType('numba')

    def njit(*args: Any, **kwargs: Any) -> Any:
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f

    fake.njit = njit  # type: ignore[attr-defined]
    sys.modules['numba'] = fake
    try:
        return importlib.import_module(pkg_name + '.cylinder_plant')
    finally:
        sys.modules['numba'] = real_numba


def _voltage(t: float) -> float:
    return 4.0 * math.sin(2 * math.pi * 4.0 * t)


def _euler_baseline(rig, seconds: float, h: float = 1e-5) -> float:
    """Simulated s per wall s of the interpreted plant under explicit Euler at ``h``."""
    cp = interpreted_plant_module()
    act = rig.actuators[0]
    p = cp.pack_params(act.plant, act.effects, rig.pump_mode)
    x = cp.initial_state(act.plant, rig.pump_mode)
    dx = np.empty(6)
    gp, gq = x[2] + x[3], 0.0
    n = int(round(seconds / h))
    per_tick = int(round(1e-3 / h))
    t0 = time.perf_counter()
    u = 0.0
    for i in range(n):
        if i % per_tick == 0:
            u = _voltage(i * h)
        gp, _qp, gq = cp.derivatives(x, u, p, gp, gq, dx)
        x += h * dx
    wall = time.perf_counter() - t0
    return n * h / wall


def _plant_speed(rig, seconds: float) -> float:
    from ehas_plant.cylinder_plant import CylinderPlant
    act = rig.actuators[0]
    plant = CylinderPlant(act.plant, act.effects, pump_mode=rig.pump_mode, substep=rig.timing.plant_substep,
                          ageing=act.ageing)
    plant.advance(0.0, rig.timing.tick)  # compile / load the cache outside the timing
    plant.reset()
    dt = rig.timing.tick
    n = int(round(seconds / dt))
    t0 = time.perf_counter()
    for k in range(n):
        plant.advance(_voltage(k * dt), dt)
    return n * dt / (time.perf_counter() - t0)


def _closed_loop_speed(rig, seconds: float) -> float:
    from .simulator import simulate
    simulate(rig.with_options(cycles=0.01 * rig.demand.frequency))  # warm the compiled kernels
    run = simulate(rig.with_options(cycles=seconds * rig.demand.frequency))
    return run.meta['realtime_factor']


def _identification_speed(rig, runs: int = 50) -> dict[str, Any]:
    """Wall time of ``runs`` OSFF RCGA runs (``ehas identify``'s default) on a simulated PI recording."""
    import os

    import numba

    from ehas_control.identification import identify, problem_from_run

    from .simulator import simulate
    ident = rig.with_options(controller='pi', frequency=1.5, cycles=3, kp=180.0, ki=100.0, amplitude=0.02)
    problem = problem_from_run(ident, simulate(ident), 'osff')
    problem.cost(0.5 * (problem.lower + problem.upper)[None, :])   # compile / load the cache outside the timing
    load = os.getloadavg()[0]
    res = identify(problem, runs=runs, seed=0)
    return {'rig': rig.name, 'runs': runs, 'wall_s': res.wall_time, 'runs_per_s': runs / res.wall_time,
            'simulations': res.evaluations, 'candidates_per_s': res.candidates_per_second,
            'generations_max': int(res.generations.max()), 'best_cost_m_s': float(res.costs.min()),
            'ticks_per_simulation': len(problem.voltage), 'threads': numba.get_num_threads(),
            'load_average_1min_at_start': load, 'target_s': 60.0, 'meets_target': res.wall_time <= 60.0}


def run_bench(args: Any) -> dict[str, Any]:
    """Measure and format the offline-simulation speed figures."""
    rig = load_rig(args.rig)
    sec = float(args.seconds)
    sys.stderr.write('bench: baseline (interpreted plant, explicit Euler, 10 us) ...\n')
    base = _euler_baseline(rig, min(sec, 0.2))
    sys.stderr.write('bench: plant (numba RK4) ...\n')
    plant = _plant_speed(rig, sec)
    out: dict[str, Any] = {'offline': {
        'baseline_euler_python_x_realtime': base,
        'plant_x_realtime': plant,
        'plant_vs_baseline': plant / base,
        'substep_s': rig.timing.plant_substep,
    }}
    lines = ['offline simulation, single_cylinder, every rig effect on (simulated s per wall s):',
             f'  baseline: interpreted plant, explicit Euler 10 us  {base:8.3f}x real time',
             f'  plant:    numba RK4 {rig.timing.plant_substep * 1e6:.0f} us, 1 ms ticks        {plant:8.1f}x real time'
             f'  ({plant / base:.0f}x the baseline; {1e3 / plant:.1f} us per 1 ms tick)']
    for c in ('pi', 'cffpi', 'osffpi'):
        sys.stderr.write(f'bench: closed loop {c} ...\n')
        f = _closed_loop_speed(rig.with_options(controller=c), sec)
        out['offline'][f'closed_loop_{c}_x_realtime'] = f
        lines.append(f'  closed loop {c:7s} (sensors, I/O, controller, plant) {f:8.1f}x real time '
                     f'({f / base:.0f}x the baseline)')
    sys.stderr.write('bench: identification, 50 OSFF RCGA runs ...\n')
    idf = _identification_speed(rig)
    out['identification'] = idf
    lines += ['', f"identification (RCGA, OSFF, {idf['runs']} runs, PI 1.5 Hz recording of {rig.name}, "
                  f"{idf['ticks_per_simulation']} ticks per simulation, {idf['threads']} threads):",
              f"  {idf['wall_s']:.1f} s wall ({idf['runs_per_s']:.2f} runs/s, {idf['simulations']} simulations, "
              f"{idf['candidates_per_s']:.0f} candidates/s, best Is {idf['best_cost_m_s']:.4g} m s); target "
              f"<= 60 s: {'met' if idf['meets_target'] else 'NOT met'} (load average "
              f"{idf['load_average_1min_at_start']:.2f} at the start)"]
    if not getattr(args, 'offline_only', False):
        out['graph'] = _graph_bench(rig, args, lines)
    out['text'] = '\n'.join(lines)
    return out


def _talker_listener(seconds: float) -> dict[str, Any]:
    """Stock rclpy 1 kHz talker -> listener in two processes (the baseline of the graph figures)."""
    import json
    import os
    import subprocess
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = env.get('ROS_DOMAIN_ID') or str(1 + (os.getpid() + 7) % 100)
    cmd = [sys.executable, '-m', 'ehas_bringup.baseline_nodes']
    listener = subprocess.Popen(cmd + ['listener', str(seconds)], stdout=subprocess.PIPE, env=env, text=True)
    talker = subprocess.Popen(cmd + ['talker', str(seconds + 2.0)], stdout=subprocess.PIPE, env=env, text=True)
    lo, _ = listener.communicate(timeout=seconds + 60)
    to, _ = talker.communicate(timeout=seconds + 60)
    t, li = json.loads(to.strip().splitlines()[-1]), json.loads(lo.strip().splitlines()[-1])
    return {'talker_rate_hz': t['rate_hz'], 'listener_rate_hz': li['rate_hz'],
            'cpu_cores': t['cpu_cores'] + li['cpu_cores'], 'talker_cpu': t['cpu_cores'],
            'listener_cpu': li['cpu_cores']}


def _graph_bench(rig, args: Any, lines: list[str]) -> dict[str, Any]:
    """(a) stock talker/listener, (b) realtime graph with recording, (c) lockstep real-time factor."""
    import tempfile

    from .analysis import analyze
    from .bringup import run_graph
    res: dict[str, Any] = {}
    sec = float(args.graph_seconds)
    sys.stderr.write('bench: stock rclpy 1 kHz talker -> listener ...\n')
    tl = _talker_listener(sec)
    res['talker_listener'] = tl
    lines += ['', 'ROS 2 graph (this machine, same run):',
              f"  baseline: stock rclpy talker -> listener at 1 kHz: talker {tl['talker_rate_hz']:.0f} Hz, "
              f"listener {tl['listener_rate_hz']:.0f} Hz, {tl['cpu_cores']:.2f} cores"]
    with tempfile.TemporaryDirectory(prefix='ehas-bench-') as tmp:
        sys.stderr.write(f'bench: realtime graph with recording, {sec:g} s ...\n')
        rt = run_graph(rig.with_options(controller='osffpi'), mode='realtime', duration=sec,
                       run_root=Path(tmp), progress=False)
        tm = analyze(rt.mcap)['timing'] if rt.mcap.exists() else {}
        res['realtime'] = {'timing': tm, 'cpu_cores_per_node': rt.cpu_per_node,
                           'cpu_cores_total': sum(rt.cpu_per_node.values()), 'problems': rt.problems}
        lines.append(f"  realtime graph + recorder: {tm.get('achieved_rate_hz', float('nan')):.1f} Hz, missed "
                     f"{tm.get('missed_ticks_pct', float('nan')):.2f} % of ticks, sample-to-command latency p50 "
                     f"{tm.get('latency_p50_ms', float('nan')):.3f} / p99 {tm.get('latency_p99_ms', float('nan')):.3f}"
                     f" / max {tm.get('latency_max_ms', float('nan')):.3f} ms, CPU "
                     f"{res['realtime']['cpu_cores_total']:.2f} cores ("
                     + ', '.join(f'{n} {c:.2f}' for n, c in rt.cpu_per_node.items()) + ')')
        sys.stderr.write('bench: lockstep graph, 3 cycles at 1 Hz ...\n')
        ls = run_graph(rig.with_options(controller='osffpi', frequency=1.0, cycles=3), mode='lockstep',
                       run_root=Path(tmp), progress=False)
        factor = ls.ticks * rig.timing.tick / ls.clocked_wall_s if ls.clocked_wall_s else float('nan')
        res['lockstep'] = {'ticks': ls.ticks, 'wall_s': ls.clocked_wall_s, 'realtime_factor': factor,
                           'cpu_cores_per_node': ls.cpu_per_node, 'problems': ls.problems}
        lines.append(f"  lockstep graph + recorder: {ls.ticks / ls.clocked_wall_s:.0f} ticks/s = {factor:.2f}x real "
                     f"time, CPU {sum(ls.cpu_per_node.values()):.2f} cores")
    lines.append('  targets: realtime >= 995 Hz, <= 0.5 % missed, p99 <= 1 ms, <= 1.6 cores; lockstep >= 1.0x')
    return res
