"""The bringup's end of a run without ROS: the clock's log mark, and the stop order with stand-in processes.

Once the plant says its last samples are acknowledged it ends itself: the bringup stops every other node
meanwhile (SIGINT), leaves the plant unsignalled unless it hangs, and stops the recorder last.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from ehas_bringup.bringup import RUN_ENDED_MARK, _LogWatch, stop_graph

#: a stand-in node: notes each signal it gets (name, time) in its file; ends on SIGINT after ``linger``
#: seconds, or by itself after ``life`` seconds
NODE = r'''
import signal, sys, time
path, life, linger = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
stop = []
def note(signum, frame):
    with open(path, 'a') as f:
        f.write(f'{signal.Signals(signum).name} {time.monotonic()}\n')
    stop.append(time.monotonic())
signal.signal(signal.SIGINT, note)
open(path, 'w').close()
end = time.monotonic() + life
while time.monotonic() < end and not stop:
    time.sleep(0.005)
if stop:
    time.sleep(linger)
with open(path, 'a') as f:
    f.write(f'EXIT {time.monotonic()}\n')
'''


def _start(tmp: Path, name: str, life: float, linger: float = 0.0) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, '-c', NODE, str(tmp / name), str(life), str(linger)],
                         start_new_session=True)
    deadline = time.monotonic() + 10
    while not (tmp / name).exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return p


def _events(tmp: Path, name: str) -> dict[str, float]:
    return {k: float(v) for k, v in (line.split() for line in (tmp / name).read_text().splitlines())}


def test_the_log_watch_finds_marks_appended_in_pieces(tmp_path):
    log = tmp_path / 'plant.log'
    log.write_bytes(b'[INFO] starting the cl')
    watch = _LogWatch(log, (b'starting the clock', RUN_ENDED_MARK))
    assert watch.update() == set()
    with open(log, 'ab') as f:
        f.write(b'ock\n[INFO] run complete\n[INFO] last samples ackno')
    assert watch.update() == {b'starting the clock'}
    with open(log, 'ab') as f:
        f.write(b'wledged after 0.106 s\n')
    assert watch.update() == {b'starting the clock', RUN_ENDED_MARK}


def test_the_log_watch_of_a_missing_file_sees_nothing(tmp_path):
    assert _LogWatch(tmp_path / 'none.log', (RUN_ENDED_MARK,)).update() == set()


def test_an_ending_plant_is_not_signalled_and_the_recorder_stops_last(tmp_path):
    """The plant ends by itself 0.6 s on; the io_module needs 0.3 s after its SIGINT; the recorder is
    signalled only after both are gone."""
    procs = {'recorder': _start(tmp_path, 'recorder', 60), 'io_module': _start(tmp_path, 'io_module', 60, 0.3),
             'plant': _start(tmp_path, 'plant', 0.6)}
    t0 = time.monotonic()
    stop_graph(procs, ['recorder', 'io_module', 'plant'], ending=['plant'])
    assert all(p.poll() is not None for p in procs.values())
    plant, io, rec = (_events(tmp_path, n) for n in ('plant', 'io_module', 'recorder'))
    assert 'SIGINT' not in plant                                  # it ended itself
    assert io['SIGINT'] < t0 + 0.3 < io['EXIT']                   # signalled at once, meanwhile
    assert rec['SIGINT'] > max(plant['EXIT'], io['EXIT'])        # the recorder last


def test_a_hung_ending_plant_is_signalled_in_the_end(tmp_path, monkeypatch):
    """An ending clock process that does not end within its wait gets SIGINT like any node."""
    import ehas_bringup.bringup as bringup
    waits = []
    real = bringup._await_exit
    monkeypatch.setattr(bringup, '_await_exit', lambda procs, names, timeout, hurry=None:
                        waits.append(timeout) or real(procs, names, 0.3, hurry))
    procs = {'recorder': _start(tmp_path, 'recorder', 60), 'plant': _start(tmp_path, 'plant', 60)}
    stop_graph(procs, ['recorder', 'plant'], ending=['plant'])
    plant, rec = _events(tmp_path, 'plant'), _events(tmp_path, 'recorder')
    assert waits == [10.0]
    assert 'SIGINT' in plant and rec['SIGINT'] > plant['EXIT']
