"""Stock rclpy 1 kHz talker and listener: the baseline of ``ehas bench`` (as ros2/demos writes them).

``python -m ehas_bringup.checks.baseline_nodes talker|listener SECONDS`` runs one side with a plain
``create_timer(0.001)`` / ``create_subscription`` and ``rclpy.spin`` (SingleThreadedExecutor),
then prints one JSON line: messages sent or received, the rate and the process CPU in cores.
"""
from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

TOPIC = '/ehas_bench/chatter'


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    role, seconds = argv[0], float(argv[1])
    rclpy.init()
    node = Node(f'bench_{role}')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    count = [0]
    if role == 'talker':
        pub = node.create_publisher(String, TOPIC, 10)
        while pub.get_subscription_count() < 1:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)

        def tick() -> None:
            msg = String()
            msg.data = f'hello {count[0]}'
            pub.publish(msg)
            count[0] += 1
        node.create_timer(0.001, tick)
    else:
        def heard(_msg: String) -> None:
            count[0] += 1
        node.create_subscription(String, TOPIC, heard, 10)
        while count[0] == 0:              # measure from the first message on
            executor.spin_once(timeout_sec=0.1)
        count[0] = 0
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        executor.spin_once(timeout_sec=0.1)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    print(json.dumps({'role': role, 'messages': count[0], 'rate_hz': count[0] / wall, 'cpu_cores': cpu / wall}),
          flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
