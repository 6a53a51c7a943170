"""Physical invariants of the plant kernel (ehas_plant.physics.cylinder_plant) on the single-cylinder rig.

Independent numbers (flows, pump supply, forces) come from tests/reference_plant.py,
which re-implements the laws without calling the kernel.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from ehas_plant.physics import cylinder_plant as cp
from ehas_plant.physics.cylinder_plant import CylinderPlant
from ehas_plant.errors import SimulationError
from ehas_plant.rig.description import load_rig

from reference_plant import RefParams, flows, net_force, opening, pump_supply

MODES = ['vd', 'fd']


@functools.lru_cache(maxsize=None)
def _rig():
    rig = load_rig('single_cylinder')
    return rig, rig.actuators[0]


def _plant(mode: str, model=None) -> CylinderPlant:
    rig, act = _rig()
    return CylinderPlant(act.plant if model is None else model, act.effects, pump_mode=mode,
                         substep=rig.timing.plant_substep)


def _ref(mode: str, model=None) -> RefParams:
    _, act = _rig()
    return RefParams.from_rig(act.plant if model is None else model, act.effects, mode)


def _no_leak_model():
    _, act = _rig()
    valve = dataclasses.replace(act.plant.valve, leakage_coefficient_a=0.0, leakage_coefficient_b=0.0)
    return dataclasses.replace(act.plant, valve=valve)


#: piston (cross-port) leakage of the c_lc cases [m^3/(s Pa)] (4.7j,k; the rig file leaves it at 0)
PISTON_LEAKAGE = 3e-11


def _with_piston_leakage(model, clc: float = PISTON_LEAKAGE):
    return dataclasses.replace(model, cylinder=dataclasses.replace(model.cylinder, piston_leakage_coefficient=clc))


def _zero_draw_pressure(p: RefParams) -> float:
    """Pump pressure when the valve draws nothing: P_p0 (VD), P_rv + Q_p0/G_rv (FD: all of Q_p0 over the relief)."""
    return p.prv + p.qp0 / p.grv if p.fd else p.cutoff_pressure


# ----------------------------------------------------------------------------- rest, creep, stops

@pytest.mark.parametrize('mode', MODES)
def test_balanced_rest_holds_while_net_force_below_breakaway(mode):
    """The force-balanced rest state at zero command does not move while |net force| stays within breakaway."""
    p = _ref(mode)
    plant = _plant(mode)
    assert net_force(plant.x, p, v=0.0) == pytest.approx(0.0, abs=1e-6)
    step = plant.substep * max(1, round(1e-4 / plant.substep))   # ~0.1 ms
    held = 0
    for _ in range(50):
        x_before = plant.x.copy()
        plant.advance(0.0, step)
        if abs(net_force(plant.x, p, v=0.0)) >= p.fs:
            break
        assert plant.x[0] == x_before[0] == 0.0 and plant.x[1] == 0.0
        held += 1
    assert held * step >= 0.5e-3, 'the stick holds for at least 0.5 ms (the leakage takes ~1 ms to build the breakaway force)'


@pytest.mark.parametrize('mode', MODES)
def test_zero_command_creep_at_stop_is_bounded(mode):
    """At zero command the leakage presses the piston into the y = 0 stop no deeper than A_r P_zero-draw / K_stop."""
    p = _ref(mode)
    plant = _plant(mode)
    depth = p.ar * _zero_draw_pressure(p) / p.kstop
    ys = []
    for _ in range(2000):                                   # 2 s
        plant.advance(0.0, 1e-3)
        ys.append(plant.x[0])
    ys = np.array(ys)
    assert ys.max() <= 0.0 and ys.min() >= -depth * (1 + 1e-6)
    assert abs(plant.x[1]) < 1e-6, 'it has come to rest'
    assert plant.outputs().pump_pressure == pytest.approx(_zero_draw_pressure(p), rel=1e-6)


@pytest.mark.parametrize('mode', MODES)
def test_zero_command_creep_mid_stroke_is_bounded_by_leakage(mode):
    """From a balanced mid-stroke rest, zero command moves the piston at most leak volume + compression volume over A_c."""
    p = _ref(mode)
    y0 = 0.1
    pz = _zero_draw_pressure(p)
    # P_c A_c - P_r A_r = k y0, with P_r chosen as in the spec's balanced rest
    pr = pz * p.ac / (p.ac + p.ar)
    pc = (p.k * y0 + p.f0 + pr * p.ar) / p.ac
    plant = _plant(mode)
    plant.reset(np.array([y0, 0.0, pc, pr, 0.0, 0.0]))
    seconds = 0.5
    for _ in range(int(round(seconds / 1e-3))):
        plant.advance(0.0, 1e-3)
        assert 0.0 < plant.x[2] <= pz * (1 + 1e-9) and 0.0 < plant.x[3] <= pz * (1 + 1e-9)
    leak_volume = p.cla * math.sqrt(pz) * seconds               # A->T through the closed land, at most
    compression_volume = (p.v0c + p.ac * p.stroke) * pz / p.beta
    assert abs(plant.x[0] - y0) <= (leak_volume + compression_volume) / p.ac
    assert plant.x[0] < y0, 'the cap drains (A->T) and the rod fills (P->B): it creeps towards retraction'


@pytest.mark.parametrize('mode', MODES)
def test_piston_leak_equalises_closed_chambers(mode):
    """Closed spool, no valve leakage: only the piston leak (4.7j,k) joins the chambers.

    From rest at y0 with P_c > P_r (force-balanced, spring compressed) the oil crosses from
    cap to rod at the rate c_lc (P_c - P_r) while the piston sticks (dP_c/dt = -beta q/V_c,
    dP_r/dt = +beta q/V_r), and the rig settles with P_c = P_r = P and the rod-area thrust
    P (A_c - A_r) balancing the spring within breakaway. Without c_lc nothing moves.
    """
    tight = _no_leak_model()
    model = _with_piston_leakage(tight)
    p = _ref(mode, model)
    y0, pc = 0.1, 3e6
    pr = (pc * p.ac - p.k * y0 - p.f0) / p.ar
    assert pc - pr > 1e6
    x0 = np.array([y0, 0.0, pc, pr, 0.0, 0.0])
    held = _plant(mode, tight)
    held.reset(x0)
    for _ in range(200):
        held.advance(0.0, 1e-3)
    assert held.x[0] == y0 and held.x[2] == pc and held.x[3] == pr, 'no path between the chambers: nothing moves'
    plant = _plant(mode, model)
    plant.reset(x0)
    h = plant.substep
    plant.advance(0.0, h)
    assert plant.x[1] == 0.0 and plant.x[0] == y0, 'still stuck after one substep'
    q = p.clc * (pc - pr)
    vc, vr = p.v0c + p.ac * y0, p.v0r - p.ar * y0
    # the difference P_c - P_r decays at rate lam = beta c_lc (1/V_c + 1/V_r): over the step the leak has flowed
    # q (1 - exp(-lam h)) / lam
    lam = p.beta * p.clc * (1.0 / vc + 1.0 / vr)
    flowed = q * -math.expm1(-lam * h) / lam
    assert plant.x[2] - pc == pytest.approx(-p.beta * flowed / vc, rel=1e-3), 'cap loses the leak'
    assert plant.x[3] - pr == pytest.approx(p.beta * flowed / vr, rel=1e-3), 'rod gains it'
    for _ in range(2000):                                   # 2 s, ~400 time constants of the leak
        plant.advance(0.0, 1e-3)
    y, v, pc1, pr1 = plant.x[:4]
    assert abs(v) < 1e-6, 'at rest'
    assert abs(pc1 - pr1) <= 1e-3 * pc1, 'the leak has equalised the chambers'
    # within breakaway, up to the force the remaining difference can still shift while the leak finishes
    assert abs(net_force(plant.x, p, v=0.0)) <= p.fs + abs(pc1 - pr1) * p.ac, \
        'rod-area thrust P (A_c - A_r) balances the spring'
    assert y < y0, 'the cap force fell as the leak drained it: the piston gave way towards retraction'


@functools.lru_cache(maxsize=None)
def _full_stroke_run(mode: str):
    """2 s at +10 V then 2 s at -10 V from rest at y = 0: states and pump pressures at every tick."""
    plant = _plant(mode)
    xs, pps = [plant.x.copy()], [plant.outputs().pump_pressure]
    for k in range(4000):
        plant.advance(10.0 if k < 2000 else -10.0, 1e-3)
        xs.append(plant.x.copy())
        pps.append(plant.outputs().pump_pressure)
    return np.array(xs), np.array(pps)


@pytest.mark.parametrize('mode', MODES)
def test_full_command_drives_to_stops_and_holds(mode):
    """+10 V drives the piston to the 0.2 m stop and -10 V back to 0; it stays there, pressures finite and >= 0."""
    p = _ref(mode)
    x, pp = _full_stroke_run(mode)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(pp))
    assert np.all(x[:, 2:4] >= p.pmin) and np.all(pp >= 0.0)
    pz = _zero_draw_pressure(p)
    out = x[:2001, 0]
    hit = int(np.argmax(out >= p.stroke))
    assert out[hit] >= p.stroke and hit < 1000, 'reaches the extension stop within 1 s'
    assert out[hit:].min() >= p.stroke - 1e-6, 'no rebound off the stop'
    assert out[hit:].max() <= p.stroke + (p.ac * pz - p.k * p.stroke) / p.kstop * (1 + 1e-6)
    assert abs(x[2000, 1]) < 1e-6 and abs(x[2000, 2] - pp[2000]) < 0.05e6, 'at rest, cap at P_p (less the leak drop)'
    back = x[2000:, 0]
    hit = int(np.argmax(back <= 0.0))
    assert back[hit] <= 0.0 and hit < 1000, 'returns to the retraction stop within 1 s'
    assert back[hit:].max() <= 1e-6
    assert back[hit:].min() >= -p.ar * pz / p.kstop * (1 + 1e-6)
    assert abs(x[-1, 1]) < 1e-6 and abs(x[-1, 3] - pp[-1]) < 0.05e6, 'at rest, rod at P_p (less the leak drop)'


@pytest.mark.parametrize('mode', MODES)
def test_chamber_volumes_stay_positive(mode):
    """Both chamber volumes stay positive (and above the kernel's 2 % guard) over a full stroke out and back."""
    p = _ref(mode)
    x, _ = _full_stroke_run(mode)
    vol_c = p.v0c + p.ac * x[:, 0]
    vol_r = p.v0r - p.ar * x[:, 0]
    assert vol_c.min() > 0.02 * p.v0c and vol_r.min() > 0.02 * p.v0r


# ----------------------------------------------------------------------------- pointwise laws

def _random_states(rng, n: int, p_high: float):
    for _ in range(n):
        yield np.array([rng.uniform(-1e-4, 0.2001), rng.uniform(-0.4, 0.4), rng.uniform(1e3, p_high),
                        rng.uniform(1e3, p_high), rng.uniform(-10.6, 10.6), rng.uniform(-500.0, 500.0)])


@pytest.mark.parametrize('clc', [0.0, PISTON_LEAKAGE])
@pytest.mark.parametrize('mode', MODES)
def test_chamber_mass_balance(mode, clc):
    """dP/dt (V/beta) equals net inflow minus the swept-volume rate in each chamber, (2.4a,b), at random states;
    the piston leak c_lc (P_c - P_r) (4.7j,k) leaves the cap chamber and enters the rod chamber."""
    model = _with_piston_leakage(_rig()[1].plant, clc)
    p = _ref(mode, model)
    params = cp.pack_params(model, _rig()[1].effects, mode)
    rng = np.random.default_rng(11)
    dx = np.empty(6)
    for x in _random_states(rng, 3000, 14e6):
        pp, _, _ = cp.derivatives(x, rng.uniform(-10, 10), params, 0.5 * (x[2] + x[3]), 0.0, dx)
        w = cp._opening(x[4], params)
        assert w == opening(x[4], p)
        qa, qb, qp = cp._valve_flows(w, pp, x[2], x[3], params)
        qa_r, qb_r, qp_r = flows(w, pp, x[2], x[3], p)
        assert (qa, qb, qp) == pytest.approx((qa_r, qb_r, qp_r), rel=1e-12, abs=1e-18)
        q_piston = clc * (x[2] - x[3])
        cap_balance = dx[2] * (p.v0c + p.ac * x[0]) / p.beta - (qa - p.ac * x[1] - q_piston)
        rod_balance = dx[3] * (p.v0r - p.ar * x[0]) / p.beta - (p.ar * x[1] - qb + q_piston)
        assert abs(cap_balance) <= 1e-12 * (abs(qa) + p.ac * abs(x[1]) + abs(q_piston)) + 1e-20
        assert abs(rod_balance) <= 1e-12 * (abs(qb) + p.ar * abs(x[1]) + abs(q_piston)) + 1e-20


def _pump_cases(rng, n: int, region: str, p: RefParams):
    top = p.cutoff_pressure if region == 'below_cutoff' else 20e6
    for _ in range(n):
        w = opening(rng.uniform(-10.6, 10.6), p) if rng.uniform() < 0.8 else 0.0
        yield w, rng.uniform(0.0, top * (0.999 if region == 'below_cutoff' else 1.0)), rng.uniform(0.0, top)


@pytest.mark.parametrize('region', ['below_cutoff', 'above_cutoff'])
@pytest.mark.parametrize('mode', MODES)
def test_pump_pressure_balances_supply_and_draw(mode, region):
    """The kernel's P_p makes pump supply equal valve draw to 1e-9 of Q_p0 (chambers below / up to above P_p0)."""
    p = _ref(mode)
    params = cp.pack_params(_rig()[1].plant, _rig()[1].effects, mode)
    rng = np.random.default_rng(3 if region == 'below_cutoff' else 5)
    failures = []
    for w, pc, pr in _pump_cases(rng, 4000, region, p):
        pp, _ = cp.solve_pump_pressure(w, pc, pr, params, 0.5 * (pc + pr), 0.0)
        assert math.isfinite(pp) and pp >= 0.0
        draw, supply = flows(w, pp, pc, pr, p)[2], pump_supply(pp, p)
        if pp == 0.0:
            ok = draw >= supply        # starved: the valve would take more than the pump gives at 0 Pa
        else:
            ok = abs(draw - supply) <= 1e-9 * p.qp0
        if not ok:
            failures.append((w, pc, pr, pp, draw - supply))
    assert not failures, (f'{len(failures)} of 4000 states off balance, e.g. (w, P_c, P_r, P_p, draw - supply) = '
                          f'{failures[:3]}')


def test_fd_zero_flow_sits_at_relief():
    """FD with no valve flow: all of Q_p0 goes over the relief, P_p = P_rv + Q_p0/G_rv, within the override of P_rv."""
    p = _ref('fd')
    expected = p.prv + p.qp0 / p.grv
    assert 0.0 < expected - p.prv <= 0.01 * p.prv
    leaky = cp.pack_params(_rig()[1].plant, _rig()[1].effects, 'fd')
    tight = cp.pack_params(_no_leak_model(), _rig()[1].effects, 'fd')
    for pc, pr in [(0.0, 0.0), (5e6, 7e6), (12e6, 3e6)]:
        assert cp.solve_pump_pressure(0.0, pc, pr, tight, 1e7, 0.0)[0] == pytest.approx(expected, rel=1e-9)
    # with the rig's leakage the closed valve draws nothing once the rod side is at the pump pressure
    assert cp.solve_pump_pressure(0.0, 5e6, expected, leaky, 1e7, 0.0)[0] == pytest.approx(expected, rel=1e-9)


def test_vd_zero_draw_sits_at_cutoff():
    """VD with no valve draw: P_p = P_p0 = P_ci (2 - coth(Q_p0/Q_c)), the (2.5a) zero-flow pressure."""
    _, act = _rig()
    pump = act.plant.pump
    p0 = pump.cutin_pressure * (2.0 - 1.0 / math.tanh(pump.nominal_flow / pump.characteristic_flow))
    params = cp.pack_params(act.plant, act.effects, 'vd')
    for pc, guess in [(0.0, 1e7), (5e6, 13e6), (12e6, 2e6)]:
        # closed spool, extension topology: the draw is the P->B leak c_lB r(P_p - P_r), zero at P_p = P_r
        assert cp.solve_pump_pressure(0.0, pc, p0, params, guess, 0.0)[0] == pytest.approx(p0, rel=1e-9)


# ----------------------------------------------------------------------------- stick

@pytest.mark.parametrize('fraction', [0.5, -0.5, 0.99, -0.99])
@pytest.mark.parametrize('mode', MODES)
def test_stick_holds_below_breakaway(mode, fraction):
    """A constant net force below breakaway on a piston at rest leaves v exactly 0 and y unchanged."""
    model = _no_leak_model()
    p = _ref(mode, model)
    y0, pr = 0.1, 6e6
    pc = (fraction * p.fs + p.k * y0 + p.f0 + pr * p.ar) / p.ac
    plant = _plant(mode, model)
    plant.reset(np.array([y0, 0.0, pc, pr, 0.0, 0.0]))
    for _ in range(500):
        plant.advance(0.0, 1e-3)
        assert plant.x[1] == 0.0 and plant.x[0] == y0
    assert net_force(plant.x, p) == pytest.approx(fraction * p.fs, rel=1e-9)


@pytest.mark.parametrize('fraction', [1.05, -1.05])
def test_above_breakaway_the_piston_moves(fraction):
    """Just above breakaway the piston leaves rest in the direction of the net force."""
    model = _no_leak_model()
    p = _ref('vd', model)
    y0, pr = 0.1, 6e6
    pc = (fraction * p.fs + p.k * y0 + p.f0 + pr * p.ar) / p.ac
    plant = _plant('vd', model)
    plant.reset(np.array([y0, 0.0, pc, pr, 0.0, 0.0]))
    plant.advance(0.0, 1e-3)
    assert math.copysign(1.0, plant.x[0] - y0) == math.copysign(1.0, fraction) and plant.x[1] != 0.0


# ----------------------------------------------------------------------------- API guards

@pytest.mark.parametrize('voltage', [float('nan'), float('inf'), -float('inf')])
def test_non_finite_coil_voltage_raises(voltage):
    """A NaN (or infinite) coil voltage raises SimulationError."""
    plant = _plant('vd')
    with pytest.raises(SimulationError):
        plant.advance(voltage, 1e-3)


@pytest.mark.parametrize('factor', [0.5, 1.5, 20.5, 19.999, -20.0])
def test_dt_not_whole_substeps_raises(factor):
    """advance() with a dt that is not a whole (non-negative) number of substeps raises ValueError."""
    plant = _plant('vd')
    with pytest.raises(ValueError):
        plant.advance(1.0, factor * plant.substep)


def test_the_benchs_interpreted_kernel_is_plain_python_and_steps_as_the_compiled_one():
    """`./ehas bench`'s baseline loads the kernel's source with its compiled and inlined functions left as
    Python: every decorator of the kernel has its identity twin there, and a tick of it gives the compiled
    tick's state."""
    from ehas_bringup.checks.bench import interpreted_plant_module
    icp = interpreted_plant_module()
    for name in ('derivatives', 'solve_pump_pressure', '_rk4_step', 'advance'):
        assert not hasattr(getattr(icp, name), 'py_func'), name
    rig, act = _rig()
    p = cp.pack_params(act.plant, act.effects, rig.pump_mode)
    x = cp.initial_state(act.plant, rig.pump_mode)
    aux = np.array([x[2] + x[3], 0.0, 0.0])
    xi, auxi = x.copy(), aux.copy()
    h, n = rig.timing.plant_substep, rig.timing.substeps
    for k in range(20):
        u = 3.0 * math.sin(2 * math.pi * 4.0 * k * 1e-3)
        assert cp.advance(x, u, p, h, n, aux)
        assert icp.advance(xi, u, p, h, n, auxi)
    np.testing.assert_allclose(xi, x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(auxi, aux, rtol=1e-12, atol=1e-18)


def test_kernel_parts_times_the_closed_loop_plants_own_tick_states():
    """checks.kernel_parts times the parts of a tick at the states a closed-loop run passes through: advancing the
    kernel from its state k with coil voltage k gives its state k + 1 and warm start bit for bit, and the states
    are the run's true ones (the recorded true position and pressures)."""
    from ehas_bringup.checks.kernel_parts import tick_states
    from ehas_bringup.offline.simulator import simulate
    st = tick_states('osffpi', cycles=0.05)
    x, warm, coil = st['x'], st['warm'], st['coil']
    rig = load_rig('single_cylinder').with_options(controller='osffpi', cycles=0.05)
    run = simulate(rig)
    assert coil.size == len(run['t']) == 50 and st['steps'] == rig.timing.substeps
    np.testing.assert_array_equal(x[:, 0], run['true_y'])
    np.testing.assert_array_equal(x[:, 2], run['true_pc'])
    for k in range(coil.size - 1):
        xs, aux = x[k].copy(), np.array([warm[k, 0], 0.0, warm[k, 1]])
        assert cp.advance(xs, float(coil[k]), st['params'], st['substep'], st['steps'], aux)
        np.testing.assert_array_equal(xs, x[k + 1])
        assert (aux[0], aux[2]) == tuple(warm[k + 1])
