"""``ehas bench``: speed figures, each beside a baseline measured in the same run.

Offline simulation: simulated seconds per wall second of the single-cylinder rig
with every rig effect on, (a) the plant alone (numba RK4 at the rig's substep),
(b) the whole closed loop (``simulator.simulate``), against the baseline (c): the
very same plant code run interpreted (its ``compiled`` decorator replaced by the identity)
and integrated by a plain explicit-Euler Python loop at 10 us steps.

Offline loops (issue 9), measured interleaved in the same run (compiled, Python, plant alone, per
repetition; ranges over the repetitions): the compiled loop (``simulate(rig)``, one numba call for the
whole run, :mod:`ehas_bringup.offline.compiled_loop`) beside the Python tick loop (``simulate(rig, compiled=False)``)
and the plant alone (a) called once per tick from Python, as the Python loop calls it, (b) replayed in one
compiled call over the same run's coil voltages (no Python per tick: the floor of the compiled loop),
on single_cylinder and serial_leg; the compiled loop's per-tick cost split into plant, controller and the
rest (sensors, A/D, clamp, D/A, recording, loop), each part timed alone in compiled replays of the same
run; the bench_bank rig over N valves where that rig exists.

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
from ehas_plant.physics.cylinder_plant import advance
from ehas_plant.physics.stepper import advance_servo
from ehas_plant.errors import ConfigError
from ehas_plant.physics.jit import compiled
from ehas_plant.rig.description import load_rig

from ..offline.compiled_loop import _controller

__all__ = ['interpreted_plant_module', 'run_bench']


def interpreted_plant_module() -> types.ModuleType:
    """Load ``ehas_plant.physics.cylinder_plant`` afresh with its compiled functions left as plain Python."""
    import ehas_plant
    pkg_name = '_ehas_plant_interpreted'
    module_name = pkg_name + '.physics.cylinder_plant'
    if module_name in sys.modules:
        return sys.modules[module_name]
    root = Path(ehas_plant.__file__).parent
    # bare packages (their __init__ not run, so physics' compiled stepper is not loaded): the kernel's
    # relative imports (.hydraulics, ..rig.params) resolve to interpreted copies beside it, and its .jit to a
    # twin whose ``compiled`` is the identity
    for name, path in ((pkg_name, root), (pkg_name + '.physics', root / 'physics')):
        pkg = types.ModuleType(name)
        pkg.__path__ = [str(path)]
        sys.modules[name] = pkg
    twin = types.ModuleType(pkg_name + '.physics.jit')

    def compiled(fn: Any = None, **_options: Any) -> Any:
        return (lambda f: f) if fn is None else fn

    twin.compiled = compiled  # type: ignore[attr-defined]
    twin.inlined = lambda fn: fn  # type: ignore[attr-defined]
    twin.scalar_law = lambda fn: fn  # type: ignore[attr-defined]
    sys.modules[twin.__name__] = twin
    return importlib.import_module(module_name)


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
    from ehas_plant.physics.cylinder_plant import CylinderPlant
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
    from ..offline.simulator import simulate
    simulate(rig.with_options(cycles=0.01 * rig.demand.frequency))  # warm the compiled kernels
    run = simulate(rig.with_options(cycles=seconds * rig.demand.frequency))
    return run.meta['realtime_factor']


@compiled
def _replay_bench(x, p, aux, h, nsub, coil):
    """The bench kernel over a run's coil voltages in one compiled call (the plant alone, no Python per tick)."""
    for k in range(coil.shape[0]):
        advance(x, coil[k], p, h, nsub, aux)
    return x[0]


@compiled
def _replay_leg(x, pcoil, ap, sp, mp, kind, h, nsteps, limit, aux, draws, coil):
    """The coupled leg stepper over a run's coil voltages (n, actuators) in one compiled call."""
    for k in range(coil.shape[0]):
        pcoil[:] = coil[k]
        advance_servo(x, pcoil, ap, sp, mp, kind, h, nsteps, limit, aux, draws)
    return x[0]


@compiled
def _replay_controllers(kinds, fbp, ffp, cs, negate, vmax, dem, y):
    """The compiled loop's controller stage alone over a run's demands (n, na, 4) and measured y (n, na)."""
    out = np.empty(10)
    acc = 0.0
    for k in range(dem.shape[0]):
        for i in range(kinds.shape[0]):
            d = dem[k, i]
            _controller(kinds[i], fbp[i], ffp[i], cs[i], negate[i], vmax[i], d[0], d[1], d[2], d[3], y[k, i], out)
            acc += out[0]
    return acc


def _coil_matrix(run) -> np.ndarray:
    names = [a.name for a in run.rig.actuators]
    if 'coil' in run.columns:
        return run['coil'][:, None].copy()
    return np.ascontiguousarray(np.array([run[f'{n}/coil'] for n in names]).T)


