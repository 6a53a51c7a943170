"""Bringup: start the rig's node graph with ``ros2 run``, record it to MCAP, stop it cleanly.

No rclpy here: the bringup is a process supervisor. Each node runs in its own
process group, started by ``ros2 run PKG EXE --ros-args ...`` where a ``ros2``
command exists, otherwise by the very executable ``ros2 run`` would start,
found through the ament index (``<prefix>/lib/PKG/EXE``).

Order: recorder, io_module, valve controllers, motion_planner, plant. The plant
waits until every topic has its readers (``wait_topics``) before it starts the
clock. A lockstep run ends when the plant has run its ticks; a realtime run after
its duration. Once the plant says its last samples are acknowledged
(:data:`RUN_ENDED_MARK` in its log; its process then ends itself), every other
node gets SIGINT (to its process group; ``ros2 run`` does not forward SIGTERM),
then SIGTERM and SIGKILL after bounded waits. A node's process ends only after
its readers acknowledged its last samples (``process.acknowledge_last_samples``),
and the recorder is stopped last, so that it writes out everything.

However the bringup itself ends, no node outlives it:

* SIGINT, SIGTERM or SIGHUP to the bringup (Ctrl-C, ``kill``, a closed terminal)
  only set a flag while the graph is up; the supervising loop sees it within
  50 ms and stops the graph in the order above (a second signal skips the
  remaining waits: SIGKILL at once, the recorder still last). The run then
  reports ``stopped by SIGTERM`` (etc.) as a problem.
* SIGKILL of the bringup: each process it started has PR_SET_PDEATHSIG(SIGTERM)
  (``_child_setup``), and every node sets it again for its own parent in
  ``run_node``. Without ``ros2`` the node is the bringup's child; with it the
  ``ros2 run`` wrapper is, and the wrapper's death signals the node.

CPU per node is measured on the node's own process: under ``ros2 run`` the
wrapper's child (found by scanning ``/proc``; the wrapper itself only waits).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import yaml
from ehas_plant.errors import RigError
from ehas_plant.machine import usable_cores
from ehas_plant.runtime.exit_codes import TEARDOWN_BACKSTOP, TEARDOWN_HUNG_CODES
from ehas_plant.runtime.topics import (TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_PLANT_STATE, TOPIC_SENSORS,
                                       TOPIC_TASK_DEMAND, TOPIC_TASK_MEASURED, command_topic)
from ehas_plant.rig.description import GRAPH_ARRANGEMENTS, GraphSettings, Rig, rig_from_dict
from ehas_plant.rig.schema import unflatten

__all__ = ['NodeSpec', 'RunResult', 'effective_raw', 'run_graph', 'find_executable', 'rig_topics', 'ARRANGEMENTS',
           'DEFAULT_ARRANGEMENT', 'process_specs']

#: how the rig's nodes map to processes: one process each (``ros2 run PKG EXE`` per node); every rig node in
#: one ``rig_container`` process (one loop, messages between them in process) with the recorder its own
#: process (``composed``); or the recorder in that container too (``composed-all``: no message leaves the
#: process, which is what twelve valves at 1 kHz need: a publish read by another process costs ~45 us more
#: than one read in process; docs/timing.md, "Composition", "Shared inputs and the recorder"); or every node but
#: the plant in it, the plant its own process (``plant-apart``: the physics keeps real time on its own core when
#: the controllers cannot; docs/timing.md, "The quadruped's plant at its stiffness step, and the plant apart")
ARRANGEMENTS = GRAPH_ARRANGEMENTS
#: the arrangements with a ``rig_container``, and those whose container hosts the recorder (every reader of the
#: rig's topics in it but the plant's: its messages handed over in process, spin.InProcessRoute)
CONTAINED = ('composed', 'composed-all', 'plant-apart')
RECORDER_HOSTED = ('composed-all', 'plant-apart')
#: the arrangement of a rig whose file has no ``graph.arrangement``
DEFAULT_ARRANGEMENT = GraphSettings().arrangement
#: how the rig's nodes read and write their named-channel topics (node parameter ``message_path``): serialized
#: CDR (:mod:`ehas_plant.runtime.channel_codec`, the default) or ``sensor_msgs/JointState`` objects (the baseline)
MESSAGE_PATHS = ('cdr', 'typed')


class BringupError(RigError):
    """A node could not be started, died, or the run did not complete."""


def effective_raw(rig: Rig) -> dict[str, Any]:
    """The rig's description with the command-line overrides (controller, gains, demand, pump) applied."""
    raw = yaml.safe_load(yaml.safe_dump(rig.raw))
    ctl = raw.setdefault('controller', {})
    ctl['type'] = rig.controller.type
    ctl['gains'] = {'kp': rig.controller.gains.kp, 'ki': rig.controller.gains.ki, 'kd': rig.controller.gains.kd}
    raw['demand'] = {'amplitude': rig.demand.amplitude, 'frequency': rig.demand.frequency,
                     'cycles': rig.demand.cycles}
    raw['pump_mode'] = rig.pump_mode
    rig_from_dict(raw, source=rig.source)  # the overrides must validate like the file
    return raw


def run_label(rig: Rig) -> str:
    """What a run directory's name says of the demand: the bench's frequency, a leg or heave plan with its
    frequency, a walk by its name (its phases time it, not a frequency)."""
    plan = rig.plan
    if plan is None:
        return f'{rig.frequency:g}Hz'
    if plan.type in ('walk_representative', 'static_walk'):
        return plan.type
    return f'{plan.type}_{rig.frequency:g}Hz'


