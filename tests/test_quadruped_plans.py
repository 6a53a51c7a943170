"""Tests of the quadruped's plans and plan checks: ehas_kinematics.plans.gait and body_plans (spec 4.2-4.5; thesis 2.11,
5.1-5.8)."""
import dataclasses
import math

import numpy as np
import pytest

from ehas_kinematics.plans import gait as G
from ehas_kinematics import quadruped as Q
from ehas_kinematics.plans.body import (TASK_CHANNELS, PlanRefused, QuadrupedPlanSettings, quadruped_plan,
                                        support_margin)
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import from_dict, to_dict

MM = 1e-3
GEO = Q.QuadrupedGeometry()
S0, W = GEO.anchor_spacing_x, 0.5 * (GEO.anchor_spacing_y + GEO.foot_offset)
DT = 1e-3


def _plan(kind='walk_representative', geo=GEO, start=None, **kw):
    return quadruped_plan(QuadrupedPlanSettings(type=kind, **kw), geo, start)


REP = _plan()
WALK = _plan('static_walk')


# ---------------------------------------------------------------- primitives (2.11, spec 4.3)


@pytest.mark.parametrize('a_f, peak', [(0.0, 1.0), (0.1, 1.0 + (math.pi - 2) * 0.1), (0.25, 1.285), (0.5, math.pi / 2)])
def test_sine_line_sine_profile(a_f, peak):
    """x(0) = 0, x(T) = s_f, continuous position and velocity, peak speed {1 + (pi - 2) a_f} s_f / T (2.11a-e)."""
    T, s = 5.0, 0.16
    t = np.linspace(0, T, 50001)
    x, v, a, j = G.sine_line_sine(G.NUMPY, t, T, s, a_f)
    assert x[0] == 0.0 and x[-1] == pytest.approx(s, abs=1e-15)
    assert np.max(np.abs(np.diff(x))) < 2 * peak * s / T * (t[1] - t[0])
    assert np.max(np.abs(np.diff(v))) < 1e-3 * s / T
    assert v.max() == pytest.approx(peak * s / T, rel=1e-3 if a_f == 0.25 else 1e-9)
    assert np.all(v >= -1e-15) and np.all(np.diff(x) >= -1e-15)
    if a_f == 0.5:
        assert np.allclose(x, 0.5 * s * (1 - np.cos(math.pi * t / T)), atol=1e-15)         # purely sinusoidal
    for k in (0, 17000, 50000):
        assert G.sine_line_sine(G.MATH, float(t[k]), T, s, a_f) == pytest.approx(
            (x[k], v[k], a[k], j[k]), rel=1e-12, abs=1e-15)


def test_blend_times_of_spec_4_5():
    """a_f = 0.25, T = 5 s: T_s = 3.055 s, T_c = 1.945 s, peak foot x speed 41.1 mm/s (spec 4.5)."""
    t_s, t_c = G.blend_times(5.0, 0.25)
    assert (t_s, t_c) == (pytest.approx(3.055, abs=5e-4), pytest.approx(1.945, abs=5e-4))
    assert G.sine_line_sine(G.MATH, 2.5, 5.0, 0.16, 0.25)[1] / MM == pytest.approx(41.1, abs=0.05)
    with pytest.raises(ConfigError, match='a_f'):
        G.blend_times(5.0, 0.6)


@pytest.mark.parametrize('fn, args', [(G.sine_line_sine, (5.0, 0.16, 0.25)), (G.sine_line_sine, (5.0, 0.16, 0.5)),
                                      (G.lift_sine, (5.0, 0.07)), (G.heave, (10.0, 0.04))])
