"""The bench plant's tick taken apart: what each part of ``cylinder_plant.advance`` costs (issue 9; docs/timing.md,
"Session 22").

``python -m ehas_bringup.checks.kernel_parts [--controller C] [--cycles N] [--repeats R]`` (from the ``./ehas``
environment). One closed-loop ``simulate`` run of the single-cylinder rig gives the coil voltages; the plant is
stepped through them once more to keep each tick's start state and solver warm start. Each part is then timed
from a compiled driver over all those states (best of ``repeats``), in ns per call:

- ``pump_solve``: :func:`~ehas_plant.physics.cylinder_plant.solve_pump_pressure` (spec 1.7 option A; 2.5a-c);
- ``valve_flows``: the port flows at the solved pressure (2.4c-f);
- ``rhs_independent``: one right-hand side (2.1b, 2.4a,b with the solve), calls independent of each other, so
  the processor overlaps them (its throughput);
- ``rk4_step``: one RK4 step of the rig's substep, four right-hand sides each fed by the last (their latency);
- ``tick_of_one_step``: ``advance`` over its first step only (one step, its checks, the output solve);
- ``tick``: ``advance`` over one 1 ms tick, every step, the event checks and splits and the output solve.

Derived: ``step_within_tick`` = (tick - tick_of_one_step) / (steps - 1), a step as the tick runs it (events and
the Karnopp stick included, on average), and ``per_tick_fixed`` = tick_of_one_step - step_within_tick, what a
call of ``advance`` costs beside its steps (its scratch arrays, the output solve). The ticks in which a step
crosses a switching surface (:func:`crossings`) are timed apart from the others: ``events_per_tick`` is the
difference times their share, what locating and splitting at the crossings adds to a tick on average. The
drivers are compiled in this process (about 15 s).
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

__all__ = ['tick_states', 'measure', 'main']


def tick_states(controller: str = 'osffpi', cycles: float = 3.0) -> dict[str, Any]:
    """The coil voltage of each tick of a closed-loop bench run, and the plant's state and warm start at its start."""
    from ehas_plant.physics.plant import make_plant
    from ehas_plant.rig.description import load_rig

    from ..offline.simulator import simulate
    rig = load_rig('single_cylinder').with_options(controller=controller, cycles=cycles)
    coil = np.ascontiguousarray(simulate(rig)['coil'])
    plant = make_plant(rig).actuators[0]          # the simulator's plant, as it builds it
    n = coil.size
    x = np.empty((n, 6))
    warm = np.empty((n, 2))
    for k in range(n):
        x[k] = plant.x
        warm[k] = plant.aux[0], plant.aux[2]
        plant.advance(float(coil[k]), rig.timing.tick)
    return {'coil': coil, 'x': x, 'warm': warm, 'params': plant.params.copy(), 'substep': plant.substep,
            'steps': int(round(rig.timing.tick / plant.substep))}


def _over_states(part):
    """A compiled driver summing ``part(x_k, warm_k, p)`` over every tick start state, ``reps`` times."""
    from ehas_plant.physics.jit import compiled

    @compiled(cache=False)
    def driver(x, warm, coil, p, h, steps, reps):
        s = 0.0
        for _ in range(reps):
            for k in range(x.shape[0]):
                s += part(x[k], warm[k], p)
        return s

    return driver


def _from_starts(step):
    """A compiled driver running ``step`` from every tick start state (a copy) and its warm start, ``reps`` times;
    ``step`` gets the warm start as ``g`` = [P_p, Q] (``_rk4_step``'s) and as ``aux`` = [P_p, 0, Q] (``advance``'s)."""
    from ehas_plant.physics.jit import compiled

    @compiled(cache=False)
    def driver(x, warm, coil, p, h, steps, reps):
        xs, g, aux = np.empty(6), np.empty(2), np.empty(3)
        k4, xt, vst = np.empty((4, 6)), np.empty(6), np.empty(3)
        s = 0.0
        for _ in range(reps):
            for k in range(x.shape[0]):
                xs[:] = x[k]
                g[0], g[1] = warm[k, 0], warm[k, 1]
                aux[0], aux[1], aux[2] = warm[k, 0], 0.0, warm[k, 1]
                step(xs, coil[k], p, h, steps, g, aux, k4, xt, vst)
                s += xs[0]
        return s

    return driver


def _drivers():
    from ehas_plant.physics import cylinder_plant as cp
    from ehas_plant.physics.jit import compiled, inlined

    @inlined
    def pump(x, warm, p):
        pp, q = cp.solve_pump_pressure(cp._opening(x[4], p), x[2], x[3], p, warm[0], warm[1])
        return pp + q

    @inlined
    def flows(x, warm, p):
        qa, qb, qp = cp._valve_flows(cp._opening(x[4], p), warm[0], x[2], x[3], p)
        return qa + qb + qp

    pump_solve, valve_flows = _over_states(pump), _over_states(flows)

    @compiled(cache=False)
    def rhs_independent(x, warm, coil, p, h, steps, reps):
        dx = np.empty(6)
        s = 0.0
        for _ in range(reps):
            for k in range(x.shape[0]):
                pp, qp, qs = cp.derivatives(x[k], coil[k], p, warm[k, 0], warm[k, 1], dx)
                s += pp + dx[1] + dx[2]
        return s

    @inlined
    def one_step(xs, u, p, h, steps, g, aux, k4, xt, vst):
        cp._rk4_step(xs, u, p, h, g, k4, xt, vst)

    @inlined
    def one_tick(xs, u, p, h, steps, g, aux, k4, xt, vst):
        cp.advance(xs, u, p, h, steps, aux)

    @inlined
    def first_step_of_tick(xs, u, p, h, steps, g, aux, k4, xt, vst):
        cp.advance(xs, u, p, h, 1, aux)

    rk4_step, tick_of_one_step, tick = _from_starts(one_step), _from_starts(first_step_of_tick), _from_starts(one_tick)

    return {'pump_solve': pump_solve, 'valve_flows': valve_flows, 'rhs_independent': rhs_independent,
            'rk4_step': rk4_step, 'tick_of_one_step': tick_of_one_step, 'tick': tick}


