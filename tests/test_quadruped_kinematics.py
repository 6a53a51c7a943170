"""Tests of the quadruped's kinematics: ehas_kinematics.quadruped (spec 0.3, 1.2, 1.4, 2.4, 2.5; thesis 2.12-2.14,
5.5)."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ehas_kinematics import leg_kernel as K
from ehas_kinematics import quadruped as Q
from ehas_kinematics.leg import LegGeometry, ik as leg_ik
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import from_dict, to_dict

MM = 1e-3
GEO = Q.QuadrupedGeometry()
VARIANTS = [GEO, dataclasses.replace(GEO, roll_model='small_angle'),
            dataclasses.replace(GEO, knee_layout='rear_mirrored')]
STROKE = GEO.leg.stroke
Z0 = (0.0, 0.0, 0.0)


def _static(body, feet):
    """Scalar demand of a pose at rest (zero derivatives)."""
    return (tuple(body), Z0, Z0, Z0), tuple((tuple(f), Z0, Z0, Z0) for f in feet)


def _feet_of(geo, body, rel):
    """World feet of anchor-relative feet rel (4, 3) for the body centre ``body``."""
    return [tuple(np.asarray(body) + np.asarray(geo.anchor_offset(j)) + rel[j - 1]) for j in Q.LEG_NUMBERS]


# ---------------------------------------------------------------- layout and rest pose (spec 1.4, 4.5)


def test_layout_of_spec_1_4():
    """Anchors (+-S0/2, +-B/2) with the rebuilt signs, feet b/2 outwards, legs 1 and 3 leading, 12 valve names."""
    assert Q.LEG_LABELS == ('RF', 'LB', 'RB', 'LF')
    s0, b, bb = GEO.anchor_spacing_x, GEO.anchor_spacing_y, GEO.foot_offset
    assert [GEO.anchor_offset(j) for j in Q.LEG_NUMBERS] == [
        (s0 / 2, b / 2, 0.0), (-s0 / 2, -b / 2, 0.0), (s0 / 2, -b / 2, 0.0), (-s0 / 2, b / 2, 0.0)]
    assert GEO.rest_feet() == ((s0 / 2, (b + bb) / 2, 0.0), (-s0 / 2, -(b + bb) / 2, 0.0),
                               (s0 / 2, -(b + bb) / 2, 0.0), (-s0 / 2, (b + bb) / 2, 0.0))
    assert [j for j in Q.LEG_NUMBERS if GEO.anchor_offset(j)[0] > 0] == [1, 3]
    assert Q.ACTUATOR_NAMES[:3] == ('lower_1', 'upper_1', 'transverse_1') and len(Q.ACTUATOR_NAMES) == 12
    assert [GEO.sigma(j) for j in Q.LEG_NUMBERS] == [1, 1, 1, 1]
    mirrored = dataclasses.replace(GEO, knee_layout='rear_mirrored')
    assert [mirrored.sigma(j) for j in Q.LEG_NUMBERS] == [1, -1, 1, -1]


def test_rest_pose_matches_spec_1_4():
    """theta_0 = 2.92 deg, z_a = 978.5 mm = in-plane rest distance x cos theta_0, all twelve strokes at mid-stroke."""
    x0, z0 = GEO.leg.rest_foot()
    theta0 = math.asin(GEO.foot_offset / 2 / -z0)
    assert math.degrees(theta0) == pytest.approx(2.92, abs=0.01)
    assert GEO.anchor_height == pytest.approx(-z0 * math.cos(theta0), abs=0.05 * MM)
    q = Q.ik(GEO, *_static(GEO.rest_body(), GEO.rest_feet()))
    for lg in q.legs:
        assert lg.theta == pytest.approx(math.atan2(0.05, GEO.anchor_height), abs=1e-15)
    y = np.array(GEO.rest_strokes()) / MM
    assert np.all(np.abs(y - 30.0) < 0.05), y                   # [A] mid-stroke; spec 4.5: (30.0, 30.0)


@pytest.mark.parametrize('layout, pairs', [('all_forward', ((31.3, 24.3), (30.0, 30.0))),
                                           ('rear_mirrored', None)])
def test_initialization_targets_of_spec_4_5(layout, pairs):
    """Parallelogram target (literal): legs 1, 4 at (30.0, 30.0) mm, legs 2, 3 at (31.3, 24.3) mm (spec 4.5 [D],
    printed to 0.1 mm; tolerance 0.1 mm for its rounded z_a)."""
    geo = dataclasses.replace(GEO, knee_layout=layout)
    body = geo.rest_body()
    rel = [np.array([0.0, s * 0.05, -geo.anchor_height]) for s in (1, -1, -1, 1)]
    for j in (2, 3):
        rel[j - 1][0] += 0.080
    y = np.array(Q.ik(geo, *_static(body, _feet_of(geo, body, rel))).strokes())[:, 0].reshape(4, 3) / MM
    if pairs is not None:
        for j in (2, 3):
            assert tuple(y[j - 1, :2]) == (pytest.approx(pairs[0][0], abs=0.1), pytest.approx(pairs[0][1], abs=0.1))
        for j in (1, 4):
            assert tuple(y[j - 1, :2]) == (pytest.approx(pairs[1][0], abs=0.1), pytest.approx(pairs[1][1], abs=0.1))
    else:                               # mirrored rear legs: legs 2 (x = -80 mm in its frame) and 4 (0) differ
        assert y[1, 1] == pytest.approx(36.84, abs=0.05) and y[3, 1] == pytest.approx(30.02, abs=0.05)
    assert np.allclose(y[:, 2], y[0, 2], atol=1e-9)            # the transverse strokes all equal (b/2 out)


def test_leg_plane_demand_is_the_serial_legs_ik():
    """Each leg's lower/upper strokes are the serial leg's IK of x = sigma r_x, z = -sqrt(r_z^2 + v^2) (spec 2.5)."""
    geo = dataclasses.replace(GEO, knee_layout='rear_mirrored')
    body = (0.03, -0.01, geo.anchor_height - 0.02)
    rel = np.array([[0.04, 0.06, -0.95], [-0.05, -0.03, -0.96], [0.0, -0.07, -0.94], [0.07, 0.05, -0.97]])
    q = Q.ik(geo, *_static(body, _feet_of(geo, body, rel)))
    for j in Q.LEG_NUMBERS:
        r = rel[j - 1]
        v = Q.ANCHOR_SIGNS[j - 1][1] * r[1]
        ref = leg_ik(geo.leg, geo.sigma(j) * r[0], -math.hypot(r[2], v))
        lg = q.legs[j - 1]
        assert lg.leg.y_l == pytest.approx(ref.y_l, abs=1e-13) and lg.leg.y_u == pytest.approx(ref.y_u, abs=1e-13)
        assert lg.theta == pytest.approx(math.atan2(v, -r[2]), abs=1e-15)
        big = math.sqrt(0.3 ** 2 + 0.12 ** 2 + 2 * 0.3 * 0.12 * math.sin(lg.theta))        # spec 2.4 IK
        assert lg.y_t == pytest.approx(big - geo.transverse.closed_length, abs=1e-14)


# ---------------------------------------------------------------- round trips


strokes12 = st.lists(st.floats(0.0, STROKE, allow_nan=False), min_size=12, max_size=12)


@settings(max_examples=200, deadline=None)
@given(strokes12, st.sampled_from(range(len(VARIANTS))),
       st.tuples(st.floats(-0.5, 0.5), st.floats(-0.2, 0.2), st.floats(0.9, 1.0)))
def test_ik_fk_round_trip_over_the_stroke_workspace(y, variant, body):
    """Any twelve strokes in range (limits included) -> feet by FK; IK for any body position gives the strokes back
    and FK(IK(p)) = p within 1e-9 m (all roll models and knee layouts)."""
    geo = VARIANTS[variant]
    rel = Q.fk(geo, y).feet
    q = Q.ik(geo, *_static(body, _feet_of(geo, body, rel)))
    back = np.array(q.strokes())[:, 0]
    assert np.max(np.abs(back - y)) < 1e-9
    assert np.max(np.abs(Q.fk(geo, back).feet - rel)) < 1e-9


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.08, 0.08), st.floats(0.02, 0.09), st.floats(-0.04, 0.05)), min_size=4,
                max_size=4), st.sampled_from(range(len(VARIANTS))))
def test_fk_of_ik_returns_the_feet_over_the_task_workspace(offsets, variant):
    """Feet within +-80 mm in X, 20-90 mm outwards and -40..+50 mm in height about the rest pose: FK(IK(p)) = p
    within 1e-9 m."""
    geo = VARIANTS[variant]
    body = geo.rest_body()
    rel = [np.array([dx, Q.ANCHOR_SIGNS[j][1] * out, -geo.anchor_height + dz]) for j, (dx, out, dz) in
           enumerate(offsets)]
    q = Q.ik(geo, *_static(body, _feet_of(geo, body, rel)))
    assert np.max(np.abs(Q.fk(geo, np.array(q.strokes())[:, 0]).feet - np.array(rel))) < 1e-9


def test_small_angle_model_is_the_thesis_2_14c():
    """roll_model small_angle: z = r_z and the lateral offset y_fa = -z tan theta (2.14c)."""
    geo = VARIANTS[1]
    y = np.array(GEO.rest_strokes()) + 0.004
    f = Q.fk(geo, y)
    assert np.allclose(f.feet[:, 2], f.z_plane, atol=0) and np.allclose(
        f.feet[:, 1] * np.array([1, -1, -1, 1]), -f.z_plane * np.tan(f.theta), atol=1e-15)
    exact = Q.fk(GEO, y)
    assert np.allclose(np.hypot(exact.feet[:, 1], exact.feet[:, 2]), -exact.z_plane, atol=1e-15)


# ---------------------------------------------------------------- derivatives


def _path(t, seed):
    """Random smooth body (n, 4, 3) and feet (n, 4, 4, 3) about the rest pose with their exact derivatives."""
    rng = np.random.default_rng(seed)
    body = np.zeros((t.size, 4, 3))
    feet = np.zeros((t.size, 4, 4, 3))
    body[:, 0] = GEO.rest_body()
    feet[:, :, 0] = GEO.rest_feet()
    for arr, shape, amp in ((body, (3,), (0.05, 0.02, 0.02)), (feet, (4, 3), (0.05, 0.02, 0.03))):
        for _ in range(2):
            a = rng.uniform(-1, 1, shape) * np.array(amp)
            w = 2 * math.pi * rng.uniform(0.2, 2.0, shape)
            ph = rng.uniform(0, 2 * math.pi, shape)
            arg = w * t.reshape((-1,) + (1,) * len(shape)) + ph
            for n, v in enumerate((np.sin(arg), w * np.cos(arg), -w * w * np.sin(arg), -w ** 3 * np.cos(arg))):
                if arr is body:
                    arr[:, n] += a * v
                else:
                    arr[:, :, n] += a * v
    return body, feet


@pytest.mark.parametrize('variant', range(len(VARIANTS)))
@pytest.mark.parametrize('seed', [1, 2])
def test_derivatives_equal_finite_differences(variant, seed):
    """All twelve strokes and the rolls: velocity, acceleration and jerk equal central differences of the order
    below along a random smooth body-and-feet path (tolerance as the leg's: 1e-5 of the peak plus the rounding
    floor)."""
    geo = VARIANTS[variant]
    h = 1e-4
    t = np.arange(0.0, 1.0, h)
    q = Q.ik_array(geo, *_path(t, seed), t=t)
    s = q.strokes()                                             # (n, 12, 4)
    series = [s[:, a, :] for a in range(12)] + [np.stack([lg.theta, lg.dtheta, lg.ddtheta, lg.dddtheta], -1)
                                                for lg in q.legs]
    for k, y in enumerate(series):
        for n in range(3):
            fd = (y[2:, n] - y[:-2, n]) / (2 * h)
            exact = y[1:-1, n + 1]
            tol = 1e-5 * np.max(np.abs(exact)) + 100 * np.finfo(float).eps * np.max(np.abs(y[:, n])) / h
            assert np.max(np.abs(fd - exact)) <= tol, (k, n)


def test_scalar_and_vectorised_ik_agree():
    """ik (math) and ik_array (numpy) give the same strokes to rounding."""
    t = np.linspace(0, 2, 50)
    body, feet = _path(t, 5)
    arr = Q.ik_array(GEO, body, feet).strokes()
    for i in range(t.size):
        one = np.array(Q.ik(GEO, body[i].tolist(), feet[i].tolist()).strokes())
        assert np.allclose(one, arr[i], rtol=1e-11, atol=1e-14)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1e-4, STROKE - 1e-4), min_size=12, max_size=12), st.sampled_from(range(len(VARIANTS))))
def test_foot_jacobian_is_the_derivative_of_fk(y, variant):
    """foot_jacobian equals central differences of fk in each stroke (h = 1e-7 m)."""
    geo = VARIANTS[variant]
    jac = Q.foot_jacobian(geo, y)
    h = 1e-7
    for a in range(12):
        d = np.zeros(12)
        d[a] = h
        fd = (Q.fk(geo, np.add(y, d)).feet - Q.fk(geo, np.subtract(y, d)).feet) / (2 * h)    # (4, 3)
        leg, col = divmod(a, 3)
        assert np.allclose(jac[leg, :, col], fd[leg], atol=1e-6), a
        others = [k for k in range(4) if k != leg]
        assert np.all(fd[others] == 0.0)


# ---------------------------------------------------------------- centre of mass (spec 1.2)


def _com_by_hand(geo, y, body):
    """Independent COM: leg points in the plane, turned about X by a rotation matrix, the masses summed."""
    total = geo.masses.body_mass * (np.asarray(body) + [geo.masses.body_com_x, geo.masses.body_com_y,
                                                         geo.masses.body_com_z])
    g = geo.leg.pack()
    for j in Q.LEG_NUMBERS:
        yl, yu, yt = y[3 * (j - 1):3 * j]
        a, b = K.angles_from_strokes(g, yl, yu)
        p = np.zeros((K.N_POINTS, 2))
        K.leg_points(g, a, b, p)
        th = geo.transverse.theta(yt)
        sy = Q.ANCHOR_SIGNS[j - 1][1]
        rot = np.array([[1, 0, 0], [0, math.cos(th), -math.sin(th)], [0, math.sin(th), math.cos(th)]])
        for row, m in zip((K.P_CU, K.P_CL, K.P_CC, K.P_CP), geo.masses.leg_masses):
            v = rot @ np.array([geo.sigma(j) * p[row, 0], 0.0, p[row, 1]])      # outward roll about +X
            v[1] *= sy
            total = total + m * (np.asarray(body) + geo.anchor_offset(j) + v)
    return total / geo.masses.total


@pytest.mark.parametrize('variant', [0, 2])
def test_centre_of_mass_equals_an_independent_sum(variant):
    """centre_of_mass (body + Table 2.2 masses) equals a hand sum with rotation matrices; 60 + 4 x 8.9 kg."""
    geo = VARIANTS[variant]
    assert geo.masses.total == pytest.approx(60 + 4 * 8.9, abs=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(5):
        y = rng.uniform(0, STROKE, 12)
        body = rng.uniform(-0.3, 0.3, 3)
        assert np.allclose(Q.centre_of_mass(geo, y, body=body), _com_by_hand(geo, y, body), atol=1e-13)
    many = rng.uniform(0, STROKE, (3, 12))
    assert Q.centre_of_mass(geo, many).shape == (3, 3)
    assert np.allclose(Q.centre_of_mass(geo, many)[1], _com_by_hand(geo, many[1], np.zeros(3)), atol=1e-13)


def test_centre_of_mass_at_rest_and_its_parameters():
    """At rest the knees-forward legs put the COM 33 mm ahead of C; mirrored rear legs centre it; the body mass and
    its offset are honoured; a massless-leg machine has its COM at C + offset."""
    y = GEO.rest_strokes()
    com = Q.centre_of_mass(GEO, y)
    assert com[0] == pytest.approx(0.0331, abs=2e-4) and abs(com[1]) < 1e-12 and com[2] < -0.1
    mirrored = VARIANTS[2]
    assert abs(Q.centre_of_mass(mirrored, mirrored.rest_strokes())[0]) < 1e-12
    heavy = dataclasses.replace(GEO, masses=dataclasses.replace(GEO.masses, body_mass=130.0))
    assert abs(Q.centre_of_mass(heavy, y)[0]) < abs(com[0])
    bare = dataclasses.replace(GEO, masses=Q.QuadrupedMasses(body_com_x=0.01, upper_member_mass=0.0,
                                                             lower_member_mass=0.0, lower_cylinder_body_mass=0.0,
                                                             lower_piston_mass=0.0))
    assert np.allclose(Q.centre_of_mass(bare, y, body=(1.0, 2.0, 3.0)), (1.01, 2.0, 3.0), atol=1e-15)


def test_body_from_stance_recovers_the_body_centre():
    """The body centre from the strokes and the grounded feet (mean over the stance legs); NaN when suspended."""
    body = np.array([0.08, 0.0, GEO.anchor_height - 0.01])
    rel = Q.fk(GEO, np.array(GEO.rest_strokes()) + 0.002).feet
    feet = np.array(_feet_of(GEO, body, rel))
    est = Q.body_from_stance(GEO, np.array(GEO.rest_strokes()) + 0.002, feet, [True, False, True, True])
    assert np.allclose(est, body, atol=1e-12)
    assert np.all(np.isnan(Q.body_from_stance(GEO, GEO.rest_strokes(), feet, [False] * 4)))


# ---------------------------------------------------------------- refusals


def test_refuses_an_unreachable_pose_naming_time_and_leg():
    """A foot of leg 3 pulled 0.3 m below its reach at t = 0.5 s: ConfigError naming the time, leg 3 (RB) and why;
    the scalar path raises SimulationError naming the leg."""
    t = np.array([0.0, 0.25, 0.5, 0.75])
    body = np.zeros((4, 4, 3))
    body[:, 0] = GEO.rest_body()
    feet = np.zeros((4, 4, 4, 3))
    feet[:, :, 0] = GEO.rest_feet()
    feet[2:, 2, 0, 2] -= 0.3                                       # leg 3, from t = 0.5 s
    feet[3, 0, 0, 2] -= 0.3                                       # leg 1 later: not the first
    with pytest.raises(ConfigError) as err:
        Q.ik_array(GEO, body, feet, t=t)
    msg = str(err.value)
    assert msg.startswith('quadruped demand at t = 0.500 s, leg 3 (RB): leg-plane point')
    assert 'outside the reach 120..820 mm' in msg
    with pytest.raises(SimulationError, match=r'quadruped leg 3 \(RB\): foot demand .*outside the reach'):
        Q.ik(GEO, body[2].tolist(), feet[2].tolist())
    with pytest.raises(ConfigError, match='at sample 2, leg 3'):
        Q.ik_array(GEO, body, feet)


def test_refuses_a_transverse_stroke_out_of_range():
    """Leg 4 rolled 25 deg outwards (its in-plane length kept) needs y_t = 68 mm > 60 mm: refused naming the
    transverse stroke."""
    body = GEO.rest_body()
    feet = [list(f) for f in GEO.rest_feet()]
    th = math.radians(25.0)                                      # in-plane distance kept at 0.98 m
    feet[3][1] = GEO.anchor_offset(4)[1] + 0.98 * math.sin(th)
    feet[3][2] = GEO.anchor_height - 0.98 * math.cos(th)
    with pytest.raises(SimulationError, match=r'leg 4 \(LF\): transverse stroke [0-9.]+ mm outside 0..60 mm'):
        Q.ik(GEO, *_static(body, feet))
    b = np.zeros((1, 4, 3))
    b[0, 0] = body
    f = np.zeros((1, 4, 4, 3))
    f[0, :, 0] = feet
    with pytest.raises(ConfigError, match=r'leg 4 \(LF\): leg-plane point .*transverse stroke'):
        Q.ik_array(GEO, b, f, t=[1.0])
    q, ok = Q.ik_array_unchecked(GEO, b, f)
    assert ok.tolist() == [[True, True, True, False]]


def test_geometry_is_a_schema_section():
    """QuadrupedGeometry round-trips through from_dict/to_dict; a bad value names its dotted key; an anchor height
    beyond the legs' strokes is refused."""
    data = to_dict(GEO)
    assert from_dict(Q.QuadrupedGeometry, data, 'mechanism') == GEO
    with pytest.raises(ConfigError, match="'mechanism.knee_layout'"):
        from_dict(Q.QuadrupedGeometry, dict(data, knee_layout='backwards'), 'mechanism')
    with pytest.raises(ConfigError, match="'mechanism.transverse.closed_length'"):
        from_dict(Q.QuadrupedGeometry, dict(data, transverse=dict(data['transverse'], closed_length=0.4)), 'mechanism')
    with pytest.raises(ConfigError, match=r'rest rectangle .*anchor_height = 1.1 m is infeasible: quadruped leg 1'):
        from_dict(Q.QuadrupedGeometry, dict(data, anchor_height=1.1), 'mechanism')
    with pytest.raises(ConfigError, match='12 actuators'):
        Q.fk(GEO, [0.03] * 11)
    assert isinstance(GEO.leg, LegGeometry)