def rig_topics(rig: Rig) -> list[str]:
    """Every topic of the rig's graph (the recorder's list)."""
    names = [a.name for a in rig.actuators]
    task = [TOPIC_TASK_DEMAND, TOPIC_TASK_MEASURED] if rig.plan is not None else []
    return ['/clock', TOPIC_SENSORS, TOPIC_MEASUREMENTS, TOPIC_DEMAND, *task, *[command_topic(n) for n in names],
            TOPIC_COIL, TOPIC_PLANT_STATE, '/diagnostics', '/parameter_events']   # live parameter changes


def find_executable(package: str, executable: str) -> list[str]:
    """The command that starts PKG's EXE: ``ros2 run`` if present, else the ament-index path it would use."""
    if shutil.which('ros2'):
        return ['ros2', 'run', package, executable]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        exe = Path(prefix) / 'lib' / package / executable
        if marker.exists() and exe.exists() and os.access(exe, os.X_OK):
            return [str(exe)]
    raise BringupError(f'executable {executable!r} of package {package!r} not found in the ament index '
                       f'(AMENT_PREFIX_PATH); was ros_ws built?')


@dataclass
class NodeSpec:
    """One node process of the graph."""

    name: str
    package: str
    executable: str
    params: dict[str, Any] = field(default_factory=dict)
    remaps: list[str] = field(default_factory=list)
    hosts: list[str] = field(default_factory=list)     # a container: its arguments, its nodes 'KIND[:NAME]'


@dataclass
class RunResult:
    """What a run left: its directory, the MCAP, per-node exit codes and problems, CPU per node."""

    run_dir: Path
    mcap: Path
    exit_codes: dict[str, int | None]
    problems: list[str]
    wall_time_s: float
    ticks: int
    domain_id: int
    cpu_per_node: dict[str, float] = field(default_factory=dict)   # cores, from the clock start to the end
    clocked_wall_s: float | None = None                               # wall time from the clock start to the end
    node_pids: dict[str, int] = field(default_factory=dict)          # each node's own process (not ros2 run's)
    stop_signal: str | None = None                                    # the signal that stopped the bringup, if any
    start_cpu_s: dict[str, float] = field(default_factory=dict)      # CPU s each process had used at the first tick

    @property
    def ok(self) -> bool:
        return not self.problems


def _write_params(path: Path, raw: dict[str, Any], specs: list[NodeSpec]) -> None:
    """The run's params file: one section per node (``/<name>``) with everything that node takes (the rig
    nodes: the ``rig.*`` description and their own values; the recorder: its own only), and no ``/**``
    section; with no specs, the rig description alone under ``/**`` (a rig node started by hand).

    Why no ``/**`` beside the node sections: rcl merges every params file and ``-p`` into one list of
    node entries, a ``-p`` going into the ``/**`` entry (created where it first appears), and rclpy applies
    the matching entries in list order, so a node's own section always beat a ``-p name:=value`` given
    after the file, whatever the argument order. With each node's values in its own section only, a
    ``-p`` after ``--params-file`` lands in a ``/**`` entry that comes later and wins, and one before the
    file loses to it: the later argument wins, as ROS users expect."""
    from ehas_plant.runtime.topics import rig_to_parameters
    rig = unflatten(rig_to_parameters(raw))
    doc: dict[str, Any] = {}
    for s in specs:
        own = dict(s.params) if s.package == 'ehas_bringup' else {**rig, **s.params}
        doc[f'/{s.name}'] = {'ros__parameters': own}
    if not specs:
        doc['/**'] = {'ros__parameters': rig}

    class _NoAliases(yaml.SafeDumper):     # rcl's parser refuses YAML anchors/aliases (the shared rig dict)
        def ignore_aliases(self, data: Any) -> bool:
            return True
    path.write_text(yaml.dump(doc, Dumper=_NoAliases, sort_keys=False))


#: environment variable: seconds each rig node of a run looks for a twin at start (``duplicate_check_window``;
#: unset: :data:`LOCAL_DUPLICATE_CHECK_WINDOW` under the run's loopback profile, else the node's 2 s). The test
#: suite sets 0.5: its graphs run one at a time, each in its own domain
DUPLICATE_CHECK_ENV = 'EHAS_DUPLICATE_CHECK_WINDOW'
#: [s] the twin-check window of a run's rig nodes under :func:`local_udp_profile` (32 initial peers on the
#: loopback, an announcement every 0.5 s): a fresh participant of that profile found an idle one's node name
#: in 0.03-0.45 s here (eight tries; with rmw_fastrtps' stock LOCALHOST settings 0.01-1.02 s, hence the nodes'
#: own 2 s); docs/timing.md, "A one-cycle run's wall time"
LOCAL_DUPLICATE_CHECK_WINDOW = 1.0


