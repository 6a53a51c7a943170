"""Tests of the valve controllers: PI/PID feedback, CFF, OSFF and the assembled controllers."""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import root

from ehas_control.laws.cff import ConventionalFeedforward
from ehas_control.laws.controllers import (CFFPI, OSFFPI, OSFFPID, PI, PID, VoltageCommand, make_controller)
from ehas_control.laws.feedback import PIDFeedback
from ehas_control.laws.osff import OrderSeparatedFeedforward, motive_gain
from ehas_kinematics.plans.demand import SinusoidDemand
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.description import Gains, load_rig

DT = 1e-3


@pytest.fixture(scope='module')
def rig():
    return load_rig('single_cylinder')


@pytest.fixture(scope='module')
def cff_model(rig):
    return rig.controller_model(rig.actuators[0], 'cffpi')


@pytest.fixture(scope='module')
def osff_model(rig):
    return rig.controller_model(rig.actuators[0], 'osffpi')


def settings(rig, type_='osffpi', signs='physical', kp=180.0, ki=100.0, kd=0.0):
    return replace(rig.controller, type=type_, retraction_signs=signs, gains=Gains(kp=kp, ki=ki, kd=kd))


def demands(freq, cycles=1.0, a=0.02):
    d = SinusoidDemand(a, freq)
    return [d.sample(k * DT) for k in range(int(round(cycles / freq / DT)))]


def pump_curve(q, pump):
    """(2.5a), written out independently of ehas_plant.physics.hydraulics."""
    return pump.cutin_pressure * (2.0 + math.cosh((q - pump.nominal_flow) / pump.characteristic_flow)
                                  / math.sinh((q - pump.nominal_flow) / pump.characteristic_flow))


# ----------------------------------------------------------------------------- feedback

def test_pid_discretisation_by_hand():
    """PIDFeedback follows e_k, I_k = I_{k-1} + e_k dt, de_k = (e_k - e_{k-1})/dt (0 first) on a fixed sequence."""
    fb = PIDFeedback(2.0, 3.0, 0.5, dt=0.01)
    # errors 0.1, 0.3, -0.2 (y_d - y)
    assert fb.step(0.15, 0.05) == pytest.approx(2 * 0.1 + 3 * 0.001 + 0.0, rel=1e-13)
    assert fb.step(0.30, 0.0) == pytest.approx(2 * 0.3 + 3 * 0.004 + 0.5 * 20.0, rel=1e-13)
    assert fb.step(0.0, 0.2) == pytest.approx(2 * -0.2 + 3 * 0.002 + 0.5 * -50.0, rel=1e-13)
    assert (fb.error, fb.integral, fb.derivative) == pytest.approx((-0.2, 0.002, -50.0), rel=1e-12)
    fb.reset()
    assert fb.step(0.1, 0.0) == pytest.approx(2 * 0.1 + 3 * 0.001, rel=1e-13)  # integral and de memory cleared


def test_pid_controller_wires_feedback_and_saturates():
    """PID controller: same hand sequence, voltage saturated at V_max while 'unsaturated' keeps the sum."""
    rig = load_rig('single_cylinder')
    c = make_controller(settings(rig, 'pid', kp=2.0, ki=3.0, kd=0.5), rig.actuators[0].models['osff'], 0.01)
    assert isinstance(c, PID)
    c.update((0.15, 0, 0, 0), 0.05)
    cmd = c.update((0.30, 0, 0, 0), 0.0)
    assert cmd.unsaturated == pytest.approx(10.612, rel=1e-12) and cmd.voltage == 10.0
    cmd = c.update((0.0, 0, 0, 0), 0.2)
    assert cmd.unsaturated == pytest.approx(-25.394, rel=1e-12) and cmd.voltage == -10.0
    assert cmd.error == pytest.approx(-0.2) and cmd.v_b == cmd.unsaturated


