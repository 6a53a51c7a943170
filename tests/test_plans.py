"""Tests of the serial leg's foot plans (spec 4.1, thesis 4.9a,b) in ehas_kinematics.plans.foot."""
import math

import numpy as np
import pytest

from ehas_kinematics.leg import LegGeometry, ik, infeasibility
from ehas_kinematics.plans.foot import CirclePlan, FootPlanSettings, VerticalPlan, foot_plan
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import from_dict, to_dict

MM = 1e-3
GEOM = LegGeometry()
X0, Z0 = GEOM.rest_foot()
Y0 = GEOM.rest_strokes()
DT = 1e-4      # fine tick for the excursion and peak-speed checks (the extrema are smooth)


def _plan(kind, freq=1.0, centre='rest', **kw):
    return foot_plan(FootPlanSettings(type=kind, frequency=freq, circle_centre=centre, **kw), GEOM)


# Spec 2.3 actuator excursions (relative to the rest strokes) and peak piston speeds at 1 Hz, lower / upper.
# They are derived checks of the geometry, at the spec's printed precision (0.1 mm, 0.1 mm/s).
EXCURSIONS = [
    ('vertical', 'rest', (-17.7, 0.0), (-10.4, 0.0), (55.6, 32.6)),
    ('circle', 'rest', (-20.0, 0.0), (-12.9, 0.8), (62.7, 44.1)),
]


@pytest.mark.parametrize('kind, centre, lower, upper, speeds', EXCURSIONS)
def test_excursions_and_peak_speeds_of_spec_2_3(kind, centre, lower, upper, speeds):
    """The strokes over a 1 Hz plan span the printed ranges and peak at the printed speeds."""
    r = _plan(kind, centre=centre).check(GEOM, DT).ik
    for y, y0, (lo, hi) in ((r.y_l, Y0[0], lower), (r.y_u, Y0[1], upper)):
        assert (y.min() - y0) / MM == pytest.approx(lo, abs=0.05)
        assert (y.max() - y0) / MM == pytest.approx(hi, abs=0.05)
    assert np.abs(r.dy_l).max() / MM == pytest.approx(speeds[0], abs=0.05)
    assert np.abs(r.dy_u).max() / MM == pytest.approx(speeds[1], abs=0.05)


def test_vertical_plan_retracts_both_cylinders_while_the_foot_rises():
    """Spec 2.3: both cylinders retract while the foot rises (first half period) and extend back after."""
    r = _plan('vertical').check(GEOM, 1e-3).ik
    rising = slice(1, 500)
    assert np.all(r.dy_l[rising] < 0) and np.all(r.dy_u[rising] < 0)
    assert np.all(r.dy_l[501:1000] > 0) and np.all(r.dy_u[501:1000] > 0)


def test_printed_circle_centre_excursions():
    """With z_c = z_f0 (spec 7 K1) the largest excursions are the printed 11.6 / 7.2 mm; the other sides
    are -10.5 / -7.0 mm (the spec prints them as +-, see the report)."""
    r = _plan('circle', centre='printed').check(GEOM, DT).ik
    dl, du = (r.y_l - Y0[0]) / MM, (r.y_u - Y0[1]) / MM
    assert np.abs(dl).max() == pytest.approx(11.6, abs=0.05)
    assert np.abs(du).max() == pytest.approx(7.2, abs=0.05)
    assert (dl.min(), du.min()) == (pytest.approx(-10.5, abs=0.05), pytest.approx(-7.0, abs=0.05))


@pytest.mark.parametrize('kind', ['vertical', 'circle'])
def test_peak_speeds_scale_linearly_with_frequency(kind):
    """Peak piston speeds scale with f over the thesis frequencies (spec 2.3)."""
    ref = _plan(kind, 1.0).check(GEOM, DT).ik
    for f in (0.1, 0.2, 0.5):
        r = _plan(kind, f).check(GEOM, DT / f).ik
        assert np.abs(r.dy_l).max() == pytest.approx(f * np.abs(ref.dy_l).max(), rel=1e-9)
        assert np.abs(r.dy_u).max() == pytest.approx(f * np.abs(ref.dy_u).max(), rel=1e-9)


