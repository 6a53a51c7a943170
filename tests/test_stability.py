"""Tests of the extended Routh stability analysis (thesis sec. 3.6-3.8, spec 4)."""
import json
import math

import numpy as np
import pytest

from ehas_control.stability import routh as S
from ehas_control.stability.routh import (CONDITIONS, Failure, Partials, analyze_cycle, coefficients, criterion,
                                          model_functions, operating_points, plot_coefficients, plot_routh,
                                          routh_column, sweep, to_json)
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig

FREQS = (0.1, 0.5, 1.0, 2.0, 3.0)   # thesis sec. 3.8: 0.1-3 Hz
A = 0.02                            # demand amplitude (3.12a)


@pytest.fixture(scope='module')
def rig():
    return load_rig('single_cylinder')


@pytest.fixture(scope='module')
def models(rig):
    act = rig.actuators[0]
    return {t: rig.controller_model(act, t) for t in ('osffpi', 'cffpi')}


@pytest.fixture(scope='module')
def results(rig, models):
    """Sweeps over FREQS for both controllers and the three gain pairs of Fig. 3.6."""
    out = {}
    for ct, m in models.items():
        for kp, ki in ((180.0, 100.0), (5000.0, 100.0), (180.0, 1.0)):
            out[ct, kp, ki] = sweep(m, rig.controller, ct, kp, ki, A, FREQS)
    return out


# ----------------------------------------------------------------------------- Routh logic

def _poly(roots):
    c = np.real(np.poly(roots))
    assert c[0] == pytest.approx(1.0)
    return c[1:]  # a2, a1, a0, a_1


def test_routh_entries_by_hand():
    """F(s) = (s+1)(s+2)(s+3)(s+4) = s^4 + 10 s^3 + 35 s^2 + 50 s + 24: r31 = 30, r41 = 42 (3.14j)."""
    a2, a1, a0, a_1 = _poly([-1, -2, -3, -4])
    assert (a2, a1, a0, a_1) == pytest.approx((10, 35, 50, 24))
    r31, r41 = routh_column(a2, a1, a0, a_1)
    assert float(r31) == pytest.approx(30.0) and float(r41) == pytest.approx(42.0)
    assert all(v.all() for v in criterion(a2, a1, a0, a_1, r31, r41).values())


@pytest.mark.parametrize('roots, stable', [
    ([-1, -2, -3, -4], True),
    ([-0.5 + 5j, -0.5 - 5j, -1 + 2j, -1 - 2j], True),
    ([-0.01 + 30j, -0.01 - 30j, -200, -0.5], True),            # lightly damped, stiff: still stable
    ([0.1 + 3j, 0.1 - 3j, -2, -3], False),                     # all coefficients > 0, yet unstable
    ([0.05 + 2000j, 0.05 - 2000j, -300, -0.6], False),         # hydraulic-like scales, unstable pair
    ([1, -2, -3, -4], False),                                  # a real RHP root: a_1 < 0
])
def test_routh_matches_numpy_roots_for_known_polynomials(roots, stable):
    """(3.15f) on a constant-coefficient quartic agrees with the root locations from numpy.roots."""
    c = _poly(roots)
    r31, r41 = routh_column(*c)
    ok = all(bool(v) for v in criterion(*c, r31, r41).values())
    assert ok is stable
    assert bool(np.max(np.roots(np.r_[1.0, c]).real) < 0) is stable


def test_routh_matches_numpy_roots_on_random_quartics():
    """2000 random positive-coefficient quartics: (3.15f) holds iff every root of numpy.roots has Re < 0."""
    rng = np.random.default_rng(1234)
    c = 10.0 ** rng.uniform(-2, 4, size=(2000, 4)) * np.array([1, 10, 100, 100])
    r31, r41 = routh_column(*c.T)
    ok = np.logical_and.reduce(list(criterion(*c.T, r31, r41).values()))
    for row, verdict in zip(c, ok):
        re = np.max(np.roots(np.r_[1.0, row]).real)
        if abs(re) < 1e-9 * max(1.0, np.abs(np.roots(np.r_[1.0, row])).max()):
            continue  # marginal: numerically undecidable
        assert verdict == (re < 0), (row, re)
    assert 0.05 < ok.mean() < 0.95  # both verdicts are exercised


