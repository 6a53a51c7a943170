"""The serial leg's report (ehas_bringup.reports.serial_leg, issue 8): Table 4.1's index definitions on a synthetic run,
the JSON shape, the --plan options of the CLI, the per-valve gain override, the ordering OSFFPID < PID of the
must-show and the gain-sensitivity runs of thesis 4.7.6."""
from __future__ import annotations

import json

import numpy as np
import pytest
from ehas_bringup import cli
from ehas_bringup.reports.serial_leg import (INDEX_NAMES, ORDERING_INDICES, OscillationThresholds, gain_sensitivity, leg_rig,
                                             oscillation_figure, sim_command, table_4_1)
from ehas_bringup.analysis.run_data import RunData, evaluate, scored
from ehas_bringup.offline.simulator import simulate
from ehas_bringup.reports.thesis_data import TABLE_4_1, TABLE_4_1_CONDITIONS, TABLE_4_1_DOUBTS
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig

LEG = load_rig('serial_leg')
#: spec manipulators 3.5: the thesis' RCGA gains per law, both valves (the rig file must carry exactly these)
THESIS_GAINS = {'pid': {'kp': 27.0, 'ki': 10.5, 'kd': 0.22}, 'osffpid': {'kp': 9.5, 'ki': 3.8, 'kd': 0.14}}
THESIS_NAMES = ('IAE_f', 'RMSE_f', 'IAE_l', 'RMSE_l', 'IAE_u', 'RMSE_u', 'CE_l', 'CE_u', 'TV_l', 'TV_u')


def _columns(n: int, dt: float) -> dict[str, np.ndarray]:
    """The columns evaluate() and the oscillation figure read, zero, with t_k = k dt."""
    cols = {c: np.zeros(n) for c in ('foot/x_d', 'foot/z_d', 'foot/x', 'foot/z', 'lower/error', 'upper/error',
                                     'lower/coil', 'upper/coil')}
    cols['t'] = np.arange(n) * dt
    return cols


def _synthetic_run(plan: str) -> RunData:
    """A leg run whose signals are chosen by hand: garbage during the settling hold, then over the scored
    n T: lower error +2 mm constant, upper error +-1 mm alternating, foot error (3, 4) mm (|e_f| = 5 mm),
    lower coil 0.2 V, upper coil alternating +0.1 / -0.3 V."""
    rig = LEG.with_overrides({'plan.settle_time': 1.0}).with_options(plan=plan, frequency=0.5, cycles=2)
    dt = rig.timing.tick
    n = int(round(rig.duration / dt))
    cols = _columns(n, dt)
    run = RunData(cols, rig)
    m = scored(run)
    hold = ~m
    k = np.arange(n)
    alt = np.where(k % 2 == 0, 1.0, -1.0)
    cols['lower/error'][:] = np.where(m, 0.002, 0.5)
    cols['upper/error'][:] = np.where(m, 0.001 * alt, -0.7)
    cols['lower/coil'][:] = np.where(m, 0.2, 9.0)
    cols['upper/coil'][:] = np.where(m, np.where(alt > 0, 0.1, -0.3), -9.0)
    # demand on a circle of radius 40 mm about (0, z_c); response offset by (-3, -4) mm
    th = 2 * np.pi * 0.5 * cols['t']
    xd, zd = 0.040 * np.sin(th), 0.040 * np.sin(th - np.pi / 2)
    cols['foot/x_d'][:], cols['foot/z_d'][:] = xd, zd
    cols['foot/x'][:] = np.where(m, xd - 0.003, 1.0)
    cols['foot/z'][:] = np.where(m, zd - 0.004, 1.0)
    assert hold.sum() == 1000 and m.sum() == 4000
    return run