def _node_specs(rig: Rig, mode: str, ticks: int, mcap: Path, rt_priority: int = 0,
                arrangement: str = 'process-per-node', message_path: str | None = None,
                duplicate_check_window: float | None = None) -> list[NodeSpec]:
    """The run's nodes, in start order (the plant last: it waits for the others), for ``arrangement`` and
    ``message_path``, which decide how many readers of each topic the plant waits for: in a container each
    channel topic the rig's nodes read as CDR has one reader (:class:`ehas_plant.runtime.spin.SharedInput`),
    which the recorder joins when it is hosted too (composed-all), and the hosted nodes' ROS clocks share one
    /clock reader (:func:`ehas_plant.runtime.process.share_clock`)."""
    container = arrangement in CONTAINED
    shared_inputs = container and message_path != 'typed'
    recorder_hosted = arrangement in RECORDER_HOSTED
    plant_apart = arrangement == 'plant-apart'
    names = [a.name for a in rig.actuators]
    # lockstep: every clocked node stops after the run's ticks; realtime: the plant does, the bringup stops the rest
    common = {'mode': mode, 'ticks': ticks if mode == 'lockstep' else 0, 'rt_priority': rt_priority}
    # every rig node's look for a twin at start (None: the node's own default)
    look = {} if duplicate_check_window is None else {'duplicate_check_window': float(duplicate_check_window)}
    common.update(look)

    def prio(offset: int) -> int:
        """SCHED_FIFO priorities around ``rt_priority``, highest first: the plant (the physical world keeps
        time), the recorder (nothing recorded is lost), then the sample-to-command path (controller, then
        io_module), the planner, forward_kinematics."""
        return max(1, rt_priority + offset) if rt_priority else 0
    # measured on a machine that could not hold every loop (docs/timing.md, "Recorder starvation"): with the
    # plant the lowest loop, the io_module and controller above it kept answering at 1 kHz and the plant fell
    # to 0.09x real time; with the recorder below the loops it lost 83 % of the ticks; with the plant on top
    # and the recorder next, the plant kept 0.95x and the recording every tick (the controller, the rig under
    # test, is what falls behind, as it would on a real rig). Every node's threads get its priority
    # (rt_threads 'all'): a DDS receive thread on the normal scheduler waits behind every other process.
    specs = [NodeSpec('recorder', 'ehas_bringup', 'recorder',
                      {'output': str(mcap), 'topics': rig_topics(rig), 'discovery_period': 0.1,
                       'rt_priority': prio(15)})]
    specs.append(NodeSpec('io_module', 'ehas_plant', 'io_module',
                          dict(common, rt_priority=prio(5), rt_threads='all')))
    for n in names:
        nm = 'valve_controller' if len(names) == 1 else f'valve_controller_{n}'
        specs.append(NodeSpec(nm, 'ehas_control', 'valve_controller',
                              {'mode': mode, 'actuator': n, 'rt_priority': prio(10), 'rt_threads': 'all', **look},
                              [f'__node:={nm}']))
    specs.append(NodeSpec('motion_planner', 'ehas_kinematics', 'motion_planner', dict(common, rt_threads='all')))
    task = rig.plan is not None       # a task-space rig (the leg): its forward kinematics node
    if task:
        specs.append(NodeSpec('forward_kinematics', 'ehas_kinematics', 'forward_kinematics',
                              {'mode': mode, 'rt_priority': prio(-5), 'rt_threads': 'all', **look}))
    # readers each topic must have before the clock starts (recorder included)
    n_ctl = len(names) + (1 if task else 0)

    def readers(rig_readers: int) -> int:
        """DDS readers of a topic the rig's nodes read ``rig_readers`` times (as CDR) and the recorder once."""
        if not shared_inputs:
            return rig_readers + 1
        return min(rig_readers, 1) + (0 if recorder_hosted and rig_readers else 1)
    # measurements: the controllers and fk, the recorder, and in realtime the planner's first-sample reader
    # (a typed one, never shared); sensors: the io_module; coil: the plant; each command: the io_module
    # (plant-apart: the plant's coil reader its own, the container's recorder another)
    wait = {TOPIC_SENSORS: readers(1), TOPIC_MEASUREMENTS: readers(n_ctl) + (1 if mode == 'realtime' else 0),
            TOPIC_DEMAND: readers(len(names)), TOPIC_COIL: 1 + readers(0) if plant_apart else readers(1),
            TOPIC_PLANT_STATE: readers(0)}
    wait.update({command_topic(n): readers(1) for n in names})
    if task:
        wait.update({TOPIC_TASK_DEMAND: 1, TOPIC_TASK_MEASURED: 1})
    if mode == 'lockstep':
        # the recorder's reader, the planner's, each clocked node's time source (in a container: one for all
        # hosted nodes, and the recorder apart has its own)
        wait['/clock'] = 1 + 2 + n_ctl if not container else 2 + (1 if recorder_hosted else 2)
    # the plant's hold after every reader has matched on its side (its settle_time, 0.5 s) covers a reader
    # whose own side of the match completes later and would miss the first volatile samples (realtime). In
    # lockstep every rig topic is reliable and transient-local with a writer history of ~1 s of ticks
    # (LOCKSTEP_QOS): such a reader gets what it missed when its match completes, so the clock starts at once
    settle = {'settle_time': 0.0} if mode == 'lockstep' else {}
    specs.append(NodeSpec('plant', 'ehas_plant', 'plant',
                          dict(common, ticks=ticks, rt_priority=prio(20), rt_threads='all',
                               wait_topics=[f'{t}={n}' for t, n in wait.items()],
                               wait_ready=[s.name for s in specs if s.package != 'ehas_bringup'], **settle)))
    return specs