def test_criterion_flags_non_finite_and_each_condition():
    """A zero a2 (r31 = -inf) fails; the per-condition arrays use the names of CONDITIONS."""
    r31, r41 = routh_column([0.0, 10.0], [35.0, 35.0], [50.0, 50.0], [24.0, 24.0])
    c = criterion([0.0, 10.0], [35.0, 35.0], [50.0, 50.0], [24.0, 24.0], r31, r41)
    assert list(c) == list(CONDITIONS)
    assert not c['a2 > 0'][0] and not c['r31 > 0'][0] and all(v[1] for v in c.values())


# ----------------------------------------------------------------------------- closed form

def test_closed_form_equals_direct_elimination(rig, models):
    """a2..a_1 of the G/H/Kc/Kr/B form equal a direct linear solve of (3.13b-f) for q_p, p_p, p_c, p_r."""
    fns = model_functions(models['osffpi'], 'osffpi')
    kp, ki = 180.0, 100.0
    for op in operating_points(models['osffpi'], rig.controller, 'osffpi', A, 2.0, 16):
        p = fns.partials_analytic(op)
        # unknowns x = (q_p, p_p, p_c, p_r); right-hand sides for the inputs (e'', e', e, int e)
        m = np.array([[1, -p.f2_Pp, -p.f2_Pc, -p.f2_Pr],
                      [-p.f1_Q, 1, 0, 0],
                      [0, -p.f3_Pp, 1, 0],
                      [0, -p.f4_Pp, 0, 1]], dtype=float)
        rhs = np.array([[0, 0, p.f2_V * kp, p.f2_V * ki],            # q_p = f2_V v_b + ...
                        [0, 0, 0, 0],
                        [-p.f3_a, -p.f3_v, -p.f3_y, 0],
                        [-p.f4_a, -p.f4_v, -p.f4_y, 0]], dtype=float)
        x = np.linalg.solve(m, rhs)
        direct = (np.array([p.f5_a, p.f5_v, p.f5_y, 0.0]) - np.array([0, 0, p.f5_V * kp, p.f5_V * ki])
                  - p.f5_Pp * x[1] - p.f5_Pc * x[2] - p.f5_Pr * x[3])   # e''' = direct . (e'', e', e, int e)
        assert coefficients(p, kp, ki) == pytest.approx(tuple(-direct), rel=1e-10)


# ----------------------------------------------------------------------------- partials

@pytest.mark.parametrize('ct', ['osffpi', 'cffpi'])
@pytest.mark.parametrize('freq', [0.5, 2.0])
def test_analytic_partials_match_central_differences(rig, models, ct, freq):
    """Every analytic f_{i,x} equals the central difference with the spec-4.2 steps, in both branches."""
    fns = model_functions(models[ct], ct)
    ops = operating_points(models[ct], rig.controller, ct, A, freq, 40)
    assert {op.extension for op in ops} == {True, False}
    for op in ops:
        pa, pn = fns.partials_analytic(op), fns.partials_numeric(op)
        for name, x, y in zip(Partials._fields, pa, pn):
            assert x == pytest.approx(y, rel=2e-3, abs=1e-12 * max(1.0, abs(y))), (name, op)


@pytest.mark.parametrize('ct', ['osffpi', 'cffpi'])
def test_analytic_and_numeric_coefficients_agree(rig, models, ct):
    """Coefficients and Routh entries along a 1 Hz cycle agree between the two partial methods."""
    ra = analyze_cycle(models[ct], rig.controller, ct, 180.0, 100.0, A, 1.0, 200, method='analytic')
    rn = analyze_cycle(models[ct], rig.controller, ct, 180.0, 100.0, A, 1.0, 200, method='numeric')
    for name in ('a2', 'a1', 'a0', 'a_1', 'r31', 'r41'):
        x, y = getattr(ra, name), getattr(rn, name)
        assert np.max(np.abs(x - y)) <= 1e-4 * np.max(np.abs(x)), name
    assert ra.stable == rn.stable