def _plant_alone(rig, run) -> tuple[float, float]:
    """(plant advanced from Python once per tick, plant replayed compiled) x real time, over ``run``'s coil."""
    from ehas_plant.physics.plant import BenchPlant, make_plant
    coil = _coil_matrix(run)
    n, dt = coil.shape[0], rig.timing.tick
    plant = make_plant(rig)
    t0 = time.perf_counter()
    for k in range(n):
        plant.advance(coil[k], dt)
    python = n * dt / (time.perf_counter() - t0)
    plant.reset()
    if isinstance(plant, BenchPlant):
        nsub = int(round(dt / plant.substep))
        cols = [np.ascontiguousarray(coil[:, i]) for i in range(coil.shape[1])]
        t0 = time.perf_counter()
        for a, c in zip(plant.actuators, cols):
            _replay_bench(a.x.copy(), a.params.copy(), a.aux.copy(), a.substep, nsub, c)
    else:
        nsteps = int(round(dt / plant.substep))
        t0 = time.perf_counter()
        _replay_leg(plant.x.copy(), plant.coil.copy(), plant.ap.copy(), plant.sp, plant.mp, plant.kind, plant.substep,
                    nsteps, plant.step_limit, plant.aux.copy(), plant.draws.copy(), coil)
    return python, n * dt / (time.perf_counter() - t0)


def _chunked_best(run_chunk, snapshot, restore, n: int, chunk: int = 250, repeats: int = 15) -> float:
    """Seconds of ``run_chunk(k0, k1)`` over ticks 0..n, each chunk timed best of ``repeats`` from its saved start
    state (``snapshot()`` / ``restore(s)``): a shared, loaded machine preempts long runs, the best of short ones
    is the cost of the code."""
    total = 0.0
    for k0 in range(0, n, chunk):
        k1 = min(n, k0 + chunk)
        s0 = snapshot()
        best = float('inf')
        for _ in range(repeats):
            restore(s0)
            t0 = time.perf_counter()
            run_chunk(k0, k1)
            best = min(best, time.perf_counter() - t0)
        total += best
    return total


def _breakdown(rig, run) -> dict[str, float]:
    """Per-tick cost [us] of the compiled loop (bench rigs) and of its plant and controller stages alone, over
    ``run``'s ticks: each 250-tick chunk best of 15 from its start state (:func:`_chunked_best`)."""
    from ehas_plant.physics.plant import BenchPlant

    from ..offline import compiled_loop as cl
    from ..offline.simulator import build_loop, tick_count
    n, dt = tick_count(rig), rig.timing.tick
    lp = build_loop(rig)
    names = [a.name for a in rig.actuators]
    one = len(names) == 1 and rig.plan is None
    dem = np.empty((n, len(names), 4))
    y = np.empty((n, len(names)))
    for i, nm in enumerate(names):
        pre = '' if one else f'{nm}/'
        for j, c in enumerate(('yd', 'yd1', 'yd2', 'yd3')):
            dem[:, i, j] = run[pre + c]
        y[:, i] = run[pre + 'y']
    coil = _coil_matrix(run)
    kinds, fbp, ffp, cs, negate, vmax = cl._controller_rows(lp.controllers)
    out: dict[str, float] = {}
    ctl_state = [cs.copy()]
    t_ctl = _chunked_best(lambda k0, k1: _replay_controllers(kinds, fbp, ffp, ctl_state[0], negate, vmax, dem[k0:k1],
                                                             y[k0:k1]),
                          lambda: ctl_state[0].copy(), lambda s: ctl_state.__setitem__(0, s.copy()), n)
    out['controller_us'] = t_ctl / n * 1e6
    plant = lp.plant
    if isinstance(plant, BenchPlant):
        nsub = int(round(dt / plant.substep))
        X = np.array([a.x for a in plant.actuators])
        P = np.array([a.params for a in plant.actuators])
        AUX = np.array([a.aux for a in plant.actuators])
        cols = [np.ascontiguousarray(coil[:, i]) for i in range(coil.shape[1])]

        def plant_chunk(k0, k1):
            for i in range(X.shape[0]):
                _replay_bench(X[i], P[i], AUX[i], plant.substep, nsub, cols[i][k0:k1])
        out['plant_us'] = _chunked_best(plant_chunk, lambda: (X.copy(), AUX.copy()),
                                        lambda s: (X.__setitem__(slice(None), s[0]), AUX.__setitem__(slice(None), s[1])),
                                        n) / n * 1e6
        # the whole compiled loop, chunk by chunk, from the packed arrays run_columns builds
        noise, sens = cl._sensor_rows(rig, n)
        io = cl._io_row(rig.io)
        dtab = np.empty((n, len(names), 4))
        dtab[:] = cl.bench_demand_table(rig, n, dt)[:, None, :]
        X = np.array([a.x for a in plant.actuators])
        AUX = np.array([a.aux for a in plant.actuators])
        aged, age = cl._bench_ageing(plant.actuators, n, nsub)
        wiring = np.array([a.wiring for a in plant.actuators])
        S = np.empty((n, cl.N_SHARED_COLS))
        A = np.empty((n, len(names), cl.N_ACT_COLS))
        status = np.zeros(3, dtype=np.int64)
        st = [cs.copy()]

        def loop_chunk(k0, k1):
            cl.bench_loop(k0, k1, 0, X.shape[0], dt, X, P, AUX, plant.substep, nsub, wiring, aged, age, noise, sens,
                          io, dtab, kinds, fbp, ffp, st[0], negate, vmax, S, A, status)

        def restore(s):
            X[:], AUX[:] = s[0], s[1]
            st[0] = s[2].copy()
        out['compiled_loop_us'] = _chunked_best(loop_chunk, lambda: (X.copy(), AUX.copy(), st[0].copy()), restore,
                                                n) / n * 1e6
        out['sensors_io_record_loop_us'] = out['compiled_loop_us'] - out['plant_us'] - out['controller_us']
    else:
        nsteps = int(round(dt / plant.substep))
        x, pc, aux, draws = plant.x.copy(), plant.coil.copy(), plant.aux.copy(), plant.draws.copy()

        def leg_chunk(k0, k1):
            _replay_leg(x, pc, plant.ap, plant.sp, plant.mp, plant.kind, plant.substep, nsteps, plant.step_limit, aux,
                        draws, coil[k0:k1])

        def restore(s):
            x[:], pc[:], aux[:] = s
        out['plant_us'] = _chunked_best(leg_chunk, lambda: (x.copy(), pc.copy(), aux.copy()), restore, n) / n * 1e6
        t0 = time.perf_counter()
        for k in range(n):
            lp.motion.sample(k * dt)
        out['ik_demand_python_us'] = (time.perf_counter() - t0) / n * 1e6
        t0 = time.perf_counter()
        for k in range(n):
            lp.task.forward(y[k])
        out['fk_python_us'] = (time.perf_counter() - t0) / n * 1e6
    return out