def test_primitive_derivatives_equal_finite_differences(fn, args):
    """Each primitive's velocity, acceleration and jerk equal central differences of the order below, away from
    the junctions of the pieces."""
    h = 1e-5
    t_s = G.blend_times(5.0, args[2])[0] if fn is G.sine_line_sine else None
    for tau in np.linspace(0.01, 4.99, 37):
        if t_s is not None and min(abs(tau - t_s / 2), abs(tau - (5.0 - t_s / 2))) < 2 * h:
            continue
        lo, mid, hi = (fn(G.MATH, tau + d, *args) for d in (-h, 0.0, h))
        for n in range(3):
            assert (hi[n] - lo[n]) / (2 * h) == pytest.approx(mid[n + 1], abs=1e-6 * (1 + abs(mid[n + 1]))), (tau, n)


def test_lift_profiles():
    """Sinusoidal lift peaks s_z at T/2 and lands at zero speed (2.11h); the triangle peaks s_z at T/2 (2.11f,g)."""
    assert G.lift_sine(G.MATH, 2.5, 5.0, 0.07) == pytest.approx((0.07, 0.0, -0.07 * 0.5 * (2 * math.pi / 5) ** 2, 0.0),
                                                               abs=1e-15)
    assert G.lift_sine(G.MATH, 5.0, 5.0, 0.07)[:2] == pytest.approx((0.0, 0.0), abs=1e-15)
    assert G.lift_triangle(G.MATH, 2.5, 5.0, 0.07)[0] == pytest.approx(0.07, abs=1e-15)
    assert G.lift_triangle(G.MATH, 4.0, 5.0, 0.07)[:2] == pytest.approx((0.028, -0.028), abs=1e-15)


# ---------------------------------------------------------------- heave (spec 4.2)


@pytest.mark.parametrize('freq', [0.1, 0.2])
def test_heave_plan(freq):
    """After the settling hold the body goes down l_com = 40 mm at T/2 and back, feet on the rectangle, all four
    grounded; 3 periods [A]; every leg does a 40 mm vertical reciprocation in its frame."""
    p = _plan('heave', frequency=freq)
    T, ts = 1 / freq, p.settings.settle_time
    assert p.duration == pytest.approx(ts + 3 * T) and [ph.name for ph in p.phases] == ['settle', 'heave']
    assert all(ph.stance == (True,) * 4 and ph.controller == 'selected' for ph in p.phases)
    assert p.mode_switch_times == ()
    body, feet = p.demand(ts + T / 2)
    assert body[0] == pytest.approx((0.0, 0.0, GEO.anchor_height - 0.040), abs=1e-15)
    assert p.demand(ts + T)[0][0][2] == pytest.approx(GEO.anchor_height, abs=1e-15)
    assert p.demand(ts + T / 4)[0][1][2] < 0                       # going down first
    assert feet == tuple((f, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3) for f in GEO.rest_feet())
    c = p.check(DT)
    lg = Q.ik_array(GEO, *p.demand_array(c.t)).legs
    for j in range(4):
        z = lg[j].plane[1][0]
        assert z.max() - z.min() == pytest.approx(0.040, rel=2e-3)   # in-plane (exact roll): 40 mm x 1.00003
    assert c.support.minimum > 0.3 and np.all(~np.isnan(c.support.margin))
    assert np.min(c.stroke_margin) > 0.015


# ---------------------------------------------------------------- the representative experiment (spec 4.5)


def test_representative_timeline_and_phase_labels():
    """26 s: initialization 0-10 s (suspended, ramp, PID), hold 10-15 s, body 15-20 s, dwell 20-21 s, foot 4 swing
    21-26 s; controllers switch at 15 s; leg 4 out of stance only in its swing."""
    names = [(ph.name, ph.t0, ph.t1) for ph in REP.phases]
    assert names == [('initialization', 0, 10), ('hold', 10, 15), ('body', 15, 20), ('dwell', 20, 21),
                     ('swing_4', 21, 26)]
    assert REP.duration == 26.0 and REP.mode_switch_times == (15.0,)
    assert [ph.controller for ph in REP.phases] == ['pid', 'pid', 'selected', 'selected', 'selected']
    assert REP.phase_at(3.0).suspended and REP.phase_at(3.0).ramp and not REP.phase_at(12.0).ramp
    assert REP.phase_at(23.0).stance == (True, True, True, False) and REP.phase_at(23.0).swing_leg == 4
    st = REP.stance_array([5.0, 17.0, 20.5, 22.0])
    assert st.tolist() == [[False] * 4, [True] * 4, [True] * 4, [True, True, True, False]]