def test_stribeck_partials_against_friction_derivative(models):
    """CFF f3_v = F_f'(v)/D3 with F_f' = sigma_v - 2|v|(F_s-F_c)/v_s^2 exp(-(v/v_s)^2) (2.2a)."""
    fns = model_functions(models['cffpi'], 'cffpi')
    for v in (1e-3, 5e-3, 2e-2, -4e-3):
        d1 = fns.friction_force(v, v >= 0)[1]
        expect = fns.sigma - 2 * abs(v) * (fns.fs - fns.fc) / fns.vs ** 2 * math.exp(-(v / fns.vs) ** 2)
        assert d1 == pytest.approx(expect, rel=1e-12)


# ----------------------------------------------------------------------------- operating point

@pytest.mark.parametrize('ct', ['osffpi', 'cffpi'])
def test_operating_point_pump_flow_is_consistent(rig, models, ct):
    """P_pf = f1(Q_pf) wherever the feedforward's pump guard is off (the op point of f1_Q, 3.13a)."""
    fns = model_functions(models[ct], ct)
    ops = operating_points(models[ct], rig.controller, ct, A, 1.0, 100)
    for op in ops:
        assert not op.pump_guard
        assert fns.f1(op.q_pump) == pytest.approx(op.p_pump, rel=1e-9)


def test_osff_operating_point_is_quasi_static(rig, models):
    """The OSFF chamber pressures (3.9c-f) are f3, f4 (2.5d-g) at the demand.

    Except at y_d' = 0 exactly, where the OSFF takes sgn(0) = 0 and f3, f4 hold the branch
    sign (+F_c); that shifts the level only, not the partials.
    """
    fns = model_functions(models['osffpi'], 'osffpi')
    ops = operating_points(models['osffpi'], rig.controller, 'osffpi', A, 2.0, 50)
    assert sum(op.v == 0.0 for op in ops) == 1
    for op in ops:
        if op.v == 0.0:
            continue
        assert fns.f3(op.p_pump, op.a, op.v, op.y, op.extension) == pytest.approx(op.p_cap, rel=1e-9)
        assert fns.f4(op.p_pump, op.a, op.v, op.y, op.extension) == pytest.approx(op.p_rod, rel=1e-9)


# ----------------------------------------------------------------------------- thesis findings

def test_osffpi_180_100_satisfies_criterion_over_0p1_to_3_hz(results):
    """K_P 180, K_I 100: every condition of (3.15f) holds over the whole cycle at 0.1-3 Hz (sec. 3.8)."""
    for r in results['osffpi', 180.0, 100.0]:
        assert r.stable, (r.frequency, r.describe())
        assert r.failures == [] and r.notes == []
        assert all(v.all() for v in r.conditions.values())
        assert to_json(r)['stable'] is True


def test_osffpi_magnitudes_comparable_with_reference_table(results):
    """Coefficient ranges at K_P 180 are of the magnitude of spec table 4.6 (reference simulations)."""
    res = results['osffpi', 180.0, 100.0]
    lo = {k: min(float(getattr(r, k).min()) for r in res) for k in ('a2', 'a1', 'a0', 'a_1', 'r31', 'r41')}
    hi = {k: max(float(getattr(r, k).max()) for r in res) for k in ('a2', 'a1', 'a0', 'a_1', 'r31', 'r41')}
    ref = {'a2': (1.89e2, 3.39e2), 'a1': (3.9e6, 4.0e6), 'a0': (3.75e7, 4.33e7), 'a_1': (2.0e7, 2.4e7),
           'r31': (3.7e6, 3.9e6)}
    for k, (rlo, rhi) in ref.items():
        assert rlo / 1.5 < lo[k] and hi[k] < rhi * 1.5, (k, lo[k], hi[k])
        assert round(math.log10(lo[k])) == round(math.log10(rlo)), k
    for r in res:  # r41 'about a0'
        assert np.allclose(r.r41, r.a0, rtol=0.02)
    # a2 is frequency independent in extension, grows with frequency in retraction (Fig. 3.7e)
    a2_max = [float(r.a2.max()) for r in res]
    assert a2_max == sorted(a2_max) and a2_max[-1] > 1.3 * a2_max[0]


