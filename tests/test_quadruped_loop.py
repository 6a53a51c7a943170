"""The quadruped's loop wiring (issue 10): the rig's plan section, the motion plan (twelve stroke demands and the
task demand), the per-phase controller laws and their handover, the task kinematics and the indices.

These run without the plant (the kinematics, the controllers and synthetic runs); the closed-loop figures are
in docs/quadruped.md with their commands.
"""
import math

import numpy as np
import pytest
from ehas_bringup.reports.quadruped import evaluate_quadruped, foot_slip, index_amplitude
from ehas_bringup.analysis.run_data import RunData, column_names
from ehas_control.laws.controllers import PID
from ehas_control.laws.phased import PhasedController, make_valve_controller, valve_segments
from ehas_kinematics.plans.body import PlanRefused, quadruped_plan
from ehas_kinematics.plans.motion import (QUADRUPED_TASK_EXTRA, QUADRUPED_TASK_MEASURED, QuadrupedMotion,
                                          controller_phases, make_motion_plan, make_task_kinematics)
from ehas_kinematics.quadruped import ACTUATOR_NAMES, centre_of_mass, fk
from ehas_kinematics.quadruped_task import pack_task, task_point
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig

PLANS = ('heave', 'walk_representative', 'static_walk')


@pytest.fixture(scope='module')
def base():
    return load_rig('quadruped')


def rig_of(base, plan='heave', controller='pid', extra=None, **overrides):
    """The rig with plan.<key> overrides and ``extra`` (dotted keys), then the command-line options."""
    sets = {**{f'plan.{k}': v for k, v in overrides.items()}, **(extra or {})}
    rig = base.with_overrides(sets) if sets else base
    return rig.with_options(plan=plan, controller=controller)


# ---------------------------------------------------------------- the plan section and the timeline


@pytest.mark.parametrize('plan,start', [('heave', 'initialization'), ('walk_representative', 'initialization'),
                                        ('static_walk', 'initialization'), ('static_walk', 'standing')])
def test_settings_timeline_is_the_plans_phases(base, plan, start):
    rig = rig_of(base, plan, static_walk_start=start)
    p = quadruped_plan(rig.plan, rig.mechanism.geometry)
    lead = [ph for ph in p.phases if ph.name in ('settle', 'initialization', 'hold')]
    assert rig.score_start == pytest.approx(lead[-1].t1, abs=1e-12)
    assert rig.duration == pytest.approx(p.duration, abs=1e-12)
    assert rig.plan.run_duration == pytest.approx(p.phases[-1].t1, abs=1e-12)


def test_the_rig_runs_the_thesis_timelines(base):
    assert (rig_of(base, 'heave').duration, rig_of(base, 'heave').score_start) == (40.0, 10.0)   # 10 s + 3 x 10 s
    assert rig_of(base, 'heave').with_options(frequency=0.2).duration == 25.0
    w = rig_of(base, 'walk_representative')
    assert (w.duration, w.score_start) == (26.0, 15.0)                # spec 4.5: 26 s, scored from phase 1
    s = rig_of(base, 'static_walk')
    assert (s.duration, s.score_start) == (45.0, 15.0)                # 15 s lead-in + six 5 s phases


def test_freq_applies_to_the_heave_only(base):
    assert rig_of(base).with_options(frequency=0.2).plan.frequency == 0.2
    with pytest.raises(ConfigError, match='phase_time'):
        base.with_options(plan='static_walk', frequency=0.2)


def test_plan_section_is_validated_by_its_schema(base):
    with pytest.raises(ConfigError, match=r"'plan'.*unknown key\(s\) \['nosuch'\]"):
        base.with_overrides({'plan.nosuch': 1})
    with pytest.raises(ConfigError, match="plan.swing_blend"):
        base.with_overrides({'plan.swing_blend': 0.7})
    with pytest.raises(ConfigError, match="plan.type"):
        base.with_options(plan='circle')


def test_an_infeasible_plan_is_refused_before_start_with_time_and_leg(base):
    rig = rig_of(base, 'walk_representative', lift=0.20)          # a 200 mm lift: leg 4's lower cylinder closes
    with pytest.raises(PlanRefused) as exc:
        make_motion_plan(rig)
    assert exc.value.leg == 4 and 21.0 < exc.value.time < 23.5
    assert f't = {exc.value.time:.3f} s' in str(exc.value) and 'leg' in str(exc.value)