def test_representative_demands_of_spec_4_5():
    """X_C 0 -> 80 mm (5.2a); foot 4 from -S0/2 to -S0/2 + 160 mm, lift 70 mm at 23.5 s (5.3b-f); final trapezium
    (5.4a-e); the average speeds 16 / 32 / 14 mm/s."""
    def pose(t):
        b, f = REP.demand(t)
        return b[0], [x[0] for x in f]
    b, f = pose(15.0)
    assert b == (0.0, 0.0, GEO.anchor_height)
    assert f == [(S0 / 2, W, 0.0), (-S0 / 2 + 0.08, -W, 0.0), (S0 / 2 + 0.08, -W, 0.0), (-S0 / 2, W, 0.0)]
    assert pose(20.0)[0][0] == pytest.approx(0.080, abs=1e-15) and pose(17.5)[0][0] == pytest.approx(0.040, abs=1e-15)
    assert pose(23.5)[1][3][2] == pytest.approx(0.070, abs=1e-15)
    b, f = pose(26.0)
    assert b[0] == pytest.approx(0.080, abs=1e-15)
    assert [x[0] for x in f] == pytest.approx([S0 / 2, -S0 / 2 + 0.08, S0 / 2 + 0.08, -S0 / 2 + 0.16], abs=1e-15)
    assert f[3][2] == pytest.approx(0.0, abs=1e-15)
    assert 0.080 / 5 == pytest.approx(0.016) and 0.160 / 5 == pytest.approx(0.032) and 0.070 / 5 == pytest.approx(0.014)


def test_representative_relative_feet_and_swing_strokes():
    """Relative x_fa: legs 1, 4 0 -> -80 mm in phase 1, legs 2, 3 +80 -> 0, leg 4 -80 -> +80 in its swing; the swing
    needs y_l in [12.3, 31.3] and y_u in [18.4, 36.8] mm (spec 4.5 [D], 0.1 mm print) -- the y_u minimum with
    a_f = 0.5; with the default a_f = 0.25 it is 18.76 mm."""
    c = REP.check(DT)
    body, feet = REP.demand_array(c.t)
    rel_x = feet[:, :, 0, 0] - body[:, None, 0, 0] - np.array([GEO.anchor_offset(j)[0] for j in Q.LEG_NUMBERS])
    at = {t: int(round(t / DT)) for t in (15.0, 20.0, 21.0, 26.0)}
    assert rel_x[at[15.0]] / MM == pytest.approx([0, 80, 80, 0], abs=1e-9)
    assert rel_x[at[20.0]] / MM == pytest.approx([-80, 0, 0, -80], abs=1e-9)
    assert rel_x[at[26.0], 3] / MM == pytest.approx(80, abs=1e-9)
    swing = slice(at[21.0], at[26.0] + 1)
    y4 = c.strokes[swing, 9:11, 0] / MM
    assert (y4[:, 0].min(), y4[:, 0].max()) == (pytest.approx(12.3, abs=0.1), pytest.approx(31.3, abs=0.1))
    assert (y4[:, 1].min(), y4[:, 1].max()) == (pytest.approx(18.76, abs=0.01), pytest.approx(36.8, abs=0.1))
    # the spec's y_u minimum 18.4 mm is that of a purely sinusoidal swing x (a_f = 0.5), not of its a_f = 0.25
    sine = _plan(swing_blend=0.5).check(DT).strokes[swing, 10, 0] / MM
    assert sine.min() == pytest.approx(18.4, abs=0.1)