def test_pi_types_ignore_kd(rig, osff_model):
    """'pi' and 'osffpi' run K_D = 0 even if gains.kd is set; 'osffpid' uses it."""
    for t in ('pi', 'osffpi'):
        c = make_controller(settings(rig, t, kp=2.0, ki=3.0, kd=7.0), osff_model, DT)
        assert c.gains == (2.0, 3.0, 0.0)
        c.update((0.0, 0, 0, 0), 0.0)
        assert c.update((0.001, 0, 0, 0), 0.0).v_b == pytest.approx(2 * 0.001 + 3 * 0.001 * DT, rel=1e-12)
    c = make_controller(settings(rig, 'osffpid', kp=2.0, ki=3.0, kd=7.0), osff_model, DT)
    assert isinstance(c, OSFFPID) and c.gains == (2.0, 3.0, 7.0)
    c.update((0.0, 0, 0, 0), 0.0)
    assert c.update((0.001, 0, 0, 0), 0.0).v_b == pytest.approx(2e-3 + 3e-6 + 7.0 * 1.0, rel=1e-12)


def test_saturation(rig, osff_model):
    """Large errors saturate the voltage at +-V_max exactly; small ones pass unchanged."""
    c = make_controller(settings(rig, 'pi'), osff_model, DT)
    cmd = c.update((0.1, 0, 0, 0), 0.0)
    assert cmd.voltage == osff_model.valve.max_voltage == 10.0 and cmd.unsaturated > 10.0
    c.reset()
    cmd = c.update((0.0, 0, 0, 0), 0.1)
    assert cmd.voltage == -10.0 and cmd.unsaturated < -10.0
    c.reset()
    cmd = c.update((0.001, 0, 0, 0), 0.0)
    assert cmd.voltage == cmd.unsaturated == pytest.approx(180 * 0.001 + 100 * 0.001 * DT)


@pytest.mark.parametrize('gains', [(-1.0, 0.0, 0.0), (1.0, -0.1, 0.0), (1.0, 0.0, -2.0), (float('nan'), 0, 0),
                                   (1.0, float('inf'), 0.0), (1.0, 0.0, float('nan')), ('abc', 0, 0)])
def test_bad_gains_rejected_atomically(rig, osff_model, gains):
    """Negative/non-finite gains raise ConfigError and leave all previous gains in place."""
    fb = PIDFeedback(2.0, 3.0, 4.0, dt=DT)
    with pytest.raises(ConfigError):
        fb.set_gains(*gains)
    assert fb.gains == (2.0, 3.0, 4.0)
    with pytest.raises(ConfigError):
        PIDFeedback(*gains, dt=DT)
    with pytest.raises(ConfigError):
        make_controller(replace(rig.controller, type='pid', gains=Gains(kp=gains[0], ki=gains[1], kd=gains[2])),
                        osff_model, DT)
    c = make_controller(settings(rig, 'osffpid', kp=2.0, ki=3.0, kd=4.0), osff_model, DT)
    with pytest.raises(ConfigError):
        c.set_gains(*gains)
    assert c.gains == (2.0, 3.0, 4.0)


@pytest.mark.parametrize('dt', [0.0, -1e-3, float('nan'), float('inf')])
def test_bad_period_rejected(rig, osff_model, cff_model, dt):
    """A non-positive or non-finite tick period raises ConfigError."""
    with pytest.raises(ConfigError):
        make_controller(settings(rig, 'pi'), osff_model, dt)
    with pytest.raises(ConfigError):
        ConventionalFeedforward(cff_model, settings(rig, 'cffpi'), dt)


def test_make_controller_types(rig, osff_model, cff_model):
    """make_controller builds the class named by settings.type and rejects unknown types and unfit models."""
    expect = {'pi': PI, 'pid': PID, 'cffpi': CFFPI, 'osffpi': OSFFPI, 'osffpid': OSFFPID}
    for t, cls in expect.items():
        m = cff_model if t == 'cffpi' else osff_model
        c = make_controller(settings(rig, t), m, DT)
        assert type(c) is cls and c.type == t and c.dt == DT
    with pytest.raises(ConfigError):
        make_controller(settings(rig, 'lqr'), osff_model, DT)
    with pytest.raises(ConfigError):  # CFF needs the bell leakage law
        make_controller(settings(rig, 'cffpi'), osff_model, DT)
    with pytest.raises(ConfigError):
        make_controller(settings(rig, 'osffpi', signs='literal'), osff_model, DT)


