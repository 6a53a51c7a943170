"""Tests of the leg/quadruped control laws: servo OSFF (spec 3.4), filtered PID (spec 3.5), polarity (spec 0.2),
the steady servo law (spec 3.2) and the linearised error dynamics (spec 3.6)."""
import math

import numpy as np
import pytest
from scipy.optimize import root

from ehas_control.laws.controllers import (OSFFPI, OSFFPID, PID, ServoOSFFPI, ServoOSFFPID, make_controller)
from ehas_control.laws.feedback import FilteredPIDFeedback, PIDFeedback
from ehas_control.laws.osff_servo import (ServoFeedforward, ServoValveModel, feedforward_pressures, motive_gains,
                                          piston_leakage_byproduct, thesis_leakage_voltages)
from ehas_control.laws.servo_steady import steady_gain, steady_opening
from ehas_control.stability.servo import servo_error_dynamics
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.params import HydraulicModel
from ehas_plant.rig.description import ControllerSettings, load_rig
from ehas_plant.rig.schema import from_dict

DT = 1e-3
CV = 5.98e-8        # set N c_vA = c_vB (spec 3.3)
CL = 8.82e-9        # set N c_lA = c_lB (spec 3.3)
F_C, ALPHA_V = 22.5, 259.5


def leg_model(pp=7e6, cva=CV, cvb=CV, cla=CL, clb=CL, clc=0.0, fc=F_C, av=ALPHA_V):
    """A 25/12 mm servo actuator as a rig HydraulicModel (set N of spec 3.3); mass, volumes, pump curve unused."""
    return from_dict(HydraulicModel, {
        'bulk_modulus': 1.3e9,
        'cylinder': {'bore': 0.025, 'rod_diameter': 0.012, 'stroke': 0.06, 'mass': 0.4, 'spring_rate': 0.0,
                     'dead_volume_cap': 2e-5, 'dead_volume_rod': 4e-5, 'piston_leakage_coefficient': clc},
        'friction': {'coulomb': fc, 'viscous': av},
        'valve': {'valve_coefficient_a': cva, 'valve_coefficient_b': cvb, 'leakage_coefficient_a': cla,
                  'leakage_coefficient_b': clb},
        'pump': {'nominal_flow': 1e-4, 'cutin_pressure': pp, 'characteristic_flow': 1e-5, 'relief_pressure': pp}})


def leg_settings(type_='osffpid', kp=9.5, ki=3.8, kd=0.14, **kw):
    data = {'type': type_, 'gains': {'kp': kp, 'ki': ki, 'kd': kd}, 'feedforward': 'servo',
            'valve_polarity': 'negative_extends', 'feedback_form': 'filtered'}
    data.update(kw)
    return from_dict(ControllerSettings, data, 'controller')


def servo(model=None, **kw):
    return ServoValveModel.from_hydraulic_model(model or leg_model(**kw))


# ----------------------------------------------------------------------------- independent spec 3.2 law

def sq(x):
    return math.copysign(math.sqrt(abs(x)), x)


def spec_residuals(u, pc, pr, v, force, m):
    """Spec 3.2 written out: four edges, signed roots, chamber continuity with c_lc, force balance."""
    pp = m.supply_pressure
    g_pa = m.valve_coefficient_a * max(u, 0.0) + m.leakage_coefficient_a
    g_at = m.valve_coefficient_a * max(-u, 0.0) + m.leakage_coefficient_a
    g_pb = m.valve_coefficient_b * max(-u, 0.0) + m.leakage_coefficient_b
    g_bt = m.valve_coefficient_b * max(u, 0.0) + m.leakage_coefficient_b
    q_a = g_pa * sq(pp - pc) - g_at * sq(pc)
    q_b = g_bt * sq(pr) - g_pb * sq(pp - pr)
    q_lc = m.piston_leakage * (pc - pr)
    return (q_a - m.cap_area * v - q_lc, q_b - m.rod_area * v - q_lc, pc * m.cap_area - pr * m.rod_area - force)