def test_initialization_ramp_from_measured_strokes():
    """(5.8a,b): each stroke ramps linearly from its measured start to the IK target in T_i, then holds; the default
    start is the rest rectangle; the transverse strokes do not move (feet stay b/2 out)."""
    rng = np.random.default_rng(4)
    y0 = rng.uniform(0.005, 0.055, 12)
    p = REP.with_start_strokes(y0)
    target = np.array(p.stroke_demand(15.0))[:, 0]
    for t in (0.0, 2.5, 10.0, 12.0):
        got = np.array(p.stroke_demand(t))
        frac = min(t / 10.0, 1.0)
        assert np.allclose(got[:, 0], y0 + frac * (target - y0), atol=1e-15)
        assert np.allclose(got[:, 1], (target - y0) / 10.0 if t <= 10.0 else 0.0, atol=1e-15)
    default = np.array(REP.stroke_demand(0.0))[:, 0]
    assert np.allclose(default, GEO.rest_strokes(), atol=1e-15)
    assert np.allclose(target[2::3], default[2::3], atol=1e-12)
    assert np.array_equal(np.array(p.stroke_demand(15.0)), np.array(REP.stroke_demand(15.0)))
    with pytest.raises(ConfigError, match='upper_2 = 0.07 m outside 0..0.06 m'):
        REP.with_start_strokes([0.03] * 4 + [0.07] + [0.03] * 7)
    with pytest.raises(ConfigError, match='12 values'):
        REP.with_start_strokes([0.03] * 3)


def test_k3_pairing_options():
    """Spec 7 K3: the literal target pairs the upper demands (1, 4), (2, 3); 'centred' with mirrored rear legs pairs
    them (1, 2), (3, 4) as the thesis says, and makes all lower demands equal."""
    y = np.array(REP.stroke_demand(12.0))[:, 0].reshape(4, 3)
    assert y[0, 1] == pytest.approx(y[3, 1], abs=1e-12) and y[1, 1] == pytest.approx(y[2, 1], abs=1e-12)
    assert abs(y[0, 1] - y[1, 1]) > 5 * MM and abs(y[0, 0] - y[1, 0]) < 1.5 * MM
    geo = dataclasses.replace(GEO, knee_layout='rear_mirrored')
    c = _plan(geo=geo, init_mode='centred')
    c.check(DT)
    y = np.array(c.stroke_demand(12.0))[:, 0].reshape(4, 3)
    assert y[0, 1] == pytest.approx(y[1, 1], abs=1e-12) and y[2, 1] == pytest.approx(y[3, 1], abs=1e-12)
    assert np.allclose(y[:, 0], y[0, 0], atol=1e-12) and abs(y[0, 1] - y[3, 1]) > 5 * MM


# ---------------------------------------------------------------- the static walk (spec 4.4)


def test_static_walk_sequence_and_cycle():
    """Six phases of one motion each: body, 4, 1, body, 2, 3; after the cycle the parallelogram is restored shifted by
    s_f; the body averages s_f / T_SW over the cycle and moves at 3 s_f / T_SW on average while it moves."""
    walk = [ph for ph in WALK.phases if ph.name not in ('initialization', 'hold')]
    assert [ph.name for ph in walk] == ['body', 'swing_4', 'swing_1', 'body', 'swing_2', 'swing_3']
    assert all(ph.t1 - ph.t0 == 5.0 for ph in walk) and WALK.duration == 45.0
    t0, t1 = walk[0].t0, walk[-1].t1
    b0, f0 = WALK.demand(t0)
    b1, f1 = WALK.demand(t1)
    assert b1[0][0] - b0[0][0] == pytest.approx(0.160, abs=1e-15)
    for j in range(4):
        assert np.allclose(np.subtract(f1[j][0], f0[j][0]), (0.160, 0.0, 0.0), atol=1e-15)
    assert (b1[0][0] - b0[0][0]) / (t1 - t0) == pytest.approx(0.160 / 30.0)
    assert 0.080 / 5.0 == pytest.approx(3 * 0.160 / 30.0)
    two = _plan('static_walk', gait_cycles=2, static_walk_start='standing')
    assert two.phases[0].name == 'settle' and two.mode_switch_times == ()
    assert two.demand(two.duration)[0][0][0] == pytest.approx(0.320, abs=1e-15)


