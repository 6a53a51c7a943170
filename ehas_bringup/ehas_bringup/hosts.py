"""The rig split the DDS way across two hosts (issue 12, "Two hosts"; docs/reliability.md).

Two hosts, each a set of the graph's nodes:

* ``rig``: the plant, the io_module and the recorder (the rig side: the I/O module's watchdog acts there, and
  the recorder keeps the coil and the plant's state whatever happens to the link, so the safe state is in
  the recording; before a cut it hears every topic of both hosts across the link);
* ``control``: the valve controller(s), the motion_planner and, on a task-space rig, forward_kinematics.

``--hosts local-split`` makes the two hosts on this machine: two network namespaces joined by a veth pair,
addresses from the 198.18.0.0/15 benchmarking range (default 198.18.0.1/30 and 198.18.0.2/30), ``lo`` up in
each. :class:`LocalSplit` is the placement ``run_graph(placement=...)`` takes: for each node the prefix that
starts it in its namespace (``ip netns exec NS``, which execs the node in place: same pid, process group,
parent-death signal and /proc CPU figures as without it) and its environment.

DDS between the hosts: a Fast DDS XML profile per host (written into the run folder, ``fastdds_<host>.xml``)
with the UDPv4 transport only (no shared memory: both namespaces see one /dev/shm, and a cut link would not
cut shared-memory traffic), no multicast, and the initial peers 127.0.0.1 (its own host) and the other
host's address, so discovery reaches exactly the two peers; ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``
so that rmw_fastrtps takes the profile as it is. Why not ``LOCALHOST`` + ``ROS_STATIC_PEERS`` +
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: under ``LOCALHOST`` rmw_fastrtps (Jazzy) turns the builtin transports
off and adds its own shared-memory and UDP transports, so the variable does not take effect (measured: the
node still maps Fast DDS segments of /dev/shm; docs/reliability.md).

While the graph runs the bringup asks :meth:`LocalSplit.check` (every 0.5 s) whether each host still hears
the other (its veth is up and receives packets); a host that lost its peer is a problem naming the lost
host and its nodes, and the run stops :data:`GRACE_S` later (the rig host's watchdogs act meanwhile).
After it, :meth:`LocalSplit.after_run` reads the recording: which nodes stopped being heard, and when, the
io_module's watchdog diagnostics, and each valve's ticks from its last command to 0 V.
"""
from __future__ import annotations

import ipaddress
import json
import os
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ehas_plant.errors import RigError
from ehas_plant.runtime.topics import (TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_PLANT_STATE, TOPIC_SENSORS,
                                       TOPIC_TASK_DEMAND, TOPIC_TASK_MEASURED)

__all__ = ['HOSTS_CHOICES', 'HostsError', 'Host', 'LocalSplit', 'host_of_node', 'fastdds_profile', 'parse_hosts',
           'can_make_namespaces', 'TEST_NET']

#: the benchmarking range (RFC 2544) the hosts' addresses come from
TEST_NET = ipaddress.ip_network('198.18.0.0/15')
DEFAULT_ADDRESSES = ('198.18.0.1/30', '198.18.0.2/30')
HOSTS_CHOICES = ('local-split',)
#: Fast DDS participants per host the initial peers reach (ports of participant ids 0..N-1): a host runs one
#: per node (bench_bank and the quadruped: 12 controllers + planner + fk on the control host)
MAX_PARTICIPANTS_PER_HOST = 32
RIG_NODES = ('recorder', 'io_module', 'plant')
CONTROL_NODES = ('valve_controller', 'motion_planner', 'forward_kinematics')
#: a host that received nothing for this long after the clock started has lost its peer (at 1 kHz the
#: graph sends hundreds of packets a second each way; before the clock only discovery, every few seconds)
SILENCE_S = 1.0
CHECK_PERIOD_S = 0.5
#: how long the run goes on after a lost peer was seen, before the bringup stops it
GRACE_S = 2.0


class HostsError(RigError):
    """A --hosts value that cannot be used, or namespaces that cannot be made."""