def _offline_loops(rig, controllers, seconds: float, repeats: int, lines: list[str]) -> dict[str, Any]:
    """Compiled loop vs Python loop vs plant alone, interleaved per repetition; ranges over the repetitions."""
    from ..offline.simulator import simulate
    res: dict[str, Any] = {}
    for c in controllers:
        r = rig.with_options(controller=c, cycles=max(1.0, round(seconds * (rig.plan.frequency if rig.plan is not None
                                                                            else rig.demand.frequency))))
        simulate(r.with_options(cycles=1)), simulate(r.with_options(cycles=1), compiled=False)   # compile / load
        fig: dict[str, list[float]] = {'compiled': [], 'python': [], 'plant_python_per_tick': [],
                                       'plant_compiled_replay': []}
        for _ in range(repeats):
            run = simulate(r)
            fig['compiled'].append(run.meta['realtime_factor'])
            fig['python'].append(simulate(r, compiled=False).meta['realtime_factor'])
            p_py, p_c = _plant_alone(r, run)
            fig['plant_python_per_tick'].append(p_py)
            fig['plant_compiled_replay'].append(p_c)
        ratio = [a / b for a, b in zip(fig['compiled'], fig['python'])]
        res[c] = {k: {'min': min(v), 'max': max(v), 'values': v} for k, v in fig.items()}
        res[c]['compiled_vs_python'] = {'min': min(ratio), 'max': max(ratio)}
        res[c]['seconds_simulated'] = len(run) * r.timing.tick
        rng = lambda k: f"{min(fig[k]):6.1f}-{max(fig[k]):6.1f}x"   # noqa: E731
        lines.append(f"  {rig.name:15s} {c:8s} compiled {rng('compiled')}  python {rng('python')} "
                     f"({min(ratio):.1f}-{max(ratio):.1f}x faster)  plant alone: per tick from Python "
                     f"{rng('plant_python_per_tick')}, compiled replay {rng('plant_compiled_replay')}")
    return res


def _bank_scaling(seconds: float, lines: list[str]) -> dict[str, Any] | None:
    """Offline real-time factor of the bench_bank rig over N valves (compiled beside Python), if the rig exists."""
    from ehas_plant.errors import ConfigError

    from ..offline.simulator import simulate
    try:
        base = load_rig('bench_bank')
    except (ConfigError, FileNotFoundError) as exc:
        lines.append(f'  bench_bank: not measured ({exc})')
        return None
    out: dict[str, Any] = {}
    for nv in (1, 2, 4, 8, 12):
        r = base.with_overrides({'bank.valves': nv}).with_options(controller='osffpi', cycles=max(1.0, seconds))
        simulate(r.with_options(cycles=0.1)), simulate(r.with_options(cycles=0.1), compiled=False)
        run = simulate(r)
        comp, threads = run.meta['realtime_factor'], run.meta['threads']
        one = simulate(r, threads=1).meta['realtime_factor'] if threads > 1 else comp
        py = simulate(r, compiled=False).meta['realtime_factor']
        out[str(nv)] = {'compiled_x_realtime': comp, 'threads': threads, 'compiled_one_thread_x_realtime': one,
                        'python_x_realtime': py}
        lines.append(f'  bench_bank N = {nv:2d} valves (osffpi): compiled {comp:7.1f}x ({threads} thread'
                     f'{"s" if threads > 1 else ""}; one thread {one:6.1f}x)  python {py:6.1f}x real time')
    out['targets'] = {'one_valve_x': 200.0, 'twelve_valves_x': 20.0}
    return out


