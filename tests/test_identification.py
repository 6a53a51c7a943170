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

from ehas_bringup.offline.simulator import simulate
from ehas_control import identification as idn
from ehas_plant.rig.description import load_rig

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
    from ehas_bringup.analysis.indices import tracking_indices
    a = held_rig.demand.amplitude
    pt = idn.predict(held_problem, truth, a)
    assert len(held_problem.voltage) == 2000 and a == 0.02
    assert pt.Is < 2.5 * held_problem.quantisation_floor          # measured 1.7x (stick on the 1 ms grid)
    assert pt.Is == pytest.approx(held_problem.cost(truth[None])[0], rel=1e-12)
    # IAE (3.17a) of the prediction error: the normalisation of ehas_bringup.analysis.indices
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

    from ehas_bringup import cli
    from ehas_bringup.analysis import run as analysis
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


def test_outputs_of_recordings_sharing_a_directory_keep_apart(tmp_path):
    """RUN/run.mcap -> RUN/identification_osff.png; DIR/a.mcap and DIR/b.mcap -> DIR/a_..., DIR/b_..."""
    from ehas_bringup.reports.identification import beside, run_label
    assert beside(tmp_path / 'r1' / 'run.mcap', 'x.png') == tmp_path / 'r1' / 'x.png'
    assert run_label(tmp_path / 'r1' / 'run.mcap') == 'r1'
    a, b = beside(tmp_path / 'a.mcap', 'x.png'), beside(tmp_path / 'b.mcap', 'x.png')
    assert a != b and a.parent == b.parent == tmp_path
    assert run_label(tmp_path / 'a.mcap') == 'a'


# ----------------------------------------------------------------------------- condition set (thesis sec. 4.6)

def _aged(rig, **kw):
    from ehas_plant.physics.ageing import AgeingProfile
    act = rig.actuators[0]
    return replace(rig, actuators=(replace(act, ageing=AgeingProfile(**kw)),))


@pytest.fixture(scope='module')
def piston_rig(model_rig):
    return _aged(model_rig, fault_time=0.0, fault_piston_leakage=3e-11)


@pytest.fixture(scope='module')
def piston_recording(piston_rig):
    return simulate(piston_rig)


@pytest.fixture(scope='module')
def piston_problem(piston_rig, piston_recording):
    return idn.problem_from_run(piston_rig, piston_recording, 'osff')


def test_piston_leak_term_matches_the_plant(piston_rig, piston_recording, piston_problem):
    """The kernel's laminar cross-port term c_lc (P_c - P_r) (out of (2.4a), into (2.4b)) is the plant's: with
    the rig's true values and c_lc = 3e-11 the model reproduces a c_lc recording down to the quantisation
    floor; without the term (c_lc = 0), or with it the wrong way round, it misses it by orders of magnitude."""
    prob = piston_problem
    act = piston_rig.actuators[0]
    aged = idn.aged_model(act.plant, act.ageing, 0.0)
    assert aged.cylinder.piston_leakage_coefficient == 3e-11 and act.plant.cylinder.piston_leakage_coefficient == 0.0
    with_leak = prob.cost_of_model(aged)
    assert with_leak < 1.6 * prob.quantisation_floor                    # measured 1.2x
    assert prob.cost_of_model(act.plant) > 1000 * with_leak             # c_lc = 0: measured 7700x
    sim = prob.simulate(aged)
    rec = piston_recording
    assert np.max(np.abs(sim['y'] - rec['true_y'][:2000])) < 10e-6
    for k, col in (('p_cap', 'true_pc'), ('p_rod', 'true_pr')):
        assert np.max(np.abs(sim[k] - rec[col][:2000])) < 0.05e6, k
    # the leak runs rod -> cap on this rig (P_r > P_c on average): a term of the wrong sign is far off
    assert np.mean(rec['true_pc'][:2000] - rec['true_pr'][:2000]) < 0.0
    clc = idn.DecisionParameter('c_lc', 'cylinder.piston_leakage_coefficient', 0.0, 1e-10, 'm^3/(s Pa)',
                                '1e-12 m^3/(s Pa)', 1e-12, math.nan, math.nan, math.nan)
    p1 = replace(prob, base_model=aged, parameters=(clc,))
    c = p1.cost(np.array([[3e-11], [0.0], [-3e-11], [6e-11]]))
    assert c[0] == with_leak
    assert c[2] == np.inf                                               # negative c_lc: non-physical
    assert c[1] > 1000 * c[0] and c[3] > 1000 * c[0]