def process_specs(specs: list[NodeSpec], arrangement: str, intra_process: bool = True) -> list[NodeSpec]:
    """The processes that run ``specs`` (the nodes): each node its own (``process-per-node``), the recorder
    alone and every rig node in one ``rig_container`` (``composed``), or every node in it (``composed-all``: the
    recorder hosted last, so that its takes follow the chain's, and the container's messages handed over in
    process), or every node but the plant in it and the plant alone after it (``plant-apart``), in the same
    start order, each hosted node with its own name (its params file section and remaps
    are the same as alone). ``intra_process`` False: composed-all's messages through DDS as well (the
    baseline of ``./ehas bench --scaling``, ``./ehas run --no-intra-process``)."""
    if arrangement not in ARRANGEMENTS:
        raise BringupError(f'arrangement {arrangement!r}; valid choices are {list(ARRANGEMENTS)}')
    if arrangement == 'process-per-node':
        return list(specs)
    alone = [s for s in specs if s.package == 'ehas_bringup']
    hosted = [s for s in specs if s.package != 'ehas_bringup']
    if arrangement in RECORDER_HOSTED:
        hosted, alone = hosted + alone, []
    # plant-apart: the plant its own process, started after the container as before
    plant = [s for s in hosted if s.executable == 'plant'] if arrangement == 'plant-apart' else []
    hosted = [s for s in hosted if s not in plant]
    items = []
    for s in hosted:
        renamed = [r.split(':=', 1)[1] for r in s.remaps if r.startswith('__node:=')]
        if len(renamed) != len(s.remaps):
            raise BringupError(f'node {s.name!r}: remaps {s.remaps} cannot be hosted (only __node:=NAME)')
        items.append(f'{s.executable}:{renamed[0]}' if renamed else s.executable)
    # every reader of the rig hosted (composed-all): the messages between the nodes handed over without DDS
    # (spin.InProcessRoute); with the recorder apart they must reach its DDS reader from tick 0
    flags = ['--intra-process'] if arrangement in RECORDER_HOSTED and intra_process else []
    return alone + [NodeSpec('rig_container', 'ehas_bringup', 'rig_container', hosts=flags + items)] + plant


#: Fast DDS transports of the rig's nodes on one host: 'udp' (UDPv4 on the loopback only; the default) or 'shm'
#: (what rmw_fastrtps sets up itself under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: shared memory and UDP).
#: Why UDP: a reader joining a running rig (`ros2 topic hz`, `ros2 topic echo`) made a rig node's DDS receive
#: thread open the newcomer's shared-memory port inside SharedMemTransport::find_port, holding the writer's
#: lock while it waited ~333 ms there, and the node's loop blocked in publish for that long (perf sched, with
#: call stacks; docs/timing.md, "Inspection"); over the loopback UDP transport a one-valve graph costs the
#: same CPU (1.33-1.36 against 1.30-1.45 cores) at the same rate and latency.
TRANSPORTS = ('udp', 'shm')
DEFAULT_TRANSPORT = 'udp'
#: [s] how often each rig participant announces itself on the loopback (the 'udp' transport)
LOCAL_ANNOUNCEMENT_PERIOD = 0.5
#: [s] the rig writers' heartbeat period on the loopback: a reliable reader acknowledges a writer's last sample
#: only at its next heartbeat, and with Fast DDS's 3 s the plant's end (its 'run complete' on /diagnostics,
#: one message a second) waited 1.9 s for the recorder's acknowledgement in every lockstep run of a process
#: per node (docs/timing.md, "A one-cycle run's wall time")
LOCAL_HEARTBEAT_PERIOD = 0.1
#: the loopback profile's file name in the run folder
LOCAL_PROFILE = 'fastdds_local.xml'


def local_udp_profile() -> str:
    """A Fast DDS XML profile (the default participant profile) for a rig on one host: the UDPv4 transport
    only, on the loopback interface, initial peers on 127.0.0.1, no multicast; a tool in the domain with
    rmw_fastrtps' LOCALHOST defaults finds the rig and talks to it over UDP."""
    from .hosts import fastdds_profile
    # a tool with the LOCALHOST defaults sends its first announcements to the first four participants' ports only;
    # the others answer at their periodic announcement (Fast DDS: every 3 s), which a `ros2 topic list` of 2 s
    # missed (CI: /ehas/plant/state and /ehas/rig_description not listed): announce every 0.5 s
    return fastdds_profile([], 32, interfaces=['127.0.0.1'], announcement_period=LOCAL_ANNOUNCEMENT_PERIOD,
                           heartbeat_period=LOCAL_HEARTBEAT_PERIOD, comment='ehas: a rig on one host over the loopback UDPv4 transport only (no shared memory; '
                                   'bringup.TRANSPORTS)')


def local_profile_applies(env: Mapping[str, str], transport: str) -> bool:
    """True when :func:`transport_env` gives the nodes :func:`local_udp_profile`: the 'udp' transport, the
    LOCALHOST discovery range, and no profile or static peers of the user's."""
    return transport == 'udp' and env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST' \
        and not (env.get('FASTRTPS_DEFAULT_PROFILES_FILE') or env.get('ROS_STATIC_PEERS'))


