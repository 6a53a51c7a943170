"""Tests of the offline parameter identification (thesis sec. 3.5): model, cost Is (3.12d), RCGA, DE.

The identification recording is a PI run (1.5 Hz, 20 mm, K_P 180, K_I 100, 3 cycles)
of the ``single_cylinder_model`` rig, whose emulated plant has exactly the OSFF
identification model's structure and known true values (Table 3.3 bounds).
"""
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ehas_bringup.simulator import simulate
from ehas_control import identification as idn
from ehas_plant.rig import load_rig

#: (3.12c) order: Fc, sigma_v, V0c, V0r, Qc, Pci -> HydraulicModel fields
OSFF_FIELDS = (('friction', 'coulomb'), ('friction', 'viscous'), ('cylinder', 'dead_volume_cap'),
               ('cylinder', 'dead_volume_rod'), ('pump', 'characteristic_flow'), ('pump', 'cutin_pressure'))


def true_vector(plant):
    return np.array([getattr(getattr(plant, g), f) for g, f in OSFF_FIELDS])


@pytest.fixture(scope='module')
def model_rig():
    return load_rig('single_cylinder_model').with_options(controller='pi', frequency=1.5, cycles=3, kp=180.0,
                                                          ki=100.0, amplitude=0.02)


@pytest.fixture(scope='module')
def recording(model_rig):
    return simulate(model_rig)


@pytest.fixture(scope='module')
def problem(model_rig, recording):
    return idn.problem_from_run(model_rig, recording, 'osff')


@pytest.fixture(scope='module')
def truth(model_rig):
    return true_vector(model_rig.actuators[0].plant)


@pytest.fixture(scope='module')
def short_problem(problem):
    """The first 0.3 s only: cheap, for the GA mechanics tests."""
    n = 300
    return replace(problem, voltage=problem.voltage[:n], y_measured=problem.y_measured[:n])


# ----------------------------------------------------------------------------- rig and problem

def test_model_rig_has_the_identification_structure(model_rig, truth):
    act = model_rig.actuators[0]
    plant, fx, sn = act.plant, act.effects, act.sensors
    assert (plant.friction_model, plant.leakage_model) == ('coulomb', 'orifice')
    assert fx.overlap_voltage == 0.0
    assert sn.lvdt_noise == sn.pressure_noise == sn.flow_noise == 0.0
    # the spool lag 2 zeta / omega_n is far below a tick; RK4 with the plant step stays stable
    assert 2 * fx.spool_damping / (2 * math.pi * fx.spool_bandwidth) < 2e-5
    assert 2 * math.pi * fx.spool_bandwidth * model_rig.timing.plant_substep < 2.0
    # known values (Table 3.1) as the rig's OSFF model; true decision values in bounds, not the means
    osff = act.models['osff']
    assert plant.cylinder.mass == osff.cylinder.mass and plant.valve == osff.valve
    assert plant.pump.nominal_flow == osff.pump.nominal_flow and plant.bulk_modulus == osff.bulk_modulus
    for prm, x in zip(idn.OSFF_PARAMETERS, truth):
        assert prm.lower < x < prm.upper, prm.name
        assert x != pytest.approx(prm.thesis_mean, rel=1e-3), prm.name


