"""The scalar laws (ehas_plant.physics.jit): one function, interpreted in the nodes, compiled in the loops.

The two forms must give the same floats, byte for byte, on the inputs the rig produces (the PID and output
kernels: tests/test_compiled_loop.py); a valve_controller process must not load numba at all (its start-up
CPU is what the change buys, issue 9).
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from ehas_control.laws import controllers as _controllers  # noqa: F401 - marks pid_kernel, finish_kernel
from ehas_control.laws.cff import cff_kernel, clamp_chamber_pressures
from ehas_control.laws.osff import osff_kernel
from ehas_control.laws.osff_servo import ServoFeedforward, servo_osff_kernel
from ehas_control.laws.servo_steady import steady_gain, steady_opening
from ehas_plant.physics import hydraulics as hy
from ehas_plant.physics.jit import compiled, compiled_law, scalar_law, scalar_laws
from ehas_plant.rig.description import load_rig

RNG = np.random.default_rng(2026)


def _same(a, b) -> bool:
    return np.array(a, dtype=float).tobytes() == np.array(b, dtype=float).tobytes()


def _fresh_process(code: str, timeout: float = 600) -> list[str]:
    """Run ``code`` in a fresh interpreter (what a node's process loads); its stdout's lines."""
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.split('\n')


def _check(law, argsets) -> None:
    fast = compiled_law(law)
    for args in argsets:
        assert _same(law(*args), fast(*args)), (law.__name__, args)


def test_the_laws_are_marked():
    names = {f.__name__ for f in scalar_laws()}
    assert {'pump_pressure', 'stribeck_friction', 'bell_leakage', 'orifice', 'orifice_and_slope',
            'clamp_chamber_pressures', 'cff_kernel', 'osff_kernel', 'servo_osff_kernel', 'steady_opening',
            'steady_gain', 'pid_kernel', 'finish_kernel'} <= names


def test_hydraulic_laws_interpreted_equal_compiled():
    n = 400
    _check(hy.pump_pressure, [(q, 3.0e6, 4.2e-4, 6e-5) for q in RNG.uniform(-1e-4, 5e-4, n)])
    _check(hy.pump_cutoff_pressure, [(3.0e6, q, 6e-5) for q in RNG.uniform(1e-4, 5e-4, 20)])
    _check(hy.stribeck_friction, [(v, 56.0, 80.0, 0.01, 800.0) for v in np.r_[RNG.normal(0, 0.05, n), 0.0, -0.0]])
    _check(hy.coulomb_friction, [(v, 56.0, 800.0) for v in np.r_[RNG.normal(0, 0.05, n), 0.0]])
    _check(hy.bell_leakage, [(pc, pr, 1e-6, 1e-7, 3.0) for pc, pr in RNG.uniform(-1e5, 8e6, (n, 2))])
    _check(hy.orifice, [(dp, 1e4) for dp in RNG.normal(0, 1e5, n)])
    _check(hy.orifice_and_slope, [(dp, 1e4) for dp in RNG.normal(0, 1e5, n)])
    _check(hy.signed_sqrt, [(x,) for x in RNG.normal(0, 1e6, n)])
    _check(hy.sqrt_pos, [(x,) for x in RNG.normal(0, 1e6, n)])
    _check(clamp_chamber_pressures, [(pc, pr, 7e6, 1e5) for pc, pr in RNG.uniform(-1e6, 9e6, (n, 2))])


def _demands(n: int):
    return [tuple(float(v) for v in d) for d in RNG.normal(0.0, (0.01, 0.06, 0.6, 6.0), (n, 4))]


@pytest.mark.parametrize('controller', ['cffpi', 'osffpi'])
def test_bench_feedforward_kernels_interpreted_equal_compiled(controller):
    """The bench's CFF and OSFF on random demands with the rig's own parameters (CFF carries its state)."""
    from ehas_control.laws.phased import make_valve_controller
    rig = load_rig('single_cylinder').with_options(controller=controller)
    c = make_valve_controller(rig, rig.actuators[0], (), rig.timing.tick)
    ff = c.feedforward
    if controller == 'osffpi':
        _check(osff_kernel, [d + ff._params for d in _demands(500)])
    else:
        fast = compiled_law(cff_kernel)
        state = ff.state
        for d in _demands(500):
            a, b = cff_kernel(*d, *state, *ff._params), fast(*d, *state, *ff._params)
            assert _same(a, b), d
            state = a[2:]


@pytest.mark.parametrize('mode', ['thesis', 'consistent', 'off'])
def test_servo_feedforward_interpreted_equals_compiled(mode):
    """The leg's servo OSFF in each leakage mode on random velocities; consistent solves the steady law."""
    rig = load_rig('serial_leg').with_overrides({'controller.leak_ff_mode': mode})
    a = rig.actuators[1]
    ff = ServoFeedforward(rig.controller_model(a, 'osffpid'), rig.controller_for(a))
    _check(servo_osff_kernel, [(v,) + ff._params for v in np.r_[RNG.normal(0, 0.05, 300), 0.0]])
    m = ff.model
    args = (m.supply_pressure, m.cap_area, m.rod_area, m.valve_coefficient_a, m.valve_coefficient_b,
            m.leakage_coefficient_a, m.leakage_coefficient_b, m.piston_leakage)
    pts = [(v, f) + args + (1e5,) for v, f in zip(RNG.normal(0, 0.05, 60), RNG.normal(0, 800.0, 60))]
    _check(steady_opening, pts)
    _check(steady_gain, [steady_opening(*p)[:3] + args + (m.viscous,) for p in pts[:20]])


def test_a_compiled_caller_inlines_a_law_marked_after_numba_loaded():
    """A law marked once numba is in use is registered at once (a module imported late)."""
    @scalar_law
    def late_law(x: float) -> float:
        return 2.0 * x + 1.0

    @compiled
    def caller(x: float) -> float:
        return late_law(x) - 1.0

    assert caller(3.0) == 6.0
    assert compiled_law(late_law)(3.0) == 7.0


def test_compiled_law_refuses_a_function_not_marked():
    with pytest.raises(ValueError, match='not a scalar law'):
        compiled_law(len)


@pytest.mark.parametrize('rig, controller', [('single_cylinder', 'osffpi'), ('single_cylinder', 'cffpi'),
                                             ('serial_leg', 'osffpid'), ('serial_leg', 'pid')])
def test_a_controller_process_does_not_load_numba(rig, controller):
    """The valve_controller node's module and its law, built and stepped, leave numba (and scipy) unloaded.

    (The quadruped's rig description loads its compiled body kinematics, so its processes load numba.)"""
    code = ('import sys\n'
            'import ehas_control.controller_node\n'
            'from ehas_control.laws.phased import make_valve_controller\n'
            'from ehas_kinematics.plans.motion import controller_phases\n'
            'from ehas_plant.rig.description import load_rig\n'
            f'rig = load_rig({rig!r}).with_options(controller={controller!r})\n'
            'for a in rig.actuators:\n'
            '    c = make_valve_controller(rig, a, controller_phases(rig), rig.timing.tick)\n'
            '    c.update((0.0, 0.01, 0.0, 0.0), 0.0)\n'
            "print(sorted(m for m in ('numba', 'scipy', 'llvmlite') if m in sys.modules))\n")
    lines = _fresh_process(code, timeout=300)
    assert lines[-2] == '[]', lines


@pytest.mark.parametrize('rig', ['single_cylinder', 'bench_bank'])
def test_a_plant_process_does_not_import_scipy_linalg(rig):
    """numba's first cache load probes for scipy's Cython BLAS; jit.preload_cython_linalg gives it the two
    extension modules, so the bench plant's start does not execute the scipy.linalg package (0.28 s of CPU).
    (The leg's plant imports scipy.optimize for its rest state, and with it scipy.linalg.)"""
    code = ('import sys\n'
            'import numpy as np\n'
            'from ehas_plant.physics.plant import make_plant\n'
            'from ehas_plant.rig.description import load_rig\n'
            f'rig = load_rig({rig!r})\n'
            'p = make_plant(rig)\n'
            'p.advance(np.zeros(len(rig.actuators)), rig.timing.tick)\n'
            "print(sorted(m for m in ('scipy.linalg', 'scipy.linalg.cython_blas', 'scipy.linalg.cython_lapack')\n"
            '             if m in sys.modules))\n')
    lines = _fresh_process(code)
    assert lines[-2] == "['scipy.linalg.cython_blas', 'scipy.linalg.cython_lapack']", lines


def test_compiled_linear_algebra_after_the_preload():
    """np.linalg.solve and a matrix product in compiled code (as the quadruped's body uses them) after the
    preload, and the scipy.linalg package imported afterwards still works."""
    code = ('import sys\n'
            'import numpy as np\n'
            'from ehas_plant.physics.jit import compiled, _PRELOADED\n'
            'def solve(a, b):\n'
            '    return np.linalg.solve(a, b) + a @ b\n'
            'f = compiled(cache=False)(solve)\n'
            'a = np.array([[4.0, 1.0], [2.0, 3.0]]); b = np.array([1.0, 2.0])\n'
            'print(np.allclose(f(a, b), np.linalg.solve(a, b) + a @ b), _PRELOADED, "scipy.linalg" in sys.modules)\n'
            'import scipy.linalg\n'
            'print(np.allclose(scipy.linalg.solve(a, b), np.linalg.solve(a, b)))\n')
    lines = _fresh_process(code)
    assert lines[-3] == "True [['scipy.linalg.cython_blas', 'scipy.linalg.cython_lapack']] False", lines
    assert lines[-2] == 'True', lines
