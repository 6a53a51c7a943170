"""Tests of the serial leg's kinematics: ehas_kinematics.leg and its numba kernel (spec 1.1, 2.1-2.3, 2.6)."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from ehas_kinematics import leg_kernel as K
from ehas_kinematics.leg import (LegGeometry, STROKE_ROUNDING, fk, foot_jacobian, ik, ik_array, infeasibility,
                                 joint_angles)
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import from_dict, to_dict

MM = 1e-3
DEG = math.pi / 180.0
GEOM = LegGeometry()
G = GEOM.pack()
STROKE = GEOM.stroke
X0, Z0 = GEOM.rest_foot()

strokes = st.floats(0.0, STROKE, allow_nan=False)


def _dist(p, q):
    return math.hypot(p[0] - q[0], p[1] - q[1])


# ---------------------------------------------------------------- spec 1.1 and 2.3


def test_derived_constants_and_rest_pose_match_spec_1_1():
    """delta, phi, f0, the rest lengths and the pins at the rest pose agree with spec 1.1 to its printed digits."""
    assert math.degrees(GEOM.delta) == pytest.approx(20.891, abs=5e-4)
    assert math.degrees(GEOM.phi) == pytest.approx(39.617, abs=5e-4)
    assert GEOM.tilt == 0.0 and GEOM.anchor_hip == pytest.approx(0.280, abs=1e-15)
    assert (X0 / MM, Z0 / MM) == (pytest.approx(0.19, abs=5e-3), pytest.approx(-979.77, abs=5e-3))
    y_l, y_u = GEOM.rest_strokes()
    assert (y_l + GEOM.closed_length_lower) / MM == pytest.approx(331.19, abs=5e-3)
    assert (y_u + GEOM.closed_length_upper) / MM == pytest.approx(348.81, abs=5e-3)
    assert 29.9 * MM < y_l < 30.1 * MM and 29.9 * MM < y_u < 30.1 * MM        # mid-stroke [A]
    pts = np.zeros((K.N_POINTS, 2))
    K.leg_points(G, GEOM.initial_alpha, GEOM.initial_beta, pts)
    printed = {K.P_H: (0, -280), K.P_K: (210.6, -559.5), K.P_LC: (-60.4, -389.4), K.P_LR: (183.8, -613.2),
               K.P_UC: (210.4, -25.8), K.P_UR: (36.1, -327.9)}
    for row, (x, z) in printed.items():
        assert pts[row] / MM == pytest.approx((x, z), abs=0.05 + 1e-9), row
    # perpendicular moment arms of the cylinder lines about k and h: |dL/dpsi| (spec 1.1: 57.7, 55.2 mm)
    dl, _, _, du = K.stroke_jacobian(G, GEOM.initial_alpha, GEOM.initial_beta)
    assert (abs(dl) / MM, abs(du) / MM) == (pytest.approx(57.7, abs=0.05), pytest.approx(55.2, abs=0.05))


# Spec 2.3 rows: (dx from x printed, dz above z_f0, alpha, beta, L_l, L_u). The printed z (-979.77, -909.77,
# -939.77) is z_f0 = -979.7749 mm rounded to 0.01 mm plus 0, 70 and 40 mm; the table's digits are reproduced
# from the unrounded z_f0 (the rounded one moves L by up to 1.4e-3 mm). The first row is f0 itself.
REFERENCE = [
    (None, 0.0, 26.600, 37.000, 331.190, 348.806),
    (0.0, 70.0, 33.260, 47.432, 313.513, 338.436),
    (40.0, 40.0, 27.040, 46.449, 321.042, 339.436),
    (-40.0, 40.0, 33.979, 39.510, 321.042, 346.367),
    (80.0, 0.0, 19.593, 42.756, 332.446, 343.156),
    (-80.0, 0.0, 32.637, 29.712, 332.446, 355.639),
]


@pytest.mark.parametrize('x_mm, up_mm, alpha, beta, big_l, big_u', REFERENCE)
def test_reference_vectors_of_spec_2_3(x_mm, up_mm, alpha, beta, big_l, big_u):
    """IK of the spec 2.3 points gives alpha, beta, L_l, L_u to 1e-3 deg / mm; FK returns the point."""
    x = X0 if x_mm is None else x_mm * MM
    z = Z0 + up_mm * MM
    r = ik(GEOM, x, z)
    assert math.degrees(r.alpha) == pytest.approx(alpha, abs=1e-3)
    assert math.degrees(r.beta) == pytest.approx(beta, abs=1e-3)
    assert (r.y_l + GEOM.closed_length_lower) / MM == pytest.approx(big_l, abs=1e-3)
    assert (r.y_u + GEOM.closed_length_upper) / MM == pytest.approx(big_u, abs=1e-3)
    back = fk(GEOM, r.y_l, r.y_u)
    assert abs(back.x_f - x) < 1e-6 * MM and abs(back.z_f - z) < 1e-6 * MM


# ---------------------------------------------------------------- round trips (hypothesis)


@settings(max_examples=300, deadline=None)
@given(strokes, strokes)
def test_fk_ik_round_trip_over_the_stroke_workspace(y_l, y_u):
    """Every stroke pair (limits included) -> foot p; IK(p) gives the strokes back and FK(IK(p)) = p within 1e-9 m."""
    p = fk(GEOM, y_l, y_u)
    r = ik(GEOM, p.x_f, p.z_f)
    assert abs(r.y_l - y_l) < 1e-9 and abs(r.y_u - y_u) < 1e-9
    assert abs(r.alpha - p.alpha) < 1e-9 and abs(r.beta - p.beta) < 1e-9
    q = fk(GEOM, r.y_l, r.y_u)
    assert abs(q.x_f - p.x_f) < 1e-9 and abs(q.z_f - p.z_f) < 1e-9


def _wide_geometry(**kw):
    """A test leg whose cylinders span almost their whole triangles (closed |a-b| + 1 mm, stroke 118 mm)."""
    base = dict(closed_length_lower=261 * MM, closed_length_upper=271 * MM, stroke=118 * MM)
    base.update(kw)
    return dataclasses.replace(GEOM, **base)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-9, 2e-3), st.floats(-20.0, 120.0))
def test_round_trip_near_the_outer_reach_limit(short, direction_deg):
    """Near hf = hk + kf (leg almost straight) FK(IK(p)) = p within 1e-9 m on a leg with wide strokes."""
    geom = _wide_geometry()
    hf = geom.hk + geom.kf - short
    eps = direction_deg * DEG
    x, z = geom.x_h + hf * math.sin(eps), geom.z_h - hf * math.cos(eps)
    r = ik(geom, x, z)
    q = fk(geom, r.y_l, r.y_u)
    assert abs(q.x_f - x) < 1e-9 and abs(q.z_f - z) < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([1, -1]), st.floats(1e-9, 2e-3), st.floats(-180.0, 180.0), st.booleans())
def test_joint_angles_near_both_reach_limits_keep_the_branch(branch, margin, direction_deg, outer):
    """Near either reach limit the geometric IK returns the point (1e-9 m) with the knee on the chosen side."""
    geom = dataclasses.replace(GEOM, knee_branch=branch)
    hf = geom.hk + geom.kf - margin if outer else abs(geom.hk - geom.kf) + margin
    eps = direction_deg * DEG
    x, z = geom.x_h + hf * math.sin(eps), geom.z_h - hf * math.cos(eps)
    alpha, beta = joint_angles(geom, x, z)
    xf, zf = K.foot(geom.pack(), alpha, beta)
    assert abs(xf - x) < 1e-9 and abs(zf - z) < 1e-9
    assert branch * math.sin(alpha + beta) > 0.0


def test_mirror_branch_is_the_reflection_of_the_knee_about_h_f():
    """knee_branch = -1 puts the knee at the mirror image of the +1 knee about the line h-f (spec 2.6)."""
    mirror = dataclasses.replace(GEOM, knee_branch=-1)
    for x, z in [(X0, Z0), (0.05, -0.9), (-0.1, -0.8)]:
        a1, b1 = joint_angles(GEOM, x, z)
        a2, b2 = joint_angles(mirror, x, z)
        h = np.array([GEOM.x_h, GEOM.z_h])
        f = np.array([x, z])
        k1 = h + GEOM.hk * np.array([math.sin(b1), -math.cos(b1)])
        k2 = h + GEOM.hk * np.array([math.sin(b2), -math.cos(b2)])
        u = (f - h) / np.linalg.norm(f - h)
        reflected = h + 2 * np.dot(k1 - h, u) * u - (k1 - h)
        assert np.allclose(k2, reflected, atol=1e-12)
        assert math.sin(a1 + b1) > 0 > math.sin(a2 + b2)


# ---------------------------------------------------------------- derivatives


def _fd(values, h):
    """Central difference of samples spaced h (interior points)."""
    return (values[2:] - values[:-2]) / (2.0 * h)


def _check_chain(r, h):
    """Each derivative of the angles and strokes equals the central difference of the one below it.

    Tolerance 1e-5 of the derivative's largest value on the path (the central difference's truncation
    error is about (h w)^2 / 6 < 3e-7 of it for the paths below, w <= 4 pi rad/s, h = 1e-4 s) plus the
    difference's rounding floor, 100 ulp of the differenced quantity over h, plus 1e3 times the smallest
    normal double: a path of a subnormal amplitude (hypothesis found 2.2e-311 m) has derivatives of ~1e-318,
    where floating point keeps no relative precision at all.
    """
    for name in ('alpha', 'beta', 'y_l', 'y_u'):
        for lo, hi in ((name, 'd' + name), ('d' + name, 'dd' + name), ('dd' + name, 'ddd' + name)):
            exact = getattr(r, hi)[1:-1]
            approx = _fd(getattr(r, lo), h)
            lower = getattr(r, lo)
            tol = (1e-5 * np.max(np.abs(exact)) + 100 * np.finfo(float).eps * np.max(np.abs(lower)) / h
                   + 1e3 * np.finfo(float).tiny)
            assert np.max(np.abs(exact - approx)) <= tol, (lo, hi, np.max(np.abs(exact - approx)), tol)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.015, 0.015), st.floats(-0.015, 0.015), st.floats(0.1, 2.0),
                          st.floats(0.0, 2 * math.pi)), min_size=1, max_size=3))
@example(terms=[(2.225073858507e-311, 0.0, 0.25, 0.0)])     # a subnormal amplitude (found by hypothesis in CI)
def test_derivatives_equal_finite_differences_along_random_smooth_paths(terms):
    """Along a random sum of sinusoids about f0 (|p - f0| < 45 mm), the IK's velocity, acceleration and
    jerk equal central differences of position, velocity and acceleration."""
    h = 1e-4
    t = np.arange(0.0, 1.0, h)
    x = np.full_like(t, X0)
    z = np.full_like(t, Z0 + 0.005)
    d = {k: np.zeros_like(t) for k in ('dx', 'dz', 'ddx', 'ddz', 'dddx', 'dddz')}
    for ax, az, f, ph in terms:
        w = 2 * math.pi * f
        s, c = np.sin(w * t + ph), np.cos(w * t + ph)
        x += ax * s
        z += az * s
        for k, v in (('', s), ('d', w * c), ('dd', -w * w * s), ('ddd', -w ** 3 * c)):
            if k:
                d[k + 'x'] += ax * v
                d[k + 'z'] += az * v
    r = ik_array(GEOM, x, z, d['dx'], d['dz'], d['ddx'], d['ddz'], d['dddx'], d['dddz'], t=t)
    _check_chain(r, h)


def test_derivatives_equal_finite_differences_along_the_circle_plan():
    """Along the 1 Hz circle of spec 4.1 (its exact foot derivatives) the stroke derivatives match differences."""
    h = 1e-4
    t = np.arange(0.0, 1.0, h)
    w, rho = 2 * math.pi, 0.04
    s, c = np.sin(w * t), np.cos(w * t)
    r = ik_array(GEOM, X0 + rho * s, Z0 + rho - rho * c, rho * w * c, rho * w * s, -rho * w * w * s,
                 rho * w * w * c, -rho * w ** 3 * c, -rho * w ** 3 * s, t=t)
    _check_chain(r, h)


def test_velocity_matches_the_spec_2_1_closed_form():
    """beta', alpha' and y' equal the printed formulas of spec 2.1 (velocities) at an arbitrary point."""
    x, z, dx, dz = 0.03, -0.93, 0.11, -0.07
    r = ik(GEOM, x, z, dx, dz)
    S = math.sin(r.alpha + r.beta)
    assert r.dbeta == pytest.approx((dx * math.sin(r.alpha) + dz * math.cos(r.alpha)) / (GEOM.hk * S), rel=1e-12)
    assert r.dalpha == pytest.approx((dz * math.cos(r.beta) - dx * math.sin(r.beta)) / (GEOM.kf * S), rel=1e-12)
    psi_l = math.pi - (r.alpha + r.beta) - GEOM.delta
    big_l = r.y_l + GEOM.closed_length_lower
    assert r.dy_l == pytest.approx(GEOM.kl_c * GEOM.kl_r * math.sin(psi_l) * -(r.dalpha + r.dbeta) / big_l,
                                   rel=1e-12)