def test_decision_vectors_follow_the_tables():
    assert [p.name for p in idn.OSFF_PARAMETERS] == ['Fc', 'sigma_v', 'V0c', 'V0r', 'Qc', 'Pci']      # (3.12c)
    assert [p.name for p in idn.CFF_PARAMETERS] == ['Fs', 'Fc', 'vs', 'sigma_v', 'V0c', 'V0r', 'Ql0', 'Ql1',
                                                    'a_l', 'Pci', 'Qc']                               # (3.12b)
    b = {p.name: (p.lower, p.upper) for p in idn.OSFF_PARAMETERS}
    assert b['V0c'] == pytest.approx((3.0e-4, 3.5e-4)) and b['V0r'] == pytest.approx((2.8e-4, 3.2e-4))
    assert b['Qc'] == pytest.approx((1.25e-4, 3.45e-4)) and b['Pci'] == pytest.approx((12e6, 13e6))
    c = {p.name: (p.lower, p.upper) for p in idn.CFF_PARAMETERS}
    assert c['vs'] == pytest.approx((1e-3, 7e-3)) and c['Ql0'] == pytest.approx((2.5e-6, 4.17e-6))
    assert c['Ql1'] == pytest.approx((0.415e-6, 1.25e-6)) and c['a_l'] == pytest.approx((0.0008, 0.002))
    for p in idn.OSFF_PARAMETERS + idn.CFF_PARAMETERS:
        assert p.lower <= p.thesis_mean <= p.upper, p.name


def test_problem_from_run_and_model_for(problem, model_rig, recording, truth):
    assert problem.dt == pytest.approx(1e-3) and len(problem.voltage) == 2000     # 3 cycles at 1.5 Hz
    np.testing.assert_array_equal(problem.voltage, recording['coil'][:2000])
    np.testing.assert_array_equal(problem.y_measured, recording['y'][:2000])
    m = problem.model_for(truth)
    plant = model_rig.actuators[0].plant
    assert true_vector(m) == pytest.approx(truth, rel=0, abs=0)
    assert m.valve == plant.valve and m.cylinder == plant.cylinder and m.pump == plant.pump
    assert m.friction.coulomb == plant.friction.coulomb and m.friction_model == 'coulomb'
    # the packed candidate equals the packed replaced model: same cost
    assert problem.cost(truth[None])[0] == problem.cost_of_model(m)
    with pytest.raises(ValueError):
        idn.problem_from_run(model_rig.with_options(pump_mode='fd'), recording, 'osff')
    with pytest.raises(ValueError):
        idn.problem_from_run(model_rig, recording, 'osff', cycles=4)
    with pytest.raises(ValueError):
        idn.problem_from_run(model_rig, recording, 'nonsense')


def test_cff_problem_uses_stribeck_and_bell(model_rig, recording):
    p = idn.problem_from_run(model_rig, recording, 'cff')
    means = np.array([q.thesis_mean for q in idn.CFF_PARAMETERS])
    m = p.model_for(means)
    assert (m.friction_model, m.leakage_model) == ('stribeck', 'bell')
    assert (m.friction.static, m.friction.stribeck_velocity) == (85.0, pytest.approx(5.17e-3))
    assert m.valve.bell_leak_amplitude == pytest.approx(3.72e-6) and m.pump.cutin_pressure == 12.77e6
    c = p.cost(means[None])[0]
    assert math.isfinite(c) and c == p.cost_of_model(m)
    # a different structure is a different model: the OSFF model with the same common values differs
    assert c != idn.problem_from_run(model_rig, recording, 'osff').cost_of_model(replace(
        m, friction_model='coulomb', leakage_model='orifice'))


def test_true_parameters_cost_is_quantisation_only(problem, recording, model_rig, truth):
    """On a model-structure recording the true vector leaves only the A/D rounding of y (and the 16 us spool)."""
    floor = problem.dt * np.sum(np.abs(recording['y'][:2000] - recording['true_y'][:2000]))
    assert floor == pytest.approx(problem.quantisation_floor, rel=0.2)       # ~LSB/4 mean rounding error
    c_true = problem.cost(truth[None])[0]
    assert c_true < 1.6 * floor
    assert c_true == problem.cost_of_model(model_rig.actuators[0].plant)
    sim = problem.simulate(truth)
    assert np.max(np.abs(sim['y'] - recording['true_y'][:2000])) < 10e-6
    assert float(sim['Is']) == pytest.approx(c_true, rel=1e-9)
    # the identified means of Table 3.3 are a much worse fit
    means = np.array([p.thesis_mean for p in idn.OSFF_PARAMETERS])
    assert problem.cost(means[None])[0] > 50 * c_true