def test_static_walk_x_margin_of_spec_4_4():
    """With C' = the body centre the X-margin along y = 0 in every swing phase is min(s_f/4, S0/2 - s_f/4) = 40 mm
    (spec 4.4 [D]); the COM estimate with the knees forward shrinks it to a few mm, still positive."""
    t = WALK.ticks(DT)
    m = support_margin(WALK, t, kind='body_line_x', com='body_centre')
    swing = WALK.stance_array(t).sum(axis=1) == 3
    assert np.min(m.margin[swing]) == pytest.approx(0.040, abs=1e-12)
    assert np.all(np.isnan(m.margin[t < 15.0])) and not np.any(np.isnan(m.margin[t >= 15.0]))
    est = support_margin(WALK, t)
    assert (est.kind, est.swing_leg_at_min) == ('body_line_x', 1)
    assert 0.0 < est.minimum < 0.005 and 25.0 < est.t_min < 30.0
    mirrored = support_margin(_plan('static_walk', geo=dataclasses.replace(GEO, knee_layout='rear_mirrored')), t)
    assert mirrored.minimum > 0.02


def test_static_walk_sway_moves_the_body_away_from_the_swinging_side():
    """static_walk_sway [A] (spec 4.4 has none): each body phase also moves Y_C, to -sway before the swings of feet
    4 and 1 (the +Y side) and to +sway before those of 2 and 3; the feet and the X plan are unchanged, the
    velocity is continuous, and the smallest edge distance of the swing triangles grows by about the sway times
    the edges' cosine (25.6 mm -> over 80 mm at 80 mm)."""
    sway = 0.080
    swayed = _plan('static_walk', static_walk_sway=sway)
    t = WALK.ticks(DT)
    b0, f0 = WALK.demand_array(t)
    b1, f1 = swayed.demand_array(t)
    assert np.array_equal(f0, f1) and np.array_equal(b0[:, :, 0], b1[:, :, 0]) and np.array_equal(b0[:, :, 2], b1[:, :, 2])
    assert not np.any(b0[:, :, 1])
    for ph in swayed.phases:
        if ph.swing_leg:
            y = b1[(t >= ph.t0) & (t < ph.t1), 0, 1]
            assert np.allclose(y, -sway if ph.swing_leg in (1, 4) else sway, atol=1e-15), ph
    assert np.max(np.abs(np.diff(b1[:, 1, 1]))) < 1e-4          # m/s per tick: no velocity step
    swing = WALK.stance_array(t).sum(axis=1) == 3
    plain = support_margin(WALK, t, kind='edge_distance', com='body_centre')
    wide = support_margin(swayed, t, kind='edge_distance', com='body_centre')
    assert plain.minimum == pytest.approx(0.0256, abs=1e-4)
    assert np.min(wide.margin[swing]) > 0.080
    swayed.check(DT)                                               # strokes and margins pass


def test_edge_distance_margin():
    """The edge distance of the first swing triangle (legs 1, 2, 3) from the body centre at X = 80 mm is the
    distance to the line through feet 1 and 2: 24 / 0.9372 = 25.6 mm."""
    m = support_margin(REP, [23.0], kind='edge_distance', com='body_centre')
    f1, f2 = np.array([S0 / 2, W]), np.array([-S0 / 2 + 0.08, -W])
    e = f1 - f2
    expect = abs(e[0] * (0 - f2[1]) - e[1] * (0.08 - f2[0])) / np.hypot(*e)
    assert m.margin[0] == pytest.approx(expect, abs=1e-12) and expect == pytest.approx(0.0256, abs=1e-4)