def test_tied_parameters_keep_the_catalogue_ratio(problem, model_rig, truth):
    """c_lB follows c_lA (and c_vB c_vA) in the base model's 2:1 ratio (A6); the packed vector and model_for agree."""
    plant = model_rig.actuators[0].plant
    cond = idn.condition_problem(problem, plant)
    assert cond.names == ('c_vA', 'c_lA', 'c_lc', 'Fc', 'sigma_v') and cond.kind == 'condition'
    v = plant.valve
    b = idn.CONDITION_BOUNDS
    lo = {p.name: p.lower for p in cond.parameters}
    hi = {p.name: p.upper for p in cond.parameters}
    assert (lo['c_lA'], hi['c_lA']) == (b.leakage_factor[0] * v.leakage_coefficient_a,
                                        b.leakage_factor[1] * v.leakage_coefficient_a)
    assert (lo['c_vA'], hi['c_vA']) == (b.valve_factor[0] * v.valve_coefficient_a,
                                        b.valve_factor[1] * v.valve_coefficient_a)
    assert (lo['c_lc'], hi['c_lc'], lo['Fc'], hi['sigma_v']) == (b.piston_leakage[0], b.piston_leakage[1],
                                                                 b.coulomb[0], b.viscous[1])
    x = np.array([0.7 * v.valve_coefficient_a, 10 * v.leakage_coefficient_a, 3e-11, 104.0, 475.0])
    m = cond.model_for(x)
    assert m.valve.leakage_coefficient_b == pytest.approx(x[1] / 2, rel=1e-15)
    assert m.valve.valve_coefficient_b == pytest.approx(x[0] / 2, rel=1e-15)
    assert m.cylinder.piston_leakage_coefficient == 3e-11 and m.friction.coulomb == 104.0
    assert m.cylinder.dead_volume_cap == plant.cylinder.dead_volume_cap               # the rest: the base model
    assert cond.cost(x[None])[0] == cond.cost_of_model(m)
    # the true healthy vector in this structure is the plant itself: the quantisation floor again
    t = idn.decision_values(cond.parameters, plant)
    assert cond.cost(t[None])[0] == problem.cost(truth[None])[0]
    with pytest.raises(ValueError):                                    # a tied field set twice
        replace(cond, parameters=cond.parameters + (idn.DecisionParameter(
            'c_lB', 'valve.leakage_coefficient_b', 1e-10, 1e-8, '', '', 1.0, 0, 0, 0),))
    with pytest.raises(ValueError):                                    # the CFF's bell leakage has no c_lA
        idn.condition_parameters(model_rig.actuators[0].models['cff'])


def test_aged_decision_values_only_for_a_constant_condition(model_rig):
    plant = model_rig.actuators[0].plant
    prm = idn.condition_parameters(plant)
    from ehas_plant.physics.ageing import AgeingProfile
    worn = idn.aged_decision_values(prm, plant, AgeingProfile(fault_time=0.0, fault_leakage_factor=10.0,
                                                              fault_friction_factor=2.0), 2.0)
    np.testing.assert_allclose(worn, [plant.valve.valve_coefficient_a, 10 * plant.valve.leakage_coefficient_a, 0.0,
                                      2 * plant.friction.coulomb, plant.friction.viscous], rtol=1e-15)
    # a step inside the recording, or a drift: no single true value
    step = idn.aged_decision_values(prm, plant, AgeingProfile(fault_time=1.0, fault_piston_leakage=1e-11), 2.0)
    assert math.isnan(step[2]) and not np.any(np.isnan(np.delete(step, 2)))
    drift = idn.aged_decision_values(prm, plant, AgeingProfile(valve_rate=-0.01), 2.0)
    assert math.isnan(drift[0]) and not np.any(np.isnan(drift[1:]))


def _result(problem, estimates):
    res = idn.identify(problem, runs=1, seed=0, settings=idn.GASettings(max_generations=1, window=100))
    return replace(res, estimates=np.asarray(estimates, dtype=float))