@pytest.mark.parametrize('ct', ['osffpi', 'cffpi'])
def test_kp_5000_makes_r31_negative(results, ct):
    """K_P 5000, K_I 100: r31 < 0 over part of the cycle at every frequency, r41 > 0 (Figs. 3.8, 3.9)."""
    for r in results[ct, 5000.0, 100.0]:
        assert r.r31.min() < 0 and not r.stable
        assert 'r31 > 0' in [f.condition for f in r.failures]
        assert r.conditions['r41 > 0'].all()
    if ct == 'osffpi':
        res = {r.frequency: r for r in results[ct, 5000.0, 100.0]}
        for f in (0.1, 0.5, 1.0):       # table 4.6: negative over the whole cycle
            assert (res[f].r31 < 0).all()
        for f in (2.0, 3.0):            # ... and over part of it
            assert (res[f].r31 < 0).any() and (res[f].r31 > 0).any()
            assert 1.5e8 < res[f].a0.min() and res[f].a0.max() < 1.5e9


def test_osffpi_ki_1_also_satisfies_criterion(results):
    """K_I only scales a_1 (A4): K_P 180, K_I 1 passes as well."""
    assert all(r.stable for r in results['osffpi', 180.0, 1.0])
    r100, r1 = results['osffpi', 180.0, 100.0][2], results['osffpi', 180.0, 1.0][2]
    assert np.allclose(r1.a_1 * 100.0, r100.a_1, rtol=1e-12) and np.allclose(r1.a2, r100.a2)


def test_cffpi_verdict_and_its_cause(rig, models, results, capsys):
    """CFFPI, K_P 180 / K_I 100, reported; where it fails, the cause is the Stribeck slope in f5.

    With the Stribeck term in d F_f/dt (spec 1.6, 4.1) the linearised friction has a negative
    slope F_f'(v) < 0 for roughly 0.04 v_s < |v| < 1.9 v_s around every velocity reversal,
    which is negative damping: a2 < 0 there. The test pins that explanation (a2 < 0 exactly where
    -f5_a dominates) and checks that without the Stribeck rate (f5 as printed in 2.5l,m) the
    criterion holds wherever the CFF's operating point is smooth.
    """
    res = results['cffpi', 180.0, 100.0]
    with capsys.disabled():
        print()
        for r in res:
            print(f'  CFFPI 180/100 {r.frequency:4g} Hz: {"stable" if r.stable else "NOT stable"}; '
                  + '; '.join(r.describe()[:2]) + ('; ' + '; '.join(r.notes) if r.notes else ''))
    fns = model_functions(models['cffpi'], 'cffpi')
    for r in res:
        if r.stable:
            continue
        if r.notes:                 # non-smooth feedforward operating point: the CFF's own artefact
            continue
        bad = ~r.conditions['a2 > 0']
        assert bad.any()
        slope = np.array([fns.friction_force(v, v >= 0)[1] for v in r.op['v']])
        assert (slope[bad] < 0).all()                              # only in the Stribeck negative slope
        v_bad = np.abs(r.op['v'][bad])
        assert v_bad.max() < 2.0 * fns.vs and v_bad.min() > 0.03 * fns.vs
        # every violation of (3.15f) lies within one sample of an a2 <= 0 sample (a0/a2 blows up at the crossing)
        near = bad | np.roll(bad, 1) | np.roll(bad, -1)
        for f in r.failures:
            assert near[~r.conditions[f.condition]].all(), f.text
    for f in FREQS:
        rv = analyze_cycle(models['cffpi'], rig.controller, 'cffpi', 180.0, 100.0, A, f,
                           friction_dynamics='viscous')
        if not rv.notes:
            assert rv.stable, (f, rv.describe())