def scipy_opening(m, v, force):
    """u holding v against force: scipy root of spec 3.2 in (u, P_c, P_r), started at the leak-free point."""
    ke, kr = motive_gains(m)
    (pce, pre), (pcr, prr) = feedforward_pressures(m)
    x0 = (ke * v, pce / 1e6, pre / 1e6) if v >= 0 else (kr * v, pcr / 1e6, prr / 1e6)

    def f(x):
        r = spec_residuals(x[0], x[1] * 1e6, x[2] * 1e6, v, force, m)
        return (r[0] / 1e-5, r[1] / 1e-5, r[2] / 1e3)
    return _solve(f, x0)[0]


def scipy_velocity(m, u, friction_sign):
    """Forward spec 3.2: v at opening u with F = F_c s + alpha_v v, scipy root in (v, P_c, P_r)."""
    def f(x):
        v = x[0]
        r = spec_residuals(u, x[1] * 1e6, x[2] * 1e6, v, m.coulomb * friction_sign + m.viscous * v, m)
        return (r[0] / 1e-5, r[1] / 1e-5, r[2] / 1e3)
    return _solve(f, (u / 4.0, 3.0, 4.0))[0]


def _solve(f, x0):
    """scipy hybr root; accepted on its scaled residual (flows in 1e-5 m^3/s, force in kN)."""
    sol = root(f, x0, method='hybr', options={'xtol': 1e-13})
    assert np.max(np.abs(f(sol.x))) < 1e-10, sol.message
    return sol.x


# ----------------------------------------------------------------------------- motive voltage and pressures

@pytest.mark.parametrize('pp, ext, ret, tol', [(7e6, 3.743, 4.267, 5e-4), (9e6, 3.30, 3.76, 5e-3)])
def test_motive_gains_set_n(pp, ext, ret, tol):
    """|V_f0/y_d'| of (4.7a) with cubed areas (spec 3.4(a), 7 V5): 3.743/4.267 V s/m at 7 MPa, 3.30/3.76 at 9 MPa."""
    ke, kr = motive_gains(servo(pp=pp))
    assert ke == pytest.approx(ext, abs=tol) and kr == pytest.approx(ret, abs=tol)


def test_feedforward_pressures_set_n():
    """Spec 3.4 [D] at 7 MPa: P_cf/P_rf = 2.19/2.85 MPa extending (thrust 1076 N), 3.70/4.81 retracting (1816 N)."""
    m = servo()
    (pce, pre), (pcr, prr) = feedforward_pressures(m)
    assert (pce / 1e6, pre / 1e6, pcr / 1e6, prr / 1e6) == pytest.approx((2.19, 2.85, 3.70, 4.81), abs=5e-3)
    assert pre * m.rod_area == pytest.approx(1076, abs=1.0) and pcr * m.cap_area == pytest.approx(1816, abs=1.0)
    # the 2:1 port option of spec 3.4: 4.52/5.87 MPa extending, 1.91/2.48 retracting
    (pce, pre), (pcr, prr) = feedforward_pressures(servo(cvb=CV / 2))
    assert (pce / 1e6, pre / 1e6, pcr / 1e6, prr / 1e6) == pytest.approx((4.52, 5.87, 1.91, 2.48), abs=5e-3)


@pytest.mark.parametrize('load', [0.0, 150.0, -141.0])
def test_motive_voltage_solves_leak_free_law(load):
    """V_f0 and P_cf, P_rf satisfy the leak-free spec 3.2 (c_l = c_lc = 0) with P_c A_c - P_r A_r = F_eff."""
    m = servo(cla=0.0, clb=0.0)
    ke, kr = motive_gains(m, load)
    for (pc, pr), v, k in zip(feedforward_pressures(m, load), (0.03, -0.03), (ke, kr)):
        r = spec_residuals(k * v, pc, pr, v, load, m)
        assert abs(r[0]) < 1e-12 and abs(r[1]) < 1e-12 and abs(r[2]) < 1e-8


def test_infeasible_load_force_rejected():
    """F_eff >= P_p A_c leaves no extension force: ConfigError naming servo_load_force."""
    m = servo()
    with pytest.raises(ConfigError, match='servo_load_force'):
        motive_gains(m, m.supply_pressure * m.cap_area)
    with pytest.raises(ConfigError, match='servo_load_force'):
        ServoFeedforward(m, leg_settings(servo_load_force=-m.supply_pressure * m.rod_area - 1.0))


