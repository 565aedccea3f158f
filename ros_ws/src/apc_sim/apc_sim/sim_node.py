"""Placeholder ``sim_node`` of apc_sim (the MuJoCo simulator node replaces its body later).

Starts an rclpy node, declares the simulator's main parameters, logs
``sim_node started`` and spins until SIGINT or SIGTERM, then exits 0.
"""
import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


class _Terminate(Exception):
    """Raised from the SIGTERM handler to leave the spin loop."""


def _on_sigterm(signum, frame):
    raise _Terminate()


class SimNode(Node):
    def __init__(self):
        super().__init__('sim_node')
        self.declare_parameter('rate_hz', 50.0)
        self.declare_parameter('physics_dt', 0.002)
        self.declare_parameter('water_level_m', 0.0)
        self.declare_parameter('publish_ground_truth', True)
        self.declare_parameter('seed', 0)
        self.get_logger().info(
            'sim_node started (placeholder: the simulator core is not wired in yet), '
            f"rate_hz={self.get_parameter('rate_hz').value}")


def main(args=None):
    # rclpy handles SIGINT (shutdown -> ExternalShutdownException / KeyboardInterrupt);
    # SIGTERM is ours so that `kill <pid>` also ends with exit code 0.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.SIGINT)
    signal.signal(signal.SIGTERM, _on_sigterm)
    node = None
    try:
        node = SimNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)  # short timeout: Python signal handlers run
    except (KeyboardInterrupt, ExternalShutdownException, _Terminate):
        pass
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            if node.context.ok():  # after SIGINT rclpy has already shut the context down
                node.get_logger().info('sim_node shutting down')
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