def test_osffpi_friction_dynamics_switch_is_inert(rig, models):
    """For the simple friction (2.2b) the 'viscous' and 'full' friction rates coincide."""
    a = analyze_cycle(models['osffpi'], rig.controller, 'osffpi', 180.0, 100.0, A, 1.0, 100)
    b = analyze_cycle(models['osffpi'], rig.controller, 'osffpi', 180.0, 100.0, A, 1.0, 100,
                      friction_dynamics='viscous')
    assert np.array_equal(a.a2, b.a2) and np.array_equal(a.a1, b.a1)


# ----------------------------------------------------------------------------- results, JSON, plots

def test_failure_intervals_cyclic_runs():
    """Runs of violations become phase intervals; a run through phase 0 wraps (start > end)."""
    bad = np.zeros(10, dtype=bool)
    bad[[0, 1, 4, 5, 6, 9]] = True
    assert S._runs(bad) == [(0.4, 0.6), (0.9, 0.1)]
    assert S._runs(np.ones(4, dtype=bool)) == [(0.0, 1.0)]
    assert S._runs(np.zeros(4, dtype=bool)) == []
    assert Failure('r31 > 0', [(0.23, 0.41)]).text == 'r31 <= 0 over 0.230-0.410 of the cycle'
    assert str(Failure('a2 > 0', [(0.0, 1.0)])) == 'a2 <= 0 over the whole cycle'


def test_to_json_round_trip(results):
    """to_json is JSON-serialisable and carries verdict, failures and the coefficient ranges."""
    r = results['osffpi', 5000.0, 100.0][3]
    d = json.loads(json.dumps(to_json(r), allow_nan=False))
    assert d['stable'] is False and d['controller'] == 'osffpi' and d['kp'] == 5000.0
    assert any(f['condition'] == 'r31 > 0' and f['intervals'] for f in d['failures'])
    assert set(d['summary']) == {'a2', 'a1', 'a0', 'a_1', 'r31', 'r41'}
    assert d['summary']['r31']['min'] == pytest.approx(float(r.r31.min()))
    assert d['summary']['a0']['max'] == pytest.approx(float(r.a0.max()))


def test_result_arrays_and_phase(results):
    """Results sample one cycle at phases i/N (N = 400 by default)."""
    r = results['osffpi', 180.0, 100.0][2]
    assert r.points == 400 and r.t.shape == r.a2.shape == r.r41.shape == (400,)
    assert r.phase[0] == 0.0 and r.phase[-1] == pytest.approx(399 / 400)
    assert set(r.conditions) == set(CONDITIONS)


def test_plots_are_written(tmp_path, results):
    """Figs. 3.7-3.9 analogues: PNG files are produced with the Agg canvas."""
    res = results['osffpi', 180.0, 100.0] + results['cffpi', 180.0, 100.0]
    p1 = plot_coefficients(res, tmp_path / 'coef.png')
    p2 = plot_routh(results['osffpi', 180.0, 100.0] + results['osffpi', 5000.0, 100.0], tmp_path / 'routh.png')
    for p in (p1, p2):
        with open(p, 'rb') as fh:
            assert fh.read(8) == b'\x89PNG\r\n\x1a\n'
    with pytest.raises(ConfigError):
        plot_routh([], tmp_path / 'x.png')


def test_bad_arguments_raise_config_error(rig, models):
    """Unknown controller type, method, friction rate or too few points are rejected by name."""
    m = models['osffpi']
    with pytest.raises(ConfigError, match='controller_type'):
        analyze_cycle(m, rig.controller, 'pi', 180.0, 100.0, A, 1.0)
    with pytest.raises(ConfigError, match='method'):
        analyze_cycle(m, rig.controller, 'osffpi', 180.0, 100.0, A, 1.0, method='exact')
    with pytest.raises(ConfigError, match='friction_dynamics'):
        analyze_cycle(m, rig.controller, 'osffpi', 180.0, 100.0, A, 1.0, friction_dynamics='none')
    with pytest.raises(ConfigError, match='points'):
        analyze_cycle(m, rig.controller, 'osffpi', 180.0, 100.0, A, 1.0, points=2)
    with pytest.raises(ConfigError, match='frequency'):
        analyze_cycle(m, rig.controller, 'osffpi', 180.0, 100.0, A, 0.0)