def test_phase_modes_are_required_on_the_quadruped_and_refused_elsewhere(base):
    raw = dict(base.raw)
    raw['controller'] = {k: v for k, v in raw['controller'].items() if k != 'phase_modes'}
    from ehas_plant.rig.description import rig_from_dict
    with pytest.raises(ConfigError, match='phase_modes'):
        rig_from_dict(raw)
    with pytest.raises(ConfigError, match='phase_modes'):
        load_rig('serial_leg').with_overrides({'controller.phase_modes.ramp_law': 'pid',
                                               'controller.phase_modes.transverse_gains.kp': 1.0})


# ---------------------------------------------------------------- the motion plan


@pytest.mark.parametrize('plan', PLANS)
def test_motion_sample_is_the_plans_strokes_and_task(base, plan):
    rig = rig_of(base, plan)
    m = make_motion_plan(rig, check=False)
    assert isinstance(m, QuadrupedMotion)
    assert m.task_channels[-len(QUADRUPED_TASK_EXTRA):] == QUADRUPED_TASK_EXTRA
    geo = rig.mechanism.geometry
    for t in (0.0, 3.3, 12.0, 17.5, 23.5, 31.0, rig.duration):
        dem, task = m.sample(t)
        assert len(dem) == 48 and len(task) == len(m.task_channels)
        want = m.plan.stroke_demand(t)
        assert dem == [v for r in want for v in r]
        body, feet = m.plan.demand(t)
        ch = dict(zip(m.task_channels, task))
        for j in (1, 2, 3, 4):
            off = geo.anchor_offset(j)
            for i, a in enumerate('xyz'):
                assert ch[f'foot{j}/r{a}'] == pytest.approx(feet[j - 1][0][i] - body[0][i] - off[i], abs=1e-15)
        com = centre_of_mass(geo, np.array([r[0] for r in want]), body=np.array(body[0]))
        assert [ch['com/x'], ch['com/y'], ch['com/z']] == pytest.approx(list(com), abs=1e-12)


