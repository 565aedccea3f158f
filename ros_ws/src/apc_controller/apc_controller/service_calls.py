"""Service calls that survive Fast DDS's service-discovery race.

wait_for_service can return before the server's response writer has matched the client's response
reader; the server then drops the response (ros2/ros2#1253, rmw_fastrtps#390). An unanswered
request is therefore sent again. Use only for idempotent services.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from rclpy.client import Client
from rclpy.task import Future


def call_with_resend(
    client: Client,
    request: Any,
    wait: Callable[[Future, float], None],
    timeout_s: float = 30.0,
    resend_s: float = 5.0,
    on_resend: Callable[[], None] | None = None,
) -> Any | None:
    """Send ``request`` and return the response, re-sending every ``resend_s`` without one; None when
    nothing answers within ``timeout_s``. ``wait(future, seconds)`` waits for the future at most that
    long (spinning the node, or polling when another thread spins it)."""
    deadline = time.monotonic() + timeout_s
    while True:
        future = client.call_async(request)
        wait(future, max(0.0, min(resend_s, deadline - time.monotonic())))
        if future.done():
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= deadline:
            return None
        if on_resend is not None:
            on_resend()


def poll_future(future: Future, seconds: float, interval_s: float = 0.01) -> None:
    """A ``wait`` for :func:`call_with_resend` when another thread spins the client's node."""
    until = time.monotonic() + seconds
    while not future.done() and time.monotonic() < until:
        time.sleep(interval_s)
