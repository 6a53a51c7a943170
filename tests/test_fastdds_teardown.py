"""The DDS participant's discovery listener let go of before the teardown (:mod:`ehas_plant.runtime.fastdds_teardown`):
the symbols it needs are in the pinned rcl, rmw_fastrtps_cpp and Fast DDS, it works on a real node, and the node's
end is still announced to the rest of the graph afterwards."""
from __future__ import annotations

import os
import time

import pytest

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


def _is_fastrtps() -> bool:
    import rclpy
    return rclpy.get_rmw_implementation_identifier() == 'rmw_fastrtps_cpp'


def test_the_three_symbols_are_found_in_the_loaded_libraries(ros_context):
    from rclpy.node import Node
    from ehas_plant.runtime.fastdds_teardown import fastdds_symbols
    if not _is_fastrtps():
        pytest.skip('another rmw')
    Node('teardown_symbols', context=ros_context[0]).destroy_node()   # rmw_fastrtps_cpp loaded by now
    syms = fastdds_symbols()
    assert not isinstance(syms, str), syms
    assert len(syms) == 3


def _names(node):
    return {n for n, _ns in node.get_node_names_and_namespaces()}


def test_released_listener_then_the_nodes_end_is_seen_by_another_participant(ros_context):
    """Release twice (the second finds the listener gone and returns at once), then destroy the node: a node in
    another context (another DDS participant) of the same domain saw it and sees it go."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from std_msgs.msg import String
    from ehas_plant.runtime.fastdds_teardown import release_listener
    if not _is_fastrtps():
        pytest.skip('another rmw')
    ctx, domain = ros_context
    other = Context()
    rclpy.init(context=other, domain_id=domain)
    try:
        watcher = Node('teardown_watcher', context=other)
        leaving = Node('teardown_leaving', context=ctx)
        pub = leaving.create_publisher(String, '/teardown/x', 1)
        end = time.monotonic() + 20.0
        while time.monotonic() < end and 'teardown_leaving' not in _names(watcher):
            time.sleep(0.05)
        assert 'teardown_leaving' in _names(watcher)
        assert release_listener(leaving) is None
        assert release_listener(leaving) is None
        assert pub.get_subscription_count() == 0      # the node still works after the release
        leaving.destroy_node()
        end = time.monotonic() + 20.0
        while time.monotonic() < end and 'teardown_leaving' in _names(watcher):
            time.sleep(0.05)
        assert 'teardown_leaving' not in _names(watcher)
        watcher.destroy_node()
    finally:
        rclpy.try_shutdown(context=other)


def test_a_gone_node_is_a_reason_not_an_error(ros_context):
    from rclpy.node import Node
    from ehas_plant.runtime.fastdds_teardown import release_listener
    node = Node('teardown_gone', context=ros_context[0])
    node.destroy_node()
    reason = release_listener(node)
    assert isinstance(reason, str) and reason