def test_integrator_matches_thesis_euler(problem):
    """RK4 at h = tick (1 ms) gives the Is of the thesis' Euler at 1e-5 s to < 1 % over the bounds."""
    rng = np.random.default_rng(5)
    X = problem.lower + rng.random((12, problem.dimension)) * (problem.upper - problem.lower)
    fast = problem.cost(X)
    euler = replace(problem, substeps=100, method='euler').cost(X)
    assert np.all(np.isfinite(fast)) and np.all(np.isfinite(euler))
    assert np.max(np.abs(fast / euler - 1.0)) < 0.01


def test_nonfinite_or_unphysical_candidates_cost_inf(short_problem):
    x = np.array([p.thesis_mean for p in idn.OSFF_PARAMETERS])
    X = np.tile(x, (5, 1))
    X[1, 0] = np.nan
    X[2, 3] = np.inf
    X[3, 2] = -1e-4                      # negative cap volume
    X[4, 4] = 0.0                        # Q_c = 0: pump curve undefined
    c = short_problem.cost(X)
    assert math.isfinite(c[0])
    assert np.all(c[1:] == np.inf) and not np.any(np.isnan(c))
    # a simulation that blows up: a vanishing moving mass makes the fixed-step integration diverge
    mass = idn.DecisionParameter('m', 'cylinder.mass', 1e-9, 10.0, 'kg', 'kg', 1.0, 2.5, 0.0, 0.0)
    p2 = replace(short_problem, parameters=(mass,))
    c2 = p2.cost(np.array([[2.5], [1e-9]]))
    assert math.isfinite(c2[0]) and c2[1] == np.inf


# ----------------------------------------------------------------------------- GA operators

def test_blx_interval_and_offspring_respect_bounds():
    lo, hi = np.array([0.0, 0.0]), np.array([10.0, 4.2])
    a, b = np.array([1.0, 5.0]), np.array([3.0, 4.0])
    ilo, ihi = idn.blx_interval(a, b, lo, hi, 0.5)
    np.testing.assert_allclose(ilo, [0.0, 3.5])          # 1 - 0.5*2 = 0 ; 4 - 0.5*1 = 3.5
    np.testing.assert_allclose(ihi, [4.0, 4.2])          # 3 + 1 = 4 ; 5 + 0.5 = 5.5 -> clipped 4.2
    rng = np.random.default_rng(0)
    kids = np.array([idn.blx_alpha(a, b, lo, hi, 0.5, rng) for _ in range(4000)]).reshape(-1, 2)
    assert np.all(kids >= ilo) and np.all(kids <= ihi)
    assert kids[:, 0].min() < 0.05 and kids[:, 0].max() > 3.95          # fills the widened interval
    # in the middle of the bounds the interval is [min - I/2, max + I/2]
    ilo, ihi = idn.blx_interval(np.array([4.0]), np.array([6.0]), np.array([0.0]), np.array([10.0]), 0.5)
    assert (ilo[0], ihi[0]) == (3.0, 7.0)


def test_ga_keeps_every_candidate_in_bounds(short_problem):
    st = idn.GASettings(max_generations=6, window=100)
    run = idn._Run(short_problem, st, np.random.default_rng(3))
    idn._evaluate(short_problem, [run])
    run.accept()
    lo, hi = short_problem.lower, short_problem.upper
    for _ in range(6):
        run.breed()
        assert np.all(run.pop >= lo) and np.all(run.pop <= hi)
        idn._evaluate(short_problem, [run])
        run.accept()
    x, _ = idn.nonuniform_mutation(np.tile(lo, (200, 1)), lo, hi, 1, 100, 1.0, 2.0, np.random.default_rng(1))
    assert np.all(x >= lo) and np.all(x <= hi)
    res = idn.run_ga(short_problem, seed=1, settings=st)
    assert np.all(res.best >= lo) and np.all(res.best <= hi)
    assert np.all(np.diff(res.history) <= 0.0)                       # elitism: min Is never rises
    assert res.best_cost == pytest.approx(short_problem.cost(res.best[None])[0], rel=0, abs=0)