def test_scalar_and_vectorised_ik_agree():
    """ik (math) and ik_array (numpy) give the same values to rounding at the same samples."""
    rng = np.random.default_rng(3)
    n = 200
    x = X0 + rng.uniform(-0.04, 0.04, n)
    z = Z0 + rng.uniform(0.0, 0.07, n)
    dv = rng.normal(size=(6, n))
    arr = ik_array(GEOM, x, z, *dv)
    for i in range(n):
        one = ik(GEOM, x[i], z[i], *dv[:, i])
        for a, b in zip(one, arr):
            assert a == pytest.approx(b[i], rel=1e-12, abs=1e-15)


# ---------------------------------------------------------------- kernel against the Python/numpy forms


@settings(max_examples=200, deadline=None)
@given(strokes, strokes)
def test_kernel_forward_kinematics_equals_fk(y_l, y_u):
    """angles_from_strokes and foot (njit) equal fk; strokes_from_angles inverts them."""
    a, b = K.angles_from_strokes(G, y_l, y_u)
    p = fk(GEOM, y_l, y_u)
    assert a == pytest.approx(p.alpha, abs=1e-14) and b == pytest.approx(p.beta, abs=1e-14)
    assert K.foot(G, a, b) == (pytest.approx(p.x_f, abs=1e-14), pytest.approx(p.z_f, abs=1e-14))
    back = K.strokes_from_angles(G, a, b)
    assert back == (pytest.approx(y_l, abs=1e-12), pytest.approx(y_u, abs=1e-12))
    r = ik(GEOM, p.x_f, p.z_f)
    assert back == (pytest.approx(r.y_l, abs=1e-12), pytest.approx(r.y_u, abs=1e-12))


