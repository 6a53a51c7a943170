"""The ROS parameters of the rig's nodes: declared with descriptors, undeclared ones refused, live ones checked.

Every parameter a node takes is declared with a ``rcl_interfaces/ParameterDescriptor`` (type, a
description carrying the unit, the range and the doc string, ``read_only`` where a change needs a
restart, integer / floating-point ranges where the schema has bounds):

* ``rig.*``: the rig description (:func:`rig_descriptor`: unit, doc, thesis reference and bounds from the
  schema's :func:`~ehas_plant.rig.schema.param` metadata). Which ``rig.*`` names exist is the params file's
  business; the rig is validated from them first (:func:`rig_from_overrides`), so an unknown, missing or
  bad key stops the node naming the ROS parameter and the rig key.
* the node's own parameters (:data:`COMMON_PARAMETERS` and the node class's ``NODE_PARAMETERS``).

Anything else the params file or ``-p`` gives the node stops it at start naming it (rclpy 7.1 with
``automatically_declare_parameters_from_overrides=False`` silently ignores overrides it never declares;
:func:`refuse_undeclared` compares them with the declared ones).

Live parameters (everything else is read-only; rclpy refuses a ``set`` of a read-only or out-of-range
value with the reason, the on-set callback refuses what the schema refuses, naming the key):

* ``valve_controller``: ``rig.controller.gains.kp``, ``ki``, ``kd`` (and the valve's own
  ``rig.actuators.<valve>.controller.gains.*`` where the rig has them) -> the controller's ``set_gains``
  between two ticks, so the next tick uses them (:class:`LiveGains`).
* ``motion_planner``: ``rig.demand.amplitude`` and ``rig.demand.frequency`` until the demand starts (the
  first ``/clock`` in lockstep, the first measurement in realtime): the plan is rebuilt and validated like
  ``--amplitude`` / ``--freq`` (stroke and tick checks). Once the demand runs they are refused with the
  reason: a change would jump the sinusoid's position or phase mid-cycle (:class:`LiveDemand`).

rclpy publishes every accepted change on ``/parameter_events`` (which the recorder records).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter

from ..errors import ConfigError

__all__ = ['NodeParam', 'COMMON_PARAMETERS', 'rig_descriptor', 'rig_key_meta', 'declare_node_parameters',
           'refuse_undeclared', 'refuse_duplicate_name', 'refuse_duplicate_names', 'LiveGains', 'LiveDemand', 'rig_file_sentence',
           'WAIT_REPORT_PERIOD', 'Throttle']

_INT_MAX = 2 ** 63 - 1


@dataclass(frozen=True)
class NodeParam:
    """One node parameter (not ``rig.*``): name, default (a value, or a ``Parameter.Type`` for "no default":
    the node's own fallback applies), unit, doc, bounds or choices, read-only."""

    name: str
    default: Any
    doc: str
    unit: str = ''
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = True


#: windows of the incoming-message checks (:mod:`ehas_plant.runtime.message_guard`) of the nodes that act on messages
#: (io_module, valve_controller, plant) in realtime [A]: the thesis does not describe the cRIO's own checks
GUARD_PARAMETERS: tuple[NodeParam, ...] = (
    NodeParam('stamp_max_age', 0.5, 'realtime: a message stamped longer ago than this is refused', unit='s',
              minimum=0.0),
    NodeParam('stamp_max_lead', 0.01, 'realtime: a message stamped further in the future than this is refused '
              '(one host, one clock: genuine ones are never ahead)', unit='s', minimum=0.0),
)
#: lockstep window of the controller, whose inputs (demand, measurement) may lead the tick it answered [A]
STAMP_FUTURE_TICKS = NodeParam('stamp_future_ticks', 100, 'lockstep: a message stamped more than this many ticks '
                               'ahead of the newest tick answered is refused (genuine ones lead by at most 2)',
                               unit='1', minimum=2)


COMMON_PARAMETERS: tuple[NodeParam, ...] = (
    NodeParam('mode', 'lockstep', 'timing mode: lockstep (the plant is the clock) or realtime (wall-clock 1 kHz)',
              choices=('lockstep', 'realtime')),
    NodeParam('ticks', 0, "ticks to run, then stop by itself (0: until stopped)", unit='1', minimum=0),
    NodeParam('rt_priority', 0, 'SCHED_FIFO priority of the loop (0: normal scheduler; root only)', unit='1',
              minimum=0, maximum=99),
    NodeParam('rt_threads', 'main', "threads given rt_priority: the loop's only (main) or every thread (all)",
              choices=('main', 'all')),
    NodeParam('message_path', 'cdr', "how the rig's named-channel topics are read and written: cdr (serialized "
              "bytes, ehas_plant.runtime.channel_codec) or typed (sensor_msgs/JointState objects; the baseline of ./ehas bench "
              "--message-path)", choices=('cdr', 'typed')),
    NodeParam('cpu', -1, 'CPU to pin the process to (-1: none)', unit='1', minimum=-1),
    NodeParam('duplicate_check_window', 2.0, 'at start, how long to look for another node of the same fully '
              'qualified name in the domain (0: no check)', unit='s', minimum=0.0, maximum=60.0),
)


# --- descriptors -----------------------------------------------------------------------------------

def _range_text(lo: Any, hi: Any, exclusive: bool = False) -> str:
    if lo is None and hi is None:
        return ''
    if hi is None:
        return f"{'>' if exclusive else '>='} {lo:g}"
    if lo is None:
        return f'<= {hi:g}'
    return f"{'(' if exclusive else '['}{lo:g}, {hi:g}]"


def _descriptor(name: str, ptype: Parameter.Type, text: str, *, read_only: bool, lo: Any = None, hi: Any = None
                ) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, type=ptype.value, description=text, read_only=read_only)
    if ptype == Parameter.Type.DOUBLE and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(from_value=float(-math.inf if lo is None else lo),
                                                     to_value=float(math.inf if hi is None else hi), step=0.0)]
    elif ptype == Parameter.Type.INTEGER and (lo is not None or hi is not None):
        d.integer_range = [IntegerRange(from_value=int(-_INT_MAX if lo is None else lo),
                                        to_value=int(_INT_MAX if hi is None else hi), step=0)]
    return d