def host_of_node(node: str) -> str:
    """The host ('rig' or 'control') a node of the graph runs on."""
    if node in RIG_NODES:
        return 'rig'
    if node in CONTROL_NODES or node.startswith('valve_controller_'):
        return 'control'
    if node == 'rig_container':
        raise HostsError("--hosts needs --arrangement process-per-node (the composed rig_container is one "
                         "process and cannot be split across hosts)")
    raise HostsError(f'node {node!r} has no host (rig: {", ".join(RIG_NODES)}; control: '
                     f'{", ".join(CONTROL_NODES)}, valve_controller_*)')


def fastdds_profile(peers: list[str], max_participants: int = MAX_PARTICIPANTS_PER_HOST,
                    interfaces: list[str] | None = None, announcement_period: float | None = None,
                    heartbeat_period: float | None = None, comment: str = 'ehas --hosts: UDPv4 only (no shared memory), no multicast, discovery to its own '
                                   'host and its peers only') -> str:
    """A Fast DDS XML profile (the default participant profile): UDPv4 only, no multicast, initial peers
    127.0.0.1 and ``peers`` (the other hosts' addresses); ``interfaces``: the only interfaces it uses (a
    whitelist; None: every one); ``announcement_period`` [s]: how often the participant announces itself to its
    peers (None: Fast DDS's 3 s); ``heartbeat_period`` [s]: the default data writer's heartbeat period, how
    long a reliable reader may wait to acknowledge a writer's last sample (None: Fast DDS's 3 s). Also the
    one-host loopback profile (``bringup.local_udp_profile``)."""
    locators = ''.join(f'\n          <locator><udpv4><address>{a}</address></udpv4></locator>'
                       for a in ['127.0.0.1', *peers])
    whitelist = '' if not interfaces else '\n      <interfaceWhiteList>' + ''.join(
        f'<address>{a}</address>' for a in interfaces) + '</interfaceWhiteList>'
    announce = '' if announcement_period is None else (
        '\n        <discovery_config><leaseAnnouncement><sec>{}</sec><nanosec>{}</nanosec></leaseAnnouncement>'
        '</discovery_config>'.format(int(announcement_period), int(round((announcement_period % 1) * 1e9))))
    writer = '' if heartbeat_period is None else (
        '\n  <data_writer profile_name="ehas_writer" is_default_profile="true">\n    <times><heartbeatPeriod>'
        '<sec>{}</sec><nanosec>{}</nanosec></heartbeatPeriod></times>\n  </data_writer>'.format(
            int(heartbeat_period), int(round((heartbeat_period % 1) * 1e9))))
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<!-- {comment} -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ehas_udpv4</transport_id>
      <type>UDPv4</type>{whitelist}
      <maxInitialPeersRange>{int(max_participants)}</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ehas_host" is_default_profile="true">
    <rtps>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports><transport_id>ehas_udpv4</transport_id></userTransports>
      <builtin>{announce}
        <metatrafficUnicastLocatorList><locator/></metatrafficUnicastLocatorList>
        <initialPeersList>{locators}
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>{writer}
</profiles>
'''


def host_env(env: dict[str, str], profile: Path) -> dict[str, str]:
    """A node's environment on a split host: the profile as it is (SYSTEM_DEFAULT), no other discovery
    setting that would override it."""
    env = dict(env)
    for k in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY', 'FASTDDS_BUILTIN_TRANSPORTS', 'RMW_FASTRTPS_USE_QOS_FROM_XML',
              'ROS_DISCOVERY_SERVER'):
        env.pop(k, None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    env['RMW_IMPLEMENTATION'] = env.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'
    return env


def _ip(*args: str, check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess:
    proc = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise HostsError(f'ip {" ".join(args)} failed ({proc.returncode}): {proc.stderr.strip()}')
    return proc


def can_make_namespaces() -> str | None:
    """None if this process can make network namespaces and veth pairs, else why not."""
    if not hasattr(os, 'geteuid') or os.geteuid() != 0:
        return 'network namespaces need root (CAP_SYS_ADMIN and CAP_NET_ADMIN)'
    try:
        probe = f'ehasprobe{os.getpid()}'
        proc = _ip('netns', 'add', probe, check=False)
        if proc.returncode != 0:
            return f'ip netns add failed: {proc.stderr.strip()}'
        _ip('netns', 'del', probe, check=False)
    except (OSError, subprocess.SubprocessError) as exc:
        return f'ip netns cannot be used here: {exc}'
    return None


def remove_stale_namespaces() -> list[str]:
    """Delete the namespaces (and so their veth ends) that a split run whose process is gone left behind
    (``ehas-PID-N-rig|ctl`` with no process PID); returns their names. A live process of that pid keeps
    them (pid reuse errs on the side of leaving them)."""
    import re
    gone = []
    for line in _ip('netns', 'list', check=False).stdout.splitlines():
        m = re.match(r'^(ehas-(\d+)-\d+-(?:rig|ctl))\b', line.strip())
        if m and not Path(f'/proc/{m.group(2)}').exists():
            _ip('netns', 'del', m.group(1), check=False)
            gone.append(m.group(1))
    return gone


@dataclass
class Host:
    """One host of a split run: its name, its address/prefix, and (local-split) its namespace and veth end."""

    name: str
    address: str                      # e.g. 198.18.0.1/30
    netns: str | None = None
    dev: str | None = None
    nodes: list[str] = field(default_factory=list)   # the nodes started on it (filled as they start)

    @property
    def ip(self) -> str:
        return self.address.split('/')[0]

    def label(self) -> str:
        nodes = ', '.join(self.nodes) if self.nodes else 'no nodes'
        return f"host {self.name!r} ({self.ip}: {nodes})"


class LocalSplit:
    """Two network namespaces joined by a veth pair: the placement of a split run on this machine.

    A context manager: ``__enter__`` makes the namespaces (unique names per process and instance),
    ``__exit__``/:meth:`close` deletes them (the veth goes with them) whatever happened."""

    _COUNT = [0]

    def __init__(self, addresses: tuple[str, str] = DEFAULT_ADDRESSES, tag: str | None = None) -> None:
        a, b = (ipaddress.ip_interface(x) for x in addresses)
        for x in (a, b):
            if x.ip not in TEST_NET:
                raise HostsError(f'--hosts address {x} is not in {TEST_NET} (the benchmarking range)')
        if a.network != b.network or a.ip == b.ip:
            raise HostsError(f'--hosts addresses {a} and {b} must be two addresses of one subnet')
        LocalSplit._COUNT[0] += 1
        # names carry the making process's pid (a later run deletes the namespaces of a dead one: a SIGKILLed
        # bringup cannot clean up) and a count; a veth name has at most 15 characters
        tag = tag or f'{os.getpid()}-{LocalSplit._COUNT[0] % 100}'
        self.tag = tag
        dev = tag.replace('-', 'x')
        self.hosts = {'rig': Host('rig', str(a), f'ehas-{tag}-rig', f'eh{dev}r'[:15]),
                      'control': Host('control', str(b), f'ehas-{tag}-ctl', f'eh{dev}c'[:15])}
        self.made = False
        self._rx: dict[str, tuple[int, float]] = {}     # host -> (rx packets, time it last grew)
        self._last_check = 0.0
        self.lost: dict[str, str] = {}                  # host -> the problem said about it
        self.lost_at: float | None = None               # time.time() of the first loss seen
        self._lost_since: dict[str, float] = {}         # host -> monotonic time its loss was first seen
        self._reported = False
        self.profiles: dict[str, Path] = {}

    # --- namespaces -----------------------------------------------------------------------------------
    def __enter__(self) -> 'LocalSplit':
        self.setup()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def setup(self) -> None:
        why = can_make_namespaces()
        if why:
            raise HostsError(f'--hosts local-split: {why}')
        remove_stale_namespaces()
        rig, ctl = self.hosts['rig'], self.hosts['control']
        try:
            self.made = True
            for h in (rig, ctl):
                _ip('netns', 'add', h.netns)
            _ip('link', 'add', rig.dev, 'type', 'veth', 'peer', 'name', ctl.dev)
            for h in (rig, ctl):
                _ip('link', 'set', h.dev, 'netns', h.netns)
                _ip('-n', h.netns, 'addr', 'add', h.address, 'dev', h.dev)
                _ip('-n', h.netns, 'link', 'set', 'lo', 'up')
                _ip('-n', h.netns, 'link', 'set', h.dev, 'up')
            # a permanent neighbour entry for the peer on each side: without it, a lost peer leaves its
            # address unresolved, the kernel queues every datagram to it for ARP (unres_qlen_bytes = 212992
            # = wmem_default here) and a DDS writer's blocking send waits for socket memory for the 3 s of
            # each resolution round: the io_module's cRIO loop stalled 2.5-3.0 s at a time after a cut
            # (measured, docs/reliability.md, "A lost peer")
            mac = {h.name: json.loads(_ip('-n', h.netns, '-j', 'link', 'show', h.dev).stdout)[0]['address']
                   for h in (rig, ctl)}
            for h, o in ((rig, ctl), (ctl, rig)):
                _ip('-n', h.netns, 'neigh', 'replace', o.ip, 'lladdr', mac[o.name], 'dev', h.dev, 'nud', 'permanent')
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Delete both namespaces (their veth ends go with them) and a veth left in this namespace."""
        if not self.made:
            return
        for h in self.hosts.values():
            _ip('netns', 'del', h.netns, check=False)
            _ip('link', 'del', h.dev, check=False)      # only if it never moved into its namespace
        self.made = False

    def exists(self) -> dict[str, bool]:
        """Whether each namespace is still listed (for the tests' cleanup check)."""
        listed = _ip('netns', 'list', check=False).stdout
        return {h.netns: any(line.split()[0] == h.netns for line in listed.splitlines() if line.strip())
                for h in self.hosts.values()}

    def cut(self, host: str = 'control') -> None:
        """Cut the link: ``ip link set DEV down`` in ``host``'s namespace (the other end loses its carrier)."""
        h = self.hosts[host]
        _ip('-n', h.netns, 'link', 'set', h.dev, 'down')

    def link_stats(self, host: str) -> dict[str, Any]:
        """The host's veth end: operstate, rx/tx packets and bytes (``ip -s -j link show``)."""
        h = self.hosts[host]
        proc = _ip('-n', h.netns, '-s', '-j', 'link', 'show', h.dev, check=False, timeout=5.0)
        try:
            info = json.loads(proc.stdout)[0]
        except (ValueError, IndexError):
            return {'operstate': 'GONE', 'rx_packets': 0, 'tx_packets': 0, 'rx_bytes': 0, 'tx_bytes': 0}
        st = info.get('stats64', info.get('stats', {}))
        return {'operstate': info.get('operstate', '?'), 'rx_packets': st['rx']['packets'],
                'tx_packets': st['tx']['packets'], 'rx_bytes': st['rx']['bytes'], 'tx_bytes': st['tx']['bytes']}

    # --- the placement run_graph uses -------------------------------------------------------------------
    def start(self, node: str, env: dict[str, str], run_dir: Path) -> tuple[list[str], dict[str, str]]:
        """The command prefix and the environment that start ``node`` on its host."""
        h = self.hosts[host_of_node(node)]
        if h.name not in self.profiles:
            peers = [o.ip for o in self.hosts.values() if o is not h]
            path = Path(run_dir) / f'fastdds_{h.name}.xml'
            path.write_text(fastdds_profile(peers))
            self.profiles[h.name] = path
        if node not in h.nodes:
            h.nodes.append(node)
        return ['ip', 'netns', 'exec', h.netns], host_env(env, self.profiles[h.name])

    def describe(self) -> str:
        roles = {'rig': ', '.join(RIG_NODES), 'control': ', '.join(CONTROL_NODES[:2]) + ' (+ forward_kinematics)'}
        return '; '.join(f'host {h.name!r} {h.address} in netns {h.netns} ({roles[h.name]})'
                         for h in self.hosts.values())

    def pids(self, host: str) -> list[int]:
        """The processes in ``host``'s namespace (``ip netns pids``)."""
        out = _ip('netns', 'pids', self.hosts[host].netns, check=False).stdout
        return [int(x) for x in out.split() if x.isdigit()]

    def check(self, clocked: bool) -> list[str]:
        """Problems for each host that lost its peer: its veth end is not up, or (after the clock started,
        while the other host's nodes still run) it received nothing for :data:`SILENCE_S`. Returned once,
        when a loss has lasted :data:`GRACE_S` (one that clears before is forgotten): until then the run goes
        on, so that the rig host's watchdogs act and the recorder keeps the safe state before the stop."""
        now = time.monotonic()
        if now - self._last_check < CHECK_PERIOD_S or self._reported:
            return []
        self._last_check = now
        for name, h in self.hosts.items():
            st = self.link_stats(name)
            rx, since = self._rx.get(name, (-1, now))
            if st['rx_packets'] != rx or not clocked:
                self._rx[name] = (st['rx_packets'], now)
                since = now
            why = None
            if st['operstate'] != 'UP':
                why = f'link {h.dev} is {st["operstate"]}' + (' (no carrier)' if st['operstate'] == 'LOWERLAYERDOWN'
                                                              else '')
            elif clocked and now - since >= SILENCE_S and all(self.pids(o) for o in self.hosts if o != name):
                # silence counts while the other host's nodes still run (a lockstep run's nodes end by
                # themselves after their ticks: their link goes quiet, nothing is lost)
                why = f'nothing received on {h.dev} for {now - since:.1f} s'
            if why is None:
                self.lost.pop(name, None)
                self._lost_since.pop(name, None)
                continue
            others = [o for o in self.hosts.values() if o is not h]
            self.lost[name] = (f'lost peer: {" and ".join(o.label() for o in others)} no longer heard on host '
                               f'{name!r} ({h.ip}): {why}')
            if name not in self._lost_since:
                self._lost_since[name] = now
                self.lost_at = self.lost_at or time.time()
        lasting = [n for n, t in self._lost_since.items() if now - t >= GRACE_S]
        if lasting:
            self._reported = True
            first = min(self._lost_since.values())
            return [f'{text}; the run stopped {now - first:.1f} s after it was seen' for text in self.lost.values()]
        return []

    def after_run(self, mcap: Path) -> list[str]:
        """After a lost peer (one :meth:`check` reported): from the recording, the nodes that stopped being
        heard (and when), the io_module's watchdog diagnostics and each valve's ticks from its last command to
        0 V; nothing when no peer was lost (a loss seen within :data:`GRACE_S` of the run's own end is not
        one)."""
        if not self._reported or not Path(mcap).exists():
            return []
        try:
            heard = heard_until(Path(mcap), [n for h in self.hosts.values() for n in h.nodes])
            safe = coil_after_last_command(Path(mcap))
        except Exception as exc:  # noqa: BLE001 - a report on a broken recording must not hide the run's problems
            return [f'lost peer: the recording could not be read for who was heard last: {exc}']
        out = []
        # the run went on GRACE_S after the loss was seen: a node last heard GRACE_S / 2 before the newest
        # message of any node stopped being heard (the recorder's log times lag under load; a margin, not 0)
        t0, newest = heard['first_tick_ns'], max(heard['last_ns'].values(), default=0)
        silent = sorted(((t, n) for n, t in heard['last_ns'].items() if newest - t > GRACE_S / 2 * 1e9))
        if silent:
            out.append('lost peer: last heard in the recording (s after the first tick): ' + ', '.join(
                f'{n} ({host_of_node(n)}) {(t - t0) * 1e-9:.3f}' for t, n in silent))
        if heard['watchdog']:
            out.append('lost peer: io_module said: ' + '; '.join(heard['watchdog']))
        if safe:
            out.append('lost peer: coil at 0 V after the last command: ' + ', '.join(
                f"{v} {'never' if r['ticks'] is None else str(r['ticks']) + ' ticks'}"
                f"{'' if r['zero_to_end'] else ' (not 0 V to the end)'}" for v, r in safe.items()))
        return out


def _owner(topic: str, nodes: list[str]) -> str | None:
    """The node of ``nodes`` that publishes ``topic`` (as the rig's nodes do), by which the recording hears it."""
    if topic.startswith('/ehas/') and topic.endswith('/command'):
        own = f"valve_controller_{topic[len('/ehas/'):-len('/command')]}"
        return own if own in nodes else ('valve_controller' if 'valve_controller' in nodes else None)
    owner = {TOPIC_DEMAND: 'motion_planner', TOPIC_TASK_DEMAND: 'motion_planner',
             TOPIC_TASK_MEASURED: 'forward_kinematics', TOPIC_SENSORS: 'plant', TOPIC_PLANT_STATE: 'plant',
             TOPIC_MEASUREMENTS: 'io_module', TOPIC_COIL: 'io_module'}.get(topic)
    return owner if owner in nodes else None


def heard_until(mcap: Path, nodes: list[str]) -> dict[str, Any]:
    """From a recording: each node's last message (the recorder's log time, ns), the first tick's (the first
    plant state), and the io_module's watchdog and 0 V diagnostics (their texts, once each)."""
    from .recording.mcap_reader import read_messages, read_raw_messages
    last: dict[str, int] = {}
    first: int | None = None
    owners: dict[str, str | None] = {}
    for raw in read_raw_messages(mcap):
        if first is None and raw.topic == TOPIC_PLANT_STATE:
            first = raw.log_time_ns
        if raw.topic not in owners:
            owners[raw.topic] = _owner(raw.topic, nodes)
        owner = owners[raw.topic]
        if owner is not None:
            last[owner] = max(last.get(owner, 0), raw.log_time_ns)
    said: list[str] = []
    for _t, _type, _log, msg in read_messages(mcap, ['/diagnostics']):
        for st in msg.status:
            if st.name == 'io_module' and ('watchdog' in st.message or '0 V' in st.message) and st.message not in said:
                said.append(st.message)
    return {'last_ns': last, 'first_tick_ns': first or 0, 'watchdog': said}


def coil_after_last_command(mcap: Path) -> dict[str, dict[str, Any]]:
    """A realtime recording's ``/ehas/coil``, per valve: the stamp of the last coil message that forwarded a
    command (its command-latency channel > 0: the io_module took a command in that loop), the stamp of the
    first 0 V after it, the ticks between (stamp difference / the rig's tick, rounded), and whether the valve
    stays at 0 V to the end of the recording. ``ticks`` None: no 0 V after the last command."""
    import yaml
    from ehas_plant.rig.description import rig_from_dict

    from .recording.mcap_reader import read_messages, rig_description
    text = rig_description(mcap)
    if text is None:
        return {}
    rig = rig_from_dict(yaml.safe_load(text))
    tick_ns = int(round(rig.timing.tick * 1e9))
    names = [a.name for a in rig.actuators]
    coil = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, list(m.position))
            for _t, _ty, _log, m in read_messages(mcap, [TOPIC_COIL])]
    coil.sort(key=lambda c: c[0])
    n = len(names)
    out = {}
    for i, v in enumerate(names):
        cmd = [j for j, (_s, x) in enumerate(coil) if len(x) == 2 * n and x[n + i] > 0]
        if not cmd:
            out[v] = {'last_command_ns': None, 'zero_ns': None, 'ticks': None, 'zero_to_end': False}
            continue
        j = cmd[-1]
        zero = next((k for k in range(j + 1, len(coil)) if coil[k][1][i] == 0.0), None)
        out[v] = {'last_command_ns': coil[j][0], 'zero_ns': None if zero is None else coil[zero][0],
                  'ticks': None if zero is None else int(round((coil[zero][0] - coil[j][0]) / tick_ns)),
                  'zero_to_end': zero is not None and all(c[1][i] == 0.0 for c in coil[zero:]),
                  'coil_before': coil[j][1][i]}
    return out


def parse_hosts(value: str | None) -> LocalSplit | None:
    """``--hosts``: None (one host, as before), ``local-split`` or ``local-split:ADDR/P,ADDR/P`` (two
    namespaces on this machine; the rig host gets the first address). Not yet entered (a context manager)."""
    if value is None or value in ('', 'none', 'local'):
        return None
    kind, _, rest = value.partition(':')
    if kind != 'local-split':
        raise HostsError(f'--hosts {value!r}; valid: local-split[:ADDR/PREFIX,ADDR/PREFIX] (two real machines: '
                         f'docs/reliability.md, "Two hosts")')
    if not rest:
        return LocalSplit()
    parts = rest.split(',')
    if len(parts) != 2:
        raise HostsError(f'--hosts {value!r}: give two addresses, the rig host\'s first (e.g. '
                         f'local-split:198.18.0.1/30,198.18.0.2/30)')
    try:
        return LocalSplit((parts[0].strip(), parts[1].strip()))
    except ValueError as exc:
        raise HostsError(f'--hosts {value!r}: {exc}') from exc