def test_vertical_plan_starts_at_rest_and_goes_up_first():
    """4.9a: x = x_f0 throughout, z starts at z_f0 at rest, rises first, peaks L_s above at T/2."""
    p = _plan('vertical', 0.5)
    x, z, dx, dz, ddx, ddz, dddx, dddz = p.sample(0.0)
    assert (x, z, dx, dz, dddz) == (X0, Z0, 0.0, 0.0, 0.0) and ddz > 0
    assert p.sample(0.3)[3] > 0
    assert p.sample(1.0)[1] == pytest.approx(Z0 + 0.070, abs=1e-15)
    t = np.linspace(0, p.duration, 501)
    assert np.all(p.sample_array(t)[:, 0] == X0)
    assert p.duration == 4.0


def test_circle_plan_starts_at_rest_and_runs_counter_clockwise():
    """4.9b with z_c = z_f0 + rho: starts at its lowest point (rest), moves +x and up first, radius rho."""
    p = _plan('circle', 1.0)
    x, z, dx, dz = p.sample(0.0)[:4]
    assert (x, z) == (pytest.approx(X0, abs=1e-15), pytest.approx(Z0, abs=1e-15)) and dx > 0 and dz == 0
    assert p.sample(0.1)[1] > Z0
    s = p.sample_array(np.linspace(0, 1, 401))
    assert np.allclose(np.hypot(s[:, 0] - X0, s[:, 1] - (Z0 + 0.04)), 0.04, atol=1e-15)
    cross = (s[:-1, 0] - X0) * (s[1:, 1] - Z0 - 0.04) - (s[:-1, 1] - Z0 - 0.04) * (s[1:, 0] - X0)
    assert np.all(cross > 0)                                     # counter-clockwise with x right, z up
    printed = _plan('circle', 1.0, centre='printed')
    assert printed.z_c == Z0 and printed.sample(0.0)[1] == pytest.approx(Z0 - 0.04, abs=1e-15)


@pytest.mark.parametrize('plan', [_plan('vertical', 0.2), _plan('circle', 1.0), _plan('circle', 0.5, 'printed')])
def test_foot_derivatives_equal_finite_differences(plan):
    """sample's velocity, acceleration and jerk equal central differences of the order below."""
    h = 1e-6 * plan.duration
    for t in np.linspace(h, plan.duration - h, 41):
        lo, mid, hi = plan.sample(t - h), plan.sample(t), plan.sample(t + h)
        for order in range(3):
            for axis in range(2):
                i = 2 * order + axis
                fd = (hi[i] - lo[i]) / (2 * h)
                scale = 0.04 * plan.omega ** (order + 1)
                assert abs(fd - mid[i + 2]) < 1e-6 * scale, (t, order, axis)


@pytest.mark.parametrize('plan', [_plan('vertical', 1.0, cycles=1.5), _plan('circle', 0.2)])
def test_sample_array_and_stroke_demand_array_agree_with_the_scalar_path(plan):
    """The numpy forms equal sample and stroke_demand to rounding, holds outside [0, duration] included."""
    t = np.concatenate([[-1.0, 0.0], np.linspace(0, plan.duration, 333), [plan.duration + 0.5]])
    arr = plan.sample_array(t)
    dem = plan.stroke_demand_array(t)
    assert arr.shape == (t.size, 8) and dem.shape == (t.size, 2, 4)
    for i, ti in enumerate(t):
        assert plan.sample(float(ti)) == pytest.approx(tuple(arr[i]), rel=1e-12, abs=1e-14)
        lower, upper = plan.stroke_demand(float(ti))
        assert lower == pytest.approx(tuple(dem[i, 0]), rel=1e-10, abs=1e-13)
        assert upper == pytest.approx(tuple(dem[i, 1]), rel=1e-10, abs=1e-13)


def test_stroke_demand_is_the_ik_of_the_foot_demand():
    """stroke_demand(t) is ik() of sample(t): the lower and upper tuples (y, y', y'', y''')."""
    p = _plan('circle', 0.5)
    r = ik(GEOM, *p.sample(0.7))
    assert p.stroke_demand(0.7) == ((r.y_l, r.dy_l, r.ddy_l, r.dddy_l), (r.y_u, r.dy_u, r.ddy_u, r.dddy_u))
    assert p.stroke_demand(0.0)[0][0] == pytest.approx(Y0[0], abs=1e-12)


