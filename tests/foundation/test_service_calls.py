"""call_with_resend: an unanswered request is sent again; nothing answering gives None in time."""

from __future__ import annotations

import time

from conftest import require_sourced_env

require_sourced_env()

from rclpy.task import Future  # noqa: E402 (needs the sourced ROS environment)

from apc_controller.service_calls import call_with_resend, poll_future  # noqa: E402


class _DropsFirstResponses:
    """A client whose server answers only from the ``answer_from``-th request on (as when Fast DDS
    drops responses before the response writer has matched)."""

    def __init__(self, answer_from: int) -> None:
        self.answer_from, self.sent, self.removed = answer_from, [], []

    def call_async(self, request) -> Future:
        future = Future()
        self.sent.append(request)
        if len(self.sent) >= self.answer_from:
            future.set_result(f"response to {request}")
        return future

    def remove_pending_request(self, future: Future) -> None:
        self.removed.append(future)


def test_a_dropped_response_is_recovered_by_sending_again():
    client, resends = _DropsFirstResponses(answer_from=3), []
    response = call_with_resend(
        client, "reset", poll_future, timeout_s=5.0, resend_s=0.05, on_resend=lambda: resends.append(1)
    )
    assert response == "response to reset"
    assert len(client.sent) == 3 and len(client.removed) == 2 and len(resends) == 2


def test_no_answer_gives_none_after_the_timeout():
    client = _DropsFirstResponses(answer_from=10**6)
    start = time.monotonic()
    assert call_with_resend(client, "reset", poll_future, timeout_s=0.3, resend_s=0.1) is None
    assert 0.3 <= time.monotonic() - start < 2.0
    assert len(client.sent) >= 3 and len(client.removed) == len(client.sent)