# ----------------------------------------------------------------------------- CFF

def test_cff_initialisation_3_5a(rig, cff_model):
    """Initial state is the no-load (3.5a) split of P_pf0 with zero derivatives, and reset() returns to it."""
    m = cff_model
    ac, ar = m.cylinder.cap_area, m.cylinder.rod_area
    lam = ar / ac
    z = (1 - lam) / (1 + lam)
    ql = 2 * m.valve.bell_leak_amplitude * math.exp(-m.valve.bell_leak_width * z * z) + m.valve.bell_leak_floor
    pp0 = pump_curve(ql, m.pump)
    ff = ConventionalFeedforward(m, settings(rig, 'cffpi'), DT)
    pc0, pr0, dpc0, dpr0 = ff.state
    assert pc0 == pytest.approx(pp0 * ar / (ac + ar), rel=1e-12)
    assert pr0 == pytest.approx(pp0 * ac / (ac + ar), rel=1e-12)
    assert (dpc0, dpr0) == (0.0, 0.0)
    assert pc0 + pr0 == pytest.approx(pp0, rel=1e-14)
    assert pc0 / pr0 == pytest.approx(lam, rel=1e-14)
    assert 12.0e6 < pp0 < m.pump.cutin_pressure
    # first tick: Q_beta = 0 (zero initial derivatives), Q_l from the initial pressures
    yd = SinusoidDemand(0.02, 1.0).sample(0.0)
    out = ff.step(*yd)
    assert out.p_pump == pytest.approx(pump_curve(0.0 + 0.0 + ql, m.pump), rel=1e-12)
    for _ in range(50):
        ff.step(*yd)
    assert ff.state != (pc0, pr0, dpc0, dpr0)
    ff.reset()
    assert ff.state == (pc0, pr0, dpc0, dpr0)
    assert ff.step(*yd) == out


def test_cff_equal_drop_3_3e_and_3_4bc(rig, cff_model):
    """CFF pressures satisfy P_cf + P_rf = P_pf (3.3e) and the force balance of (3.4b,c) at every tick."""
    m = cff_model
    ac, ar = m.cylinder.cap_area, m.cylinder.rod_area
    fr = m.friction
    ff = ConventionalFeedforward(m, settings(rig, 'cffpi'), DT)
    for yd in demands(2.0, cycles=2):
        out = ff.step(*yd)
        assert out.p_cap + out.p_rod == pytest.approx(out.p_pump, rel=1e-13)
        v = yd[1]
        ffr = (fr.coulomb + (fr.static - fr.coulomb) * math.exp(-(v / fr.stribeck_velocity) ** 2)) * np.sign(v) \
            + fr.viscous * v
        fd = m.cylinder.mass * yd[2] + m.cylinder.spring_rate * yd[0] + ffr
        assert out.p_cap * ac - out.p_rod * ar == pytest.approx(fd, abs=1e-6)
        assert 0 < out.p_cap < out.p_pump and 0 < out.p_rod < out.p_pump


