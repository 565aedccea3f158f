#!/usr/bin/env python3
"""Flood a command topic with invalid (NaN) messages at a set rate, for a bounded time.

    source scripts/env.sh
    python scripts/benchmarks/flood.py --topic /apc/actuator_cmd --rate 15000 --seconds 5
    python scripts/benchmarks/flood.py --topic /cmd_vel --rate 15000 --seconds 5

A hostile or broken client: the stack must reject every message cheaply and keep its control loop
running (scripts/benchmarks/benchmark_floods.py measures it, tests/reliability/test_floods.py asserts
it). Prints the number of messages sent and the achieved rate; stops after --seconds or --count.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import rclpy
from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import serialize_message

from apc_common import robot_spec as spec
from apc_msgs.msg import ActuatorCommand

NAN = math.nan


def nan_message(topic: str):
    """A message for ``topic`` whose every value is NaN (the right array lengths, so only values are bad)."""
    if topic.endswith("cmd_vel"):
        msg = Twist()
        msg.linear.x = msg.linear.y = msg.linear.z = msg.angular.z = NAN
        return msg
    msg = ActuatorCommand()
    msg.joint_position_targets_rad = [NAN] * spec.NUM_JOINTS
    msg.thrusts_n = [NAN] * spec.NUM_THRUSTERS
    return msg


def flood(topic: str, rate_hz: float, seconds: float, count: int) -> tuple[int, float]:
    """Publish NaN messages on ``topic`` at up to ``rate_hz``; returns (messages sent, seconds taken)."""
    rclpy.init()
    node = Node("apc_flood")
    msg = nan_message(topic)
    data = serialize_message(msg)  # published pre-serialised: the flood costs the flooder little
    qos = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(type(msg), topic, qos)
    deadline_wait = time.monotonic() + 30.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline_wait:
        time.sleep(0.05)  # flood only once someone listens
    print(f"[flood] flooding {topic} at {rate_hz:.0f} msg/s for {seconds:g} s", flush=True)
    sent, start = 0, time.monotonic()
    period = 1.0 / rate_hz
    try:
        while sent < count:
            now = time.monotonic()
            if now - start >= seconds:
                break
            due = int((now - start) / period) + 1
            for _ in range(min(due - sent, count - sent, 200)):  # bursts of at most 200 between clock reads
                pub.publish(data)
                sent += 1
            if sent >= due:
                time.sleep(min(period * 50, 0.002))
    finally:
        elapsed = time.monotonic() - start
        node.destroy_node()
        rclpy.try_shutdown()
    return sent, elapsed


def main() -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--topic", default="/apc/actuator_cmd", help="/apc/actuator_cmd or /cmd_vel")
    parser.add_argument("--rate", type=float, default=15000.0, help="messages per second")
    parser.add_argument("--seconds", type=float, default=5.0, help="at most this long [s]")
    parser.add_argument("--count", type=int, default=1_000_000, help="at most this many messages")
    args = parser.parse_args()
    if not (args.rate > 0 and 0 < args.seconds <= 600 and args.count > 0):
        print("[flood] --rate, --seconds (<= 600) and --count must be positive", file=sys.stderr)
        return 2
    sent, elapsed = flood(args.topic, args.rate, args.seconds, args.count)
    print(
        f"[flood] {args.topic}: {sent} NaN messages in {elapsed:.2f} s ({sent / max(elapsed, 1e-9):.0f} msg/s)",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