@pytest.mark.parametrize('plan', PLANS)
def test_a_checked_plan_samples_its_ticks_from_the_checks_table(base, plan):
    """After the check, a tick t_k = k dt reads the check's vectorised demands (no IK per tick): the same
    values as the scalar path to rounding, the same channels; a time off the tick grid (or past the plan)
    takes the scalar path."""
    rig = rig_of(base, plan)
    checked = make_motion_plan(rig)
    scalar = make_motion_plan(rig, check=False)
    dt = rig.timing.tick
    n = checked.checked.t.size
    ticks = sorted({0, 1, 2, 5000, 10_000, 17_321, n // 2, n - 2, n - 1} & set(range(n)))
    for k in ticks:
        (dem, task), (dem_s, task_s) = checked.sample(k * dt), scalar.sample(k * dt)
        assert len(dem) == len(dem_s) == 48 and len(task) == len(task_s)
        assert dem == pytest.approx(dem_s, rel=1e-12, abs=1e-15)
        assert task == pytest.approx(task_s, rel=1e-12, abs=1e-15)
        assert dem == checked.checked.strokes[k].ravel().tolist()      # the table's row, not a new IK
    off_grid = 0.5 * dt * 3
    assert checked.sample(off_grid) == scalar.sample(off_grid)
    past = (n + 10) * dt
    assert checked.sample(past) == scalar.sample(past)


def test_the_heave_demands_40_mm_down_and_back_on_the_body(base):
    m = make_motion_plan(rig_of(base, 'heave'), check=False)
    z = [dict(zip(m.task_channels, m.sample(t)[1]))['body/z'] for t in (10.0, 15.0, 20.0)]
    za = base.mechanism.geometry.anchor_height
    assert z == pytest.approx([za, za - 0.040, za], abs=1e-12)                 # (5.6)


def test_wrong_actuator_order_is_refused(base):
    from dataclasses import replace
    swapped = replace(base, actuators=tuple(base.actuators[i] for i in [1, 0] + list(range(2, 12))))
    with pytest.raises(ConfigError, match='actuators'):
        QuadrupedMotion(swapped)


# ---------------------------------------------------------------- task kinematics


@pytest.mark.parametrize('roll', ['exact', 'small_angle'])
def test_compiled_task_point_equals_the_numpy_fk_and_com(base, roll):
    rig = base.with_overrides({'mechanism.geometry.roll_model': roll})
    geo = rig.mechanism.geometry
    p = pack_task(geo)
    rng = np.random.default_rng(3)
    r, c = np.empty((4, 3)), np.empty(3)
    for y in rng.uniform(0.005, 0.055, (50, 12)):
        task_point(p, y, r, c)
        assert np.allclose(r, fk(geo, y).feet, atol=1e-13, rtol=0)
        assert np.allclose(c, centre_of_mass(geo, y), atol=1e-13, rtol=0)


@pytest.mark.parametrize('plan,t', [('heave', 15.0), ('walk_representative', 18.0),
                                    ('walk_representative', 23.5), ('static_walk', 27.0)])
def test_task_kinematics_of_the_demanded_strokes_give_the_demand(base, plan, t):
    rig = rig_of(base, plan)
    m = make_motion_plan(rig, check=False)
    tk = make_task_kinematics(rig)
    assert tk.channels == QUADRUPED_TASK_MEASURED
    dem, task = m.sample(t)
    d = dict(zip(m.task_channels, task))
    got = dict(zip(tk.channels, tk.forward(dem[0::4], int(round(t / rig.timing.tick)))))
    for k in ('body/x', 'body/y', 'body/z', 'com/x', 'com/y', 'com/z'):
        assert got[k] == pytest.approx(d[k], abs=1e-9), k
    for j in (1, 2, 3, 4):
        for a in 'xyz':
            assert got[f'foot{j}/r{a}'] == pytest.approx(d[f'foot{j}/r{a}'], abs=1e-9)


def test_task_kinematics_sees_a_body_offset_through_the_stance_feet(base):
    """Strokes that put the body 5 mm lower (feet fixed) read back as C 5 mm lower."""
    rig = rig_of(base, 'heave')
    m = make_motion_plan(rig, check=False)
    tk = make_task_kinematics(rig)
    k = int(round(15.0 / rig.timing.tick))
    body, feet = m.plan.demand(15.0)
    from ehas_kinematics.quadruped import ik
    low = ((body[0][0], body[0][1], body[0][2] - 0.005),) + body[1:]
    y = [r[0] for r in ik(rig.mechanism.geometry, low, feet).strokes()]
    got = dict(zip(tk.channels, tk.forward(y, k)))
    assert got['body/z'] == pytest.approx(body[0][2] - 0.005, abs=1e-9)


# ---------------------------------------------------------------- per-phase laws


def test_valve_laws_per_phase(base):
    for plan in PLANS:
        for law in ('pid', 'osffpid'):
            rig = rig_of(base, plan, law)
            ph = controller_phases(rig)
            for a in rig.actuators:
                segs = valve_segments(rig, a, ph)
                if a.name.startswith('transverse'):                     # spec 3.5: PID only, always
                    assert [(t, s.type, (s.gains.kp, s.gains.ki, s.gains.kd)) for t, s in segs] == \
                        [(0.0, 'pid', (25.0, 15.0, 0.2))]
                    continue
                gains = (25.0, 15.0, 0.2) if law == 'pid' else (10.0, 5.0, 0.1)      # spec 3.5 table
                got = [(t, s.type, (s.gains.kp, s.gains.ki, s.gains.kd)) for t, s in segs]
                if plan == 'heave' or law == 'pid':
                    assert got == [(0.0, law, gains)]
                else:                                   # the ramp and hold on PID with the run's gains, then OSFFPID
                    assert got == [(0.0, 'pid', gains), (15.0, 'osffpid', gains)]


def test_ramp_gains_option_pid_set(base):
    rig = rig_of(base, 'walk_representative', 'osffpid', {'controller.phase_modes.ramp_gains': 'pid_set'})
    segs = valve_segments(rig, rig.actuators[0], controller_phases(rig))
    assert [(s.type, s.gains.kp) for _, s in segs] == [('pid', 25.0), ('osffpid', 10.0)]


def _first_order_run(ctl, n, switch_k=None, y0=0.03):
    """A valve-cylinder caricature: y' = -g V (negative voltage extends), a constant load creep c; demand a ramp."""
    dt, g, creep = 1e-3, 0.3, 2e-3
    y, out = y0, []
    for k in range(n):
        if isinstance(ctl, PhasedController):
            ctl.select(k)
        yd = y0 + 0.01 * k * dt
        cmd = ctl.update((yd, 0.01, 0.0, 0.0), y)
        out.append(cmd)
        y += dt * (-g * cmd.voltage + creep)
    return out


@pytest.mark.parametrize('handover', ['bumpless', 'carry'])
def test_law_switch_on_the_labelled_tick_and_its_handover(base, handover):
    rig = rig_of(base, 'walk_representative', 'osffpid', {'controller.phase_modes.handover': handover})
    act = rig.actuators[1]
    ctl = make_valve_controller(rig, act, [(0.0, 'pid'), (0.5, 'selected')], rig.timing.tick)
    assert isinstance(ctl, PhasedController) and ctl.starts == [0, 500]
    out = _first_order_run(ctl, 800)
    assert [h.tick for h in ctl.handovers] == [500] and ctl.type == 'osffpid'
    assert (out[499].v_f0, out[500].v_f0 != 0.0) == (0.0, True)        # the feedforward starts on tick 500
    step = abs(out[500].voltage - out[499].voltage)
    typical = max(abs(out[k].voltage - out[k - 1].voltage) for k in range(400, 499))
    if handover == 'bumpless':
        assert step < 3 * typical + 1e-12                                # as smooth as the PID's own ticks
        assert abs(ctl.handovers[0].step) < 1e-12
        parts = out[500]
        assert parts.v_f0 + parts.v_fl + parts.v_fbeta + parts.v_b == pytest.approx(parts.unsaturated, abs=1e-12)
    else:
        assert step > 10 * typical                                       # the feedforward steps in


def test_the_switch_is_by_tick_index_so_sim_and_node_agree(base):
    rig = rig_of(base, 'static_walk', 'osffpid')
    a, b = (make_valve_controller(rig, rig.actuators[0], controller_phases(rig), rig.timing.tick)
            for _ in range(2))
    tick_ns = int(round(rig.timing.tick * 1e9))
    va = _first_order_run(a, 20)                    # the simulator: select(k)
    for k in range(20):
        b.select((k * tick_ns) // tick_ns)          # the node: select(stamp // tick)
    assert isinstance(a, PhasedController) and a.starts[1] == 15000
    assert all(isinstance(c, PID) for c in a.controllers[:1])
    assert [c.voltage for c in va] == [c.voltage for c in _first_order_run(
        make_valve_controller(rig, rig.actuators[0], controller_phases(rig), rig.timing.tick), 20)]


# ---------------------------------------------------------------- indices of a synthetic run


def _synthetic_run(rig, offsets, slip_leg=0, slip=0.0):
    """Measured = demand - offsets (task channels), actuators with error 1 mm, 0.5 V; the plant's feet where
    planned (plus a slip of ``slip`` on ``slip_leg`` growing linearly over its stance)."""
    m = make_motion_plan(rig, check=False)
    tk = make_task_kinematics(rig)
    dt = 0.01
    t = np.arange(int(round(rig.duration / dt))) * dt
    cols = {c: np.zeros(t.size) for c in column_names(rig, m.task_channels, (), tk.channels)}
    cols['t'] = t
    body, feet = m.plan.demand_array(t)
    for k, tk_ in enumerate(t):
        _, task = m.sample(float(tk_))
        for c, v in zip(m.task_channels, task):
            cols[f'{c}_d'][k] = v
    for c in tk.channels:
        cols[c] = cols[f'{c}_d'] - offsets.get(c, 0.0)
    strokes = m.plan.stroke_demand_array(t)[:, :, 0]
    for i, n in enumerate(ACTUATOR_NAMES):
        cols[f'{n}/error'] = np.full(t.size, 1e-3)
        cols[f'{n}/coil'] = np.full(t.size, 0.5)
        cols[f'{n}/true_y'] = strokes[:, i]
    for i, a in enumerate('xyz'):
        cols[f'true/body/{a}'] = body[:, 0, i]
    for j in (1, 2, 3, 4):
        for i, a in enumerate('xyz'):
            cols[f'true/foot_{j}/{a}'] = feet[:, j - 1, 0, i].copy()
    if slip_leg:
        st = m.plan.stance_array(t)[:, slip_leg - 1] & (t >= rig.score_start)
        cols[f'true/foot_{slip_leg}/x'] += np.where(st, slip * (t - rig.score_start) / rig.plan.duration, 0.0)
    from dataclasses import replace
    return RunData(cols, replace(rig, timing=replace(rig.timing, tick=dt)))


def test_indices_of_a_synthetic_heave(base):
    rig = rig_of(base, 'heave')
    run = _synthetic_run(rig, {'com/z': 0.002, 'com/x': -0.001, 'foot2/rz': 0.004}, slip_leg=3, slip=0.8e-3)
    res = evaluate_quadruped(run)
    i = res['indices']
    a = index_amplitude(rig.plan)
    assert a == 0.020
    assert i['IAE_com_z'] == pytest.approx(0.002 / a, rel=1e-9)
    assert i['IAE_com_x'] == pytest.approx(0.001 / a, rel=1e-9)
    assert i['RMSE_com_z'] == pytest.approx(0.002, rel=1e-9)
    assert res['foot_leg'] == 2 and i['IAE_foot_z'] == pytest.approx(0.004 / a, rel=1e-9)
    for n in ACTUATOR_NAMES:
        assert i[f'IAE_{n}'] == pytest.approx(1e-3 / a, rel=1e-9)
        assert i[f'CE_{n}'] == pytest.approx(0.25 / 4.0, rel=1e-9)           # V_max = 2 V (spec 5.1)
        assert i[f'TV_{n}'] == pytest.approx(0.5 * res['scored_s'], rel=1e-9)
    assert i['foot_slip_max'] == pytest.approx(0.8e-3, rel=0.01)
    assert res['foot_slip_per_foot_m']['foot_1'] == 0.0
    assert i['support_margin_min'] > 0.25                                     # heave: 360 mm of plan check


def test_indices_of_a_synthetic_static_walk_support_and_swing_foot(base):
    rig = rig_of(base, 'static_walk')
    run = _synthetic_run(rig, {})
    res = evaluate_quadruped(run)
    i = res['indices']
    assert i['IAE_com_z'] == 0.0 and i['foot_slip_max'] == 0.0
    # the planned walk's margin (docs/quadruped.md: 1.79 mm at 28.137 s on the 1 ms grid)
    assert 0.0 < i['support_margin_min'] < 0.004
    assert 27.0 < res['support']['t_min_s'] < 30.0
    wr = evaluate_quadruped(_synthetic_run(rig_of(base, 'walk_representative'), {'foot4/rx': 0.003}))
    assert wr['foot_leg'] == 4 and wr['indices']['IAE_foot_x'] == pytest.approx(0.003 / 0.08, rel=1e-9)


def test_foot_slip_is_left_out_without_plant_feet(base):
    rig = rig_of(base, 'heave')
    run = _synthetic_run(rig, {})
    for j in (1, 2, 3, 4):
        for a in 'xyz':
            del run.columns[f'true/foot_{j}/{a}']
    assert foot_slip(run, np.ones(len(run), bool)) is None
    res = evaluate_quadruped(run)
    assert 'foot_slip_max' not in res['indices'] and any('foot_slip_max' in n for n in res['notes'])
    assert math.isfinite(res['indices']['support_margin_min'])


# ---------------------------------------------------------------- the robot stands and heaves on its feet

@pytest.fixture(scope='module')
def heave_runs(base):
    """One 0.2 Hz heave cycle after a 1 s hold, both laws, offline on the default rig (valve set N_tight,
    integrals started holding the rest)."""
    from ehas_bringup.reports.quadruped import evaluate_quadruped
    from ehas_bringup.offline.simulator import simulate
    out = {}
    for law in ('pid', 'osffpid'):
        rig = rig_of(base, controller=law, settle_time=1.0, cycles=1).with_options(frequency=0.2)
        run = simulate(rig)
        out[law] = (run, evaluate_quadruped(run))
    return out


def test_the_free_standing_robot_holds_its_pose_and_heaves_on_its_feet(heave_runs):
    """Both laws: the body follows the 40 mm heave within 6 mm in Z with X held within 15 mm, every stroke
    within 2 mm of its demand, every foot still (slip < 1 mm) and the supply at its relief (measured 2026-12-24:
    Z 4.0 / 2.5 mm, X 1.4 / 6.6 mm, strokes 1.03 / 0.69 mm, slip 18 / 48 um for PID / OSFFPID; the twelve
    valves' rest draw is 28.7 L/min of the pump's 58.8 under N_tight; under the leg's set C it is 57.2 and the
    pump pressure collapses in the first descent, docs/quadruped_plant.md "Valve set")."""
    for law, (run, res) in heave_runs.items():
        z = run['true/body/z']
        assert z.min() < z[0] - 0.035, (law, z[0] - z.min())          # the body went down by about 40 mm
        zd = run['body/z_d'] - run['body/z_d'][0] + z[0]
        assert np.max(np.abs(z - zd)) < 6e-3, law
        assert np.max(np.abs(run['true/body/x'] - run['true/body/x'][0])) < 15e-3, law
        for a in run.rig.actuators:
            assert np.max(np.abs(run[f'{a.name}/yd'] - run[f'{a.name}/true_y'])) < 2e-3, (law, a.name)
        assert res['indices']['foot_slip_max'] < 1e-3, law
        assert run['true_pp'].min() > 0.99 * run.rig.supply.relief_pressure, law


def test_the_loop_starts_holding_the_rest_voltage(heave_runs):
    """integral_start 'holding': the first command of every valve is its rest holding voltage (plant rest
    solve) to within the first tick's measurement noise through K_P."""
    from ehas_plant.physics.plant import rest_holding_voltages
    run = heave_runs['pid'][0]
    hold = rest_holding_voltages(run.rig)
    for i, a in enumerate(run.rig.actuators):
        assert run[f'{a.name}/voltage'][0] == pytest.approx(hold[i], abs=25.0 * 3e-5), a.name


def test_osffpid_tracks_the_heave_better_than_pid_in_com_z(heave_runs):
    """Issue 10 must-show (spec 5.5): OSFFPID below PID in IAE_com_z, here on one 0.2 Hz cycle (the full
    three-cycle runs at 0.1 and 0.2 Hz are in docs/quadruped.md)."""
    assert heave_runs['osffpid'][1]['indices']['IAE_com_z'] < heave_runs['pid'][1]['indices']['IAE_com_z']


@pytest.mark.parametrize('build', ['make_motion_plan(rig, check=False)', 'make_task_kinematics(rig)'])
def test_the_per_tick_kernel_is_compiled_at_construction(build):
    """The planner's and forward_kinematics' per-tick kernel (task_point) is compiled or loaded from numba's cache
    when the core object is built, before a node's loop starts, not at its first tick (cold cache: ~1 s there)."""
    import subprocess
    import sys
    code = ('from ehas_plant.rig.description import load_rig\n'
            'from ehas_kinematics.plans.motion import make_motion_plan, make_task_kinematics\n'
            'from ehas_kinematics.quadruped_task import task_point\n'
            "rig = load_rig('quadruped')\n"
            'assert not task_point.signatures\n'
            f'{build}\n'
            'print(len(task_point.signatures))\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout.split()[-1]) >= 1


def test_the_swayed_static_walk_keeps_the_com_inside_the_support(base):
    """Issue 10's static walk under PID with plan.static_walk_sway = 80 mm [A]: the support margin stays positive
    through the whole cycle (the spec 4.4 gait without sway tips in leg 1's swing: docs/quadruped.md, "The static
    walk"). Open loop, a stance foot slides more than 1 mm (the landed feet off their planned footholds: the
    stance legs fight through the ground); with the footholds registered at touchdown none slides 1 mm."""
    from ehas_bringup.offline.simulator import simulate
    rig = rig_of(base, 'static_walk', static_walk_sway=0.080)
    ind = evaluate_quadruped(simulate(rig))['indices']
    assert ind['support_margin_min'] > 0.02, ind['support_margin_min']
    assert ind['RMSE_com_z'] < 0.003
    assert ind['foot_slip_max'] > 1e-3, ind['foot_slip_max']
    registered = evaluate_quadruped(simulate(rig_of(base, 'static_walk', static_walk_sway=0.080,
                                                    foothold_registration='touchdown')))['indices']
    assert registered['support_margin_min'] > 0.02, registered['support_margin_min']
    assert registered['foot_slip_max'] < 1e-3, registered['foot_slip_max']


@pytest.mark.parametrize('margin,slip,verdict', [(0.06, 0.0005, 'holds'), (0.06, 0.002, 'does not hold'),
                                                 (-0.01, 0.0005, 'does not hold')])
def test_the_report_judges_the_registered_static_walk_on_both_criteria(margin, slip, verdict):
    from ehas_bringup.reports.quadruped import REPORT_RUN_OPTIONS, claims
    res = {'static_walk_pid_registered': {'indices': {'support_margin_min': margin, 'foot_slip_max': slip}}}
    (c,) = [c for c in claims(res, {}) if 'foothold_registration=touchdown' in c['claim']]
    assert c['verdict'] == verdict
    assert REPORT_RUN_OPTIONS['static_walk_pid_registered']['plan.foothold_registration'] == 'touchdown'