@settings(max_examples=100, deadline=None)
@given(strokes, strokes)
def test_kernel_stroke_jacobian_is_the_exact_derivative(y_l, y_u):
    """stroke_jacobian equals central differences of strokes_from_angles (h = 1e-6 rad)."""
    a, b = K.angles_from_strokes(G, y_l, y_u)
    jac = K.stroke_jacobian(G, a, b)
    h = 1e-6
    fa = (np.array(K.strokes_from_angles(G, a + h, b)) - K.strokes_from_angles(G, a - h, b)) / (2 * h)
    fb = (np.array(K.strokes_from_angles(G, a, b + h)) - K.strokes_from_angles(G, a, b - h)) / (2 * h)
    assert np.allclose(jac, (fa[0], fb[0], fa[1], fb[1]), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(strokes, strokes)
def test_foot_jacobian_is_the_derivative_of_fk(y_l, y_u):
    """foot_jacobian equals central differences of fk in the strokes (h = 1e-7 m)."""
    y_l = min(max(y_l, 1e-6), STROKE - 1e-6)
    y_u = min(max(y_u, 1e-6), STROKE - 1e-6)
    jac = foot_jacobian(GEOM, y_l, y_u)
    h = 1e-7
    cols = []
    for dl, du in ((h, 0.0), (0.0, h)):
        hi, lo = fk(GEOM, y_l + dl, y_u + du), fk(GEOM, y_l - dl, y_u - du)
        cols.append([(hi.x_f - lo.x_f) / (2 * h), (hi.z_f - lo.z_f) / (2 * h)])
    assert np.allclose(jac, np.array(cols).T, atol=1e-6)
    many = foot_jacobian(GEOM, np.array([y_l, y_u]), np.array([y_u, y_l]))
    # the array path and the scalar path agree to rounding (numpy's vectorised trigonometry is not libm's
    # bit for bit: a small entry that comes from a cancellation may differ by more than 1e-14 of itself)
    assert many.shape == (2, 2, 2)
    assert np.allclose(many[0], jac, rtol=1e-13, atol=1e-13 * np.abs(jac).max())


@settings(max_examples=100, deadline=None)
@given(strokes, strokes)
def test_leg_points_keep_the_link_lengths(y_l, y_u):
    """leg_points: every link, pin distance and COM offset of spec 1.1 holds, and the cylinder lengths are L."""
    a, b = K.angles_from_strokes(G, y_l, y_u)
    p = np.zeros((K.N_POINTS, 2))
    K.leg_points(G, a, b, p)
    geo = GEOM
    checks = [(K.P_H, K.P_K, geo.hk), (K.P_K, K.P_F, geo.kf), (K.P_H, K.P_LC, geo.hl_c), (K.P_K, K.P_LC, geo.kl_c),
              (K.P_K, K.P_LR, geo.kl_r), (K.P_H, K.P_UC, geo.hu_c), (K.P_H, K.P_UR, geo.hu_r),
              (K.P_H, K.P_CU, geo.hc_u), (K.P_K, K.P_CL, geo.kc_l), (K.P_LC, K.P_CC, geo.cap_to_body_com),
              (K.P_LR, K.P_CP, geo.rod_to_piston_com),
              (K.P_LC, K.P_LR, y_l + geo.closed_length_lower), (K.P_UC, K.P_UR, y_u + geo.closed_length_upper)]
    for i, j, length in checks:
        assert _dist(p[i], p[j]) == pytest.approx(length, abs=1e-12), (i, j)
    assert math.hypot(*p[K.P_UC]) == pytest.approx(geo.au_c, abs=1e-12)          # |a u_c|, anchor at 0
    assert tuple(p[K.P_F]) == pytest.approx(K.foot(G, a, b), abs=1e-15)
    # collinear points: u_r, c_u on h-k; l_r, c_l on k-f; c_c, c_p on l_c-l_r, each on the right side
    for start, mid, end in ((K.P_H, K.P_UR, K.P_K), (K.P_H, K.P_CU, K.P_K), (K.P_K, K.P_LR, K.P_F),
                            (K.P_K, K.P_CL, K.P_F), (K.P_LC, K.P_CC, K.P_LR), (K.P_LR, K.P_CP, K.P_LC)):
        assert _dist(p[start], p[mid]) + _dist(p[mid], p[end]) == pytest.approx(_dist(p[start], p[end]), abs=1e-12)
    # l_c on the posterior (-x) side of h-k, u_c on the +x side of the vertical through h (spec 0.1, 2.1)
    hk_dir = p[K.P_K] - p[K.P_H]
    lc_rel = p[K.P_LC] - p[K.P_H]
    assert hk_dir[0] * lc_rel[1] - hk_dir[1] * lc_rel[0] < 0 < p[K.P_UC, 0] - p[K.P_H, 0]


def test_kernel_runs_inside_another_njit_function():
    """The kernel functions compose inside a caller's @njit function (as in the plant's kernel)."""
    from numba import njit

    @njit
    def round_trip(g, y_l, y_u, out):
        a, b = K.angles_from_strokes(g, y_l, y_u)
        K.leg_points(g, a, b, out)
        return K.strokes_from_angles(g, a, b), K.stroke_jacobian(g, a, b)

    out = np.zeros((K.N_POINTS, 2))
    (yl, yu), jac = round_trip(G, 0.02, 0.045, out)
    assert (yl, yu) == (pytest.approx(0.02, abs=1e-12), pytest.approx(0.045, abs=1e-12))
    assert tuple(out[K.P_F]) == pytest.approx((fk(GEOM, 0.02, 0.045).x_f, fk(GEOM, 0.02, 0.045).z_f), abs=1e-14)
    assert jac[2] == 0.0 and jac[0] == jac[1] < 0


def test_fk_never_returns_nan_beyond_the_triangles():
    """Strokes far outside their range give the straight-triangle pose, never NaN (acos clipped)."""
    for y_l, y_u in ((-1.0, 0.03), (0.03, 1.0), (-1.0, 1.0)):
        p = fk(GEOM, y_l, y_u)
        assert all(math.isfinite(v) for v in p)
        a, b = K.angles_from_strokes(G, y_l, y_u)
        assert math.isfinite(a) and math.isfinite(b)


def test_pack_layout_matches_the_geometry():
    """pack() puts each field and derived constant at its documented G_* index."""
    g = GEOM.pack()
    assert g.shape == (K.G_SIZE,) and g.dtype == np.float64
    assert (g[K.G_HK], g[K.G_KF], g[K.G_KLC], g[K.G_KLR]) == (GEOM.hk, GEOM.kf, GEOM.kl_c, GEOM.kl_r)
    assert (g[K.G_HUC], g[K.G_HUR], g[K.G_XH], g[K.G_ZH]) == (GEOM.hu_c, GEOM.hu_r, GEOM.x_h, GEOM.z_h)
    assert (g[K.G_LL_CLOSED], g[K.G_LU_CLOSED]) == (GEOM.closed_length_lower, GEOM.closed_length_upper)
    assert (g[K.G_DELTA], g[K.G_PHI], g[K.G_TILT]) == (GEOM.delta, GEOM.phi, GEOM.tilt)
    assert (g[K.G_KCL], g[K.G_HCU], g[K.G_LCCC], g[K.G_LRCP]) == (
        GEOM.kc_l, GEOM.hc_u, GEOM.cap_to_body_com, GEOM.rod_to_piston_com)
    assert (g[K.G_STROKE], g[K.G_KNEE_BRANCH]) == (GEOM.stroke, 1.0)
    g[0] = 99.0
    assert GEOM.pack()[0] == GEOM.hk                       # a fresh copy each call


# ---------------------------------------------------------------- alternative hip reading (spec 7 G1)


def test_hip_off_the_anchor_vertical_uses_the_true_anchor_triangle():
    """With h = (65, -175) mm, u_c stays au_c from the anchor and hu_c from h (tilt term), FK(IK) still holds."""
    alt = dataclasses.replace(GEOM, x_h=0.065, z_h=-0.175)
    assert alt.tilt == pytest.approx(math.atan2(-0.065, 0.175), abs=1e-15)
    p = np.zeros((K.N_POINTS, 2))
    K.leg_points(alt.pack(), alt.initial_alpha, alt.initial_beta, p)
    assert math.hypot(*p[K.P_UC]) == pytest.approx(alt.au_c, abs=1e-12)
    assert _dist(p[K.P_UC], p[K.P_H]) == pytest.approx(alt.hu_c, abs=1e-12)
    x, z = alt.rest_foot()
    assert (x / MM, z / MM) == (pytest.approx(65.2, abs=0.05), pytest.approx(-874.8, abs=0.05))
    r = ik(alt, x + 0.01, z + 0.02)
    q = fk(alt, r.y_l, r.y_u)
    assert abs(q.x_f - x - 0.01) < 1e-9 and abs(q.z_f - z - 0.02) < 1e-9


# ---------------------------------------------------------------- refusals (spec 2.6)


def test_refuses_a_point_outside_the_reach_naming_time_and_point():
    """A demand beyond hk + kf raises ConfigError naming the first failing time, point and the reach."""
    t = np.array([0.0, 0.411, 0.412, 0.413])
    z = np.array([Z0, Z0, -1.2, -1.3])
    with pytest.raises(ConfigError) as err:
        ik_array(GEOM, np.zeros(4), z, t=t)
    msg = str(err.value)
    assert 't = 0.412 s' in msg and 'x = 0 m' in msg and 'z = -1.2 m' in msg
    assert 'hf = 920.0 mm outside the reach 120..820 mm' in msg
    with pytest.raises(SimulationError, match='outside the reach'):
        ik(GEOM, 0.0, -1.2)
    with pytest.raises(SimulationError, match='outside the reach'):
        ik(GEOM, GEOM.x_h, GEOM.z_h)                               # foot on the hip: hf = 0
    with pytest.raises(ConfigError, match='at sample 1 '):
        ik_array(GEOM, [0.0, 0.0], [Z0, -0.1])


def test_refuses_a_stroke_outside_its_range_naming_time_and_point():
    """A reachable point that needs y_l > stroke raises naming the lower stroke and its range."""
    # strokes just beyond the range, mapped to their foot points by FK (the FK itself does not refuse)
    beyond = fk(GEOM, STROKE + 1.2e-3, 0.03)
    t = np.array([0.0, 0.25])
    with pytest.raises(ConfigError) as err:
        ik_array(GEOM, [X0, beyond.x_f], [Z0, beyond.z_f], t=t)
    msg = str(err.value)
    assert 't = 0.250 s' in msg and 'lower stroke 61.2 mm outside 0..60 mm' in msg and 'upper' not in msg
    below = fk(GEOM, 0.03, -0.5e-3)
    assert infeasibility(GEOM, below.x_f, below.z_f) == 'upper stroke -0.5 mm outside 0..60 mm'
    exact = fk(GEOM, 0.0, STROKE)
    assert infeasibility(GEOM, exact.x_f, exact.z_f) == ''         # the limits themselves are allowed
    assert STROKE_ROUNDING < 1e-9


def test_refuses_a_point_off_the_mounting_branch():
    """A reachable point with both strokes in range but the upper cylinder past its dead point is refused."""
    psi_u0 = math.pi - GEOM.initial_beta - GEOM.phi                 # rest psi_u, stroke ~30 mm
    beta = math.pi - GEOM.phi + psi_u0                              # psi_u = -psi_u0: same length, flipped side
    alpha = GEOM.initial_alpha + GEOM.initial_beta - beta           # same psi_l as at rest
    x, z = K.foot(G, alpha, beta)
    y_l, y_u = K.strokes_from_angles(G, alpha, beta)
    assert 0 < y_l < STROKE and 0 < y_u < STROKE
    why = infeasibility(GEOM, x, z)
    assert why.startswith('upper cylinder off its mounting branch (psi = -') and 'stroke' not in why
    with pytest.raises(ConfigError, match=r't = 1\.000 s .*upper cylinder off its mounting branch'):
        ik_array(GEOM, [X0, x], [Z0, z], t=[0.0, 1.0])
    with pytest.raises(SimulationError, match='mounting branch'):
        ik(GEOM, x, z)


def test_mirror_knee_branch_is_refused_for_the_thesis_mounting():
    """knee_branch = -1 is honoured: the mirror knee at f0 bends the lower cylinder past its range, refused."""
    mirror = dataclasses.replace(GEOM, knee_branch=-1)
    why = infeasibility(mirror, X0, Z0)
    assert 'lower' in why and why != ''
    with pytest.raises(ConfigError, match="knee on the other side"):
        mirror.validate()


# ---------------------------------------------------------------- schema section


def test_geometry_is_a_schema_section():
    """LegGeometry round-trips through from_dict/to_dict; bad values name their dotted key."""
    data = to_dict(GEOM)
    assert from_dict(LegGeometry, data, 'rig.leg') == GEOM
    with pytest.raises(ConfigError, match="'rig.leg.knee_branch' = 0 must be"):
        from_dict(LegGeometry, dict(data, knee_branch=0), 'rig.leg')
    with pytest.raises(ConfigError, match="'rig.leg.hl_c'"):
        from_dict(LegGeometry, dict(data, hl_c=0.9), 'rig.leg')
    with pytest.raises(ConfigError, match="'rig.leg.closed_length_lower'"):
        from_dict(LegGeometry, dict(data, closed_length_lower=0.25), 'rig.leg')
    with pytest.raises(ConfigError, match=r'initial pose .*: lower stroke 29\.990 mm outside 0\.\.20 mm'):
        from_dict(LegGeometry, dict(data, stroke=0.02), 'rig.leg')
    with pytest.raises(ConfigError, match="'rig.leg.stroke'"):
        from_dict(LegGeometry, dict(data, stroke=-0.06), 'rig.leg')


@pytest.mark.parametrize('name', ['closed_length_lower', 'closed_length_upper'])
def test_a_cylinder_that_cannot_reach_its_full_stroke_is_refused(name):
    """Both bounds of the cylinder triangle hold: a closed length whose full stroke passes a + b is refused
    (the check once read ``not x and y``, so only the lower bound was enforced)."""
    g = LegGeometry()
    a, b = (g.kl_c, g.kl_r) if name == 'closed_length_lower' else (g.hu_c, g.hu_r)
    too_long = a + b - g.stroke / 2            # above |a - b|, but closed + stroke > a + b
    assert abs(a - b) < too_long
    with pytest.raises(ConfigError, match=f"'{name}'.*must lie inside the cylinder triangle"):
        dataclasses.replace(g, **{name: too_long}).validate()