def test_index_definitions_on_a_synthetic_run():
    """(4.12a-g) by hand over the scored 2 T = 4 s only (the settling hold's garbage ignored):
    IAE_i = int|e|/(a n T), RMSE_i = sqrt(mean e^2), CE_i = int V^2/(V_max^2 n T) with V_max = 2 V, TV = int|V|."""
    run = _synthetic_run('vertical')
    res = evaluate(run)
    i = res['indices']
    a, dur = 0.035, 4.0
    assert i['IAE_l'] == pytest.approx(0.002 / a, rel=1e-12)
    assert i['RMSE_l'] == pytest.approx(0.002, rel=1e-12)
    assert i['IAE_u'] == pytest.approx(0.001 / a, rel=1e-12)
    assert i['RMSE_u'] == pytest.approx(0.001, rel=1e-12)
    assert i['IAE_f'] == pytest.approx(0.005 / a, rel=1e-9)
    assert i['RMSE_f'] == pytest.approx(0.005, rel=1e-9)
    assert res['foot']['RMSE_fx'] == pytest.approx(0.003, rel=1e-9)
    assert res['foot']['RMSE_fz'] == pytest.approx(0.004, rel=1e-9)
    assert i['CE_l'] == pytest.approx(0.2 ** 2 / 4.0, rel=1e-12)
    assert i['CE_u'] == pytest.approx((0.1 ** 2 + 0.3 ** 2) / 2 / 4.0, rel=1e-12)
    assert i['TV_l'] == pytest.approx(0.2 * dur, rel=1e-12)
    assert i['TV_u'] == pytest.approx(0.2 * dur, rel=1e-12)
    assert res['scored_ticks'] == 4000


def test_index_names_are_the_thesis():
    """`indices` of a leg run: exactly Table 4.1's names in its order, the circle's radius error under `foot`;
    the thesis table of thesis_data has the same names, both controllers and eight conditions."""
    for plan in ('vertical', 'circle'):
        res = evaluate(_synthetic_run(plan))
        assert tuple(res['indices']) == THESIS_NAMES
        assert ('RMSE_rho' in res['foot']) == (plan == 'circle')
    assert INDEX_NAMES == THESIS_NAMES
    assert set(ORDERING_INDICES) <= set(THESIS_NAMES)
    assert all(len(TABLE_4_1[k][c]) == len(TABLE_4_1_CONDITIONS) == 8 for k in TABLE_4_1 for c in ('osffpid', 'pid'))
    # the two OCR doubts of spec 7 M1 are flagged, on entries that exist
    assert {(k, c, p, f) for k, c, p, f in TABLE_4_1_DOUBTS} == {('IAE_l', 'osffpid', 'vertical', 1.0),
                                                                 ('IAE_l', 'osffpid', 'circle', 1.0)}
    assert TABLE_4_1['IAE_l']['osffpid'][TABLE_4_1_CONDITIONS.index(('circle', 1.0))] == 6.315


def test_sim_json_of_the_leg(capsys):
    """`ehas sim --rig serial_leg --plan P --controller C --freq F --json` prints evaluate()'s result with the
    thesis' index names; the plan and controller are the ones asked for."""
    rc = cli.main(['sim', '--rig', 'serial_leg', '--plan', 'vertical', '--controller', 'osffpid', '--freq', '1',
                   '--cycles', '1', '--set', 'plan.settle_time=1', '--json'])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert (res['plan'], res['controller'], res['frequency_hz'], res['cycles']) == ('vertical', 'osffpid', 1.0, 1.0)
    assert tuple(res['indices']) == THESIS_NAMES
    assert all(np.isfinite(v) and v >= 0 for v in res['indices'].values())


@pytest.mark.parametrize('argv', [['sim', '--plan', 'vertical'], ['run', '--plan', 'circle'],
                                  ['report', '--plan', 'vertical'], ['report', '--gain-sensitivity']])