def _identification_speed(rig, runs: int = 50) -> dict[str, Any]:
    """Wall time of ``runs`` OSFF RCGA runs (``ehas identify``'s default) on a simulated PI recording."""
    import os

    import numba

    from ehas_control.identification import identify, problem_from_run

    from ..offline.simulator import simulate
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
    """Measure and format the offline-simulation speed figures (``--scaling``: only the graph scaling table)."""
    if getattr(args, 'scaling', None):
        from ..bringup import ARRANGEMENTS
        valves = [int(v) for v in str(args.scaling).split(',') if v.strip()]
        arrs = [args.arrangement] if getattr(args, 'arrangement', None) else list(ARRANGEMENTS)
        if 'composed-all' in arrs:        # beside it, its baseline: the same container through DDS
            arrs.insert(arrs.index('composed-all') + 1, 'composed-all' + DDS_SUFFIX)
        lines: list[str] = []
        path = getattr(args, 'message_path', None)
        res = {'scaling': graph_scaling(valves, arrs, float(args.graph_seconds), lines, plot=args.plot,
                                        lockstep_seconds=float(getattr(args, 'lockstep_seconds', 1.0)),
                                        message_path='cdr' if path in (None, 'both') else path)}
        res['text'] = '\n'.join(lines).strip('\n')
        return res
    rig = load_rig(args.rig)
    if rig.mechanism_type != 'spring_mass' or len(rig.actuators) != 1:
        raise ConfigError(f"bench --rig {args.rig}: the bench's baselines are the single cylinder's (a rig with "
                          f"mechanism spring_mass and one actuator); the serial leg's offline loops and graph are "
                          f"in every bench run, twelve valves in --scaling")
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
        lines.append(f'  closed loop {c:7s} (sensors, I/O, controller, plant; compiled loop) {f:8.1f}x real time '
                     f'({f / base:.0f}x the baseline)')
    from ..offline.simulator import simulate
    repeats = int(getattr(args, 'repeats', 3) or 3)
    import os
    load = os.getloadavg()[0]
    lines += ['', f'offline loops (issue 9), interleaved, ranges over {repeats} repetitions (x real time; '
                  f'target 200x for one valve; load average {load:.2f} at the start):']
    loops: dict[str, Any] = {}
    for name, ctls in ((args.rig, ('pi', 'pid', 'cffpi', 'osffpi', 'osffpid')), ('serial_leg', ('pid', 'osffpid'))):
        sys.stderr.write(f'bench: offline loops {name} ...\n')
        r = rig if name == args.rig else load_rig(name)
        loops[name] = _offline_loops(r, ctls, sec, repeats, lines)
        run = simulate(r.with_options(controller=ctls[-1], cycles=max(1.0, round(
            sec * (r.plan.frequency if r.plan is not None else r.demand.frequency)))))
        bd = _breakdown(run.rig, run)
        loops[name]['breakdown_us_per_tick'] = bd
        if 'compiled_loop_us' in bd:
            lines.append(f"  {name} {ctls[-1]} per tick (250-tick chunks, best of 15): compiled loop "
                         f"{bd['compiled_loop_us']:.2f} us = plant {bd['plant_us']:.2f} + controller "
                         f"{bd['controller_us']:.3f} + sensors/A-D/D-A/recording/loop {bd['sensors_io_record_loop_us']:.2f}")
        else:
            lines.append(f"  {name} {ctls[-1]} per tick (250-tick chunks, best of 15): plant {bd['plant_us']:.2f} us, "
                         f"controller {bd['controller_us']:.3f} us; in Python once per tick: IK demand "
                         f"{bd['ik_demand_python_us']:.2f} us, FK of the measured strokes {bd['fk_python_us']:.2f} us")
    sys.stderr.write('bench: offline bench_bank scaling ...\n')
    loops['bench_bank'] = _bank_scaling(min(sec, 1.0), lines)
    loops['load_average_1min_at_start'] = load
    loops['load_average_1min_at_end'] = os.getloadavg()[0]
    out['offline_loops'] = loops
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
    cmd = [sys.executable, '-m', 'ehas_bringup.checks.baseline_nodes']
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

    from ..bringup import run_graph
    res: dict[str, Any] = {}
    sec = float(args.graph_seconds)
    sys.stderr.write('bench: stock rclpy 1 kHz talker -> listener ...\n')
    tl = _talker_listener(sec)
    res['talker_listener'] = tl
    lines += ['', 'ROS 2 graph (this machine, same run):',
              f"  baseline: stock rclpy talker -> listener at 1 kHz: talker {tl['talker_rate_hz']:.0f} Hz, "
              f"listener {tl['listener_rate_hz']:.0f} Hz, {tl['cpu_cores']:.2f} cores"]
    from ..bringup import MESSAGE_PATHS
    chosen = getattr(args, 'message_path', None) or 'both'
    paths = list(MESSAGE_PATHS) if chosen == 'both' else [chosen]
    arr = getattr(args, 'arrangement', None)
    with tempfile.TemporaryDirectory(prefix='ehas-bench-') as tmp:
        for path in paths:      # cdr first, then the typed baseline, one after the other in this run
            sys.stderr.write(f'bench: realtime graph with recording, {sec:g} s, message path {path} ...\n')
            rt_res = _realtime_figures(rig.with_options(controller='osffpi'), sec, Path(tmp), arrangement=arr,
                                       message_path=path)
            tm = rt_res['timing']
            lines.append(f"  realtime graph + recorder [{path}]: {tm.get('achieved_rate_hz', float('nan')):.1f} Hz, "
                         f"missed {tm.get('missed_ticks_pct', float('nan')):.2f} % of ticks, sample-to-command "
                         f"latency p50 {tm.get('latency_p50_ms', float('nan')):.3f} / p99 "
                         f"{tm.get('latency_p99_ms', float('nan')):.3f} / max {tm.get('latency_max_ms', float('nan')):.3f}"
                         f" ms, CPU {rt_res['cpu_cores_total']:.2f} cores ("
                         + ', '.join(f'{n} {c:.2f}' for n, c in rt_res['cpu_cores_per_node'].items()) + ')')
            sys.stderr.write(f'bench: lockstep graph, 3 cycles at 1 Hz, message path {path} ...\n')
            ls_res = _lockstep_figures(rig.with_options(controller='osffpi', frequency=1.0, cycles=3), Path(tmp),
                                       arrangement=arr, message_path=path)
            factor = ls_res['realtime_factor']
            lines.append(f"  lockstep graph + recorder [{path}]: {factor / rig.timing.tick:.0f} ticks/s = {factor:.2f}x "
                         f"real time (first tick to last, the plant's figure), CPU "
                         f"{sum(ls_res['cpu_cores_per_node'].values()):.2f} cores")
            res[path] = {'realtime': rt_res, 'lockstep': ls_res}
        # the recorder's baseline: the same realtime run with it taking each message as it comes
        sys.stderr.write(f'bench: realtime graph, {sec:g} s, message path {paths[0]}, recorder unbatched ...\n')
        rt = run_graph(rig.with_options(controller='osffpi'), mode='realtime', duration=sec, run_root=Path(tmp),
                       progress=False, arrangement=arr, message_path=paths[0], recorder={'batch_period': 0.0})
        rec_batched = res[paths[0]]['realtime']['cpu_cores_per_node'].get('recorder', float('nan'))
        rec_each = rt.cpu_per_node.get('recorder', float('nan'))
        ratio = rec_batched / rec_each if rec_each else float('nan')
        res['recorder_batching'] = {'batched_cores': rec_batched, 'unbatched_cores': rec_each,
                                    'unbatched_cpu_cores_per_node': rt.cpu_per_node,
                                    'ratio_batched_over_unbatched': ratio}
        lines.append(f"  recorder [{paths[0]}]: batched (its default batch_period) {rec_batched:.2f} cores, each message as it "
                     f"comes (batch_period 0) {rec_each:.2f} cores: {ratio:.2f}x")
    first = res[paths[0]]
    res['realtime'], res['lockstep'] = first['realtime'], first['lockstep']   # the default path's, as before
    if len(paths) == 2:
        a, b = (res[p] for p in paths)
        ratio = {'realtime_cpu_cores': a['realtime']['cpu_cores_total'] / b['realtime']['cpu_cores_total']
                 if b['realtime']['cpu_cores_total'] else float('nan'),
                 'lockstep_realtime_factor': a['lockstep']['realtime_factor'] / b['lockstep']['realtime_factor']}
        res['ratio_cdr_over_typed'] = ratio
        lines.append(f"  cdr / typed: realtime CPU {ratio['realtime_cpu_cores']:.2f}x, lockstep real-time factor "
                     f"{ratio['lockstep_realtime_factor']:.2f}x")
    lines.append('  targets: realtime >= 995 Hz, <= 0.5 % missed, p99 <= 1 ms, <= 1.6 cores; lockstep >= 1.0x')
    runs = []
    with tempfile.TemporaryDirectory(prefix='ehas-bench-') as tmp:
        for a in dict.fromkeys([arr or rig.graph.arrangement, 'composed-all']):
            sys.stderr.write(f'bench: a one-cycle ./ehas run, {a} ...\n')
            _one_cycle_run(a, Path(tmp))                        # warm: numba's cache, the page cache
            runs.append(_one_cycle_run(a, Path(tmp)))
    res['one_cycle_run'] = runs
    for r in runs:
        if 'overhead_s' in r:
            lines.append(f"  a one-cycle ./ehas run ({r['arrangement']}, lockstep, warm): {r['total_s']:.2f} s in all = "
                         f"first tick after {r['first_tick_s']:.2f} s, ticks {r['ticks_s']:.2f} s, recording closed "
                         f"{r['recording_closed_after_last_tick_s']:.2f} s after the last tick, analysis, plot and "
                         f"exit {r['analysis_and_exit_s']:.2f} s; overhead {r['overhead_s']:.2f} s (target <= 4 s, "
                         f"first tick <= 2 s, closed <= 1 s)")
            if r.get('start_cpu_s'):
                c = r['start_cpu_s']
                lines.append(f"    CPU used by the first tick: {sum(c.values()):.2f} s in all ("
                             + ', '.join(f'{n} {v:.2f}' for n, v in c.items()) + ')')
        else:
            lines.append(f"  a one-cycle ./ehas run ({r['arrangement']}): not split (exit {r['exit_code']}; "
                         f"{r.get('problem', 'log marks missing')})")
    res['serial_leg'] = _leg_graph(arr, sec, lines)
    res['quadruped'] = _quadruped_graph(arr, sec, lines)
    return res