def test_roulette_picks_better_candidates_more_often():
    rng = np.random.default_rng(2)
    cost = np.array([1.0, 2.0, 4.0, 8.0, np.inf])
    f = idn.fitness_from_cost(cost, 'inverse')
    np.testing.assert_allclose(f, [1.0, 0.5, 0.25, 0.125, 0.0])       # (min Is / Is): 1/Is up to a factor
    counts = np.bincount(idn.roulette_select(f, 40000, rng), minlength=5) / 40000
    np.testing.assert_allclose(counts[:4], np.array([8, 4, 2, 1]) / 15, atol=0.01)
    assert counts[4] == 0.0
    fr = idn.fitness_from_cost(cost, 'rank')
    np.testing.assert_array_equal(fr, [5, 4, 3, 2, 0])
    counts = np.bincount(idn.roulette_select(fr, 40000, rng), minlength=5)
    assert counts[0] > counts[1] > counts[2] > counts[3] > 0 and counts[4] == 0
    # all-infinite population: uniform selection, no crash
    assert idn.roulette_select(idn.fitness_from_cost(np.full(4, np.inf)), 10, rng).max() < 4


def test_mutation_probability_and_step_decay():
    probs = [idn.mutation_probability(g, 100, 0.5, 0.1) for g in (0, 25, 50, 100)]
    assert probs[0] == 0.5 and probs[-1] == pytest.approx(0.1) and np.all(np.diff(probs) < 0)
    lo, hi = np.zeros(3), np.ones(3)
    x = np.full((5000, 3), 0.5)
    steps = []
    for g in (1, 30, 60, 90, 100):
        y, mask = idn.nonuniform_mutation(x, lo, hi, g, 100, 1.0, 4.0, np.random.default_rng(g))
        assert mask.all()
        steps.append(np.mean(np.abs(y - x)))
    assert np.all(np.diff(steps) < 0) and steps[0] > 0.2 and steps[-1] == 0.0
    y, mask = idn.nonuniform_mutation(x, lo, hi, 10, 100, 0.2, 4.0, np.random.default_rng(0))
    assert mask.mean() == pytest.approx(0.2, abs=0.02)
    np.testing.assert_array_equal(y[~mask], x[~mask])


def test_identify_runs_are_independent_and_reproducible(short_problem):
    st = idn.GASettings(max_generations=5, window=100)
    res = idn.identify(short_problem, runs=3, seed=11, settings=st)
    children = np.random.SeedSequence(11).spawn(3)
    for r, child in zip(res.runs, children):
        alone = idn.run_ga(short_problem, seed=np.random.default_rng(child), settings=st)
        np.testing.assert_array_equal(alone.best, r.best)
        np.testing.assert_array_equal(alone.history, r.history)
    again = idn.identify(short_problem, runs=3, seed=11, settings=st)
    np.testing.assert_array_equal(again.estimates, res.estimates)
    assert not np.array_equal(res.estimates[0], res.estimates[1])         # separate streams
    assert res.history.shape == (3, 6)


def test_statistics_use_the_thesis_sd_formula(short_problem):
    st = idn.GASettings(max_generations=3, window=100)
    res = idn.identify(short_problem, runs=4, seed=0, settings=st)
    p = res.estimates
    pe = p.sum(axis=0) / 4                                                  # (3.12f)
    sd_pct = 100 * np.sqrt(((p - pe) ** 2).sum(axis=0) / 4) / pe            # (3.12g)
    np.testing.assert_allclose(res.mean, pe)
    np.testing.assert_allclose(res.sd_percent, sd_pct)
    assert 'SD % of mean' in res.table() and 'MPa' in res.table()
    assert set(res.summary()) == set(short_problem.names)