def transport_env(env: dict[str, str], transport: str, run_dir: Path) -> dict[str, str]:
    """The nodes' environment for ``transport`` (:data:`TRANSPORTS`): 'udp' writes
    :func:`local_udp_profile` into the run folder and points the nodes at it (``SYSTEM_DEFAULT``, so that
    rmw_fastrtps takes the profile as it is), unless the user chose a discovery range other than LOCALHOST or
    a profile of their own; 'shm' leaves rmw_fastrtps' LOCALHOST defaults."""
    if transport not in TRANSPORTS:
        raise BringupError(f'transport {transport!r}; valid choices are {list(TRANSPORTS)}')
    if not local_profile_applies(env, transport):
        return env
    profile = Path(run_dir) / LOCAL_PROFILE
    profile.write_text(local_udp_profile())
    env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile), ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT')
    env['RMW_IMPLEMENTATION'] = env.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'
    return env


#: the environment variable that caps OpenBLAS's thread pool in each node process (see ``_env``)
NODE_BLAS_THREADS_VARIABLE = 'OPENBLAS_NUM_THREADS'


def _env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    # one OpenBLAS thread in a node (respecting a value you set): its arrays are a few channels, never BLAS
    # work, and numpy's import starting a thread per core cost each process ~0.13 s of CPU here
    # (docs/timing.md, "Session 18")
    env.setdefault(NODE_BLAS_THREADS_VARIABLE, '1')
    # who started the nodes (pid and start time, against pid reuse): a node under ros2 run checks it is still
    # there once its own parent-death signal is set (stop._bringup_gone)
    try:
        start = Path(f'/proc/{os.getpid()}/stat').read_text().rsplit(')', 1)[1].split()[19]
        env['EHAS_BRINGUP'] = f'{os.getpid()}:{start}'
    except (OSError, IndexError):
        env['EHAS_BRINGUP'] = str(os.getpid())
    return env


_RUNS_STARTED = [0]


def private_domain_id() -> int:
    """ROS_DOMAIN_ID from the environment if set, else a fresh one per run (1..100, from pid and run count)."""
    if os.environ.get('ROS_DOMAIN_ID'):
        return int(os.environ['ROS_DOMAIN_ID'])
    _RUNS_STARTED[0] += 1
    return 1 + (os.getpid() * 7 + _RUNS_STARTED[0] * 13) % 100


def _child_setup() -> None:
    """In each node's process: its own process group, and SIGTERM when the bringup dies (Linux),
    so that no node outlives a killed bringup and talks into a later run's domain."""
    os.setsid()
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process from /proc (Linux), in seconds."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return None