def _restart_text(read_only: bool) -> str:
    return 'read-only: a change needs a restart' if read_only else 'live: takes effect at the next tick'


@functools.lru_cache(maxsize=None)
def _describe(cls: type) -> dict[str, dict[str, Any]]:
    from ..rig.schema import describe
    return describe(cls)


@functools.lru_cache(maxsize=None)
def _section_classes(section: str) -> tuple[type, ...]:
    """The schema classes of one rig section, imported when a key of it is first described: the plan's
    settings live beside the plans, whose module imports the quadruped's kinematics and numba (0.5 s of a
    node's start, measured with cProfile on an io_module of the single cylinder, which has no plan keys)."""
    if section == 'plan':
        try:
            from ehas_kinematics.plans.body import QuadrupedPlanSettings
            from ehas_kinematics.plans.foot import FootPlanSettings
        except ImportError:  # pragma: no cover - the kinematics package is not installed
            return ()
        return (FootPlanSettings, QuadrupedPlanSettings)   # the leg's, the quadruped's (a rig has one)
    if section == 'ageing':
        from ..physics.ageing import AgeingProfile
        return (AgeingProfile,)
    from ..rig.params import HydraulicModel, IOParams, RigEffects, SensorParams, ServoEffects, SupplyParams, TimingParams
    from ..rig.description import ControllerSettings, DemandSettings, Gains, GraphSettings
    return {'model': (HydraulicModel,), 'effects': (RigEffects, ServoEffects), 'sensors': (SensorParams,),
            'controller': (ControllerSettings,), 'gains': (Gains,), 'demand': (DemandSettings,),
            'timing': (TimingParams,), 'io': (IOParams,), 'supply': (SupplyParams,),
            'graph': (GraphSettings,)}.get(section, ())


def _schema_path(parts: list[str]) -> tuple[str, list[str]] | None:
    """A rig key's parts (without ``rig.``) -> (schema section, the field's dotted parts), None if unknown."""
    if parts[:1] == ['actuators'] and len(parts) > 2:
        parts = parts[2:]                                     # actuators.<name>.<layer>...
        if parts[:2] == ['controller', 'gains']:
            return 'gains', parts[2:]
    if not parts:
        return None
    head = parts[0]
    if head == 'known':
        return 'model', parts[1:]
    if head == 'identified' and len(parts) > 2:
        return 'model', parts[2:]
    if head == 'rig' and len(parts) > 1:
        if parts[1] == 'valve_sets' and len(parts) > 3:
            return 'model', parts[3:]
        if parts[1] in ('model', 'effects', 'sensors', 'ageing'):
            return parts[1], parts[2:]
        return None
    if head in ('controller', 'demand', 'timing', 'io', 'supply', 'plan', 'graph'):
        return head, parts[1:]
    return None