def test_plan_options_on_the_bench_are_a_clear_error(argv, capsys):
    """--plan (and the leg report's options) on the single-cylinder bench: exit 2 and a message naming --plan /
    the leg, before anything runs."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert 'error' in err and ('plan' in err or 'leg' in err), err


def test_bench_on_a_coupled_rig_is_a_clear_error(capsys):
    """`ehas bench --rig serial_leg` (its baselines are the single cylinder's): exit 2 naming where the leg's
    figures are, instead of an AttributeError from the bench plant's packing."""
    assert cli.main(['bench', '--rig', 'serial_leg', '--offline-only']) == 2
    err = capsys.readouterr().err
    assert 'single cylinder' in err and 'serial leg' in err, err


def test_bench_sim_is_the_bench():
    """`ehas sim` on the single cylinder still gives the bench's indices (3.17a-d) with its amplitude and
    condition summary (the --plan option defaults to None and changes nothing there)."""
    args = cli.build_parser().parse_args(['sim', '--cycles', '1', '--freq', '2'])
    assert args.plan is None
    rig = cli._rig_from_args(args)
    assert rig == load_rig('single_cylinder').with_options(frequency=2.0, cycles=1)


def test_per_actuator_gain_override():
    """actuators[i].controller.gains: the upper valve's K_P alone (thesis 4.7.6), through Rig.controller_for and
    into the simulator's controllers; a bad override is refused naming its key."""
    rig = leg_rig(LEG, 'pid', 'vertical', 0.2, upper_kp_ratio=2.5)
    lower, upper = rig.actuators
    assert rig.controller_for(lower).gains.kp == 27.0
    assert rig.controller_for(upper).gains.kp == pytest.approx(67.5)
    assert rig.controller_for(upper).gains.ki == 10.5 and rig.controller_for(upper).gains.kd == 0.22
    from ehas_bringup.offline.simulator import build_loop
    ctl = build_loop(rig).controllers
    assert ctl[0].gains[0] == 27.0 and ctl[1].gains[0] == pytest.approx(67.5)
    # the command-line gains still reach the valves without an override; the control law is the rig's
    rig = leg_rig(LEG, 'osffpid', 'vertical', 0.2, upper_kp_ratio=2.0)
    assert rig.controller_for(upper).type == 'osffpid' and rig.controller_for(rig.actuators[1]).gains.kp == 19.0
    with pytest.raises(ConfigError, match='actuators.upper.controller.gains'):
        LEG.with_overrides({'actuators': [{'name': 'lower'}, {'name': 'upper', 'controller': {'gains': {'kp': -1}}}]})
    with pytest.raises(ConfigError, match='only .gains.'):
        LEG.with_overrides({'actuators': [{'name': 'lower'}, {'name': 'upper', 'controller': {'type': 'pid'}}]})


@pytest.mark.parametrize('law', ['pid', 'osffpid'])
def test_each_law_runs_with_its_own_gains_by_default(law):
    """controller.gain_sets (spec 3.5): `--controller LAW` alone gives that law the thesis' gains on both valves
    (the OSFFPID no longer inherits the PID's), in the simulator's controllers too; the report's command is
    that plain command."""
    args = cli.build_parser().parse_args(['sim', '--rig', 'serial_leg', '--controller', law, '--plan', 'vertical'])
    rig = cli._rig_from_args(args)
    assert rig.controller.type == law
    for a in rig.actuators:
        assert vars(rig.controller_for(a).gains) == THESIS_GAINS[law]
    from ehas_bringup.offline.simulator import build_loop
    assert [c.gains for c in build_loop(rig).controllers] == [tuple(THESIS_GAINS[law].values())] * 2
    assert rig == leg_rig(LEG, law, 'vertical', rig.plan.frequency)
    assert sim_command('serial_leg', law, 'vertical', 0.5) == \
        f'./ehas sim --rig serial_leg --plan vertical --controller {law} --freq 0.5 --json'


def test_gain_overrides_over_the_law_set():
    """--set controller.gains.K overrides the selected law's set key by key, whichever way the law is chosen
    (--controller after --set, or --set controller.type); a per-valve override goes over that; the bench's one
    complete gains is unchanged; a law with no set and no gains, an unknown law or gain name, a negative gain
    are refused naming the key."""
    osf = LEG.with_overrides({'controller.gains.kp': 19.0}, label='--set').with_options(controller='osffpid')
    assert vars(osf.controller.gains) == {'kp': 19.0, 'ki': 3.8, 'kd': 0.14}
    assert LEG.with_overrides({'controller.type': 'osffpid', 'controller.gains.ki': 1.0}).controller.gains.ki == 1.0
    assert LEG.with_options(controller='osffpid').with_options(controller='pid').controller == LEG.controller
    r = LEG.with_overrides({'actuators': [{'name': 'lower'}, {'name': 'upper', 'controller': {'gains': {'kd': 0.3}}}]}
                           ).with_options(controller='osffpid')
    assert [vars(r.controller_for(a).gains) for a in r.actuators] == [THESIS_GAINS['osffpid'],
                                                                      {**THESIS_GAINS['osffpid'], 'kd': 0.3}]
    bench = load_rig('single_cylinder')
    assert bench.controller.gain_sets is None and bench.with_options(controller='pi').controller.gains == \
        bench.controller.gains
    with pytest.raises(ConfigError, match=r"'controller.gains'.*no set for control law 'pi'"):
        LEG.with_options(controller='pi')
    assert LEG.with_overrides({'controller.gains': {'kp': 5.0}}).with_options(controller='pi').controller.gains.kp == 5.0
    for key, value, match in (('controller.gain_sets.pdi', {'kp': 1.0}, r"'controller.gain_sets'.*unknown.*pdi"),
                              ('controller.gain_sets.osffpid.kq', 1.0, r"'controller.gain_sets.osffpid'.*kq"),
                              ('controller.gain_sets.osffpid.kp', -1.0, r"'controller.gain_sets.osffpid.kp'"),
                              ('controller.gains.kx', 1.0, r"'controller.gains'.*kx")):
        with pytest.raises(ConfigError, match=match):
            LEG.with_overrides({key: value}, label='--set')


@pytest.mark.parametrize('rig_name', ['serial_leg', 'serial_leg_model', 'single_cylinder', 'bench_bank'])
def test_valve_polarity_matches_the_wiring(rig_name):
    """Spec 0.2: every shipped rig's controller valve_polarity is its valves' wiring_sign (negative_extends with
    -1 on the leg, positive_extends with +1 on the bench), and a description where they disagree is refused
    with the reason (it would run as positive feedback), whichever of the two is changed."""
    rig = load_rig(rig_name)
    want = {'positive_extends': 1, 'negative_extends': -1}[rig.controller.valve_polarity]
    assert all(a.plant.valve.wiring_sign == want for a in rig.actuators)
    flip = 'negative_extends' if want == 1 else 'positive_extends'
    for over in ({'controller.valve_polarity': flip}, {'known.valve.wiring_sign': -want}):
        with pytest.raises(ConfigError, match=r"valve_polarity.*disagrees.*wiring_sign.*positive feedback"):
            rig.with_overrides(over)


def test_table_4_1_json_shape(tmp_path):
    """A one-condition report: rows with the thesis' names beside the thesis' values (SI), the ratios with
    the thesis' own, the ordering check and the RMSE_f note, written to table_4_1.json."""
    res = table_4_1('serial_leg', tmp_path, plans=('circle',), freqs=(0.5,), progress=False, plots=False,
                    overrides={'plan.settle_time': 2.0, 'plan.cycles': 1})
    on_disk = json.loads((tmp_path / 'table_4_1.json').read_text())
    assert on_disk['rows'] == json.loads(json.dumps(res['rows']))
    assert [r['controller'] for r in res['rows']] == ['osffpid', 'pid']
    for r in res['rows']:
        assert tuple(r['indices']) == THESIS_NAMES and tuple(r['thesis']) == THESIS_NAMES
        assert r['gains'] == {'lower': THESIS_GAINS[r['controller']], 'upper': THESIS_GAINS[r['controller']]}
        assert '--set plan.settle_time=2' in r['command']
        assert '--plan circle' in r['command'] and '--freq 0.5' in r['command']
    j = TABLE_4_1_CONDITIONS.index(('circle', 0.5))
    assert res['rows'][1]['thesis']['RMSE_l'] == pytest.approx(TABLE_4_1['RMSE_l']['pid'][j] / 1e3)
    (ratio,) = res['ratios']
    assert ratio['RMSE_l_thesis'] == pytest.approx(3.64 / 1.23)
    assert ratio['RMSE_l'] == pytest.approx(res['rows'][1]['indices']['RMSE_l'] / res['rows'][0]['indices']['RMSE_l'])
    assert res['rmse_l_ratio_0_5hz']['circle']['thesis'] == 2.96
    o = res['ordering']
    assert o['conditions'] == 1 and o['holds'] == (not o['failures'])
    assert 'RMSE_f' in res['text'] and '24 mm' in res['rmse_f_note']
    # the measured feedback-voltage variation per run and the steady account of the condition (leg_holding)
    for r in res['rows']:
        for a in ('lower', 'upper'):
            assert set(r['voltages'][a]) == {'feedback', 'feedforward', 'total'}
            assert r['voltages'][a]['feedback']['std_v'] > 0
    (split,) = res['holding_split'].values()
    assert (split['plan'], split['frequency_hz']) == ('circle', 0.5) and set(split['actuators']) == {'lower', 'upper'}
    assert 'steady account' in res['text'] and 'feedback voltage v_b' in res['text']


#: Issue 8's must-show is OSFFPID below PID at all eight conditions of Table 4.1 (16 leg simulations with the
#: rig's 10 s settling hold: several minutes on two shared cores, so the full set is `./ehas report --rig
#: serial_leg`'s check line, docs/serial_leg.md). Here: the two 1 Hz conditions, where the emulated leg shows
#: it, and the slowest condition, where it does not (strict xfail: the day the emulation shows it there, this
#: test fails and the marker must go).
SUBSET = [pytest.param('vertical', 1.0), pytest.param('circle', 1.0),
          pytest.param('vertical', 0.1, marks=pytest.mark.xfail(
              strict=True, reason='measured: the emulated leg\'s OSFFPID is above PID at 0.1-0.2 Hz (and in '
                                  'some indices at 0.5 Hz): its feedback must supply a 20-30 mV swing of the '
                                  'piston-leak holding voltage (friction steps, posture) that the OSFF leaves out; '
                                  'docs/serial_leg.md'))]


@pytest.mark.parametrize('plan, freq', SUBSET)
def test_osffpid_below_pid(plan, freq):
    """Issue 8 must-show: OSFFPID below PID in IAE_f, RMSE_l and RMSE_u (each controller with its thesis
    gains, spec 3.5), scored over 2 cycles after the rig's settling hold."""
    idx = {c: evaluate(simulate(leg_rig(LEG, c, plan, freq)))['indices'] for c in ('osffpid', 'pid')}
    worse = {k: (idx['osffpid'][k], idx['pid'][k]) for k in ORDERING_INDICES if not idx['osffpid'][k] < idx['pid'][k]}
    assert not worse, f'{plan} {freq:g} Hz: OSFFPID not below PID in {worse}'


def test_oscillation_figure_detects_an_oscillation():
    """The figure's band excludes the plan's own content and flags a hunting voltage: a run's upper voltage
    with a 3 Hz, 30 mV sine added (0.2 Hz plan) oscillates, the same run without it does not, and a slow
    (2 x f) swing of the same size stays outside the band."""
    rig = LEG.with_overrides({'plan.settle_time': 1.0}).with_options(plan='vertical', frequency=0.2, cycles=1)
    n = int(round(rig.duration / rig.timing.tick))
    cols = _columns(n, rig.timing.tick)
    t = cols['t']
    rng = np.random.default_rng(1)
    base = 0.18 + 0.02 * np.sin(2 * np.pi * 0.2 * t) + 1e-3 * rng.standard_normal(n)
    th = OscillationThresholds()
    for extra, expect in ((0.0, False), (0.030 * np.sin(2 * np.pi * 3.0 * t), True),
                          (0.030 * np.sin(2 * np.pi * 0.4 * t), False)):
        cols['upper/coil'] = base + extra
        cols['upper/error'] = 1e-4 * np.sin(2 * np.pi * 0.2 * t) + 1e-6 * rng.standard_normal(n)
        fig = oscillation_figure(RunData(dict(cols), rig), 'upper', th)
        assert fig['oscillates'] is expect, (fig, expect)
        assert fig['band_hz'] == [th.band_low_factor * 0.2, th.band_high]
    assert fig['voltage_band_rms_v'] < th.voltage_rms_limit


@pytest.fixture(scope='module')
def sensitivity():
    """Thesis 4.7.6 at 0.2 Hz, upper K_P x1 and x2.5, both controllers: one cycle after a 5 s hold. The figure's
    band starts at 5 f = 1 Hz, so the slow settling of the integral (time constant ~K_P/K_I = 2.5 s) stays
    below it and one 5 s cycle holds many periods of any hunting."""
    return gain_sensitivity('serial_leg', None, ratios=(1.0, 2.5), cycles=1, overrides={'plan.settle_time': 5.0},
                            progress=False, plots=False)


def test_gain_sensitivity_x1_and_x2_5(sensitivity):
    """The figure is named with its thresholds, the override reaches the upper valve only, and OSFFPID stays
    smooth at both ratios (thesis 4.7.6: 'no large oscillation at any ratio')."""
    res = sensitivity
    assert 'band-passed' in res['figure'] and res['thresholds'] == vars(OscillationThresholds())
    rows = {(r['controller'], r['upper_kp_ratio']): r for r in res['rows']}
    assert set(rows) == {(c, k) for c in ('pid', 'osffpid') for k in (1.0, 2.5)}
    for c in ('pid', 'osffpid'):
        g1, g25 = rows[(c, 1.0)]['gains'], rows[(c, 2.5)]['gains']
        assert g25['upper']['kp'] == pytest.approx(2.5 * g1['upper']['kp'])
        assert g25['upper']['ki'] == g1['upper']['ki'] == THESIS_GAINS[c]['ki']
        assert g25['lower'] == g1['lower'] == THESIS_GAINS[c]
        for k in (1.0, 2.5):
            o = rows[(c, k)]['oscillation']['upper']
            assert np.isfinite(o['voltage_band_rms_v']) and o['band_hz'] == [1.0, 20.0]
    for k in (1.0, 2.5):
        assert not rows[('osffpid', k)]['oscillation']['upper']['oscillates']
    assert res['figure'] in res['text']


@pytest.mark.xfail(strict=True, reason='measured: the emulated leg\'s PID does not oscillate at upper K_P x2.5 '
                                       '(it stays smooth far beyond: docs/serial_leg.md, gain sensitivity)')
def test_pid_oscillates_at_x2_5_only(sensitivity):
    """Thesis 4.7.6: PID at x2.5 shows large oscillations, at x1 it does not."""
    rows = {(r['controller'], r['upper_kp_ratio']): r['oscillation']['upper']['oscillates']
            for r in sensitivity['rows']}
    assert rows[('pid', 2.5)] and not rows[('pid', 1.0)]


def test_a_recording_that_ends_inside_the_hold_is_a_clear_error():
    """A leg run cut before its scored plan starts (e.g. ``./ehas run --duration`` shorter than the settling hold):
    RigError naming the end and the hold, not numpy's 'zero-size array' from the indices."""
    from ehas_bringup.analysis.run_data import RunData, evaluate
    from ehas_plant.errors import RigError
    rig = load_rig('serial_leg').with_overrides({'plan.settle_time': 0.2}).with_options(cycles=0.5, frequency=2.0)
    run = simulate(rig)
    cut = RunData({k: v[:150] for k, v in run.columns.items()}, run.rig)
    with pytest.raises(RigError, match=r'ends at t = 0\.149 s, before its scored plan starts at 0\.2 s'):
        evaluate(cut)
    assert evaluate(run)['scored_ticks'] == 250