def test_identify_de_on_the_same_cost(short_problem):
    res = idn.identify_de(short_problem, seed=0, maxiter=3, popsize=2)
    assert np.all(res.best >= short_problem.lower) and np.all(res.best <= short_problem.upper)
    assert res.best_cost == pytest.approx(short_problem.cost(res.best[None])[0])
    assert np.all(np.diff(res.history) <= 0) and res.evaluations >= 12


# ----------------------------------------------------------------------------- identification accuracy

def test_rcga_recovers_the_true_osff_parameters(problem, truth, tmp_path):
    """Reduced RCGA (24 runs, <= 100 generations) on the model rig: every mean within 5 % or the thesis
    SD, whichever is wider; the well-conditioned pump parameters much closer."""
    calls = []
    res = idn.identify(problem, runs=24, seed=0, progress=lambda g, a, b: calls.append((g, a)))
    sd = np.array([p.thesis_sd for p in idn.OSFF_PARAMETERS])
    tol = np.maximum(0.05 * np.abs(truth), sd)
    err = np.abs(res.mean - truth)
    assert np.all(err <= tol), dict(zip(problem.names, np.round(err / tol, 2)))
    rel = np.abs(res.mean / truth - 1)
    assert rel[5] < 0.005 and rel[4] < 0.05           # Pci, Qc: 12.3 MPa and 2.6e-4 are off mid-bounds
    # Fc and sigma_v are identifiable only in the combination Fc + sigma_v*v (v ~ 0.13 m/s)
    combo = lambda x: x[0] + 0.13 * x[1]               # noqa: E731
    assert combo(res.mean) == pytest.approx(combo(truth), rel=0.05)
    # the best run reaches the cost of the truth (the quantisation floor)
    assert np.min(res.costs) <= 1.05 * problem.cost(truth[None])[0]
    assert calls[0] == (0, 24) and calls[-1][1] == 0
    assert res.history.shape[0] == 24 and np.all(np.diff(res.convergence) <= 0)
    out = idn.plot_convergence(res, str(tmp_path / 'fig_3_5.png'))
    assert (tmp_path / 'fig_3_5.png').stat().st_size > 10_000 and out.endswith('.png')


# ----------------------------------------------------------------------------- prediction, bias, --validate

@pytest.fixture(scope='module')
def held_rig(model_rig):
    return model_rig.with_options(frequency=1.0, cycles=2)


@pytest.fixture(scope='module')
def held_recording(held_rig):
    return simulate(held_rig)


@pytest.fixture(scope='module')
def held_problem(held_rig, held_recording):
    return idn.problem_from_run(held_rig, held_recording, 'osff', cycles=2)


def test_true_parameters_predict_a_held_out_run(held_problem, held_recording, held_rig, truth):
    """On the model rig the true vector predicts a held-out run (1 Hz, not the 1.5 Hz of identification)
    down to the quantisation floor; the Table 3.3 means, 1-3 SD from the truth, do far worse."""
    from ehas_bringup.indices import tracking_indices
    a = held_rig.demand.amplitude
    pt = idn.predict(held_problem, truth, a)
    assert len(held_problem.voltage) == 2000 and a == 0.02
    assert pt.Is < 2.5 * held_problem.quantisation_floor          # measured 1.7x (stick on the 1 ms grid)
    assert pt.Is == pytest.approx(held_problem.cost(truth[None])[0], rel=1e-12)
    # IAE (3.17a) of the prediction error: the normalisation of ehas_bringup.indices
    e = pt.y - held_problem.y_measured
    assert pt.IAE == pytest.approx(tracking_indices(e, e, held_problem.dt, a, 10.0)['IAE'], rel=1e-12)
    assert pt.IAE == pytest.approx(pt.Is / (a * held_problem.duration), rel=1e-12)
    assert pt.max_abs_error < 25e-6                                 # measured 15 um; LSB 6.4 um
    np.testing.assert_allclose(pt.y, held_recording['true_y'][:2000], atol=25e-6)
    means = np.array([p.thesis_mean for p in idn.OSFF_PARAMETERS])
    pm = idn.predict(held_problem, means, a)
    assert pm.Is > 50 * pt.Is and pm.IAE > 50 * pt.IAE
    # a vector and the HydraulicModel it stands for predict identically
    assert idn.predict(held_problem, held_problem.model_for(means), a).Is == pm.Is
    with pytest.raises(ValueError):
        idn.predict(held_problem, truth, 0.0)