def rig_key_meta(key: str, plan_schema: type | None = None) -> dict[str, Any] | None:
    """The schema metadata (unit, doc, ref, bounds, type) of a rig key such as ``known.cylinder.bore`` or
    ``actuators.lower.rig.effects.spool_bandwidth``; None for keys without a schema field. ``plan_schema``: the
    rig's plan settings class (the leg's and the quadruped's share key names such as ``type`` with other
    meanings); without it the leg's is looked up first."""
    found = _schema_path(key.split('.'))
    if found is None:
        return None
    section, field = found
    classes = (plan_schema,) if section == 'plan' and plan_schema is not None else _section_classes(section)
    for cls in classes:
        meta = _describe(cls).get('.'.join(field))
        if meta is not None:
            return meta
    return None


def rig_descriptor(name: str, value: Any, read_only: bool,
                   plan_schema: type | None = None) -> tuple[Any, ParameterDescriptor]:
    """The value to declare and the descriptor of ROS parameter ``name`` = ``rig.<key>`` (``plan_schema``: as
    :func:`rig_key_meta`)."""
    key = name[len('rig.'):]
    meta = rig_key_meta(key, plan_schema)
    ptype = Parameter.Type.from_parameter_value(value)
    parts = []
    lo = hi = None
    if meta is not None:
        if meta.get('type') is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)                 # a float field written as 180: declared DOUBLE, set as 200.0
            ptype = Parameter.Type.DOUBLE
        unit = meta.get('unit') or ''
        parts.append(meta.get('doc', '') + (f' [{unit}]' if unit and unit != '1' else ''))
        lo, hi = meta.get('minimum'), meta.get('maximum')
        rng = _range_text(lo, hi, bool(meta.get('exclusive_minimum')))
        if rng:
            parts.append(f'range {rng}')
        if meta.get('choices'):
            parts.append(f"choices {list(meta['choices'])}")
        if meta.get('ref'):
            parts.append(f"ref {meta['ref']}")
    parts.append(f'rig key {key}')
    parts.append(_restart_text(read_only))
    return value, _descriptor(name, ptype, '; '.join(p for p in parts if p), read_only=read_only, lo=lo, hi=hi)


def _node_descriptor(p: NodeParam) -> tuple[Any, ParameterDescriptor]:
    ptype = p.default if isinstance(p.default, Parameter.Type) else Parameter.Type.from_parameter_value(p.default)
    parts = [p.doc + (f' [{p.unit}]' if p.unit and p.unit != '1' else '')]
    rng = _range_text(p.minimum, p.maximum)
    if rng:
        parts.append(f'range {rng}')
    if p.choices:
        parts.append(f'choices {list(p.choices)}')
    parts.append(_restart_text(p.read_only))
    return p.default, _descriptor(p.name, ptype, '; '.join(parts), read_only=p.read_only, lo=p.minimum,
                                  hi=p.maximum)


def _check_node_value(p: NodeParam, value: Any) -> None:
    """The file's (or -p's) value of a node parameter: ConfigError naming it when out of its choices/range."""
    if value is None:
        return
    if p.choices and value not in p.choices:
        raise ConfigError(f'parameter {p.name!r} = {value!r}; valid choices are {list(p.choices)}')
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        unit = f' {p.unit}' if p.unit and p.unit != '1' else ''
        if p.minimum is not None and value < p.minimum:
            raise ConfigError(f'parameter {p.name!r} = {value!r}{unit} must be >= {p.minimum:g}')
        if p.maximum is not None and value > p.maximum:
            raise ConfigError(f'parameter {p.name!r} = {value!r}{unit} must be <= {p.maximum:g}')


def declare_node_parameters(node: Any, params: tuple[NodeParam, ...], overrides: Mapping[str, Parameter],
                            rig_live: frozenset[str] = frozenset()) -> None:
    """Declare the node's parameters: the ``rig.*`` overrides (with their schema descriptors; the rig was
    validated from them already) and ``params``. A value of the wrong type or out of range stops the node
    naming the parameter (ConfigError)."""
    decl: list[tuple[str, Any, ParameterDescriptor]] = []
    plan = getattr(getattr(node, 'rig', None), 'plan', None)
    for name, p in overrides.items():
        if name.startswith('rig.'):
            value, desc = rig_descriptor(name, p.value, read_only=name not in rig_live,
                                         plan_schema=type(plan) if plan is not None else None)
            decl.append((name, value, desc))
    for p in params:
        value, desc = _node_descriptor(p)
        if p.name in overrides:
            given = overrides[p.name].value
            want = desc.type
            got = Parameter.Type.from_parameter_value(given).value
            if want == Parameter.Type.DOUBLE.value and got == Parameter.Type.INTEGER.value:
                given = float(given)
            elif want != got:
                raise ConfigError(f'parameter {p.name!r} = {given!r}: expected a '
                                  f'{Parameter.Type(want).name.lower().replace("_", " ")}')
            _check_node_value(p, given)
            value = given
        decl.append((p.name, value, desc))
    for name, value, desc in decl:
        node.declare_parameter(name, value, desc, ignore_override=True)