# ----------------------------------------------------------------------------- closed-loop check (issue 4)

from ehas_bringup.reports import stability_check as SC  # noqa: E402
from ehas_bringup.reports.stability_check import (DEFAULT_THRESHOLDS, Thresholds, agreement, closed_loop_check,  # noqa: E402
                                                  envelope, oscillation_metrics, overall_agreement, plot_closed_loop)
from ehas_plant.errors import SimulationError                                        # noqa: E402

DT = 1e-3
FAST_VALVE = {'spool_bandwidth': 200.0, 'overlap_voltage': 0.0}   # near-ideal valve: the criterion's assumption


@pytest.fixture(scope='module')
def closed(rig):
    """Short closed-loop runs (2 cycles, the first skipped) of the cases the tests below classify."""
    runs = {}
    for key, (ct, kp, freq, eff) in {
            'osffpi180': ('osffpi', 180.0, 1.0, None), 'osffpi2500': ('osffpi', 2500.0, 1.0, None),
            'osffpi5000': ('osffpi', 5000.0, 1.0, None), 'cffpi180': ('cffpi', 180.0, 1.0, None),
            'fast180': ('osffpi', 180.0, 1.0, FAST_VALVE), 'fast5000': ('osffpi', 5000.0, 1.0, FAST_VALVE),
    }.items():
        runs[key] = closed_loop_check(rig, ct, kp, 100.0, freq, cycles=2.0, effects=eff)
    return runs


def _square_error(freq, cycles, level=0.5e-3):
    """A demand-locked, square-ish tracking error (friction/integrator steps at the reversals) [m]."""
    t = np.arange(int(round(cycles / freq / DT))) * DT
    return t, level * np.tanh(5.0 * np.sin(2 * np.pi * freq * t))


def test_oscillation_detector_responds_to_an_injected_limit_cycle():
    """Period-count test: a 14 Hz, 0.5 mm oscillation during extension is found; the bare error is not."""
    f, fo = 0.2, 14.0
    t, base = _square_error(f, 2)
    noise = np.random.default_rng(0).normal(0.0, 3e-6, t.size)       # LVDT-like noise
    ext = (t * f) % 1.0 < 0.5
    osc = np.where(ext, 0.5e-3 * np.sin(2 * np.pi * fo * t), 0.0)
    clean = oscillation_metrics(base + noise, DT, f, A)
    hit = oscillation_metrics(base + noise + osc, DT, f, A)
    assert clean['test'] == hit['test'] == 'period count'
    assert not clean['oscillating'] and clean['hf_power_fraction'] < 0.01
    assert hit['oscillating'] and hit['dominant_frequency'] == pytest.approx(fo, abs=0.5)
    assert hit['periods_above']['extension'] > 0.9 * fo / (2 * f)
    assert hit['periods_above']['retraction'] < 0.1 * hit['periods_above']['extension']   # only the envelope's spill


def test_oscillation_detector_rejects_a_decaying_ring_down():
    """A zeta = 0.1 ring-down after every reversal carries high-frequency power but is not sustained."""
    f, fo, zeta = 0.2, 14.0, 0.1
    t, base = _square_error(f, 2, level=0.2e-3)
    w = 2 * np.pi * fo
    ring = np.zeros_like(t)
    for t0 in np.arange(0.0, t[-1], 0.5 / f):                          # reversals at phases 0 and 0.5
        s = t - t0
        ring += np.where(s >= 0, 0.5e-3 * np.exp(-zeta * w * np.clip(s, 0, None)) * np.sin(w * s), 0.0)
    m = oscillation_metrics(base + ring, DT, f, A)
    assert m['hf_power_fraction'] >= DEFAULT_THRESHOLDS.osc_power_fraction      # the power-share guard passes ...
    assert max(m['periods_above'].values()) < DEFAULT_THRESHOLDS.osc_min_cycles  # ... the period count does not
    assert not m['oscillating']
    sustained = oscillation_metrics(base + 0.5e-3 * np.sin(w * t), DT, f, A)     # same amplitude, not decaying
    assert sustained['oscillating']