# ----------------------------------------------------------------------------- leakage voltage

def test_thesis_leakage_voltage_literal_and_recommended():
    """(5.7b,c) with the literal set N c_l: -0.310/-0.273 V (spec 3.4(b) warning); c_l,ff = 8.82e-11: 1/100 of it."""
    m = servo()
    ext, ret = thesis_leakage_voltages(m, CL, CL)
    assert ext == pytest.approx(-0.310, abs=5e-4) and ret == pytest.approx(-0.273, abs=5e-4)
    assert thesis_leakage_voltages(m, 8.82e-10, 8.82e-10) == pytest.approx((-0.031, -0.027), abs=5e-4)
    ff = ServoFeedforward(m, leg_settings())          # default leak_ff_mode thesis, c_l,ff 8.82e-11
    assert ff.leak_voltages == pytest.approx((ext / 100.0, ret / 100.0), rel=1e-12)
    assert max(abs(x) for x in ff.leak_voltages) < 0.004
    # 2:1 ports (c_lB = c_l,ff c_vB/c_vA by 4.6c): spec 3.4(b) +0.50/+0.53 V with the literal c_l
    assert thesis_leakage_voltages(servo(cvb=CV / 2), CL, CL / 2) == pytest.approx((0.50, 0.53), abs=6e-3)


def test_piston_leakage_byproduct_changes_sign():
    """(4.7j,k) by-product: opposite signs on the two half cycles (spec 3.4(b): non-physical)."""
    ext, ret = piston_leakage_byproduct(servo(), CL, CL)
    assert ext * ret < 0.0


@pytest.mark.parametrize('clc', [0.0, 1.2e-11, 3.3e-11])
@pytest.mark.parametrize('v', [-0.08, -0.02, -1e-3, 0.0, 1e-3, 0.02, 0.08])
def test_consistent_leakage_matches_scipy_solve(clc, v):
    """'consistent' v_l = u_exact(y_d') - u_0(y_d') equals an independent scipy root of the spec 3.2 law."""
    model = leg_model(clc=clc)
    m = servo(model)
    ff = ServoFeedforward(model, leg_settings(leak_ff_mode='consistent'))
    u0, ul, uf, pp, pc, pr = ff.step_raw(v)
    assert uf == 0.0 and pp == m.supply_pressure
    assert u0 + ul == pytest.approx(scipy_opening(m, v, 0.0), abs=1e-9)


def test_consistent_mode_spec_figures():
    """Spec 3.2/3.4 [D]: u = 0 creeps out at ~4.9 mm/s, 141 N tension needs u ~ -0.029 V, retraction bias ~ +0.021 V
    (valve sense, c_lc = 0) rising to ~0.15 V with c_lc = 1.2e-11."""
    m = servo()
    args = (m.supply_pressure, m.cap_area, m.rod_area, CV, CV, CL, CL, 0.0, 1e4)
    assert abs(steady_opening(4.9e-3, 0.0, *args)[0]) < 5e-4
    assert steady_opening(0.0, -141.0, *args)[0] == pytest.approx(-0.029, abs=1e-3)
    for clc, bias, tol in ((0.0, 0.021, 3e-3), (1.2e-11, 0.15, 3e-2)):
        c = make_controller(leg_settings(leak_ff_mode='consistent'), leg_model(clc=clc), DT)
        v_fl = [c.feedforward.step_raw(v)[1] * -1.0 for v in (-0.06, -0.02, -0.005)]   # V = -u (spec 0.2)
        assert np.all(np.abs(np.array(v_fl) - bias) < tol), v_fl


def test_leak_mode_off():
    """leak_ff_mode off: no leakage voltage on either branch."""
    ff = ServoFeedforward(servo(), leg_settings(leak_ff_mode='off'))
    assert ff.step_raw(0.03)[1] == 0.0 and ff.step_raw(-0.03)[1] == 0.0


# ----------------------------------------------------------------------------- friction voltage