def refuse_undeclared(node: Any, overrides: Mapping[str, Any]) -> None:
    """Every parameter the params file or ``-p`` gave the node must be one it declared; ConfigError naming
    the others (rclpy ignores them silently when undeclared parameters are not allowed)."""
    declared = set(node._parameters)      # rclpy 7.1: the declared parameters (use_sim_time included)
    extra = sorted(set(overrides) - declared)
    if extra:
        own = sorted(n for n in declared if not n.startswith('rig.'))
        raise ConfigError(f'{node.get_fully_qualified_name()}: unknown parameter(s) {extra}; this node\'s '
                          f'parameters are {own} and the rig description\'s rig.*')


def refuse_duplicate_name(node: Any, window: float, running: Callable[[], bool] = lambda: True,
                          period: float = 0.05, since: float | None = None) -> None:
    """Look for another node with this node's fully qualified name until ``window`` seconds of discovery have
    passed since ``since`` (``time.monotonic()`` when the process's DDS participant was made; default now),
    looking at least once; ConfigError naming it if one is there (two /plant nodes in one domain would both
    drive the rig)."""
    refuse_duplicate_names([node], window, running, period, since)


def refuse_duplicate_names(nodes: Any, window: float, running: Callable[[], bool] = lambda: True,
                           period: float = 0.05, since: float | None = None) -> None:
    """:func:`refuse_duplicate_name` for the nodes of one process at once (a container: one window, not one
    per node)."""
    if window <= 0.0 or not nodes:
        return
    end = (time.monotonic() if since is None else since) + window
    while running():
        seen: dict[tuple[str, str], int] = {}
        for entry in nodes[0].get_node_names_and_namespaces():
            seen[(entry[0], entry[1])] = seen.get((entry[0], entry[1]), 0) + 1
        for node in nodes:
            n = seen.get((node.get_name(), node.get_namespace()), 0)
            if n > 1:
                raise ConfigError(f'another node named {node.get_fully_qualified_name()!r} is already running in '
                                  f'ROS_DOMAIN_ID {node.context.get_domain_id()}'
                                  f' ({n} nodes of that name seen): stop it, or give this one another name '
                                  f'(--ros-args -r __node:=NAME) or another ROS_DOMAIN_ID')
        if time.monotonic() >= end:
            return
        time.sleep(period)


# --- waiting ---------------------------------------------------------------------------------------

#: a node waiting for its peers says what it waits for this often [s] (INFO)
WAIT_REPORT_PERIOD = 3.0


class Throttle:
    """``report()`` is True once every ``period`` seconds (monotonic), the first time one period after
    creation: a wait that ends quickly says nothing."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.next = time.monotonic() + period

    def __call__(self) -> bool:
        now = time.monotonic()
        if now < self.next:
            return False
        self.next = now + self.period
        return True


# --- live parameters -------------------------------------------------------------------------------

class LiveGains:
    """``valve_controller``: the feedback gains, applied through the controller's ``set_gains``."""

    FIELDS = ('kp', 'ki', 'kd')

    @staticmethod
    def names(node: Any, overrides: Mapping[str, Parameter]) -> frozenset[str]:
        act = overrides['actuator'].value if 'actuator' in overrides else node.rig.actuators[0].name
        section = {f'rig.controller.gains.{f}' for f in LiveGains.FIELDS}
        own = {f'rig.actuators.{act}.controller.gains.{f}' for f in LiveGains.FIELDS}
        return frozenset(section | own)

    @staticmethod
    def _effective(node: Any, changes: Mapping[str, Any]) -> dict[str, float]:
        def value(name: str) -> Any:
            if name in changes:
                return changes[name]
            return node.get_parameter(name).value if node.has_parameter(name) else None
        act = node.actuator
        out: dict[str, Any] = {}
        for f in LiveGains.FIELDS:
            own = value(f'rig.actuators.{act}.controller.gains.{f}')
            out[f] = own if own is not None else value(f'rig.controller.gains.{f}')
        return {k: (0.0 if v is None else v) for k, v in out.items()}

    @staticmethod
    def check(node: Any, changes: Mapping[str, Any]) -> str | None:
        from ..rig.description import Gains
        from ..rig.schema import from_dict
        for name, v in changes.items():     # each key as the user wrote it
            field = name.rsplit('.', 1)[1]
            try:
                from_dict(Gains, {'kp': 0.0, field: v}, name[len('rig.'):].rsplit('.', 1)[0])
            except ConfigError as exc:
                return f'ROS parameter {name!r}: {exc}'
        return None

    @staticmethod
    def apply(node: Any, changes: Mapping[str, Any]) -> None:
        g = LiveGains._effective(node, changes)
        node.controller.set_gains(float(g['kp']), float(g['ki']), float(g['kd']))
        node.get_logger().info(f'gains of {node.actuator!r} now K_P {g["kp"]:g}, '
                               f'K_I {g["ki"]:g}, K_D {g["kd"]:g} (from the next tick)')