def test_reference_models_and_decision_values(problem, held_problem, model_rig, truth):
    act = model_rig.actuators[0]
    refs, missing = idn.reference_models(problem, act.models['osff'], act.plant)
    assert list(refs) == ['catalogue', 'true_in_model', 'rig_plant'] and missing == {}
    assert refs['catalogue'] is act.models['osff']
    np.testing.assert_array_equal(idn.decision_values(problem.parameters, refs['true_in_model']), truth)
    preds = idn.validate(refs, held_problem, 0.02)
    # the model rig's plant has the identification structure: the two true-value models coincide
    assert preds['true_in_model'].Is == preds['rig_plant'].Is
    assert preds['catalogue'].Is > 50 * preds['true_in_model'].Is
    text = idn.format_predictions([('held-out', held_problem, preds)], idn.prediction_labels('osff'))
    assert 'Table 3.3 means' in text and 'quantisation floor' in text
    # CFF: the rig (Coulomb friction, orifice leakage) has no Stribeck or bell-leakage values
    cff = replace(problem, kind='cff', parameters=idn.CFF_PARAMETERS, base_model=act.models['cff'])
    vals = idn.decision_values(cff.parameters, act.plant)
    assert [n for n, v in zip(cff.names, vals) if not math.isfinite(v)] == ['Fs', 'vs', 'Ql0', 'Ql1', 'a_l']
    refs, missing = idn.reference_models(cff, act.models['cff'], act.plant)
    assert 'true_in_model' not in refs and 'Ql0' in missing['true_in_model']


def test_bound_hits_and_bias_report(short_problem, truth):
    lo, hi = short_problem.lower, short_problem.upper
    span = hi - lo
    x = lo + 0.5 * span
    x[0] = lo[0] + 0.009 * span[0]           # within 1 % of the range: at the lower bound
    x[1] = lo[1] + 0.011 * span[1]           # just outside
    x[4] = hi[4] - 0.005 * span[4]
    assert idn.bound_hits(x, lo, hi) == ['lower', None, None, None, 'upper', None]
    assert idn.bound_hits(x, lo, hi, fraction=0.02) == ['lower', 'lower', None, None, 'upper', None]
    res = idn.identify(short_problem, runs=2, seed=0, settings=idn.GASettings(max_generations=1, window=100))
    est = np.array([x, x + 0.1 * span * np.array([0, 0, 1, 0, 0, 0])])     # run 2 moves V0c only
    res = replace(res, estimates=est)
    true = truth.copy()
    true[3] = np.nan                                                        # e.g. not in the rig's structure
    rep = idn.bias_report(res, true)
    assert rep['Fc']['at_bound'] == 'lower' and rep['Qc']['at_bound'] == 'upper'
    assert rep['sigma_v']['at_bound'] is None and rep['Fc']['runs_at_bound'] == 1.0
    assert rep['V0c']['runs_at_bound'] == 0.0
    assert rep['Pci']['bias'] == pytest.approx(x[5] - truth[5])
    assert rep['Pci']['rel_bias'] == pytest.approx(x[5] / truth[5] - 1)
    assert rep['V0c']['bias_in_sd'] == pytest.approx((x[2] + 0.05 * span[2] - truth[2]) / (0.05 * span[2]))
    assert rep['Fc']['bias_in_sd'] is None                                 # SD 0 over the runs
    assert rep['V0r']['bias'] is None and rep['V0r']['true'] is None
    table = idn.format_bias_table(res, rep)
    assert 'bias vs rig true value' in table and 'Fc (lower), Qc (upper)' in table and 'n/a' in table