# ---------------------------------------------------------------- checks and refusals


def test_check_refuses_an_unstable_plan_naming_time_and_leg():
    """A required support margin above the 40 mm of the body centre refuses the static walk at the start of foot
    4's swing (t = 20 s); with the COM estimate the representative plan passes a 60 mm requirement but not 70 mm."""
    with pytest.raises(PlanRefused) as err:
        _plan('static_walk', required_support_margin=0.041, support_com='body_centre').check(DT)
    assert err.value.time == 20.0 and err.value.leg == 4
    assert str(err.value).startswith('quadruped plan at t = 20.000 s (leg 4 (LF) in swing): support margin '
                                     '(body_line_x) 40.00 mm not above the required 41 mm')
    assert isinstance(err.value, ConfigError)
    _plan(required_support_margin=0.060).check(DT)
    with pytest.raises(PlanRefused, match=r'leg 4 \(LF\) in swing'):
        _plan(required_support_margin=0.070).check(DT)


def test_check_refuses_a_stroke_inside_its_margin():
    """A 13 mm stroke margin refuses the representative swing where y_l of leg 4 first drops below 13 mm; a 250 mm
    lift leaves the lower stroke range, refused at the first tick a scalar scan finds, naming leg 4."""
    c = REP.check(DT)
    y = c.strokes[:, 9, 0]
    first = c.t[np.argmax((y < 0.013) & (c.t >= 15.0))]
    with pytest.raises(PlanRefused) as err:
        _plan(stroke_margin=0.013).check(DT)
    assert (err.value.time, err.value.leg, err.value.actuator) == (pytest.approx(first, abs=1e-12), 4, 'lower_4')
    assert str(err.value).startswith(f'quadruped plan at t = {first:.3f} s, leg 4 (LF): lower_4 stroke ')
    assert str(err.value).endswith(' mm within the stroke margin 13 mm of its range 0..60 mm')
    high = _plan(lift=0.25)
    first = next(k * DT for k in range(21000, 26001) if _infeasible(high, k * DT))
    with pytest.raises(PlanRefused) as err:
        high.check(DT)
    assert (err.value.time, err.value.leg) == (pytest.approx(first, abs=1e-12), 4)
    assert str(err.value).startswith(f'quadruped demand at t = {first:.3f} s, leg 4 (LF): leg-plane point')
    assert 'lower stroke' in str(err.value) and 'outside 0..60 mm' in str(err.value)


def _infeasible(plan, t):
    try:
        plan.stroke_demand(t)
    except SimulationError:
        return True
    return False


def test_check_figures_and_ticks():
    """check covers every tick and the end; the stroke margins are the distance to the nearer range end."""
    c = REP.check(DT)
    assert c.t[0] == 0.0 and c.t[-1] == 26.0 and c.t.size == 26001 and c.strokes.shape == (26001, 12, 4)
    planned = c.t >= 15.0
    y = c.strokes[planned, :, 0]
    assert np.allclose(c.stroke_margin, np.minimum(y, 0.06 - y).min(axis=0), atol=0)
    assert c.support.minimum == pytest.approx(np.nanmin(c.support.margin))
    with pytest.raises(ConfigError, match='dt'):
        REP.check(0.0)


@pytest.mark.parametrize('plan', [REP, WALK, _plan('heave', frequency=0.2)])
def test_scalar_and_array_paths_agree(plan):
    """demand/stroke_demand (math, per tick) equal their array forms (ramp included); sample() is the motion-plan
    protocol (48 stroke values, the task channels)."""
    t = np.concatenate([[-1.0], np.linspace(0, plan.duration, 157), [plan.duration + 1.0]])
    body, feet = plan.demand_array(t)
    strokes = plan.stroke_demand_array(t)
    for i, ti in enumerate(t):
        b, f = plan.demand(float(ti))
        assert np.allclose(b, body[i], rtol=1e-12, atol=1e-15) and np.allclose(f, feet[i], rtol=1e-12, atol=1e-15)
        assert np.allclose(plan.stroke_demand(float(ti)), strokes[i], rtol=1e-10, atol=1e-13)
    flat, task = plan.sample(17.3)
    assert len(flat) == 48 and len(task) == len(TASK_CHANNELS) == 18
    assert flat[:4] == list(plan.stroke_demand(17.3)[0])