#: the switching surfaces of ``cylinder_plant._watched``, in its order
SURFACES = ('velocity', 'overlap_high', 'overlap_low', 'spool_zero', 'stop_low', 'stop_high', 'breakaway')


def crossings(states: dict[str, Any]) -> tuple[np.ndarray, dict[str, int]]:
    """(switching-surface crossings seen at each tick, their count by surface): the first check of each step of
    ``advance`` (``_switch_fraction`` after the whole step), each step taken whole from the tick's start."""
    from ehas_plant.physics import cylinder_plant as cp
    from ehas_plant.physics.jit import compiled

    @compiled(cache=False)
    def count(x, warm, coil, p, h, steps):
        k4, xt, vst = np.empty((4, 6)), np.empty(6), np.empty(3)
        xs, x0, g = np.empty(6), np.empty(6), np.empty(2)
        per_tick = np.zeros(x.shape[0], dtype=np.int64)
        by_surface = np.zeros(7, dtype=np.int64)
        for k in range(x.shape[0]):
            xs[:] = x[k]
            g[:] = warm[k]
            for _ in range(steps):
                x0[:] = xs
                cp._rk4_step(xs, coil[k], p, h, g, k4, xt, vst)
                theta, which = cp._switch_fraction(x0, xs, p)
                if theta < 1.0 and which >= 0:
                    per_tick[k] += 1
                    by_surface[which] += 1
                cp._after_step(xs, p)
        return per_tick, by_surface

    per_tick, by_surface = count(states['x'], states['warm'], states['coil'], states['params'], states['substep'],
                                 states['steps'])
    return per_tick, dict(zip(SURFACES, (int(c) for c in by_surface)))


def _subset(states: dict[str, Any], rows: np.ndarray) -> dict[str, Any]:
    return dict(states, x=np.ascontiguousarray(states['x'][rows]), warm=np.ascontiguousarray(states['warm'][rows]),
                coil=np.ascontiguousarray(states['coil'][rows]))


def _best_ns(f, args, n: int, repeats: int, inner: int) -> float:
    f(*args, 1)
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args, inner)
        best = min(best, time.perf_counter() - t0)
    return best / (inner * n) * 1e9


def measure(states: dict[str, Any], per_tick: np.ndarray, repeats: int = 7, inner: int = 3) -> dict[str, float]:
    """ns per call of each part over ``states`` (:func:`tick_states`), best of ``repeats`` timings of ``inner``
    passes; plus the derived ``step_within_tick``, ``per_tick_fixed`` and, from ``per_tick`` (the crossings of
    each tick, :func:`crossings`), ``events_per_tick`` (the module's docstring)."""
    def args(st):
        return st['x'], st['warm'], st['coil'], st['params'], st['substep'], st['steps']
    n = states['coil'].size
    drivers = _drivers()
    out = {name: _best_ns(f, args(states), n, repeats, inner) for name, f in drivers.items()}
    steps = states['steps']
    out['step_within_tick'] = (out['tick'] - out['tick_of_one_step']) / (steps - 1)
    out['per_tick_fixed'] = out['tick_of_one_step'] - out['step_within_tick']
    hit = np.flatnonzero(per_tick > 0)
    calm = np.flatnonzero(per_tick == 0)
    if hit.size and calm.size:
        # the same tick driver over the ticks with a crossing and over those without: what the located events cost
        out['tick_with_crossing'] = _best_ns(drivers['tick'], args(_subset(states, hit)), hit.size, repeats, inner)
        out['tick_without'] = _best_ns(drivers['tick'], args(_subset(states, calm)), calm.size, repeats, inner)
        out['events_per_tick'] = (out['tick_with_crossing'] - out['tick_without']) * hit.size / n
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m ehas_bringup.checks.kernel_parts', description=__doc__.split('\n')[0])
    ap.add_argument('--controller', default='osffpi')
    ap.add_argument('--cycles', type=float, default=3.0, help='cycles of the rig file demand (1 Hz: seconds)')
    ap.add_argument('--repeats', type=int, default=7)
    args = ap.parse_args(argv)
    states = tick_states(args.controller, args.cycles)
    per_tick, by_surface = crossings(states)
    fig = measure(states, per_tick, args.repeats)
    steps = states['steps']
    print(f'single_cylinder {args.controller}, {states["coil"].size} tick start states, RK4 substep '
          f'{states["substep"] * 1e6:g} us ({steps} a tick); ns per call, best of {args.repeats}:')
    for name, value in fig.items():
        print(f'  {name:22s} {value:9.1f}')
    print(f'  a right-hand side within a step: {fig["rk4_step"] / 4:.1f} ns (independent: '
          f'{fig["rhs_independent"]:.1f}); the tick {fig["tick"] / 1e3:.2f} us = {1e6 / fig["tick"]:.0f}x real '
          f'time for the plant alone, {steps} x {fig["step_within_tick"]:.0f} ns of steps and '
          f'{fig["per_tick_fixed"]:.0f} ns beside them')
    print(f'  crossings: {int(per_tick.sum())} in {int((per_tick > 0).sum())} of {per_tick.size} ticks ('
          + ', '.join(f'{k} {v}' for k, v in by_surface.items() if v) + ')'
          + (f'; located, they cost {fig["events_per_tick"]:.0f} ns a tick on average' if 'events_per_tick' in fig
             else ''))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