def _children_of(pids: set[int]) -> dict[int, list[int]]:
    """Direct children of each of ``pids``, from the ppid field of every ``/proc/<pid>/stat`` (Linux; this
    kernel has no ``/proc/<pid>/task/<tid>/children``)."""
    out: dict[int, list[int]] = {p: [] for p in pids}
    try:
        entries = os.listdir('/proc')
    except OSError:
        return out
    for e in entries:
        if not e.isdigit():
            continue
        try:
            ppid = int(Path(f'/proc/{e}/stat').read_text().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if ppid in out:
            out[ppid].append(int(e))
    return out


class _NodePids:
    """Each node's own process: the started one, or under ``ros2 run`` the wrapper's child (once it exists)."""

    def __init__(self, procs: dict[str, subprocess.Popen], wrapped: bool) -> None:
        self.procs = procs
        self.wrapped = wrapped
        self.pids: dict[str, int] = {}

    def update(self) -> dict[str, int]:
        missing = {p.pid: n for n, p in self.procs.items() if n not in self.pids and p.poll() is None}
        if missing and not self.wrapped:
            self.pids.update({n: pid for pid, n in missing.items()})
        elif missing:
            for wrapper, kids in _children_of(set(missing)).items():
                if len(kids) == 1:
                    self.pids[missing[wrapper]] = kids[0]
        return self.pids


class _StopSignals:
    """While the graph is up, SIGINT/SIGTERM/SIGHUP to the bringup only record the signal (restored after).

    Raising from the handler instead (Python's KeyboardInterrupt) could land inside the stop sequence
    and leave it half done. Only the main thread may set handlers; elsewhere nothing is changed."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.received: list[int] = []
        self._old: dict[int, Any] = {}

    def __enter__(self) -> '_StopSignals':
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum: int, _frame: object) -> None:
        self.received.append(signum)

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @property
    def first(self) -> str | None:
        return signal.Signals(self.received[0]).name if self.received else None


#: the clock process's log line when it starts the clock: the run's first tick (``PlantNode``)
CLOCK_STARTED_MARK = b'starting the clock'
#: the clock process's log line when its ticks are over and the recorder has acknowledged its last samples
#: (``PlantNode.finish``); from then on its process only ends itself (its middleware teardown, ~0.3 s here)
RUN_ENDED_MARK = b'last samples acknowledged'


class _LogWatch:
    """Which of some marks a growing log file holds, reading only what was appended since the last look."""

    def __init__(self, path: Path, marks: Sequence[bytes]) -> None:
        self.path, self.marks, self.seen = path, tuple(marks), set()
        self._offset, self._tail = 0, b''

    def update(self) -> set[bytes]:
        if len(self.seen) < len(self.marks):
            try:
                with open(self.path, 'rb') as f:
                    f.seek(self._offset)
                    new = f.read()
            except OSError:
                return self.seen
            self._offset += len(new)
            text = self._tail + new
            self.seen.update(m for m in self.marks if m in text)
            self._tail = text[-max(len(m) for m in self.marks):]
        return self.seen


def _await_exit(procs: dict[str, subprocess.Popen], names: list[str], timeout: float, hurry: Any = None) -> None:
    """Wait (bounded) for processes that end by themselves, without signalling them."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(procs[n].poll() is None for n in names):
        if hurry is not None and hurry():
            return
        time.sleep(0.02)


def _pid_alive(pid: int) -> bool:
    """Whether ``pid`` runs (not gone, not a zombie waiting to be reaped)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except (OSError, IndexError):
        return False


def _stop(procs: dict[str, subprocess.Popen], order: list[str], timeout: float = 5.0,
          hurry: Any = None, node_pids: dict[str, int] | None = None) -> None:
    """SIGINT each node's process group, then SIGTERM, then SIGKILL, each wait bounded.

    Under ``ros2 run`` the started process is the wrapper, which forwards SIGINT only, and the node runs in
    a session of its own: SIGTERM and SIGKILL also go to the node's own process (``node_pids``), and a node
    counts as stopped when both are gone (a node hung in its teardown outlived its killed wrapper).
    ``hurry()`` true (a second stop signal to the bringup) ends the current wait at once."""
    own = {n: pid for n, pid in (node_pids or {}).items() if n in procs and pid != procs[n].pid}

    def alive(n: str) -> bool:
        return procs[n].poll() is None or (n in own and _pid_alive(own[n]))
    for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        up = [n for n in order if alive(n)]
        if not up:
            return
        for n in up:
            try:
                os.killpg(procs[n].pid, sig)
            except ProcessLookupError:
                pass
            if sig != signal.SIGINT and n in own:
                try:
                    os.kill(own[n], sig)
                except ProcessLookupError:
                    pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(alive(n) for n in up):
            if hurry is not None and hurry() and sig != signal.SIGKILL:
                break
            time.sleep(0.02)


def fault_grace(rig: Rig, local: bool) -> float:
    """[s] After a node died mid-run, how long the bringup lets the rig's watchdogs act before it stops the
    rest: twice the slowest watchdog (the plant's output watchdog, ``io.output_watchdog_ticks``), then a
    reliable repair of their reports to the recorder (a heartbeat period under the loopback profile, else
    0.5 s). A normal end needs none: every node's process ends after its last samples are acknowledged."""
    return 2.0 * rig.io.output_watchdog_ticks * rig.timing.tick + (LOCAL_HEARTBEAT_PERIOD if local else 0.5)


def stop_graph(procs: dict[str, subprocess.Popen], order: list[str], ending: Sequence[str] = (),
               hurry: Any = None, node_pids: dict[str, int] | None = None) -> None:
    """The graph's stop, each step bounded (:func:`_stop`): SIGINT to every node but the recorder and the
    ``ending`` processes (the clock process once it said its run ended: it ends itself, and is signalled only
    if it has not after 10 s), then the recorder, last, so that it writes out what the others sent."""
    _stop(procs, [n for n in order if n != 'recorder' and n in procs and n not in ending], timeout=10.0,
          hurry=hurry, node_pids=node_pids)
    ending = [n for n in ending if n in procs]
    if ending:
        _await_exit(procs, ending, 10.0, hurry=hurry)
        _stop(procs, ending, timeout=10.0, hurry=hurry, node_pids=node_pids)
    _stop(procs, [n for n in order if n == 'recorder' and n in procs], timeout=30.0, hurry=hurry,
          node_pids=node_pids)


def twin_window(asked: float | None, local: bool) -> float | None:
    """The rig nodes' ``duplicate_check_window`` for a run [s]: ``asked``, else :data:`DUPLICATE_CHECK_ENV`,
    else :data:`LOCAL_DUPLICATE_CHECK_WINDOW` when the nodes get the run's loopback profile (``local``: one
    host and :func:`local_profile_applies`), else None (the nodes' own 2 s)."""
    if asked is None and os.environ.get(DUPLICATE_CHECK_ENV):
        try:
            asked = float(os.environ[DUPLICATE_CHECK_ENV])
        except ValueError:
            raise BringupError(f'{DUPLICATE_CHECK_ENV}={os.environ[DUPLICATE_CHECK_ENV]!r}: not a number of seconds') \
                from None
    if asked is None and local:
        asked = LOCAL_DUPLICATE_CHECK_WINDOW
    return asked


def run_graph(rig: Rig, *, mode: str = 'lockstep', record: Path | None = None, run_root: Path,
              duration: float | None = None, progress: bool = True, rt_priority: int | None = None,
              stall_timeout: float = 30.0, arrangement: str | None = None, placement: Any = None,
              message_path: str | None = None, recorder: Mapping[str, Any] | None = None,
              transport: str | None = None, intra_process: bool = True,
              meanwhile: Callable[[], None] | None = None,
              duplicate_check_window: float | None = None) -> RunResult:
    """Start the graph, run it, stop it; return what happened. The MCAP is always closed before return.

    ``meanwhile``: called once where work beside the run costs it least (the CLI imports its analysis): as
    soon as the processes are started when they are fewer than this machine's cores (a core is left over while
    they start); else in lockstep at the first tick (the ticks run one hop at a time, so a core is left over);
    else once the run's ticks are over (the process that ends the run has exited, or the run stopped), while
    the nodes exit and the recorder closes its file. (A one-cycle run, warm, 2026-12-25: a process per node
    importing at the start had its first tick after 3.4-4.1 s and 5.5-6.3 s of overhead, importing at the
    ticks' end 2.6-3.0 s and 4.8-5.8 s; composed-all importing at the end 3.7-4.3 s of overhead, at the start
    2.3-3.7 s. Session 19, a process per node, six interleaved pairs: importing at the first tick 4.59-6.49 s
    of wall in all (median 5.14) against 5.13-6.56 s (5.35) at the ticks' end, once the nodes' end had become
    quick enough that the CLI waited 0.3 s for its import; the ticks took up to 1 s longer in two pairs.)
    ``duplicate_check_window``: how long each rig node looks for a twin in the domain at start [s]; None: the
    environment's :data:`DUPLICATE_CHECK_ENV` if set, else :data:`LOCAL_DUPLICATE_CHECK_WINDOW` where the nodes
    get the run's loopback profile (:func:`local_profile_applies`), else the node's default (2 s).

    ``transport`` (:data:`TRANSPORTS`, default :data:`DEFAULT_TRANSPORT`): the nodes' Fast DDS transports on
    one host (a ``placement`` sets its own).

    ``recorder``: parameters of the recorder node over the bringup's (e.g. ``{'batch_period': 0.0}``, the
    unbatched baseline of ``./ehas bench``); see :mod:`ehas_bringup.recording.recorder_node`.

    ``message_path`` (:data:`MESSAGE_PATHS`, default the nodes' own: cdr): how the rig's nodes read and write
    their named-channel topics, serialized bytes or message objects (the baseline, ``./ehas bench
    --message-path``); the topics' bytes are the same either way.

    ``arrangement`` (:data:`ARRANGEMENTS`, default the rig's ``graph.arrangement``): a process per node, or the
    rig's nodes composed in one ``rig_container``; the result's exit codes and CPU are per process.
    ``intra_process`` (composed-all only): the container's messages handed over in process (default) or, False,
    through DDS (:func:`process_specs`).

    ``placement`` (None: every node on this host, as before): where each node runs, e.g. a
    :class:`~ehas_bringup.hosts.LocalSplit`: ``start(name, env, run_dir)`` gives the node's command prefix and
    environment; ``check(clocked)`` (polled) the problems of a lost host, which stop the run;
    ``after_run(mcap)`` what the recording says about it."""
    arrangement = arrangement or rig.graph.arrangement
    if mode not in ('lockstep', 'realtime'):
        raise BringupError(f"mode {mode!r}; valid choices are ['lockstep', 'realtime']")
    transport = transport or DEFAULT_TRANSPORT
    # every node on this host under the run's loopback profile: decides the twin window and the stop grace
    local = placement is None and local_profile_applies(_env(0), transport)
    duplicate_check_window = twin_window(duplicate_check_window, local)
    ticks = int(round((duration if duration is not None else rig.duration) / rig.timing.tick))
    stamp = time.strftime('%Y%m%d-%H%M%S')
    run_dir = run_root / f'{stamp}_{rig.name}_{rig.controller.type}_{run_label(rig)}_{mode}'
    k = 1
    while run_dir.exists():
        run_dir = run_root / f'{stamp}_{rig.name}_{rig.controller.type}_{run_label(rig)}_{mode}_{k}'
        k += 1
    (run_dir / 'logs').mkdir(parents=True)
    mcap = Path(record) if record is not None else run_dir / 'run.mcap'
    mcap = mcap if mcap.suffix == '.mcap' else mcap.with_suffix('.mcap')
    if rt_priority is None:
        # realtime: the loops ask for SCHED_FIFO like a cRIO's timed loop (root only). Lockstep keeps the
        # normal scheduler: with every DDS thread at FIFO priority a lockstep chain was seen to stall.
        rt_priority = 50 if mode == 'realtime' and hasattr(os, 'geteuid') and os.geteuid() == 0 else 0
    specs = _node_specs(rig, mode, ticks, mcap.resolve(), rt_priority, arrangement=arrangement,
                        duplicate_check_window=duplicate_check_window,
                        message_path=message_path)
    specs[-1].params['stall_timeout'] = float(stall_timeout)   # the plant ends a stalled lockstep run
    if message_path is not None:
        if message_path not in MESSAGE_PATHS:
            raise BringupError(f'message path {message_path!r}; valid choices are {list(MESSAGE_PATHS)}')
        for s in specs:
            if s.package != 'ehas_bringup':    # the rig's nodes; the recorder takes bytes in any case
                s.params['message_path'] = message_path
    raw = effective_raw(rig)
    # the recorder puts the resolved rig and the run information (version, command line) into the MCAP
    from .recording.mcap_writer import run_info
    specs[0].params.update(rig_description=yaml.safe_dump(raw, sort_keys=False), run_info=yaml.safe_dump(
        run_info(mode=mode, rig=rig.name, run_dir=str(run_dir)), sort_keys=False))
    specs[0].params.update(recorder or {})
    params = run_dir / 'params.yaml'
    _write_params(params, raw, specs)
    nodes = specs
    specs = process_specs(nodes, arrangement, intra_process)
    clock = next(s.name for s in specs if s.name == 'plant' or 'plant' in s.hosts)   # the process that ends a run
    domain = private_domain_id()
    env = transport_env(_env(domain), transport, run_dir)
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    problems: list[str] = []
    cpu: dict[str, float] = {}
    clocked: float | None = None
    started = time.monotonic()
    order = [s.name for s in specs]
    wrapped = find_executable(specs[0].package, specs[0].executable)[0] == 'ros2'
    node_pids = _NodePids(procs, wrapped)
    stops = _StopSignals().__enter__()
    try:
        for s in specs:
            if stops.received:
                break
            cmd = find_executable(s.package, s.executable) + s.hosts + ['--ros-args', '--params-file', str(params)]
            if mode == 'lockstep':
                cmd += ['-p', 'use_sim_time:=true']
            for r in s.remaps:
                cmd += ['-r', r]
            prefix, node_env = placement.start(s.name, env, run_dir) if placement is not None else ([], env)
            logs[s.name] = open(run_dir / 'logs' / f'{s.name}.log', 'wb')
            procs[s.name] = subprocess.Popen(prefix + cmd, stdout=logs[s.name], stderr=subprocess.STDOUT,
                                             env=node_env, preexec_fn=_child_setup, cwd=run_dir)
        if progress and not stops.received:
            sys.stderr.write(f'run: {len(nodes)} nodes in {len(specs)} processes started ({mode}, {arrangement}, '
                             f'ROS_DOMAIN_ID={domain}), '
                             f'{ticks} ticks; logs in {run_dir / "logs"}\n')
        early = len(specs) < usable_cores()      # a core is left over while the processes start
        if meanwhile is not None and early and not stops.received:
            meanwhile()
            meanwhile = None
        limit = ticks * rig.timing.tick * (1.0 if mode == 'realtime' else 60.0) + 120.0
        plant_log = _LogWatch(run_dir / 'logs' / f'{clock}.log', (CLOCK_STARTED_MARK, RUN_ENDED_MARK))
        ending: list[str] = []     # the clock process once it said its run ended: it ends itself, not signalled
        cpu0: dict[str, float | None] = {}
        t_clock: float | None = None
        cpu_last: dict[str, tuple[float, float]] = {}   # node -> (time, cpu s) of its newest reading
        while not stops.received:
            time.sleep(0.05)
            pids = node_pids.update()
            marks = plant_log.update()
            if t_clock is None and CLOCK_STARTED_MARK in marks:
                t_clock = time.monotonic()
                cpu0 = {n: _cpu_seconds(pids[n]) if n in pids else None for n in procs}
                if meanwhile is not None and mode == 'lockstep':   # one hop at a time: a core is left over
                    meanwhile()
                    meanwhile = None
            if t_clock is not None:
                now = time.monotonic()
                for n, p in procs.items():
                    c = _cpu_seconds(pids[n]) if n in pids and p.poll() is None else None
                    if c is not None:
                        cpu_last[n] = (now, c)
            plant = procs[clock].poll()
            dead = [n for n in order if n != clock and procs[n].poll() is not None]
            if dead:
                problems += [f'node {n!r} exited early with code {procs[n].returncode} '
                             f'(see {run_dir / "logs" / (n + ".log")})' for n in dead]
                break
            if plant is not None:
                if plant != 0:
                    problems.append(f"node {clock!r} exited with code {plant} (see {run_dir / 'logs' / (clock + '.log')})")
                break
            if RUN_ENDED_MARK in marks:
                ending.append(clock)
                break
            if time.monotonic() - started > limit:
                problems.append(f'run did not finish within {limit:.0f} s')
                break
            lost = placement.check(t_clock is not None) if placement is not None else []
            if lost:
                problems += lost
                break
        if problems and not stops.received:    # a node died: let the watchdogs act and report before the stop
            time.sleep(fault_grace(rig, local))
        if meanwhile is not None:
            meanwhile()
        if t_clock is not None:
            clocked = time.monotonic() - t_clock
            for n, (t1, c1) in cpu_last.items():
                if cpu0.get(n) is not None and t1 > t_clock:
                    cpu[n] = (c1 - cpu0[n]) / (t1 - t_clock)
    finally:
        try:
            if stops.received:
                problems.append(f'stopped by {stops.first}')
                if progress:
                    sys.stderr.write(f'run: {stops.first}: stopping the graph (recorder last)\n')
            n_signals = len(stops.received)

            def hurry() -> bool:
                return len(stops.received) > max(n_signals, 1)
            # generous SIGINT graces (a clean stop takes well under a second; on a loaded machine a node's
            # interpreter teardown took seconds, and a SIGTERM arriving then finds Python's default handler
            # back: the stress check saw a recorder end -15 after writing everything); the recorder
            # flushes and indexes its file, so it gets longer
            stop_graph(procs, order, ending, hurry=hurry, node_pids=node_pids.update())
        finally:
            stops.__exit__()
            for f in logs.values():
                f.close()
    codes = {n: p.returncode for n, p in procs.items()}
    for n, c in codes.items():
        if c in TEARDOWN_HUNG_CODES:
            # a clean end whose middleware teardown hung (process._teardown_guard): its outputs were safe
            # and its files closed before; said, not a failure of the run
            if progress:
                sys.stderr.write(f'run: warning: node {n!r} ended cleanly but its middleware teardown hung; '
                                 f'ended by its {TEARDOWN_BACKSTOP:g} s backstop (stacks in '
                                 f'{run_dir / "logs" / (n + ".log")})\n')
            continue
        if c not in (0, None) and c != -signal.SIGINT and not any(n in p for p in problems):
            problems.append(f'node {n!r} exited with code {c} (see {run_dir / "logs" / (n + ".log")})')
    if placement is not None:
        problems += placement.after_run(mcap)
    return RunResult(run_dir, mcap, codes, problems, time.monotonic() - started, ticks, domain, cpu, clocked,
                     dict(node_pids.pids), stops.first, {n: c for n, c in cpu0.items() if c is not None})