@pytest.mark.parametrize('plan', [REP, WALK])
def test_plan_derivatives_equal_finite_differences(plan):
    """The body and feet velocity, acceleration and jerk equal central differences inside the phases."""
    h = 1e-5
    for ph in plan.phases:
        for t in np.linspace(ph.t0 + 0.01, ph.t1 - 0.01, 9):
            lo, mid, hi = (np.array(plan.demand_array([t + d])[1][0]) for d in (-h, 0.0, h))   # feet (4, 4, 3)
            fd = (hi[:, :3] - lo[:, :3]) / (2 * h)
            assert np.allclose(fd, mid[:, 1:], atol=1e-5 * (1 + np.abs(mid[:, 1:]))), (ph.name, t)


def test_settings_are_a_schema_section():
    """QuadrupedPlanSettings round-trips and validates choices and bounds with dotted keys."""
    s = QuadrupedPlanSettings()
    assert (s.type, s.heave_length, s.stride, s.lift, s.phase_time, s.swing_blend) == (
        'heave', 0.040, 0.160, 0.070, 5.0, 0.25)
    data = to_dict(s)
    assert from_dict(QuadrupedPlanSettings, data, 'plan') == s
    with pytest.raises(ConfigError, match="'plan.type' = 'trot'"):
        from_dict(QuadrupedPlanSettings, dict(data, type='trot'), 'plan')
    with pytest.raises(ConfigError, match="'plan.swing_blend'"):
        from_dict(QuadrupedPlanSettings, dict(data, swing_blend=0.7), 'plan')
    with pytest.raises(ConfigError, match="'plan.init_mode'"):
        from_dict(QuadrupedPlanSettings, dict(data, init_mode='middle'), 'plan')


def test_plan_figures(capsys):
    """The plan-check figures of docs/quadruped.md (run with -s to print them): per plan the minimum support margin
    (both kinds, both COM points) and the smallest stroke margin on the default geometry."""
    from ehas_kinematics.plans.body import plan_figures
    rows = {r['plan']: r for r in plan_figures(DT)}
    walk = rows['static_walk']
    assert walk['support_min_swing_body_line_x_body_centre_mm'] == pytest.approx(40.0, abs=1e-9)   # spec 4.4
    assert 0.0 < walk['support_min_body_line_x_estimate_mm'] < 5.0
    assert rows['walk_representative']['support_min_body_line_x_estimate_mm'] > 60.0
    assert all(r['stroke_margin_min_mm'] > 12.0 for r in rows.values())
    with capsys.disabled():
        print()
        for r in rows.values():
            print(f"{r['plan']:<20} support margin min [mm] (x along the body line / edge distance): "
                  f"COM estimate {r['support_min_body_line_x_estimate_mm']:.2f} / "
                  f"{r['support_min_edge_distance_estimate_mm']:.2f} "
                  f"(t = {r['t_min_body_line_x_estimate_s']:.3f} s), body centre "
                  f"{r['support_min_body_line_x_body_centre_mm']:.2f} / "
                  f"{r['support_min_edge_distance_body_centre_mm']:.2f}; "
                  f"stroke margin min {r['stroke_margin_min_mm']:.2f} mm ({r['stroke_margin_min_actuator']}, "
                  f"t = {r['stroke_margin_min_t_s']:.3f} s)")
            print('    stroke ranges [mm]: ' + ', '.join(f'{k} {lo:.2f}..{hi:.2f}' for k, (lo, hi) in
                                                      r['stroke_range_mm'].items()))