def _one_cycle_run(arrangement: str, run_root: Path) -> dict[str, Any]:
    """Wall time of a whole warm ``./ehas run --cycles 1`` (single cylinder, lockstep) in ``arrangement``, split
    by the run's own log stamps: command start -> the plant's first tick ("starting the clock") -> its last
    ("run complete") -> the recorder's closed file ("wrote") -> the command's exit (analysis and plot)."""
    import json
    import re
    import subprocess

    from ..bringup import CLOCK_STARTED_MARK
    stamp = re.compile(rb'^\[\w+\] \[(\d+\.\d+)\] \[[\w/]+\]: (.*)$')
    cmd = [sys.executable, '-m', 'ehas_bringup.cli', 'run', '--cycles', '1', '--arrangement', arrangement,
           '--runs-dir', str(run_root), '--json']
    t0 = time.time()
    proc = subprocess.run(cmd, capture_output=True, timeout=600)
    t_end = time.time()
    out: dict[str, Any] = {'arrangement': arrangement, 'total_s': t_end - t0, 'exit_code': proc.returncode}
    try:
        summary = json.loads(proc.stdout)
        run_dir = Path(summary['run_dir'])
    except (ValueError, KeyError):
        out['problem'] = proc.stderr.decode(errors='replace')[-300:]
        return out
    out['start_cpu_s'] = summary.get('start_cpu_s') or {}     # each process's CPU at the first tick
    marks: dict[str, float] = {}
    for log in (run_dir / 'logs').glob('*.log'):
        for line in log.read_bytes().splitlines():
            m = stamp.match(line)
            if m is None:
                continue
            for key, text in (('first_tick', CLOCK_STARTED_MARK), ('last_tick', b'run complete'),
                              ('closed', b' messages on ')):
                if text in m.group(2) and key not in marks:
                    marks[key] = float(m.group(1))
    if len(marks) == 3:
        out.update(first_tick_s=marks['first_tick'] - t0, ticks_s=marks['last_tick'] - marks['first_tick'],
                   recording_closed_after_last_tick_s=marks['closed'] - marks['last_tick'],
                   analysis_and_exit_s=t_end - marks['closed'])
        out['overhead_s'] = out['total_s'] - out['ticks_s']
    return out