def test_friction_voltage_first_order():
    """(4.7l-o) v_f* = |V_f0| (F_c + alpha_v |y_d'|)/(2 P_p A_x): 0.3-0.8 % of V_f0 up to 60 mm/s (spec: ~0.5 %),
    and the first-order change of the exact motive voltage when the friction force is added to F_eff."""
    m = servo()
    ff = ServoFeedforward(m, leg_settings(friction_ff=True))
    off = ServoFeedforward(m, leg_settings(friction_ff=False))
    for v in (0.005, 0.03, 0.06, -0.005, -0.03, -0.06):
        u0, _, uf, *_ = ff.step_raw(v)
        assert off.step_raw(v)[2] == 0.0 and off.step_raw(v)[0] == u0
        area = m.cap_area if v >= 0 else m.rod_area
        assert uf == pytest.approx(u0 * (F_C + ALPHA_V * abs(v)) / (2 * m.supply_pressure * area), rel=1e-12)
        assert 0.003 < uf / u0 < 0.008
        f = F_C + ALPHA_V * abs(v)
        exact = motive_gains(m, f if v >= 0 else -f)[0 if v >= 0 else 1] * v - u0
        x = f / (m.supply_pressure * area)        # first order: the neglected term is 3x/4 of v_f*
        assert uf == pytest.approx(exact, rel=x)


# ----------------------------------------------------------------------------- PID form and sign

def test_filtered_pid_by_hand():
    """Spec 3.5 discrete form: backward-Euler integral clamped at |K_I I| <= 0.05 V, derivative filtered with
    tau = 20 ms (d_k = (tau d_{k-1} + e_k - e_{k-1})/(tau + dt), d_0 = 0); dt = 10 ms, K = (2, 3, 0.5)."""
    fb = FilteredPIDFeedback(2.0, 3.0, 0.5, dt=0.01, filter_time=0.02, integrator_clamp=0.05)
    errors = (0.1, 0.3, 0.5, 0.5, 0.5, -0.2)
    i_max = 0.05 / 3.0
    integral = (0.001, 0.004, 0.009, 0.014, i_max, i_max - 0.002)   # tick 5 (0.019) clamped
    d = [0.0]
    for k in range(1, 6):
        d.append((0.02 * d[-1] + errors[k] - errors[k - 1]) / 0.03)
    assert d[1:3] == pytest.approx([0.2 / 0.03, (0.02 * 0.2 / 0.03 + 0.2) / 0.03], rel=1e-12)
    for e, i, dk in zip(errors, integral, d):
        assert fb.step(e, 0.0) == pytest.approx(2 * e + 3 * i + 0.5 * dk, rel=1e-12)
        assert (fb.integral, fb.derivative) == pytest.approx((i, dk), rel=1e-12)
    fb.reset()
    assert fb.step(0.1, 0.0) == pytest.approx(0.2 + 0.003, rel=1e-13)


def test_filtered_pid_limits_equal_plain():
    """tau = 0 and a clamp that never binds reproduce the plain PIDFeedback bit for bit."""
    rng = np.random.default_rng(3)
    plain = PIDFeedback(27.0, 10.5, 0.22, dt=DT)
    filt = FilteredPIDFeedback(27.0, 10.5, 0.22, dt=DT, filter_time=0.0, integrator_clamp=1e9)
    for e in rng.normal(0.0, 1e-3, 500):
        assert filt.step(e, 0.0) == plain.step(e, 0.0)


def test_leg_pid_sign_filter_and_clamp_through_controller():
    """PID on the leg: V = -PID(e) (spec 0.2, 3.5), filtered derivative and clamp from the settings."""
    st = leg_settings('pid', kp=2.0, ki=3.0, kd=0.5, derivative_filter_time=0.02, integrator_clamp=0.05)
    c = make_controller(st, leg_model(), 0.01)
    ref = FilteredPIDFeedback(2.0, 3.0, 0.5, dt=0.01, filter_time=0.02, integrator_clamp=0.05)
    assert isinstance(c, PID) and isinstance(c.feedback, FilteredPIDFeedback) and c.polarity == -1.0
    for e in (0.1, 0.3, 0.5, 0.5, 0.5, -0.2, 4.0):
        cmd = c.update((e, 0.0, 0.0, 0.0), 0.0)
        pid = ref.step(e, 0.0)
        assert cmd.v_b == -pid and cmd.unsaturated == -pid and cmd.error == e
        assert cmd.voltage == max(-10.0, min(10.0, -pid))
    assert cmd.voltage == -10.0          # e = 4 m saturates towards extension (negative V)