def test_condition_changes_spread_threshold_and_readings(problem, model_rig):
    """A change is read when it exceeds 2 SD of either identification's runs AND 10 % (c_lc: 3e-12 absolute);
    the thesis' reading follows the wear direction; friction is read through F_m = F_c + sigma_v v_m."""
    short = replace(problem, voltage=problem.voltage[:300], y_measured=problem.y_measured[:300])
    cond = idn.condition_problem(short, model_rig.actuators[0].plant)
    base = np.array([3.46e-8, 3.8e-9, 1e-14, 52.0, 475.0])
    jitter = np.array([[1.0], [1.001], [0.999]])
    b = _result(cond, base * jitter)
    # c_vA -5 % (beyond the spread, below 10 %), c_lA x10, c_lc +3e-11, F_c up 60 N with sigma_v down 100:
    # F_m (v_m 0.11) +49 N
    aged = base * np.array([0.95, 10.0, 1.0, 1.0, 1.0]) + np.array([0.0, 0.0, 3e-11, 60.0, -100.0])
    a = _result(cond, aged * jitter)
    ch = idn.condition_changes(b, a, v_m=0.11)
    assert list(ch) == ['c_vA', 'c_lA', 'c_lc', 'Fc', 'sigma_v', 'F_m']
    assert ch['c_vA']['exceeds_spread'] and not ch['c_vA']['significant'] and ch['c_vA']['reading'] is None
    assert ch['c_lA']['significant'] and ch['c_lA']['rel_change'] == pytest.approx(9.0)
    assert ch['c_lA']['reading'].startswith('valve wear')
    assert ch['c_lc']['rel_change'] is None and ch['c_lc']['significant']              # from ~0: absolute
    assert ch['c_lc']['reading'].startswith('piston clearance')
    assert ch['Fc']['significant'] and ch['Fc']['reading'] is None and not ch['Fc']['read']    # read via F_m
    assert ch['F_m']['change'] == pytest.approx(60.0 - 0.11 * 100.0)
    assert ch['F_m']['reading'].startswith('seal degradation')
    found = idn.condition_findings(ch)
    assert [f.split(':')[0] for f in found] == ['c_lA', 'c_lc', 'F_m']
    # the other way round: c_lA falls 90 % -- significant, but against the wear direction
    back = idn.condition_changes(a, b, v_m=0.11)
    assert back['c_lA']['significant'] and back['c_lA']['reading'].startswith('opposite')
    assert 'c_lA' not in ' '.join(idn.condition_findings(back))
    # a change inside the runs' spread is not significant however large
    wide = _result(cond, base * np.array([[0.5], [1.0], [1.5]]))
    assert not idn.condition_changes(wide, _result(cond, base * 1.3 * jitter))['c_vA']['significant']
    # c_lc below the absolute threshold, and no F_m row without v_m
    small = idn.condition_changes(b, _result(cond, (base + np.array([0, 0, 2e-12, 0, 0])) * jitter))
    assert small['c_lc']['exceeds_spread'] and not small['c_lc']['significant'] and 'F_m' not in small
    assert small['Fc']['read']
    # a mean at a positive lower bound (c_lA at 0.2x, 0.6 % of the range above zero) keeps a relative change
    low = base.copy()
    low[1] = cond.lower[1]
    at_low = idn.condition_changes(_result(cond, low * jitter), _result(cond, low * 1.002 * jitter))
    assert at_low['c_lA']['rel_change'] == pytest.approx(0.002) and not at_low['c_lA']['significant']
    assert at_low['c_lA']['baseline_at_bound'] == 'lower'
    text = idn.format_condition_table(a, ch)
    assert 'valve wear' in text and 'piston clearance' in text and 'F_m = Fc + sigma_v v_m' in text
    with pytest.raises(ValueError):
        idn.condition_changes(b, _result(short, np.tile([50.0, 450.0, 3.2e-4, 3e-4, 2e-4, 12.5e6], (3, 1))))
    # v_m of a recording: mean(v^2)/mean|v|, between the mean and the peak speed of the 1.5 Hz, 20 mm demand
    vm = idn.friction_speed(problem)
    v = np.diff(problem.y_measured) / problem.dt
    assert np.mean(np.abs(v)) < vm < np.max(np.abs(v))