def cff_reference(model, st, dt, seq):
    """Independent transcription of spec 2.2 steps 0-6 (no guards), plain Python."""
    cyl, fr, va, pu = model.cylinder, model.friction, model.valve, model.pump
    ac, ar, lam = cyl.cap_area, cyl.rod_area, cyl.rod_area / cyl.cap_area
    beta, m, k, cva = model.bulk_modulus, cyl.mass, cyl.spring_rate, va.valve_coefficient_a
    fc, fs, vs, sig = fr.coulomb, fr.static, fr.stribeck_velocity, fr.viscous

    def bell(pc, pr):
        r = pc / pr
        return 2 * va.bell_leak_amplitude * math.exp(-va.bell_leak_width * ((1 - r) / (1 + r)) ** 2) + va.bell_leak_floor

    pp0 = pump_curve(bell(lam, 1.0), pu)
    pc, pr, dpc, dpr = pp0 * ar / (ac + ar), pp0 * ac / (ac + ar), 0.0, 0.0
    out = []
    for yd, yd1, yd2, yd3 in seq:
        ext = yd1 >= 0
        vc, vr = cyl.dead_volume_cap + ac * yd, cyl.dead_volume_rod - ar * yd
        q_am = ac * max(yd1, 0.0) - ar * min(yd1, 0.0)
        q_beta = (dpc * vc if ext else dpr * vr) / beta
        ql = bell(pc, pr)
        pp = max(pump_curve(q_am + q_beta + ql, pu), st.min_pump_pressure)
        sgn = float(np.sign(yd1))
        fd = m * yd2 + k * yd + (fc + (fs - fc) * math.exp(-(yd1 / vs) ** 2)) * sgn + sig * yd1
        pcn, prn = (fd + pp * ar) / (ac + ar), (pp * ac - fd) / (ac + ar)
        dpc, dpr = (pcn - pc) / dt, (prn - pr) / dt
        pc, pr = pcn, prn
        qla = math.sqrt(pc) * ql / (math.sqrt(pc) + math.sqrt(pr))
        qlb = math.sqrt(pr) * ql / (math.sqrt(pc) + math.sqrt(pr))
        dff = -2 * yd1 * yd2 * (fs - fc) / vs ** 2 * math.exp(-(yd1 / vs) ** 2) * sgn + sig * yd2
        s_l = 1.0 if (ext or st.retraction_signs == 'thesis') else -1.0
        n = (m * yd3 + dff + k * yd1 + beta * yd1 * (ac ** 2 / vc + ar ** 2 / vr)
             + s_l * beta * (ac * qla / vc + ar * qlb / vr))
        dv = beta * ac * cva * (1 / vc + lam ** 2 / vr) * math.sqrt(pp - pc if ext else pc)
        out.append((n / dv, pp, pc, pr))
    return out


@pytest.mark.parametrize('signs', ['physical', 'thesis'])
@pytest.mark.parametrize('freq', [0.5, 2.0])
def test_cff_matches_reference_transcription(rig, cff_model, signs, freq):
    """The compiled CFF tick sequence equals an independent plain-Python transcription of spec 2.2."""
    st = settings(rig, 'cffpi', signs)
    seq = demands(freq, cycles=1.5)
    ref = cff_reference(cff_model, st, DT, seq)
    ff = ConventionalFeedforward(cff_model, st, DT)
    for yd, r in zip(seq, ref):
        out = ff.step(*yd)
        assert tuple(out) == pytest.approx(r, rel=1e-9, abs=1e-12)


def test_cff_voltage_close_to_quasi_static(rig, cff_model):
    """At peak velocity V_f is near the quasi-static A_c y_d'/(c_vA sqrt(P_pf - P_cf)) (compressibility/leak small)."""
    ff = ConventionalFeedforward(cff_model, settings(rig, 'cffpi'), DT)
    seq = demands(1.0)
    for k, yd in enumerate(seq):
        out = ff.step(*yd)
        if k == 250:  # t = T/4, peak extension velocity
            qs = cff_model.cylinder.cap_area * yd[1] / (cff_model.valve.valve_coefficient_a
                                                        * math.sqrt(out.p_pump - out.p_cap))
            assert out.v_f == pytest.approx(qs, rel=0.05)
            assert 1.0 < out.v_f < 3.0


def test_cff_retraction_sign_conventions(rig, cff_model):
    """Extension V_f is identical in both conventions; in retraction 'physical' (s_l = -1) is below 'thesis' (s_l = +1)."""
    phys = ConventionalFeedforward(cff_model, settings(rig, 'cffpi', 'physical'), DT)
    thes = ConventionalFeedforward(cff_model, settings(rig, 'cffpi', 'thesis'), DT)
    n_ret = 0
    for yd in demands(1.0):
        a, b = phys.step(*yd), thes.step(*yd)
        if yd[1] >= 0:
            assert a == b
        else:
            n_ret += 1
            assert a.v_f < b.v_f
            assert a.v_f < 0 and (b.v_f - a.v_f) < 0.2  # the leakage term is a small correction
            assert a.p_pump == b.p_pump and a.p_cap == b.p_cap
    assert n_ret > 400