def test_single_cylinder_defaults_unchanged():
    """The single cylinder's settings keep the plain feedback, positive polarity and the Ch. 3 OSFF classes."""
    rig = load_rig('single_cylinder')
    st = rig.controller
    assert (st.feedforward, st.valve_polarity, st.feedback_form) == ('proportional', 'positive_extends', 'plain')
    from dataclasses import replace
    for t, cls in (('osffpi', OSFFPI), ('osffpid', OSFFPID)):
        c = make_controller(replace(st, type=t), rig.controller_model(rig.actuators[0], t), DT)
        assert type(c) is cls and type(c.feedback) is PIDFeedback and c.polarity == 1.0


def test_polarity_flips_every_voltage_of_the_single_cylinder_law():
    """valve_polarity negative_extends on the Ch. 3 OSFFPID: every voltage field negated exactly, rest equal."""
    from dataclasses import replace
    rig = load_rig('single_cylinder')
    model = rig.controller_model(rig.actuators[0], 'osffpid')
    pos = make_controller(replace(rig.controller, type='osffpid'), model, DT)
    neg = make_controller(replace(rig.controller, type='osffpid', valve_polarity='negative_extends'), model, DT)
    for k in range(200):
        t = k * DT
        yd = (0.02 * (1 - math.cos(2 * math.pi * t)), 0.02 * 2 * math.pi * math.sin(2 * math.pi * t), 0.0, 0.0)
        a, b = pos.update(yd, yd[0] - 1e-4), neg.update(yd, yd[0] - 1e-4)
        assert (b.voltage, b.unsaturated, b.v_f0, b.v_fl, b.v_fbeta, b.v_b) == \
            (-a.voltage, -a.unsaturated, -a.v_f0, -a.v_fl, -a.v_fbeta, -a.v_b)
        assert (b.error, b.p_pump_est, b.p_cap_est, b.p_rod_est) == (a.error, a.p_pump_est, a.p_cap_est, a.p_rod_est)


# ----------------------------------------------------------------------------- assembled servo OSFFPID

@pytest.mark.parametrize('v', [0.04, 0.0, -0.04])
def test_servo_osffpid_composes_thesis_sign(v):
    """V = -sgn(y_d')(|V_f0| + v_l* + v_f*) - PID(e) (4.3, 4.4, spec 3.4/3.5): each command field by hand."""
    model = leg_model()
    m = servo(model)
    st = leg_settings(friction_ff=True)
    c = make_controller(st, model, DT)
    assert isinstance(c, ServoOSFFPID) and c.gains == (9.5, 3.8, 0.14)
    ke, kr = motive_gains(m)
    vle, vlr = thesis_leakage_voltages(m, 8.82e-11, 8.82e-11)
    (pce, pre), (pcr, prr) = feedforward_pressures(m)
    s, k, vl, pc, pr, area = (1, ke, vle, pce, pre, m.cap_area) if v >= 0 else (-1, kr, vlr, pcr, prr, m.rod_area)
    vf0 = abs(v) * k
    vf = vf0 * (F_C + ALPHA_V * abs(v)) / (2 * 7e6 * area)
    cmd = c.update((0.01, v, 0.0, 0.0), 0.009)
    e = 0.01 - 0.009
    pid = 9.5 * e + 3.8 * e * DT          # first tick: d_0 = 0
    assert cmd.v_f0 == pytest.approx(-s * vf0, abs=1e-15) and cmd.v_fl == pytest.approx(-s * vl, rel=1e-12)
    assert cmd.v_fbeta == pytest.approx(-s * vf, abs=1e-15) and cmd.v_b == pytest.approx(-pid, rel=1e-12)
    assert cmd.unsaturated == pytest.approx(cmd.v_f0 + cmd.v_fl + cmd.v_fbeta + cmd.v_b, rel=1e-14)
    assert cmd.voltage == cmd.unsaturated and cmd.error == pytest.approx(e)
    assert (cmd.p_pump_est, cmd.p_cap_est, cmd.p_rod_est) == pytest.approx((7e6, pc, pr), rel=1e-12)