class LiveDemand:
    """``motion_planner``: the bench demand's amplitude and frequency, until the demand starts."""

    NAMES = frozenset({'rig.demand.amplitude', 'rig.demand.frequency'})

    @staticmethod
    def names(node: Any, overrides: Mapping[str, Parameter]) -> frozenset[str]:
        return LiveDemand.NAMES if node.rig.plan is None else frozenset()

    @staticmethod
    def _started(node: Any) -> bool:
        return node.next_k is not None or bool(node.live)

    @staticmethod
    def _rig(node: Any, changes: Mapping[str, Any]) -> Any:
        amp = changes.get('rig.demand.amplitude', node.rig.demand.amplitude)
        freq = changes.get('rig.demand.frequency', node.rig.demand.frequency)
        return node.rig.with_options(amplitude=amp, frequency=freq)

    @staticmethod
    def check(node: Any, changes: Mapping[str, Any]) -> str | None:
        if LiveDemand._started(node):
            return (f'{sorted(changes)}: the demand is running; a change now would jump the sinusoid\'s position '
                    f'or phase mid-cycle. It may change before the run starts (the first /clock in lockstep, the '
                    f'first measurement in realtime); for this run restart with --freq / --amplitude')
        try:
            LiveDemand._rig(node, changes)
        except ConfigError as exc:
            return str(exc)
        return None

    @staticmethod
    def apply(node: Any, changes: Mapping[str, Any]) -> None:
        from ehas_kinematics.plans.motion import make_motion_plan
        node.rig = LiveDemand._rig(node, changes)
        node.motion = make_motion_plan(node.rig)
        d = node.rig.demand
        node.get_logger().info(f'demand now a = {d.amplitude:g} m, f = {d.frequency:g} Hz (before the start)')


def on_set_callback(node: Any, live: Any, live_names: frozenset[str]) -> Callable[[list[Parameter]], SetParametersResult]:
    """The node's on-set callback: rclpy has refused read-only and out-of-range values already; this refuses
    what the schema (or the node's state) refuses, with the reason."""
    def callback(params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in live_names}
        if live is None or not changes:
            return SetParametersResult(successful=True)
        reason = live.check(node, changes)
        return SetParametersResult(successful=reason is None, reason=reason or '')
    return callback


def post_set_callback(node: Any, live: Any, live_names: frozenset[str]) -> Callable[[list[Parameter]], None]:
    def callback(params: list[Parameter]) -> None:
        changes = {p.name: p.value for p in params if p.name in live_names}
        if live is not None and changes:
            live.apply(node, changes)
    return callback


# --- a rig file given as a params file ------------------------------------------------------------

def rig_file_sentence(args: list[str] | None, error: BaseException) -> str | None:
    """If rcl could not parse a ``--params-file`` because it is a rig description, the sentence to say."""
    text = str(error)
    if 'params file' not in text and 'ros__parameters' not in text:
        return None
    argv = list(args or [])
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']
    for path in files:
        try:
            from ..rig.description import load_yaml
            data = load_yaml(path)
        except ConfigError:
            continue
        if isinstance(data, dict) and ('actuators' in data or 'extends' in data or 'known' in data) \
                and not any(isinstance(v, dict) and 'ros__parameters' in v for v in data.values()):
            return (f'{path!r} is a rig file, not a ROS params file: start the node through ./ehas run '
                    f'(which writes the run\'s RUN/params.yaml), or give --params-file the params.yaml of a run')
    if files:
        return f'cannot read the params file(s) {files}: {text.splitlines()[0]}'
    return None