# ----------------------------------------------------------------------------- OSFF

def quasi_static_pressures(model, pp, f, ext):
    """(2.5d-g) with D3 = A_c (1 + lambda/Omega^2)."""
    ac, lam, om = model.cylinder.cap_area, model.cylinder.area_ratio, model.mismatch_factor
    d3 = ac * (1 + lam / om ** 2)
    if ext:
        return (lam * ac * pp / om ** 2 + f) / d3, (ac * pp / om ** 2 - f / om ** 2) / d3
    return (lam * ac * pp + f) / d3, (ac * pp - f / om ** 2) / d3


def load_force(model, yd):
    fr = model.friction
    return (model.cylinder.mass * yd[2] + model.cylinder.spring_rate * yd[0]
            + fr.coulomb * np.sign(yd[1]) + fr.viscous * yd[1])


@pytest.mark.parametrize('freq', [0.1, 1.0, 3.0])
def test_osff_pressures_match_quasi_static(rig, osff_model, freq):
    """OSFF chamber pressures (3.9c-f) equal the quasi-static (2.5d-g) and the (Ac yd'/(cvA Vf0))^2 form."""
    ff = OrderSeparatedFeedforward(osff_model, settings(rig))
    va, ac, lam = osff_model.valve, osff_model.cylinder.cap_area, osff_model.cylinder.area_ratio
    for yd in demands(freq):
        out = ff.step(*yd)
        ext = yd[1] >= 0
        pc, pr = quasi_static_pressures(osff_model, out.p_pump, load_force(osff_model, yd), ext)
        assert (out.p_cap, out.p_rod) == pytest.approx((pc, pr), rel=1e-12)
        if abs(yd[1]) > 1e-4:
            qa = (ac * yd[1] / (va.valve_coefficient_a * out.v_f0)) ** 2
            qb = (lam * ac * yd[1] / (va.valve_coefficient_b * out.v_f0)) ** 2
            if ext:
                assert (out.p_cap, out.p_rod) == pytest.approx((out.p_pump - qa, qb), rel=1e-9)
            else:
                assert (out.p_cap, out.p_rod) == pytest.approx((qa, out.p_pump - qb), rel=1e-9)


def test_osff_pump_pressure_uses_motive_flow_only(rig, osff_model):
    """P_pf follows (3.7e,f): the pump curve at A_c y_d' (extension) or A_r |y_d'| (retraction)."""
    ff = OrderSeparatedFeedforward(osff_model, settings(rig))
    cyl = osff_model.cylinder
    for yd in demands(2.0):
        q = cyl.cap_area * yd[1] if yd[1] >= 0 else cyl.rod_area * -yd[1]
        assert ff.step(*yd).p_pump == pytest.approx(pump_curve(q, osff_model.pump), rel=1e-12)


def test_motive_gain_closed_form(osff_model):
    """motive_gain equals A_c^3 (1/c_vA^2 + lambda^3/c_vB^2) with the Table 3.1 numbers."""
    ac = math.pi * 0.040 ** 2 / 4
    lam = (0.040 ** 2 - 0.020 ** 2) / 0.040 ** 2
    k_expected = ac ** 3 * (1 / 3.46e-8 ** 2 + lam ** 3 / 1.73e-8 ** 2)
    assert lam == pytest.approx(0.75, rel=1e-15)
    assert motive_gain(osff_model) == pytest.approx(k_expected, rel=1e-13)
    assert motive_gain(osff_model) == pytest.approx(4.455e6, rel=0.01)  # magnitude check [N s^2 V^2/m^2]


