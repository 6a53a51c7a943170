"""The rig split the DDS way across two hosts (issue 12, "Two hosts"): two network namespaces joined by a veth
pair (ehas_bringup.hosts.LocalSplit), the plant, io_module and recorder on host 'rig', the controller and the
planner on host 'control', Fast DDS over UDPv4 only with discovery to the two peers.

* lockstep: the split run records ehas sim sample for sample (as tests/test_graph_lockstep.py compares), each
  node ran in its namespace, no node mapped a Fast DDS shared-memory segment, and the graph's messages went
  over the veth (its packet counters, both ways, at least one packet per tick);
* realtime, the link cut mid-run (``ip link set DEV down`` in the control namespace): the I/O watchdog puts
  the valve at 0 V within ``io.watchdog_ticks`` ticks of the last command it forwarded (from the recorded
  /ehas/coil stamps), the valve stays there, and the bringup names the lost host and its nodes.

Realtime, not lockstep, for the cut: the I/O watchdog counts the cRIO loop's wall-clock ticks, and a lockstep
io_module has none (message-driven: a lockstep run without commands stalls until the plant's stall_timeout).

Skipped, with the reason, where network namespaces cannot be made (not root, no ``ip netns``). Each fixture
deletes its namespaces (and so the veth) in its finalizer, whatever the run did; the last test checks it.
"""
import os
import threading
import time

import pytest
from ehas_bringup.bringup import run_graph
from ehas_bringup.hosts import LocalSplit, can_make_namespaces, coil_after_last_command
from ehas_bringup.recording.mcap_reader import is_complete
from ehas_plant.rig.description import load_rig
from test_graph_lockstep import assert_records_the_simulator

WHY_NOT = can_make_namespaces() if os.environ.get('AMENT_PREFIX_PATH') else 'needs the ./ehas environment'
pytestmark = pytest.mark.skipif(WHY_NOT is not None, reason=str(WHY_NOT))

#: ticks of slack beyond the watchdog's own (as tests/test_faults.py): the loop that counts and the stamps
#: run apart when a starved loop loses ticks (spin.Deadlines restarts its schedule)
SLACK = 5
#: packets one end of the veth may count that the other does not yet (its two ends are read one after the other)
IN_FLIGHT = 2
MADE: list[LocalSplit] = []      # every split the fixtures made, for the cleanup check


def _split(request) -> LocalSplit:
    split = LocalSplit()
    MADE.append(split)
    request.addfinalizer(split.close)
    split.setup()
    return split


def _wait_for_clock(run_root, th, timeout=300.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and th.is_alive():
        for log in run_root.glob('*/logs/plant.log'):
            if b'starting the clock' in log.read_bytes():
                return True
        time.sleep(0.05)
    return False


class _Watch(threading.Thread):
    """While the run goes: the processes in each namespace and whether any maps a Fast DDS SHM segment."""

    def __init__(self, split):
        super().__init__(daemon=True)
        self.split, self.done = split, threading.Event()
        self.pids = {h: set() for h in split.hosts}
        self.shm_maps: dict[int, list[str]] = {}

    def run(self):
        while not self.done.is_set():
            for h in self.split.hosts:
                for pid in self.split.pids(h):
                    self.pids[h].add(pid)
                    try:
                        maps = open(f'/proc/{pid}/maps').read()
                    except OSError:
                        continue
                    segs = sorted({line.split()[-1] for line in maps.splitlines() if '/dev/shm/fastrtps' in line})
                    if segs:
                        self.shm_maps[pid] = segs
            self.done.wait(0.5)


@pytest.fixture(scope='module')
def split_lockstep(request, tmp_path_factory):
    split = _split(request)
    rig = load_rig('single_cylinder').with_options(controller='osffpi', frequency=1.0, cycles=2)
    before = {h: split.link_stats(h) for h in split.hosts}
    watch = _Watch(split)
    watch.start()
    try:
        res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp('split'), progress=False,
                        placement=split)
    finally:
        watch.done.set()
        watch.join()
    after = {h: split.link_stats(h) for h in split.hosts}
    return rig, res, split, watch, before, after


def test_a_split_lockstep_run_records_the_simulator_sample_for_sample(split_lockstep):
    rig, res, _split_, _watch, _b, _a = split_lockstep
    assert res.ok, res.problems
    assert all(c == 0 for c in res.exit_codes.values()), res.exit_codes
    assert_records_the_simulator(rig, res.mcap)


def test_each_node_ran_in_its_namespace_without_shared_memory(split_lockstep):
    _rig, res, split, watch, _b, _a = split_lockstep
    where = {'recorder': 'rig', 'io_module': 'rig', 'plant': 'rig', 'valve_controller': 'control',
             'motion_planner': 'control'}
    assert set(res.node_pids) == set(where), res.node_pids
    for node, host in where.items():
        assert res.node_pids[node] in watch.pids[host], (node, host, res.node_pids, watch.pids)
    assert not watch.shm_maps, f'Fast DDS shared memory mapped by {watch.shm_maps}'
    for host in split.hosts:
        profile = (res.run_dir / f'fastdds_{host}.xml').read_text()
        assert '<useBuiltinTransports>false</useBuiltinTransports>' in profile and '<type>UDPv4</type>' in profile


