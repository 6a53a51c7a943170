"""``rig_container``: several rig nodes in one process, served by one loop (the composed arrangement, issue 9).

Usage::

    ros2 run ehas_bringup rig_container [--intra-process] NODE[:NAME] ... [--ros-args --params-file FILE ...]

``NODE`` is one of :data:`NODE_KINDS` (the executables of the same name: ``plant``, ``io_module``,
``valve_controller``, ``motion_planner``, ``forward_kinematics``, and ``recorder``, whose file is closed with
the container's end); ``NAME`` renames that node (its own
``-r __node:=NAME``, e.g. ``valve_controller:valve_controller_valve01``). Each hosted node is the same class
its own executable runs, a separate rclpy node with its own name, parameters (its ``/<name>`` section of the
params file: the process's ``--ros-args`` apply to every node, and each takes its own section), topics and
/diagnostics, so ``ros2 node list`` shows the same graph as a process per node. Every node stays runnable
alone (``ros2 run ehas_plant plant ...``).

One thread serves them all (:class:`ehas_plant.runtime.spin.Host`): one take loop over every subscription in the
rig's chain order (sensors, clock, demand, measurements, commands, coil), messages between hosted nodes
delivered in process (Fast DDS hands them over inside ``publish``), and the nodes' loops (the plant's, the
io_module's cRIO loop, the planner's) run cooperatively on one shared period. Stop signals, the parent's
death, a fatal error in any hosted node (every hosted node's outputs to their safe state, exit 2 or 1) and
the end (when the first loop ends: the plant after its ticks) are :func:`ehas_plant.runtime.process.run_nodes`'s.

``--intra-process`` (rclcpp's ``use_intra_process_comms``): a message one hosted node publishes for others is
handed over in process, without the DDS publish and take, while no reader outside the process has matched
its topic (:class:`ehas_plant.runtime.spin.InProcessRoute`); the bringup asks for it in ``composed-all``, where the
recorder is hosted too.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

from ehas_plant.runtime.topics import TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_SENSORS

__all__ = ['NODE_KINDS', 'main', 'parse_nodes', 'chain_rank']

NODE_KINDS = ('plant', 'io_module', 'valve_controller', 'motion_planner', 'forward_kinematics', 'recorder')


def _node_class(kind: str) -> type:
    if kind == 'plant':
        from ehas_plant.plant_node import PlantNode
        return PlantNode
    if kind == 'io_module':
        from ehas_plant.io_node import IONode
        return IONode
    if kind == 'valve_controller':
        from ehas_control.controller_node import ValveControllerNode
        return ValveControllerNode
    if kind == 'motion_planner':
        from ehas_kinematics.planner_node import PlannerNode
        return PlannerNode
    if kind == 'recorder':
        from .recording.recorder_node import RecorderNode
        return RecorderNode
    from ehas_kinematics.fk_node import ForwardKinematicsNode
    return ForwardKinematicsNode


def parse_nodes(items: list[str]) -> list[tuple[str, str | None]]:
    """``['plant', 'valve_controller:valve_controller_valve01']`` -> ``[('plant', None), ('valve_controller',
    'valve_controller_valve01')]``; ValueError naming a bad item."""
    out: list[tuple[str, str | None]] = []
    for item in items:
        kind, _, name = item.partition(':')
        if kind not in NODE_KINDS:
            raise ValueError(f'rig_container: {item!r}: unknown node {kind!r}; valid nodes are {list(NODE_KINDS)}')
        if _ and not name:
            raise ValueError(f'rig_container: {item!r}: empty name after ":"')
        out.append((kind, name or None))
    names = [n or k for k, n in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f'rig_container: node name(s) {dup} given twice (rename with NODE:NAME)')
    return out


_RANK = {TOPIC_SENSORS: 0, '/clock': 1, TOPIC_DEMAND: 2, TOPIC_MEASUREMENTS: 3, TOPIC_COIL: 5}


def chain_rank(sub: Any) -> int:
    """A subscription's place in a tick's chain (plant -> io_module -> controllers -> io_module -> plant), so
    that one pass over the subscriptions carries a tick through every hop in this process."""
    topic = sub.topic_name
    if topic in _RANK:
        return _RANK[topic]
    if topic.startswith('/ehas/') and topic.endswith('/command'):
        return 4
    return 6


def _factory(kind: str, name: str | None) -> Callable[[], Any]:
    """The node's constructor, its module imported when it is called (by :func:`run_nodes`, once the
    process's participant discovers: the imports overlap the twin check's window)."""
    cli = ['--ros-args', '-r', f'__node:={name}'] if name else None
    if kind == 'recorder':         # not a RigNode: no rig description, no duplicate check of its own
        return lambda: _node_class(kind)(cli_args=cli)
    return lambda: _node_class(kind)(cli_args=cli, check_duplicate=False)


def main(args: list[str] | None = None) -> int:
    from ehas_plant.runtime.process import run_nodes
    argv = list(args if args is not None else sys.argv)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if not own or any(a in ('-h', '--help') for a in own):
        sys.stderr.write(__doc__.split('\n\n')[1] + '\n' if own else 'rig_container: no nodes given\n')
        return 0 if own else 2
    in_process = '--intra-process' in own
    own = [a for a in own if a != '--intra-process']
    if not own:
        sys.stderr.write('rig_container: no nodes given\n')
        return 2
    try:
        nodes = parse_nodes(own)
    except ValueError as exc:
        sys.stderr.write(f'[fatal] {exc}\n')
        return 2
    factories = [_factory(k, n) for k, n in nodes]
    profile = os.environ.get('EHAS_CONTAINER_PROFILE')   # a cProfile of the whole process, for docs/timing.md
    if not profile:
        return run_nodes(factories, argv, order=chain_rank, in_process=in_process)
    import cProfile
    prof = cProfile.Profile()
    try:
        return prof.runcall(run_nodes, factories, argv, order=chain_rank, in_process=in_process)
    finally:
        prof.dump_stats(profile)


if __name__ == '__main__':
    raise SystemExit(main())