@pytest.mark.parametrize('t_frac', [0.05, 0.25, 0.4, 0.6, 0.75, 0.95])
def test_motive_voltage_solves_quasi_static_flow_equations(rig, osff_model, t_frac):
    """V_f0 = y_d' sqrt(K/D_m) equals the V of a numerical solve of the metered flows and the force balance."""
    ff = OrderSeparatedFeedforward(osff_model, settings(rig))
    yd = SinusoidDemand(0.02, 1.0).sample(t_frac)
    out = ff.step(*yd)
    pp, fd = out.p_pump, load_force(osff_model, yd)
    ac, ar = osff_model.cylinder.cap_area, osff_model.cylinder.rod_area
    cva, cvb = osff_model.valve.valve_coefficient_a, osff_model.valve.valve_coefficient_b
    v1 = yd[1]
    ext = v1 >= 0
    # closed form of the spec, written out here
    dm = ac * pp - fd if ext else (ar / ac) * ac * pp + fd
    assert out.v_f0 == pytest.approx(v1 * math.sqrt(motive_gain(osff_model) / dm), rel=1e-13)

    def residual(x):
        v, pc, pr = x[0], x[1] * 1e6, x[2] * 1e6
        if ext:
            qa = cva * v * math.sqrt(abs(pp - pc)) - ac * v1
            qb = cvb * v * math.sqrt(abs(pr)) - ar * v1
        else:
            qa = cva * v * math.sqrt(abs(pc)) - ac * v1
            qb = cvb * v * math.sqrt(abs(pp - pr)) - ar * v1
        return [qa / (ac * abs(v1)), qb / (ar * abs(v1)), (pc * ac - pr * ar - fd) / 1e3]

    guess = [math.copysign(1.0, v1), 5.0, 5.0]
    sol = root(residual, guess, method='hybr', options={'xtol': 1e-14})
    assert max(abs(r) for r in residual(sol.x)) < 1e-12
    assert sol.x[0] == pytest.approx(out.v_f0, rel=1e-9)
    assert sol.x[1] * 1e6 == pytest.approx(out.p_cap, rel=1e-9)
    assert sol.x[2] * 1e6 == pytest.approx(out.p_rod, rel=1e-9)


def test_osff_correction_magnitudes_at_1hz(rig, osff_model):
    """At 1 Hz v_fl is about 0.1 V and v_fbeta a few mV (spec 2.3 notes)."""
    ff = OrderSeparatedFeedforward(osff_model, settings(rig))
    outs = [ff.step(*yd) for yd in demands(1.0)]
    vfl = np.array([o.v_fl for o in outs])
    vfb = np.array([o.v_fbeta for o in outs])
    vf0 = np.array([o.v_f0 for o in outs])
    assert 0.07 < np.abs(vfl).min() and np.abs(vfl).max() < 0.15
    assert 1e-3 < np.abs(vfb).max() < 1e-2
    assert 1.5 < np.abs(vf0).max() < 3.5


@pytest.mark.parametrize('t_frac', [0.1, 0.3, 0.45, 0.6, 0.8])
def test_osff_compressibility_voltage_matches_load_force_rate(rig, osff_model, t_frac):
    """v_fbeta times its port-weighted gain equals A_c dP_cf/dt - A_r dP_rf/dt (= dF/dt) by finite differences."""
    ff = OrderSeparatedFeedforward(osff_model, settings(rig, signs='physical'))
    d = SinusoidDemand(0.02, 1.0)
    h = 1e-6
    lo, mid, hi = ff.step(*d.sample(t_frac - h)), ff.step(*d.sample(t_frac)), ff.step(*d.sample(t_frac + h))
    cyl, va = osff_model.cylinder, osff_model.valve
    ac, ar = cyl.cap_area, cyl.rod_area
    yd = d.sample(t_frac)
    vc, vr = cyl.dead_volume_cap + ac * yd[0], cyl.dead_volume_rod - ar * yd[0]
    pp, pc, pr = mid.p_pump, mid.p_cap, mid.p_rod
    if yd[1] >= 0:
        gain = va.valve_coefficient_a * ac * math.sqrt(pp - pc) / vc + va.valve_coefficient_b * ar * math.sqrt(pr) / vr
    else:
        gain = va.valve_coefficient_a * ac * math.sqrt(pc) / vc + va.valve_coefficient_b * ar * math.sqrt(pp - pr) / vr
    rate = (ac * (hi.p_cap - lo.p_cap) - ar * (hi.p_rod - lo.p_rod)) / (2 * h)
    assert mid.v_fbeta * osff_model.bulk_modulus * gain == pytest.approx(rate, rel=1e-5)


