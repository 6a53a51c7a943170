"""Time this tree's plant kernels against another tree's, in one process, on the same coil voltages (issue 9;
docs/timing.md, "session 21").

``python -m ehas_bringup.checks.kernel_ab OTHER_ROOT [--rigs single_cylinder,serial_leg,quadruped] [--ticks N]
[--repeats R]`` (from the ``./ehas`` environment). OTHER_ROOT is another checkout of ehas, for example a clone at
an older commit. Its ``ehas_plant`` package is copied under another name and imported beside this tree's own.
Both plants are built from the same rig description and fed the coil voltages of one closed-loop ``simulate``
run of this tree. They are timed in turn: the bench kernel from a compiled driver (its tick is a few us, so a
Python call per tick would hide it), the coupled leg and quadruped stepper from Python once per tick. Printed
for each rig: the median per tick of each tree, their ratio, and whether the two end states are bit for bit
equal.

The machine's speed here varies by up to a factor of two within an hour. Timing both trees in one process and
in turn compares them; separate runs of ``./ehas bench`` do not.
"""
from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

import numpy as np

__all__ = ['load_other_plant_package', 'compare', 'main']

#: the rigs timed by default, with the plan each runs (None: the rig file's)
DEFAULT_RIGS = {'single_cylinder': None, 'serial_leg': 'circle', 'quadruped': 'heave'}
_OTHER = '_ehas_plant_other'


def load_other_plant_package(root: Path) -> ModuleType:
    """``root``'s ``ehas_plant`` package, imported as ``_ehas_plant_other`` from a temporary copy.

    The package imports itself only relatively, so the copy is a second, independent set of modules: its own
    numba dispatchers and its own cache entries."""
    src = Path(root) / 'ehas_plant' / 'ehas_plant'
    if not (src / 'physics' / 'cylinder_plant.py').exists():
        raise SystemExit(f'kernel_ab: {root} holds no ehas_plant package (looked for {src})')
    dest = Path(tempfile.mkdtemp(prefix='ehas-kernel-ab-')) / _OTHER
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns('__pycache__'))
    sys.path.insert(0, str(dest.parent))
    return importlib.import_module(_OTHER)


def _bench_driver(advance: Callable[..., Any]) -> Callable[..., Any]:
    from ehas_plant.physics.jit import compiled

    @compiled(cache=False)
    def replay(x, p, aux, h, nsub, coil):
        for j in range(coil.shape[0]):
            advance(x, coil[j], p, h, nsub, aux)

    return replay


def _timers(rig: Any, other_rig: Any, coil: np.ndarray) -> dict[str, Callable[[], np.ndarray]]:
    """Per tree (the other one loaded by :func:`load_other_plant_package`), a function that runs the coil record
    through a fresh plant and returns its end state."""
    from ehas_plant.physics import cylinder_plant
    from ehas_plant.physics.plant import BenchPlant, make_plant
    ours = make_plant(rig)
    theirs = importlib.import_module(_OTHER + '.physics.plant').make_plant(other_rig)
    dt = rig.timing.tick
    if isinstance(ours, BenchPlant):
        column = np.ascontiguousarray(coil[:, 0])
        other_kernel = importlib.import_module(_OTHER + '.physics.cylinder_plant')
        drivers = {'this tree': (_bench_driver(cylinder_plant.advance), ours.actuators[0]),
                   'other tree': (_bench_driver(other_kernel.advance), theirs.actuators[0])}

        def bench(name: str) -> Callable[[], np.ndarray]:
            drive, a = drivers[name]
            nsub = int(round(dt / a.substep))

            def run() -> np.ndarray:
                x, p, aux = a.x.copy(), a.params.copy(), a.aux.copy()
                drive(x, p, aux, a.substep, nsub, column)
                return x
            return run
        return {name: bench(name) for name in drivers}

    def stepped(plant: Any) -> Callable[[], np.ndarray]:
        def run() -> np.ndarray:
            plant.reset()
            for k in range(coil.shape[0]):
                plant.advance(coil[k], dt)
            return np.array(plant.x, dtype=float)
        return run
    return {'this tree': stepped(ours), 'other tree': stepped(theirs)}


def compare(rig_name: str, plan: str | None, ticks: int, repeats: int) -> str:
    """One rig's line (the other tree loaded by :func:`load_other_plant_package`): each tree's median per tick,
    the ratio, and the end states' equality."""
    from ehas_plant.rig.description import load_rig
    from ehas_bringup.offline.simulator import simulate
    from .bench import _coil_matrix
    options = dict(controller='pid', frequency=None, cycles=None, amplitude=None, pump_mode=None, kp=None, ki=None,
                   plan=plan)
    if plan is None:
        options['controller'] = None
    rig = load_rig(rig_name).with_options(**options)
    other_rig = importlib.import_module(_OTHER + '.rig.description').load_rig(rig_name).with_options(**options)
    coil = np.ascontiguousarray(_coil_matrix(simulate(rig))[:ticks])
    timers = _timers(rig, other_rig, coil)
    ends = {name: run() for name, run in timers.items()}          # compile, or load the cache, outside the timing
    per_tick: dict[str, list[float]] = {name: [] for name in timers}
    for _ in range(repeats):
        for name, run in timers.items():
            t0 = time.perf_counter()
            ends[name] = run()
            per_tick[name].append((time.perf_counter() - t0) / coil.shape[0] * 1e6)
    med = {name: float(np.median(v)) for name, v in per_tick.items()}
    same = np.array_equal(ends['this tree'], ends['other tree'])
    return (f"  {rig_name:16s} {plan or '':10s} {coil.shape[0]:6d} ticks: this tree {med['this tree']:8.2f} us/tick, "
            f"other tree {med['other tree']:8.2f} us/tick: {med['other tree'] / med['this tree']:.2f}x; "
            f"end states {'bit for bit equal' if same else 'DIFFERENT'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m ehas_bringup.checks.kernel_ab', description=__doc__.split('\n\n')[0])
    ap.add_argument('other_root', type=Path, help='another checkout of ehas (its ehas_plant package is compared)')
    ap.add_argument('--rigs', default=','.join(DEFAULT_RIGS), help='comma-separated rig names (default: %(default)s)')
    ap.add_argument('--ticks', type=int, default=2000, help='ticks of the coil record per timing (default 2000)')
    ap.add_argument('--repeats', type=int, default=7, help='timings of each tree, in turn (default 7)')
    args = ap.parse_args(argv)
    load_other_plant_package(args.other_root)
    print(f'plant kernels, this tree against {args.other_root} (median of {args.repeats} timings each, in turn; '
          f'x = the other tree\'s time over this one\'s):', flush=True)
    for name in args.rigs.split(','):
        print(compare(name, DEFAULT_RIGS.get(name), args.ticks, args.repeats), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
