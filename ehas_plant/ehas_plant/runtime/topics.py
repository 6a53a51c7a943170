"""Topic names, channel layouts and the rig <-> ROS-parameter mapping (no rclpy).

Every rig topic is a ``sensor_msgs/JointState`` in the *named-channel* convention:
``name[i]`` labels a channel ``<actuator>/<quantity>`` (or ``pump/<quantity>``) and
``position[i]`` carries its value in SI units; ``header.stamp`` is the tick's time.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..errors import ConfigError
from ..rig.schema import flatten, unflatten

__all__ = ['TOPIC_SENSORS', 'TOPIC_MEASUREMENTS', 'TOPIC_DEMAND', 'TOPIC_COIL', 'TOPIC_PLANT_STATE',
           'TOPIC_TASK_DEMAND', 'TOPIC_TASK_MEASURED', 'TOPIC_READY',
           'command_topic', 'COMMAND_FIELDS', 'sensor_channels', 'measurement_channels', 'demand_channels',
           'command_channels', 'coil_channels', 'plant_state_channels', 'rig_to_parameters', 'parameters_to_raw']

TOPIC_SENSORS = '/ehas/sensors'             # plant -> io_module, analog voltages [V]
TOPIC_MEASUREMENTS = '/ehas/measurements'   # io_module -> controllers, SI after A/D
TOPIC_DEMAND = '/ehas/demand'               # motion_planner -> controllers
TOPIC_COIL = '/ehas/coil'                   # io_module -> plant, coil voltages after D/A [V]
TOPIC_PLANT_STATE = '/ehas/plant/state'    # plant: the true state, for analysis (one topic: one publish per tick)
TOPIC_TASK_DEMAND = '/ehas/task/demand'     # motion_planner: the task-space demand (the leg's foot), SI
TOPIC_TASK_MEASURED = '/ehas/task/measured' # forward_kinematics: the task space of the measured strokes, SI
TOPIC_READY = '/ehas/ready'                 # each node's name once its loop runs (std_msgs/String, latched)


def command_topic(actuator: str) -> str:
    """Per-valve controller output topic ``/ehas/<actuator>/command``."""
    return f'/ehas/{actuator}/command'


def sensor_channels(actuators: Sequence[str]) -> list[str]:
    return [f'{a}/lvdt' for a in actuators] + ['pump/pressure_transducer', 'pump/flowmeter']


def measurement_channels(actuators: Sequence[str]) -> list[str]:
    return [f'{a}/position' for a in actuators] + ['pump/pressure', 'pump/flow']


def demand_channels(actuators: Sequence[str]) -> list[str]:
    return [f'{a}/{q}' for a in actuators for q in ('y', 'dy', 'ddy', 'dddy')]


COMMAND_FIELDS = ('voltage', 'unsaturated', 'v_f0', 'v_fl', 'v_fbeta', 'v_b', 'error', 'p_pump_est',
                  'p_cap_est', 'p_rod_est')


def command_channels(actuator: str) -> list[str]:
    return [f'{actuator}/{f}' for f in COMMAND_FIELDS]


def coil_channels(actuators: Sequence[str]) -> list[str]:
    """Coil voltage [V] per actuator, then the age [s] of the sample each command answered when the
    io_module took it (realtime: sample-to-command latency; lockstep: 0)."""
    return [f'{a}/coil' for a in actuators] + [f'{a}/command_latency' for a in actuators]



def plant_state_channels(actuators: Sequence[str], mechanism: Sequence[str] = ()) -> list[str]:
    """True state: y [m], v [m/s], P_c, P_r [Pa], spool [V] per actuator; pump P_p [Pa], Q_p, valve draw [m^3/s];
    then the mechanism's outputs (the leg: ``foot/x``, ``foot/z`` [m], ``joint/alpha``, ``joint/beta`` [rad])."""
    return [f'{a}/{q}' for a in actuators for q in ('position', 'velocity', 'cap_pressure', 'rod_pressure',
                                                    'spool')] + ['pump/pressure', 'pump/flow', 'pump/valve_flow'] \
        + list(mechanism)


# --- rig description <-> ROS parameters -------------------------------------------------------

def rig_to_parameters(raw: dict[str, Any]) -> dict[str, Any]:
    """Flatten a rig description for a params file: the actuator list becomes a mapping by name."""
    data = dict(raw)
    acts = data.pop('actuators', [])
    data['actuator_names'] = [str(a['name']) for a in acts]
    data['actuators'] = {str(a['name']): {k: v for k, v in a.items() if k != 'name'} or {'present': True}
                         for a in acts}
    flat = flatten({'rig': data})
    return {k: v for k, v in flat.items()}


def parameters_to_raw(flat: dict[str, Any]) -> dict[str, Any]:
    nested = unflatten(flat).get('rig', {})
    names = nested.pop('actuator_names', None)
    acts = nested.pop('actuators', {})
    if names is None:
        raise ConfigError("missing parameter 'rig.actuator_names'")
    lst = []
    for n in names:
        entry = dict(acts.get(n, {}))
        entry.pop('present', None)
        lst.append({'name': n, **entry})
    nested['actuators'] = lst
    return nested