@pytest.mark.parametrize('t_frac', [0.1, 0.3, 0.6, 0.8])
def test_osff_leakage_voltage_averages_port_voltages(rig, osff_model, t_frac):
    """Physical v_fl is the mean of the voltages whose metered flow carries each port's orifice leak (2.3c,d)."""
    ff = OrderSeparatedFeedforward(osff_model, settings(rig, signs='physical'))
    yd = SinusoidDemand(0.02, 1.0).sample(t_frac)
    o = ff.step(*yd)
    va = osff_model.valve
    pp, pc, pr = o.p_pump, o.p_cap, o.p_rod
    if yd[1] >= 0:  # A->T leak out of the cap, P->B leak into the rod chamber: more opening
        dv_a = va.leakage_coefficient_a * math.sqrt(pc) / (va.valve_coefficient_a * math.sqrt(pp - pc))
        dv_b = va.leakage_coefficient_b * math.sqrt(pp - pr) / (va.valve_coefficient_b * math.sqrt(pr))
    else:  # P->A leak into the cap, B->T leak out of the rod chamber: more negative V
        dv_a = -va.leakage_coefficient_a * math.sqrt(pp - pc) / (va.valve_coefficient_a * math.sqrt(pc))
        dv_b = -va.leakage_coefficient_b * math.sqrt(pr) / (va.valve_coefficient_b * math.sqrt(pp - pr))
    assert o.v_fl == pytest.approx(0.5 * (dv_a + dv_b), rel=1e-12)
    assert abs(dv_a - dv_b) > 0.01  # the two ports disagree (Omega != 1), so the average matters


def test_osff_retraction_sign_conventions(rig, osff_model):
    """Retraction: physical gives v_fl < 0 and v_fbeta with sgn(k yd') < 0; thesis flips both; extension agrees."""
    phys = OrderSeparatedFeedforward(osff_model, settings(rig, signs='physical'))
    thes = OrderSeparatedFeedforward(osff_model, settings(rig, signs='thesis'))
    d = SinusoidDemand(0.02, 1.0)
    ext, ret = d.sample(0.25), d.sample(0.75)
    a, b = phys.step(*ext), thes.step(*ext)
    assert a == b and a.v_fl > 0 and a.v_fbeta > 0 and a.v_f0 > 0
    a, b = phys.step(*ret), thes.step(*ret)
    assert a.v_f0 == b.v_f0 < 0
    assert a.v_fl < 0 < b.v_fl and a.v_fl == -b.v_fl
    assert a.v_fbeta < 0 < b.v_fbeta and a.v_fbeta == -b.v_fbeta


@pytest.mark.parametrize('freq', [5.0, 9.0])
def test_osff_guards_keep_estimates_finite(rig, osff_model, freq):
    """Above ~4.5 Hz the pump curve fails; the guards keep P_pf >= floor and chamber pressures inside the band."""
    st = settings(rig)
    ff = OrderSeparatedFeedforward(osff_model, st)
    outs = [ff.step(*yd) for yd in demands(freq)]
    arr = np.array(outs)
    assert np.isfinite(arr).all()
    pp = arr[:, 3]
    assert (pp >= st.min_pump_pressure).all()
    assert (pp == st.min_pump_pressure).any()  # the floor was needed
    assert (arr[:, 4] >= st.pressure_margin).all() and (arr[:, 4] <= pp - st.pressure_margin).all()
    assert (arr[:, 5] >= st.pressure_margin).all() and (arr[:, 5] <= pp - st.pressure_margin).all()


# ----------------------------------------------------------------------------- assembled controllers