def _realtime_figures(rig, seconds: float, run_root: Path, **graph: Any) -> dict[str, Any]:
    """One realtime run of ``rig`` for ``seconds`` with recording (``graph``: run_graph's options): the recording's
    timing, CPU per node and in all, the problems."""
    from ..analysis.run import analyze
    from ..bringup import run_graph
    rt = run_graph(rig, mode='realtime', duration=seconds, run_root=run_root, progress=False, **graph)
    tm = analyze(rt.mcap)['timing'] if rt.mcap.exists() else {}
    return {'timing': tm, 'cpu_cores_per_node': rt.cpu_per_node, 'cpu_cores_total': sum(rt.cpu_per_node.values()),
            'problems': rt.problems}


def _lockstep_figures(rig, run_root: Path, **graph: Any) -> dict[str, Any]:
    """One lockstep run of ``rig``: its ticks, wall time, the plant's real-time factor (nan if none), CPU, problems."""
    from ..bringup import run_graph
    ls = run_graph(rig, mode='lockstep', run_root=run_root, progress=False, **graph)
    factor = _plant_factor(ls)
    return {'ticks': ls.ticks, 'wall_s': ls.clocked_wall_s, 'realtime_factor': float('nan') if factor is None
            else factor, 'cpu_cores_per_node': ls.cpu_per_node, 'problems': ls.problems}


def _leg_graph(arrangement: str | None, seconds: float, lines: list[str]) -> dict[str, Any]:
    """The serial leg's graph (issue 8), after a 0.5 s hold: the 0.5 Hz circle under OSFFPID realtime for
    ``seconds`` with recording, and lockstep over one 1 Hz cycle; in the bench's arrangement."""
    # a 0.5 s hold, so that the realtime run's seconds are the circle's (the rig file's 10 s hold would fill them)
    leg = load_rig('serial_leg').with_overrides({'plan.settle_time': 0.5}).with_options(
        controller='osffpid', plan='circle', frequency=0.5)
    return _rig_graph(leg, 'serial leg', 'circle 0.5 Hz, OSFFPID', leg.with_options(frequency=1.0, cycles=1),
                      '1 cycle at 1 Hz', arrangement, seconds, lines,
                      ('issue 8', 995.0, 0.5, 1.8))


def _quadruped_graph(arrangement: str | None, seconds: float, lines: list[str]) -> dict[str, Any]:
    """The quadruped's graph (issues 9, 10), after a 0.5 s hold: the 0.2 Hz heave under PID realtime for
    ``seconds`` with recording, and lockstep over one heave cycle; in the bench's arrangement."""
    quad = load_rig('quadruped').with_overrides({'plan.settle_time': 0.5}).with_options(
        controller='pid', plan='heave', frequency=0.2)
    return _rig_graph(quad, 'quadruped', 'heave 0.2 Hz, PID', quad.with_options(cycles=1), '1 heave cycle',
                      arrangement, seconds, lines, ('issue 9, twelve valves', 990.0, 1.0, 1.9))