def test_make_controller_servo_selection():
    """feedforward servo: osffpi/osffpid -> ServoOSFFPI/ServoOSFFPID, PI types keep K_D = 0, cffpi refused."""
    model = leg_model()
    c = make_controller(leg_settings('osffpi', kd=0.3), model, DT)
    assert type(c) is ServoOSFFPI and c.gains == (9.5, 3.8, 0.0)
    assert type(make_controller(leg_settings('osffpid'), model, DT)) is ServoOSFFPID
    with pytest.raises(ConfigError, match='cffpi'):
        make_controller(leg_settings('cffpi'), model, DT)
    with pytest.raises(ConfigError, match='leak_ff_mode'):
        from_dict(ControllerSettings, {'type': 'osffpid', 'gains': {'kp': 1.0}, 'leak_ff_mode': 'exact'})
    with pytest.raises(ConfigError, match='integrator_clamp'):
        from_dict(ControllerSettings, {'type': 'pid', 'gains': {'kp': 1.0}, 'integrator_clamp': 0.0})


@pytest.mark.parametrize('bad', [float('nan'), float('inf'), -float('inf')])
@pytest.mark.parametrize('where', [0, 1, 2, 3, 4])
@pytest.mark.parametrize('type_, mode', [('osffpid', 'thesis'), ('osffpid', 'consistent'), ('pid', 'thesis')])
def test_nonfinite_input_raises_and_keeps_state(bad, where, type_, mode):
    """A NaN/inf demand or measurement raises SimulationError naming it, leaving the state as it was."""
    model = leg_model(clc=1.2e-11)
    st = leg_settings(type_, leak_ff_mode=mode, friction_ff=True)
    c, ref = make_controller(st, model, DT), make_controller(st, model, DT)
    seq = [(0.03 * (1 - math.cos(2 * math.pi * k * DT)), 0.06 * math.pi * math.sin(2 * math.pi * k * DT), 0.0, 0.0)
           for k in range(100)]
    for yd in seq[:40]:
        c.update(yd, yd[0] - 1e-3)
        ref.update(yd, yd[0] - 1e-3)
    yd, y = list(seq[40]), seq[40][0]
    if where < 4:
        yd[where] = bad
    else:
        y = bad
    with pytest.raises(SimulationError) as exc:
        c.update(tuple(yd), y)
    assert ('y_measured' if where == 4 else f'demand[{where}]') in str(exc.value)
    for yd in seq[40:60]:
        assert c.update(yd, yd[0]) == ref.update(yd, yd[0])


def test_servo_voltage_bounded_over_hard_run():
    """3 m/s demands with a stuck piston: finite voltages within +-V_max in every leak mode."""
    for mode in ('thesis', 'consistent', 'off'):
        c = make_controller(leg_settings(leak_ff_mode=mode, friction_ff=True), leg_model(clc=1.2e-11), DT)
        volts = np.array([c.update((0.03, 3.0 * math.sin(0.05 * k), 0.0, 0.0), 0.06).voltage for k in range(400)])
        assert np.isfinite(volts).all() and np.abs(volts).max() == 10.0


# ----------------------------------------------------------------------------- steady gain and stability

@pytest.mark.parametrize('clc', [0.0, 1.2e-11])
@pytest.mark.parametrize('u', [0.15, 0.02, -0.02, -0.15])
def test_steady_gain_matches_scipy_finite_difference(clc, u):
    """g = dy'/du by implicit differentiation equals a central difference of an independent scipy forward solve."""
    m = servo(clc=clc)
    s = 1.0 if scipy_velocity(m, u, 1.0) >= 0 else -1.0
    v = scipy_velocity(m, u, s)
    h = 1e-5
    g_fd = (scipy_velocity(m, u + h, s) - scipy_velocity(m, u - h, s)) / (2 * h)
    args = (m.supply_pressure, m.cap_area, m.rod_area, CV, CV, CL, CL, clc)
    uu, pc, pr, ok = steady_opening(v, F_C * s + ALPHA_V * v, *args, 1e4)
    assert ok and uu == pytest.approx(u, abs=1e-9)
    assert steady_gain(uu, pc, pr, *args, ALPHA_V) == pytest.approx(g_fd, rel=1e-5)


