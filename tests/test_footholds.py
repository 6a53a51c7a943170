"""The foothold registration of the quadruped's planner (ehas_kinematics.plans.footholds; issue 10): the
landed foot's measured position replaces its planned foothold in X and Y from the next tick on, bounded by
plan.foothold_registration_limit; 'off' (the thesis' open-loop plan) registers nothing."""
import numpy as np
import pytest
from ehas_kinematics.plans.motion import QuadrupedMotion, QuadrupedTaskKinematics
from ehas_kinematics.quadruped import ik
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig


def _rig(**plan):
    sets = {'plan.static_walk_start': 'standing', 'plan.settle_time': 0.1, 'plan.phase_time': 0.5,
            'plan.static_walk_sway': 0.08, **{f'plan.{k}': v for k, v in plan.items()}}
    return load_rig('quadruped').with_overrides(sets).with_options(plan='static_walk')


def _strokes_of(plan, t, shift):
    """The twelve strokes of the plan's pose at t with the feet moved by ``shift`` (4, 3) [m]."""
    return [r[0] for r in ik(plan.geometry, *plan.demand(t, shift)).strokes()]


def test_a_touchdown_registers_the_landed_foot_where_it_is():
    rig = _rig(foothold_registration='touchdown')
    motion = QuadrupedMotion(rig)
    reg = motion.registration
    assert reg.active and sorted(reg.ticks.items()) == [(1100, 4), (1600, 1), (2600, 2), (3100, 3)]
    k = 1100
    before = motion.sample(k * 1e-3)
    assert reg.needs(k + 1) == k and reg.needs(k) is None        # the demand after a touchdown waits for it
    shift = np.zeros((4, 3))
    shift[3] = (0.004, -0.003, 0.002)                             # foot 4 landed 4 mm ahead, 3 mm aside, 2 mm up
    shift[0] = (0.010, 0.0, 0.0)                                  # foot 1 (in stance) is not registered here
    assert motion.observe(k, _strokes_of(motion.plan, k * 1e-3, shift))
    assert reg.needs(k + 1) is None
    np.testing.assert_allclose(reg.offsets[3], (0.004, -0.003, 0.0), atol=1e-9)   # X, Y; Z is the ground's
    assert not reg.offsets[:3].any()
    # the next demand is the plan's with foot 4 moved: its strokes are the IK of the moved foothold
    flat, task = motion.sample((k + 1) * 1e-3)
    want = _strokes_of(motion.plan, (k + 1) * 1e-3, np.vstack([np.zeros((3, 3)), [[0.004, -0.003, 0.0]]]))
    np.testing.assert_allclose(flat[0::4], want, atol=1e-12)
    assert flat[0::4] != before[0][0::4]
    # the forward kinematics repeats the registration on the same measurements
    fk = QuadrupedTaskKinematics(rig)
    fk.forward(_strokes_of(motion.plan, k * 1e-3, shift), k)
    np.testing.assert_array_equal(fk.registration.offsets, reg.offsets)


def test_a_foot_far_off_its_plan_is_registered_up_to_the_limit():
    motion = QuadrupedMotion(_rig(foothold_registration='touchdown', foothold_registration_limit=0.005))
    shift = np.zeros((4, 3))
    shift[3] = (0.030, 0.040, 0.0)
    motion.observe(1100, _strokes_of(motion.plan, 1.1, shift))
    np.testing.assert_allclose(motion.registration.offsets[3], (0.003, 0.004, 0.0), atol=1e-9)


def test_off_registers_nothing_and_the_planned_demand_stays():
    rig = _rig()
    motion = QuadrupedMotion(rig)
    assert not motion.registration.active and motion.registration.needs(10**6) is None
    shift = np.zeros((4, 3))
    shift[3] = (0.004, 0.0, 0.0)
    assert not motion.observe(1100, _strokes_of(motion.plan, 1.1, shift))
    assert motion.sample(1.101)[0] == motion.plan.sample(1.101)[0]
    with pytest.raises(ConfigError, match='foothold_registration'):
        load_rig('quadruped').with_overrides({'plan.foothold_registration': 'always'})


def test_realtime_registers_every_pending_touchdown_with_the_newest_measurement():
    motion = QuadrupedMotion(_rig(foothold_registration='touchdown'))
    shift = np.zeros((4, 3))
    shift[3] = (0.002, 0.0, 0.0)
    y = _strokes_of(motion.plan, 1.1, shift)
    assert not motion.registration.observe_latest(1100, y)           # not yet past the touchdown
    assert motion.registration.observe_latest(1105, y)
    assert motion.registration.offsets[3, 0] == pytest.approx(0.002, abs=1e-9)