def test_full_rig_bias_and_held_out_prediction():
    """On the full rig (spool lag, 0.8 V overlap, noise: not in the model) P_ci and Q_c end at their
    bounds; the identified model predicts a held-out run better than the catalogue and the rig's true
    values in the model structure do, yet stays orders of magnitude above the quantisation floor."""
    rig = load_rig('single_cylinder').with_options(controller='pi', frequency=1.5, cycles=3, kp=180.0, ki=100.0,
                                                   amplitude=0.02)
    prob = idn.problem_from_run(rig, simulate(rig), 'osff')
    held_rig = rig.with_options(controller='osffpi', frequency=1.0, cycles=2)
    held = idn.problem_from_run(held_rig, simulate(held_rig), 'osff', cycles=2)
    res = idn.identify(prob, runs=6, seed=0)
    act = rig.actuators[0]
    rep = idn.bias_report(res, idn.decision_values(prob.parameters, act.plant))
    assert rep['Pci']['at_bound'] == 'lower' and rep['Qc']['at_bound'] == 'upper'
    refs, _ = idn.reference_models(prob, act.models['osff'], act.plant)
    preds = idn.validate({'identified_mean': res.mean, **refs}, held, 0.02)
    assert preds['identified_mean'].Is < 0.95 * min(preds['catalogue'].Is, preds['true_in_model'].Is)
    assert preds['identified_mean'].Is > 100 * held.quantisation_floor


def test_cli_identify_validate_json(monkeypatch, capsys, tmp_path, model_rig, recording, held_rig,
                                    held_recording, truth):
    """``ehas identify RUN --validate HELD --json`` on simulated recordings (load_run patched: no MCAP)."""
    import json

    from ehas_bringup import analysis, cli
    ident, held = tmp_path / 'ident' / 'run.mcap', tmp_path / 'held' / 'run.mcap'
    ident.parent.mkdir()
    held.parent.mkdir()
    runs = {str(ident): recording, str(held): held_recording}
    monkeypatch.setattr(analysis, 'load_run', lambda path: (runs[str(path)], {}))
    assert cli.main(['identify', str(ident), '--runs', '2', '--validate', str(held), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['runs'] == 2 and list(out['parameters']) == [p.name for p in idn.OSFF_PARAMETERS]
    pci = out['parameters']['Pci']
    assert pci['true'] == truth[5] and pci['rel_err'] == pytest.approx(pci['mean'] / truth[5] - 1)
    assert {'bias', 'at_bound', 'runs_at_bound', 'lower', 'upper', 'sd'} <= set(pci)
    val = out['validation']
    assert [r['role'] for r in val['recordings']] == ['in-sample', 'held-out']
    h = val['recordings'][1]
    assert h['frequency_hz'] == 1.0 and h['duration_s'] == pytest.approx(2.0)
    p = h['predictions']
    assert set(p) == {'identified_mean', 'identified_best', 'catalogue', 'true_in_model', 'rig_plant'}
    assert p['true_in_model']['Is_m_s'] < 2.5 * h['quantisation_floor_m_s']
    assert p['catalogue']['Is_m_s'] > 10 * p['identified_best']['Is_m_s']
    assert val['models']['true_in_model']['parameters']['Qc'] == truth[4]
    # the plots: convergence beside RUN, predicted vs recorded y for in-sample and held-out
    assert (ident.parent / 'identification_osff.png').exists()
    assert sorted(Path(x).name for x in val['plots']) == ['prediction_osff_held.png', 'prediction_osff_in_sample.png']
    assert cli.main(['identify', str(ident), '--runs', '1', '--validate', str(held), '--no-plots']) == 0
    text = capsys.readouterr().out
    assert 'bias vs rig true value' in text and 'held-out' in text and 'rig true values, model structure' in text