def cycle_velocity(a=0.035, f=0.5, n=400):
    t = np.arange(n) / n / f
    return a * 2 * math.pi * f * np.sin(2 * math.pi * f * t)


def test_leak_free_gain_is_inverse_motive_gain():
    """Leak- and friction-free, g = F_x/D_x (4.10f,g) = 1/K_x on both branches, and the plant gain agrees."""
    m = servo(cla=0.0, clb=0.0, fc=0.0, av=0.0)
    v = cycle_velocity()[1:]
    ke, kr = motive_gains(m)
    ff = servo_error_dynamics(m, v, 9.5, 3.8, 0.14)
    pl = servo_error_dynamics(m, v, 9.5, 3.8, 0.14, gain_source='plant')
    expect = np.where(v >= 0, 1 / ke, 1 / kr)
    assert np.allclose(ff.gain, expect, rtol=1e-12) and np.allclose(pl.gain, expect, rtol=1e-8)
    # at rest the leak-free plant has no defined operating pressures: g unknown, reported as a failure
    rest = servo_error_dynamics(m, [0.0, 0.01], 9.5, 3.8, 0.14, gain_source='plant')
    assert math.isnan(rest.gain[0]) and not rest.stable and math.isnan(rest.kd_required)


def test_clean_reading_coefficients_and_stability():
    """Clean equivalent (1 + g K_D) e' + g K_P e + g K_I int e = 0: coefficients by hand, stable at the thesis'
    OSFFPID and PID gains, no K_D needed (threshold -1/g < 0)."""
    m = servo()
    v = cycle_velocity()
    for kp, ki, kd in ((9.5, 3.8, 0.14), (27.0, 10.5, 0.22), (9.5, 3.8, 0.0)):
        for src in ('feedforward', 'plant'):
            d = servo_error_dynamics(m, v, kp, ki, kd, gain_source=src)
            assert np.all(d.gain > 0) and d.stable and d.kd_required == 0.0
            assert np.allclose(d.a2, 1 + d.gain * kd, rtol=1e-14)
            assert np.allclose(d.a1, d.gain * kp / (1 + d.gain * kd), rtol=1e-14)
            assert np.allclose(d.a0, d.gain * ki / (1 + d.gain * kd), rtol=1e-14)
            assert np.allclose(d.kd_threshold, -1 / d.gain, rtol=1e-14)
    # viscous friction enters D_x as 0.5 alpha_v |V_f0|: the feedforward gain falls with speed
    d = servo_error_dynamics(leg_model(), v, 9.5, 3.8, 0.14)      # a rig HydraulicModel goes through the adapter
    assert np.array_equal(d.gain, servo_error_dynamics(m, v, 9.5, 3.8, 0.14).gain)
    sm = d.summary()
    assert sm['stable'] and sm['stable_fraction'] == 1.0 and sm['kd_required'] == 0.0
    assert sm['gain_retraction'][1] < sm['gain_extension'][1]
    ext = v > 0
    assert np.all(np.diff(d.gain[ext][np.argsort(v[ext])]) <= 0)


def test_thesis_reading_needs_kd_on_retraction():
    """Printed (4.10f): a2 = -1 + g K_D on retraction, so K_D > 1/g (~4.27 V s/m leak-free, set N); the thesis'
    K_D = 0.14 fails on every retraction sample, K_D above the threshold passes; extension never binds."""
    m = servo(cla=0.0, clb=0.0, fc=0.0, av=0.0)
    v = cycle_velocity()
    d = servo_error_dynamics(m, v, 9.5, 3.8, 0.14, reading='thesis')
    ret = v < 0
    assert d.kd_required == pytest.approx(motive_gains(m)[1], rel=1e-12)
    assert not d.stable and np.all(~d.stable_samples[ret]) and np.all(d.stable_samples[~ret])
    assert np.allclose(d.a2[ret], -1 + d.gain[ret] * 0.14, rtol=1e-14)
    assert servo_error_dynamics(m, v, 9.5, 3.8, 1.001 * d.kd_required, reading='thesis').stable
    assert not servo_error_dynamics(m, v, 9.5, 3.8, 0.999 * d.kd_required, reading='thesis').stable