def test_oscillation_detector_power_share_regime():
    """At 2 Hz a stroke holds < 12 periods of 14 Hz: the power-share test decides, both ways."""
    f = 2.0
    t = np.arange(int(round(2 / f / DT))) * DT
    base = 1e-3 * np.sin(2 * np.pi * f * t) + 0.2e-3 * np.sin(6 * np.pi * f * t)   # lag error + 3rd harmonic
    osc = 0.8e-3 * np.sin(2 * np.pi * 14.0 * t)
    a, b = oscillation_metrics(base, DT, f, A), oscillation_metrics(base + osc, DT, f, A)
    assert a['test'] == b['test'] == 'power share'
    assert not a['oscillating'] and b['oscillating']
    tiny = oscillation_metrics(base * 1e-3 + osc * 1e-3, DT, f, A)   # oscillation-dominated but below 0.1 mm
    assert tiny['hf_power_fraction'] > 0.25 and not tiny['oscillating']


def test_envelope_and_threshold_validation():
    """The sliding rms of a sine is A/sqrt(2); bad thresholds and unknown rig effects are rejected."""
    x = 2.0 * np.sin(2 * np.pi * np.arange(2000) / 50.0)
    assert envelope(x, 100)[100:-100] == pytest.approx(np.full(1800, 2.0 / math.sqrt(2)), rel=1e-9)
    with pytest.raises(ConfigError):
        Thresholds(osc_power_fraction=1.5)
    with pytest.raises(ConfigError):
        Thresholds(settle_cycles=-1.0)
    with pytest.raises(ConfigError, match='spool_bandwith'):
        SC.with_effects(load_rig('single_cylinder'), {'spool_bandwith': 1.0})
    with pytest.raises(ConfigError, match='rig.effects.spool_bandwidth'):
        SC.with_effects(load_rig('single_cylinder'), {'spool_bandwidth': -5.0})
    fast = SC.with_effects(load_rig('single_cylinder'), FAST_VALVE).actuators[0].effects
    assert fast.spool_bandwidth == 200.0 and fast.overlap_voltage == 0.0


def test_closed_loop_osffpi_180_is_bounded_without_oscillation(closed, results):
    """OSFFPI 180/100 at 1 Hz: bounded, no sustained oscillation, no saturation; agrees with (3.15f)."""
    r = closed['osffpi180']
    assert r.failure is None and r.bounded and not r.oscillating and not r.saturating
    assert r.saturation < DEFAULT_THRESHOLDS.saturation_fraction and r.stop_strikes == 0
    assert r.max_abs_error < 0.5 * A and r.max_chamber_pressure < r.pressure_limit
    assert r.hf_power_fraction < DEFAULT_THRESHOLDS.osc_power_fraction_short
    crit = results['osffpi', 180.0, 100.0][FREQS.index(1.0)]
    assert agreement(crit.stable, r)['verdict'] == 'agree (stable)'


def test_closed_loop_osffpi_5000_is_a_bounded_saturated_limit_cycle(closed, results):
    """OSFFPI 5000/100 at 1 Hz: r31 < 0 and the rig runs a bounded ~14 Hz limit cycle at the +-10 V limit."""
    r = closed['osffpi5000']
    assert r.bounded and r.oscillating and r.saturating
    assert r.saturation > 0.3 and r.hf_power_fraction > 0.5
    assert 10.0 <= r.dominant_frequency <= 20.0            # the spool-lag loop mode, not the ~300 Hz resonance
    assert r.max_abs_error < A                              # contained, as in the thesis' Fig. 3.6
    assert r.indices['IAE'] > closed['osffpi180'].indices['IAE'] * 0.5   # no better tracking than 180 V/m
    crit = results['osffpi', 5000.0, 100.0][FREQS.index(1.0)]
    a = agreement(crit.stable, r)
    assert a['verdict'] == 'agree (unstable)' and not a['conservative']