def test_plan_holds_its_end_points_outside_its_span():
    """Before 0 and after the last cycle the foot holds its start / end point with zero derivatives."""
    p = _plan('vertical', 1.0, cycles=1.5)                       # ends at the top, 70 mm up
    assert p.sample(-0.5) == (X0, Z0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    end = p.sample(5.0)
    assert end[:2] == (pytest.approx(X0), pytest.approx(Z0 + 0.070, abs=1e-15)) and end[2:] == (0.0,) * 6
    lower, upper = p.stroke_demand(5.0)
    assert lower[1:] == (0.0, 0.0, 0.0) and upper[1:] == (0.0, 0.0, 0.0)
    with pytest.raises(SimulationError, match='not finite'):
        p.sample(float('nan'))


def test_check_refuses_an_infeasible_plan_at_its_first_failing_tick():
    """A 200 mm vertical plan leaves the stroke range; check names the first failing tick found by a scalar scan."""
    dt = 1e-3
    p = _plan('vertical', 1.0, vertical_stroke=0.200)
    first = next(k * dt for k in range(2001) if infeasibility(GEOM, *p.sample(k * dt)[:2]))
    x, z = p.sample(first)[:2]
    with pytest.raises(ConfigError) as err:
        p.check(GEOM, dt)
    msg = str(err.value)
    assert msg.startswith(f'foot demand at t = {first:.3f} s (x = {x:.6g} m, z = {z:.6g} m): ')
    assert 'lower stroke' in msg and 'outside 0..60 mm' in msg
    with pytest.raises(SimulationError, match='stroke'):
        p.stroke_demand(0.5)


def test_check_uses_the_geometry_it_is_given():
    """The same plan passes on the thesis leg and is refused on a leg with a shorter stroke."""
    p = _plan('circle', 1.0)
    p.check(GEOM, 1e-3)
    short = from_dict(LegGeometry, dict(to_dict(GEOM), stroke=0.0305))     # the circle lifts y_u 0.8 mm above its 30 mm rest
    with pytest.raises(ConfigError, match='upper stroke'):
        p.check(short, 1e-3)
    with pytest.raises(ConfigError, match='dt'):
        p.check(GEOM, 0.0)


def test_check_covers_every_tick_and_the_end():
    """check samples t_k = k dt up to and including the duration."""
    p = _plan('vertical', 0.3)                                   # duration 6.666.. s: not a multiple of dt
    c = p.check(GEOM, 1e-3)
    assert c.t[0] == 0.0 and c.t[-1] == p.duration and np.all(np.diff(c.t) > 0)
    assert np.allclose(np.diff(c.t)[:-1], 1e-3, rtol=0, atol=1e-15) and c.t.size == 6668


def test_settings_are_a_schema_section():
    """FootPlanSettings round-trips and validates its choices and bounds with dotted keys."""
    s = FootPlanSettings()
    assert (s.type, s.cycles, s.vertical_stroke, s.circle_radius, s.circle_centre) == (
        'vertical', 2.0, 0.070, 0.040, 'rest')
    data = to_dict(s)
    assert from_dict(FootPlanSettings, data, 'leg_plan') == s
    with pytest.raises(ConfigError, match="'leg_plan.type' = 'square'"):
        from_dict(FootPlanSettings, dict(data, type='square'), 'leg_plan')
    with pytest.raises(ConfigError, match="'leg_plan.circle_centre'"):
        from_dict(FootPlanSettings, dict(data, circle_centre='centre'), 'leg_plan')
    with pytest.raises(ConfigError, match="'leg_plan.frequency'"):
        from_dict(FootPlanSettings, dict(data, frequency=0.0), 'leg_plan')
    assert FootPlanSettings(frequency=0.2, cycles=2).duration == 10.0
    assert isinstance(foot_plan(FootPlanSettings(type='circle'), GEOM), CirclePlan)
    assert isinstance(foot_plan(s, GEOM), VerticalPlan)
    with pytest.raises(ConfigError):
        VerticalPlan(GEOM, -1.0, 2, 0.07)
    with pytest.raises(ConfigError):
        CirclePlan(GEOM, 1.0, 2, 0.04, centre='middle')