def test_stability_rejects_bad_input():
    """Unknown reading or gain source, negative gains, non-finite velocities: ConfigError."""
    m = servo()
    for kw in ({'reading': 'printed'}, {'gain_source': 'sensor'}):
        with pytest.raises(ConfigError):
            servo_error_dynamics(m, [0.01], 1.0, 1.0, 0.1, **kw)
    with pytest.raises(ConfigError):
        servo_error_dynamics(m, [0.01], -1.0, 1.0, 0.1)
    with pytest.raises(ConfigError):
        servo_error_dynamics(m, [0.01, float('nan')], 1.0, 1.0, 0.1)


# ----------------------------------------------------------------------------- a loop that starts holding a load

@pytest.mark.parametrize('type_', ['pid', 'osffpid'])
@pytest.mark.parametrize('form', ['plain', 'filtered'])
def test_start_holding_gives_the_voltage_at_rest_and_survives_reset(type_, form):
    """integral_start 'holding': at e = 0 and a demand at rest the first command is the holding voltage,
    with the feedforward's rest part (the servo leakage voltage of 5.7b) left out of the integral; a reset
    comes back to the same start, and the loop then runs as one started at 0 V plus the constant K_I I_0."""
    st = leg_settings(type_, kp=25.0, ki=15.0, kd=0.2, feedback_form=form)
    c = make_controller(st, leg_model(pp=9e6), DT)
    c.start_holding(0.181)
    plain = make_controller(st, leg_model(pp=9e6), DT)
    for _ in range(2):
        cmd = c.update((0.03, 0.0, 0.0, 0.0), 0.03)
        assert cmd.unsaturated == pytest.approx(0.181, abs=1e-15)
        assert cmd.v_b + cmd.v_f0 + cmd.v_fl + cmd.v_fbeta == pytest.approx(0.181, abs=1e-15)
        ref = plain.update((0.03, 0.0, 0.0, 0.0), 0.03)
        assert cmd.v_f0 == ref.v_f0 and cmd.v_fl == ref.v_fl and ref.v_b == 0.0
        for e in (1e-4, 2e-4, -3e-4):
            a, b = c.update((0.03 + e, 0.0, 0.0, 0.0), 0.03), plain.update((0.03 + e, 0.0, 0.0, 0.0), 0.03)
            assert a.unsaturated - b.unsaturated == pytest.approx(0.181 - ref.unsaturated, abs=1e-12)
        c.reset()
        plain.reset()


def test_start_holding_refusals():
    """No integral (K_I = 0), a voltage past V_max or past the integrator clamp, and the Ch. 3 feedforward laws
    (whose rest feedforward is not a holding voltage) are refused by name."""
    with pytest.raises(ConfigError, match='K_I > 0'):
        make_controller(leg_settings('pid', ki=0.0), leg_model(), DT).start_holding(0.1)
    with pytest.raises(ConfigError, match='V_max'):
        make_controller(leg_settings('pid'), leg_model(), DT).start_holding(11.0)
    with pytest.raises(ConfigError, match='integrator clamp'):
        make_controller(leg_settings('pid', integrator_clamp=0.05), leg_model(), DT).start_holding(0.1)
    bench = load_rig('single_cylinder')
    ctl = make_controller(bench.controller.__class__(**{**bench.controller.__dict__, 'type': 'osffpi'}),
                          bench.controller_model(bench.actuators[0], 'osffpi'), DT)
    with pytest.raises(ConfigError, match='servo-valve rigs'):
        ctl.start_holding(0.1)


def test_integral_start_holding_is_refused_on_the_bench():
    """The bench's plant solves no rest holding voltage: 'holding' there is refused naming the key."""
    with pytest.raises(ConfigError, match="controller.integral_start"):
        load_rig('single_cylinder').with_overrides({'controller.integral_start': 'holding'})