def test_osffpi_composes_parts(rig, osff_model):
    """OSFFPI voltage is sat(V_f0 + v_fl + v_fbeta + v_b) with the OSFF's own outputs (3.1d, 3.6a)."""
    c = make_controller(settings(rig, 'osffpi'), osff_model, DT)
    ff = OrderSeparatedFeedforward(osff_model, settings(rig))
    fb = PIDFeedback(180.0, 100.0, dt=DT)
    for k, yd in enumerate(demands(2.0)):
        y = yd[0] - 0.002 * math.sin(0.01 * k)
        cmd = c.update(yd, y)
        o = ff.step(*yd)
        vb = fb.step(yd[0], y)
        assert (cmd.v_f0, cmd.v_fl, cmd.v_fbeta, cmd.p_pump_est, cmd.p_cap_est, cmd.p_rod_est) == \
            (o.v_f0, o.v_fl, o.v_fbeta, o.p_pump, o.p_cap, o.p_rod)
        assert cmd.v_b == vb and cmd.error == yd[0] - y
        assert cmd.unsaturated == o.v_f0 + o.v_fl + o.v_fbeta + vb
        assert cmd.voltage == max(-10.0, min(10.0, cmd.unsaturated))


def test_cffpi_puts_whole_vf_in_vf0(rig, cff_model):
    """CFFPI reports V_f in v_f0, zeros in v_fl/v_fbeta, and V = sat(V_f + v_b) (3.1b)."""
    c = make_controller(settings(rig, 'cffpi'), cff_model, DT)
    ff = ConventionalFeedforward(cff_model, settings(rig, 'cffpi'), DT)
    for yd in demands(1.0):
        cmd = c.update(yd, yd[0] + 1e-4)
        o = ff.step(*yd)
        assert (cmd.v_f0, cmd.v_fl, cmd.v_fbeta) == (o.v_f, 0.0, 0.0)
        assert (cmd.p_pump_est, cmd.p_cap_est, cmd.p_rod_est) == (o.p_pump, o.p_cap, o.p_rod)
        assert cmd.unsaturated == o.v_f + cmd.v_b


def test_pi_reports_zero_feedforward(rig, osff_model):
    """PI's command has zero feedforward parts and pressure estimates, and is a VoltageCommand."""
    c = make_controller(settings(rig, 'pi'), osff_model, DT)
    cmd = c.update(SinusoidDemand(0.02, 1.0).sample(0.3), 0.01)
    assert isinstance(cmd, VoltageCommand)
    assert (cmd.v_f0, cmd.v_fl, cmd.v_fbeta, cmd.p_pump_est, cmd.p_cap_est, cmd.p_rod_est) == (0.0,) * 6
    assert cmd.voltage == cmd.v_b != 0.0


@pytest.mark.parametrize('bad', [float('nan'), float('inf'), -float('inf')])
@pytest.mark.parametrize('where', [0, 1, 2, 3, 4])
@pytest.mark.parametrize('type_', ['pi', 'cffpi', 'osffpi'])
def test_nonfinite_input_raises_and_keeps_state(rig, cff_model, osff_model, bad, where, type_):
    """A NaN/inf demand or measurement raises SimulationError naming it, without changing controller state."""
    model = cff_model if type_ == 'cffpi' else osff_model
    c = make_controller(settings(rig, type_), model, DT)
    ref = make_controller(settings(rig, type_), model, DT)
    seq = demands(1.0, cycles=0.1)
    for yd in seq[:40]:
        c.update(yd, yd[0] - 1e-3)
        ref.update(yd, yd[0] - 1e-3)
    yd = list(seq[40])
    y = yd[0]
    if where < 4:
        yd[where] = bad
    else:
        y = bad
    with pytest.raises(SimulationError) as exc:
        c.update(tuple(yd), y)
    name = 'y_measured' if where == 4 else f'demand[{where}]'
    assert name in str(exc.value)
    for yd in seq[40:60]:
        assert c.update(yd, yd[0]) == ref.update(yd, yd[0])


def test_voltage_bounded_and_finite_over_hard_run(rig, cff_model, osff_model):
    """Over a 9 Hz run with a piston stuck below the demand every controller emits finite voltages within +-V_max."""
    for t in ('pi', 'pid', 'cffpi', 'osffpi', 'osffpid'):
        c = make_controller(settings(rig, t, kd=1.0), cff_model if t == 'cffpi' else osff_model, DT)
        volts = np.array([c.update(yd, -0.06).voltage for yd in demands(9.0, cycles=3)])
        assert np.isfinite(volts).all() and np.abs(volts).max() <= 10.0
        assert np.abs(volts).max() == 10.0