def _rig_graph(rig, label: str, what: str, lockstep_rig, lockstep_what: str, arrangement: str | None,
               seconds: float, lines: list[str], targets: tuple[str, float, float, float]) -> dict[str, Any]:
    """A rig's realtime run of ``seconds`` with recording and a lockstep run of ``lockstep_rig``, with the
    figures against ``targets`` = (whose, rate Hz, missed %, cores; p99 <= 1 ms)."""
    import tempfile
    whose, rate, missed, max_cores = targets
    with tempfile.TemporaryDirectory(prefix='ehas-bench-rig-') as tmp:
        sys.stderr.write(f'bench: {label} realtime graph with recording, {seconds:g} s ...\n')
        rt = _realtime_figures(rig, seconds, Path(tmp), arrangement=arrangement)
        sys.stderr.write(f'bench: {label} lockstep graph, 0.5 s hold + {lockstep_what} ...\n')
        ls = _lockstep_figures(lockstep_rig, Path(tmp), arrangement=arrangement)
    tm, cores, factor = rt['timing'], rt['cpu_cores_total'], ls['realtime_factor']
    out = {'arrangement': arrangement or rig.graph.arrangement, 'realtime': rt, 'lockstep': ls}
    ok = (tm.get('achieved_rate_hz', 0.0) >= rate and tm.get('missed_ticks_pct', 100.0) <= missed
          and tm.get('latency_p99_ms', 1e9) <= 1.0 and cores <= max_cores)
    out['meets_realtime_targets'] = ok
    nan = float('nan')
    lines += ['', f"{label} graph ({out['arrangement']}; {what}, recording on):",
              f"  realtime: {tm.get('achieved_rate_hz', nan):.1f} Hz, missed {tm.get('missed_ticks_pct', nan):.2f} % "
              f"of ticks, max gap {tm.get('max_gap_ms', nan):.2f} ms, latency p99 {tm.get('latency_p99_ms', nan):.3f} "
              f"ms, CPU {cores:.2f} cores ("
              + ', '.join(f'{n} {c:.2f}' for n, c in rt['cpu_cores_per_node'].items()) + ')',
              f"  lockstep: {factor:.2f}x real time (the plant's figure)",
              f"  targets ({whose}): >= {rate:g} Hz, <= {missed:g} % missed, p99 <= 1 ms, <= {max_cores:g} cores: "
              f"{'met' if ok else 'NOT met'}"]
    return out


# --- the graph against the number of valves, per arrangement (issue 9) ----------------------------------

#: a scaling row label's suffix: the arrangement with its in-process routes off, every message through DDS
#: (``composed-all/dds``: the baseline of spin.InProcessRoute)
DDS_SUFFIX = '/dds'

def _plant_factor(res) -> float | None:
    """The run's one real-time factor: the plant's ticks over their own wall time (first tick to last), as its
    log, the run summary and ``--json`` give it (:func:`ehas_bringup.recording.mcap_reader.run_complete`)."""
    from ..recording.mcap_reader import run_complete
    done = run_complete(res.mcap) if res.mcap.exists() else None
    return done['realtime_factor'] if done else None


def _container_profile(res) -> str | None:
    log = res.run_dir / 'logs' / 'rig_container.log'
    if not log.exists():
        return None
    for line in log.read_text(errors='replace').splitlines():
        if 'container loop time over' in line:
            return line.split('container ', 1)[1]
    return None


