"""Faults in a running graph (issue 12): a node killed (SIGKILL) or stalled (SIGSTOP 200 ms) mid-run. The
valves reach 0 V by the watchdog that should act, after its ticks (its own report on /diagnostics in the
recording, with the wall time from the last input, and the 0 V output after it); the bringup names the dead node
and stops the run; the recording reads up to the fault (ehas_bringup.checks.faults)."""
import os

import pytest
from ehas_bringup.checks.faults import run_fault
from ehas_plant.rig.description import load_rig

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

RIG = load_rig('single_cylinder')
#: below this share of its ticks recorded before the fault the machine did not hold the rig in real time
#: (other processes' load); the watchdogs' behaviour is then not what is being tested
HELD = 0.9


def _realtime_held(r):
    if r.held_rate is None or r.held_rate < HELD:
        pytest.skip(f'the machine did not hold the rig at 1 kHz before the fault ({r.held_rate} of the ticks '
                    f'recorded); rerun on a quieter machine')


@pytest.mark.parametrize('node, limit', [('valve_controller', RIG.io.watchdog_ticks),
                                         ('motion_planner', RIG.io.watchdog_ticks),
                                         ('plant', RIG.io.watchdog_ticks),
                                         ('io_module', RIG.io.output_watchdog_ticks)])
def test_a_killed_node_in_realtime_puts_the_valves_at_0_V(tmp_path, node, limit):
    r = run_fault(RIG, node, 'KILL', 'realtime', tmp_path, seconds=6.0)
    _realtime_held(r)
    assert not r.ok
    assert any(node in p for p in r.problems), r.problems
    assert r.recording_complete, r.notes
    assert r.ticks_to_safe is not None, (r.safe_by, r.notes)
    assert r.ticks_to_safe == limit, (r.ticks_to_safe, r.safe_by, r.notes)
    assert "0 V recorded after the trip" in r.notes or node == "io_module", r.notes


def test_a_killed_controller_in_lockstep_runs_no_tick_on_a_stale_command(tmp_path):
    r = run_fault(RIG.with_options(cycles=60), 'valve_controller', 'KILL', 'lockstep', tmp_path)
    assert not r.ok and any('valve_controller' in p for p in r.problems), r.problems
    assert r.ticks_to_safe == 0, r.notes


def test_a_killed_recorder_is_named_and_its_file_repaired(tmp_path):
    r = run_fault(RIG, 'recorder', 'KILL', 'realtime', tmp_path, seconds=6.0)
    assert not r.ok and any('recorder' in p for p in r.problems), r.problems
    assert not r.recording_complete and r.repaired
    assert r.messages_kept > 500


def test_a_stalled_controller_trips_the_watchdog_and_the_run_recovers(tmp_path):
    """SIGSTOP 200 ms (more than the 20-tick watchdog): the coil goes to 0 V, then, after SIGCONT, commands
    flow again and the run completes."""
    r = run_fault(RIG, 'valve_controller', 'STOP', 'realtime', tmp_path, seconds=6.0, pause=0.2)
    _realtime_held(r)
    assert r.ok, r.problems
    assert r.ticks_to_safe == RIG.io.watchdog_ticks, (r.ticks_to_safe, r.notes)


def test_the_fault_reaches_the_named_node_only(tmp_path):
    """The plant's process, not the io_module's (whose path holds 'ehas_plant'), nor a ``ros2 run`` wrapper;
    a controller by its ``__node:=`` name. Stand-in processes with the nodes' command lines."""
    import subprocess
    import sys

    from ehas_bringup.checks.faults import node_processes
    run = tmp_path / 'run'
    run.mkdir()
    lib = tmp_path / 'install' / 'ehas_plant' / 'lib' / 'ehas_plant'
    lib.mkdir(parents=True)
    args = ['--ros-args', '--params-file', str(run / 'params.yaml')]
    procs = {}
    try:
        for name in ('plant', 'io_module'):
            (lib / name).write_text('import time\ntime.sleep(60)\n')
            procs[name] = subprocess.Popen([sys.executable, str(lib / name), *args])
        ctl = lib.parent.parent.parent / 'ehas_control' / 'lib' / 'ehas_control'
        ctl.mkdir(parents=True)
        (ctl / 'valve_controller').write_text('import time\ntime.sleep(60)\n')
        procs['valve_controller_lower'] = subprocess.Popen(
            [sys.executable, str(ctl / 'valve_controller'), *args, '-r', '__node:=valve_controller_lower'])
        procs['wrapper'] = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)', 'ros2', 'run',
                                             'ehas_plant', 'plant', *args])
        import time
        time.sleep(0.5)
        assert node_processes('plant', run) == [procs['plant'].pid]
        assert node_processes('io_module', run) == [procs['io_module'].pid]
        assert node_processes('valve_controller_lower', run) == [procs['valve_controller_lower'].pid]
        assert node_processes('valve_controller', run) == []
        assert node_processes('plant', tmp_path / 'other') == []
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