def test_closed_loop_oscillates_where_the_criterion_still_holds(rig, models, closed):
    """OSFFPI 2500/100 at 1 Hz: (3.15f) holds, the rig with its 15 Hz spool lag oscillates (criterion optimistic)."""
    crit = analyze_cycle(models['osffpi'], rig.controller, 'osffpi', 2500.0, 100.0, A, 1.0)
    r = closed['osffpi2500']
    assert crit.stable and r.bounded and r.oscillating
    a = agreement(crit.stable, r)
    assert a['optimistic'] and not a['agree'] and a['verdict'] == 'optimistic'


def test_closed_loop_cffpi_180_criterion_is_conservative(closed, results):
    """CFFPI 180/100 at 1 Hz: (3.15f) fails near the reversals (Stribeck slope) but the run is bounded and calm."""
    r = closed['cffpi180']
    crit = results['cffpi', 180.0, 100.0][FREQS.index(1.0)]
    assert not crit.stable and r.bounded and not r.oscillating
    a = agreement(crit.stable, r)
    assert a['conservative'] and a['verdict'] == 'conservative'
    summary = overall_agreement([1.0], [a])
    assert summary['conservative'] and summary['conservative_at_hz'] == [1.0] and not summary['agree']


def test_fast_valve_runs_5000_without_oscillation(closed, results):
    """With a 200 Hz spool and no overlap 5000 V/m is bounded, calm and tracks better than 180 V/m (cf. Fig. 3.6)."""
    fast, slow = closed['fast5000'], closed['fast180']
    assert fast.bounded and not fast.oscillating and not fast.saturating
    assert fast.indices['IAE'] < slow.indices['IAE']
    crit = results['osffpi', 5000.0, 100.0][FREQS.index(1.0)]
    assert agreement(crit.stable, fast)['verdict'] == 'conservative'


def test_simulation_failure_counts_as_unbounded(rig, monkeypatch):
    """A run the simulator stops (non-finite state) is reported unbounded, with its message."""
    def boom(_rig, **_kw):
        raise SimulationError('plant state is nan')
    monkeypatch.setattr(SC, 'simulate', boom)
    r = closed_loop_check(rig, 'osffpi', 180.0, 100.0, 1.0, cycles=2.0)
    assert not r.bounded and r.unstable and r.failure == 'plant state is nan'
    d = json.loads(json.dumps(r.to_json(), allow_nan=False))
    assert d['verdict'] == 'unbounded' and d['indices']['IAE'] is None
    assert agreement(True, r)['verdict'] == 'optimistic'


def test_closed_loop_json_and_plot(closed, tmp_path):
    """to_json is strict JSON without the arrays; plot_closed_loop writes a PNG."""
    d = json.loads(json.dumps(closed['osffpi5000'].to_json(), allow_nan=False))
    assert d['verdict'] == 'bounded, sustained oscillation, saturating' and 'error' not in d
    assert set(d['periods_above']) == {'extension', 'retraction'}
    p = plot_closed_loop([closed['osffpi180'], closed['osffpi5000']], tmp_path / 'cl.png')
    with open(p, 'rb') as fh:
        assert fh.read(8) == b'\x89PNG\r\n\x1a\n'


def test_cli_stability_sets_simulation_beside_criterion(capsys):
    """`ehas stability --json` carries a closed_loop object per frequency and an overall agreement."""
    from ehas_bringup.cli import main
    assert main(['stability', '--kp', '180', '--freq', '1', '--sim-cycles', '2', '--no-plots', '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    cl = d['per_frequency'][0]['closed_loop']
    assert cl['bounded'] is True and cl['agreement']['verdict'] == 'agree (stable)'
    assert d['agreement']['agree'] is True and d['agreement']['conservative'] is False
    assert d['closed_loop_settings']['cycles'] == 2.0
    assert main(['stability', '--freq', '1', '--no-closed-loop', '--no-plots', '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert 'closed_loop' not in d['per_frequency'][0] and 'agreement' not in d
    assert main(['stability', '--freq', '1', '--effect', 'spool_bandwidth', '--no-plots']) == 2