def test_the_messages_went_over_the_veth_both_ways(split_lockstep):
    """Each command and each measurement crosses the link once per tick: at least one packet per tick
    each way on the veth ends' counters (rig end rx = control end tx)."""
    _rig, res, _split_, _watch, before, after = split_lockstep
    d = {h: {k: after[h][k] - before[h][k] for k in ('rx_packets', 'tx_packets', 'rx_bytes', 'tx_bytes')}
         for h in after}
    print('veth counters over the run:', d)
    assert d['rig']['rx_packets'] >= res.ticks and d['control']['rx_packets'] >= res.ticks, d
    # the same link seen from its two ends. The ends are read by two `ip` calls one after the other, so a packet
    # sent between them, or still in the receiving end's queue, shows on one end only (once 10448 against 10447)
    assert abs(d['rig']['rx_packets'] - d['control']['tx_packets']) <= IN_FLIGHT, d
    assert abs(d['rig']['tx_packets'] - d['control']['rx_packets']) <= IN_FLIGHT, d


@pytest.fixture(scope='module')
def cut_realtime(request, tmp_path_factory):
    split = _split(request)
    rig = load_rig('single_cylinder').with_options(controller='osffpi', frequency=1.0, cycles=8)
    root = tmp_path_factory.mktemp('cut')
    out = {}

    def go():
        out['res'] = run_graph(rig, mode='realtime', run_root=root, duration=8.0, progress=False, placement=split)
    th = threading.Thread(target=go)
    th.start()
    clocked = _wait_for_clock(root, th)
    if clocked:
        time.sleep(2.5)                      # into the run: commands flowing
        out['cut_ns'] = time.time_ns()
        split.cut('control')
    th.join()
    assert clocked, out.get('res') and out['res'].problems
    _held_before(rig, out['res'].mcap, out['cut_ns'])
    return rig, out['res'], split


def _held_before(rig, mcap, t_ns):
    """Skip when the machine did not hold the rig at 1 kHz before the cut (the plant's or the I/O module's loop
    recorded under 90 % of its ticks: load, or the split's UDP traffic on two cores); the watchdog, which
    counts the I/O module's loops, would then describe the load, not the rig."""
    from ehas_bringup.checks.faults import held_rate
    from ehas_plant.runtime.topics import TOPIC_MEASUREMENTS, TOPIC_SENSORS
    held = held_rate(mcap, rig.timing.tick, t_ns, (TOPIC_SENSORS, TOPIC_MEASUREMENTS)) or 0.0
    if held < 0.9:
        pytest.skip(f'the machine did not hold the rig at 1 kHz before the cut ({held:.2f} of the ticks of the '
                    f'slower loop recorded)')


def test_a_cut_link_puts_every_valve_at_0_V_within_the_watchdog(cut_realtime):
    rig, res, _split_ = cut_realtime
    assert is_complete(res.mcap), 'the recording was not closed'
    safe = coil_after_last_command(res.mcap)
    print('coil after the last command:', safe)
    assert set(safe) == {a.name for a in rig.actuators}
    for valve, r in safe.items():
        assert r['ticks'] is not None, (valve, r, res.problems)
        assert 0 < r['ticks'] <= rig.io.watchdog_ticks + SLACK, (valve, r)
        assert r['zero_to_end'], (valve, r)


def test_a_cut_link_is_reported_with_the_lost_host_and_its_nodes(cut_realtime):
    _rig, res, _split_ = cut_realtime
    print(*res.problems, sep='\n')
    assert not res.ok
    lost = [p for p in res.problems if p.startswith('lost peer:')]
    assert any("host 'control'" in p and 'valve_controller' in p and 'motion_planner' in p and 'DOWN' in p
               for p in lost), res.problems
    heard = [p for p in lost if 'last heard in the recording' in p]
    assert heard and 'valve_controller (control)' in heard[0] and 'io_module' not in heard[0], res.problems
    assert any('coil at 0 V after the last command' in p for p in lost), res.problems
    # the nodes themselves were stopped by the bringup, none failed
    assert all(c == 0 for c in res.exit_codes.values()), res.exit_codes


def test_the_namespaces_and_the_veth_are_gone(split_lockstep, cut_realtime, request):
    """The finalizers delete what the fixtures made; here the module's fixtures are torn down first by
    closing each split (as its finalizer does) and checking nothing of it is left."""
    assert len(MADE) >= 2
    for split in MADE:
        split.close()
        assert not any(split.exists().values()), split.exists()
        links = os.popen('ip -o link show').read()
        assert all(h.dev not in links for h in split.hosts.values()), links