def graph_scaling(valves: list[int], arrangements: list[str], seconds: float, lines: list[str],
                  plot: str | None = None, lockstep_seconds: float = 1.0, message_path: str = 'cdr') -> dict[str, Any]:
    """bench_bank (osffpi, 1 Hz) with N valves in each arrangement: a realtime run of ``seconds`` with the
    recorder (rate, missed ticks, max gap, p99 sample-to-command latency, CPU per process and in total) and a
    lockstep run of ``lockstep_seconds`` (real-time factor: the plant's ticks over its own loop time, and over
    the bringup's clock-to-exit span). Runs interleaved per N (process-per-node is each row's baseline, and
    ``composed-all/dds`` composed-all's without its in-process routes); the 1-minute load average beside each
    run. ``message_path``: the nodes' (cdr, or the typed baseline)."""
    import os
    import tempfile

    from ehas_plant.errors import RigError

    from ..analysis.run import analyze
    from ..bringup import run_graph
    base = load_rig('bench_bank')
    rows: list[dict[str, Any]] = []
    lines += ['', f'graph scaling, bench_bank osffpi 1 Hz, recorder on, message path {message_path}; realtime '
                  f'{seconds:g} s, lockstep '
                  f'{lockstep_seconds:g} s of rig time per run (load = 1-minute load average at the start / end):',
              f"  {'N':>2s} {'arrangement':16s} {'rate Hz':>8s} {'missed %':>8s} {'max gap':>8s} {'p99 ms':>7s} "
              f"{'CPU':>5s}  {'lockstep x':>10s} {'(to exit)':>9s}  load  CPU per process"]
    with tempfile.TemporaryDirectory(prefix='ehas-scaling-') as tmp:
        for nv in valves:
            rig = base.with_overrides({'bank.valves': nv}).with_options(controller='osffpi', frequency=1.0)
            for label in arrangements:
                arr, dds = label.removesuffix(DDS_SUFFIX), label.endswith(DDS_SUFFIX)
                sys.stderr.write(f'bench: scaling N = {nv}, {label}: realtime {seconds:g} s ...\n')
                load0 = os.getloadavg()[0]
                rt = run_graph(rig, mode='realtime', duration=seconds, run_root=Path(tmp), progress=False,
                               arrangement=arr, message_path=message_path, intra_process=not dds)
                try:
                    tm = analyze(rt.mcap)['timing'] if rt.mcap.exists() else {}
                except RigError as exc:          # e.g. a node that never started: the row says so
                    tm = {}
                    rt.problems.append(f'analysis: {exc}')
                load1 = os.getloadavg()[0]
                sys.stderr.write(f'bench: scaling N = {nv}, {label}: lockstep {lockstep_seconds:g} s ...\n')
                ls = run_graph(rig.with_options(cycles=lockstep_seconds), mode='lockstep', run_root=Path(tmp),
                               progress=False, arrangement=arr, message_path=message_path, intra_process=not dds)
                load2 = os.getloadavg()[0]
                own = _plant_factor(ls)
                to_exit = ls.ticks * rig.timing.tick / ls.clocked_wall_s if ls.clocked_wall_s else None
                row = {'valves': nv, 'arrangement': label, 'message_path': message_path,
                       'realtime': {'timing': tm, 'cpu_cores_per_process': rt.cpu_per_node,
                                    'cpu_cores_total': sum(rt.cpu_per_node.values()), 'problems': rt.problems,
                                    'container_profile': _container_profile(rt),
                                    'load_average_1min': [load0, load1]},
                       'lockstep': {'ticks': ls.ticks, 'realtime_factor': own, 'realtime_factor_to_exit': to_exit,
                                    'cpu_cores_per_process': ls.cpu_per_node,
                                    'cpu_cores_total': sum(ls.cpu_per_node.values()), 'problems': ls.problems,
                                    'container_profile': _container_profile(ls),
                                    'load_average_1min': [load1, load2]}}
                rows.append(row)
                f = lambda v, spec: format(v, spec) if isinstance(v, (int, float)) else 'n/a'   # noqa: E731
                lines.append(
                    f"  {nv:2d} {label:16s} {f(tm.get('achieved_rate_hz'), '8.1f')} "
                    f"{f(tm.get('missed_ticks_pct'), '8.2f')} {f(tm.get('max_gap_ms'), '8.2f')} "
                    f"{f(tm.get('latency_p99_ms'), '7.3f')} {row['realtime']['cpu_cores_total']:5.2f}  "
                    f"{f(own, '10.2f')} {f(to_exit, '9.2f')}  {load0:.1f}/{load2:.1f}  "
                    + ', '.join(f'{n} {c:.2f}' for n, c in rt.cpu_per_node.items())
                    + (f"  PROBLEMS {rt.problems + ls.problems}" if rt.problems or ls.problems else ''))
                sys.stderr.write(lines[-1] + '\n')
    lines.append('  targets (issue 9): twelve valves realtime >= 990 Hz, <= 1 % missed, p99 <= 1 ms, <= 1.9 cores '
                 'with the recorder; lockstep >= 1.0x')
    out: dict[str, Any] = {'rows': rows, 'realtime_seconds': seconds, 'lockstep_seconds': lockstep_seconds}
    if plot:
        out['plot'] = _plot_scaling(rows, arrangements, Path(plot))
        lines.append(f'  plot: {out["plot"]}')
    return out


def _plot_scaling(rows: list[dict[str, Any]], arrangements: list[str], path: Path) -> str:
    """A PNG of cost against N: realtime CPU (cores), missed ticks, p99 latency, lockstep real-time factor."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    panels = [(('realtime', 'cpu_cores_total'), 'realtime CPU, all processes [cores]', 1.9),
              (('realtime', 'timing', 'missed_ticks_pct'), 'realtime missed ticks [%]', 1.0),
              (('realtime', 'timing', 'latency_p99_ms'), 'realtime p99 sample-to-command [ms]', 1.0),
              (('lockstep', 'realtime_factor'), 'lockstep [x real time]', 1.0)]
    for ax, (keys, title, target) in zip(axes.flat, panels):
        for arr in arrangements:
            pts = []
            for r in rows:
                if r['arrangement'] != arr:
                    continue
                v: Any = r
                for k in keys:
                    v = v.get(k) if isinstance(v, dict) else None
                if isinstance(v, (int, float)):
                    pts.append((r['valves'], v))
            if pts:
                ax.plot(*zip(*pts), marker='o', label=arr)
        ax.axhline(target, color='grey', lw=0.8, ls='--', label='issue 9 target (12 valves)')
        ax.set_title(title, fontsize=10)
        ax.set_xlabel('valves N (bench_bank)')
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