def test_condition_reidentification_reads_the_injected_faults(model_rig, recording, piston_rig, piston_problem,
                                                              problem):
    """On the model rig (the identification structure) DE re-identification of the condition set, the other
    values fixed at the rig's, recovers a piston leak and a tenfold valve leakage in size and direction, and
    names them; the untouched valve coefficient is not read. Short DE (2 runs, <= 40 iterations)."""
    plant = model_rig.actuators[0].plant
    leak_rig = _aged(model_rig, fault_time=0.0, fault_leakage_factor=10.0)
    leak_problem = idn.problem_from_run(leak_rig, simulate(leak_rig), 'osff')
    kw = dict(runs=2, seed=0, maxiter=40)
    healthy = idn.identify_de_runs(idn.condition_problem(problem, plant), **kw)
    assert healthy.history.shape[0] == 2 and np.all(healthy.generations <= 40)
    vm = idn.friction_speed(problem)
    for rig, prob, name, true_change in ((piston_rig, piston_problem, 'c_lc', 3e-11),
                                         (leak_rig, leak_problem, 'c_lA', 9 * plant.valve.leakage_coefficient_a)):
        cond = idn.condition_problem(prob, plant)
        res = idn.identify_de_runs(cond, **kw)
        act = rig.actuators[0]
        true = idn.aged_decision_values(cond.parameters, act.plant, act.ageing, cond.duration)
        ch = idn.condition_changes(healthy, res, v_m=vm, true_aged=true,
                                   true_baseline=idn.decision_values(cond.parameters, plant))
        assert ch[name]['change'] == pytest.approx(true_change, rel=0.05), name
        assert ch[name]['true_change'] == pytest.approx(true_change)
        assert ch[name]['significant'] and ch[name]['direction'] == 'up'
        assert ch['c_vA']['reading'] is None, name
        assert name in [f.split(':')[0] for f in idn.condition_findings(ch)]


def test_cli_identify_condition_baseline_json(monkeypatch, capsys, tmp_path, recording, piston_recording):
    """``ehas identify AGED --condition --baseline HEALTHY --json`` (load_run patched: simulated recordings;
    1 DE run of <= 40 iterations each, so only the large piston-leak change is asserted)."""
    import json

    from ehas_bringup import cli
    from ehas_bringup.analysis import run as analysis
    healthy, aged = tmp_path / 'healthy' / 'run.mcap', tmp_path / 'aged' / 'run.mcap'
    healthy.parent.mkdir()
    aged.parent.mkdir()
    runs = {str(healthy): recording, str(aged): piston_recording}
    monkeypatch.setattr(analysis, 'load_run', lambda path: (runs[str(path)], {}))
    argv = ['identify', str(aged), '--condition', '--baseline', str(healthy), '--runs', '1',
            '--generations', '40']
    assert cli.main(argv + ['--json', '--no-plots']) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out['set'], out['method'], out['runs'], out['fixed'], out['max_generations']) == (
        'condition', 'de', 1, 'identified', 40)
    assert list(out['fixed_identification']['parameters']) == [p.name for p in idn.OSFF_PARAMETERS]
    assert list(out['changes']) == ['c_vA', 'c_lA', 'c_lc', 'Fc', 'sigma_v', 'F_m']
    c = out['changes']['c_lc']
    assert c['significant'] and c['direction'] == 'up' and c['reading'].startswith('piston clearance')
    assert c['true_baseline'] == 0.0 and c['true_aged'] == 3e-11
    assert c['change'] == pytest.approx(3e-11, rel=0.1)
    assert any(f.startswith('c_lc: piston clearance') for f in out['findings'])
    ids = out['identifications']
    assert set(ids) == {'baseline', 'aged'} and ids['aged']['parameters']['c_lc']['true'] == 3e-11
    assert out['bounds']['c_lA']['tied'] == ['valve.leakage_coefficient_b']
    assert out['thresholds'] == {'significance_sd': 2.0, 'min_relative': 0.1, 'min_piston_leakage': 3e-12}
    # text, catalogue values fixed, with the convergence plot of both identifications
    assert cli.main(argv[:-4] + ['--runs', '1', '--generations', '20', '--fixed', 'catalogue']) == 0
    text = capsys.readouterr().out
    assert 'fixed values: the catalogue' in text and 'reading (thesis sec. 4.6)' in text
    assert (aged.parent / 'identification_condition.png').exists()
    # misuse is a one-line error (exit 2)
    assert cli.main(['identify', str(aged), '--baseline', str(healthy)]) == 2
    assert cli.main(argv + ['--model', 'cff']) == 2
