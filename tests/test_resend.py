"""A resent request counts only once its last copy is answered: a late answer to an earlier copy
would let a run start while a copied reset is still on its way to the controller, which then
clears the controller's half-received step 0 (the run stalls) or its state mid-run (a silently
different result; both seen when a reset was served after the plant's start)."""

from types import SimpleNamespace

import pytest
from rclpy.task import Future

from sma_nodes.errors import PeerTimeout
from sma_nodes.ros.rig import RigClient


def copies():
    """The copies a request sends (one Future each, as ``call_async`` gives) and its send()."""
    sent: list[Future] = []

    def send() -> Future:
        sent.append(Future())
        return sent[-1]

    return sent, send


def stub(spin, ready_timeout: float) -> SimpleNamespace:
    """A RigClient's waits without ROS: ``spin`` as given, ``await_answer`` the real one."""
    client = SimpleNamespace(spin=spin, rig=SimpleNamespace(ready_timeout=ready_timeout))
    client.await_answer = lambda *args: RigClient.await_answer(client, *args)
    return client


def test_a_resent_request_waits_for_the_answer_to_its_last_copy():
    sent, send = copies()

    def spin(until, what, timeout, future=None):
        """One wait of the client, which ends as soon as ``until()`` holds: the first copy's
        answer comes late, only once a second copy has been sent (a lost, then repaired,
        answer); the service then answers every copy in the order sent."""
        if len(sent) >= 2:
            for k, future in enumerate(sent):
                if not future.done():
                    future.set_result(f"answer to copy {k + 1}")
                    if until():
                        return
        if not until():
            raise PeerTimeout(f"timed out after {timeout:g} s waiting for {what}")

    client = stub(spin, 60.0)
    result = RigClient.answered(client, send, "the controller to answer reset", resend=True)
    assert len(sent) == 2 and all(f.done() for f in sent)  # no copy still to be served
    assert result == "answer to copy 2"


def test_a_request_not_resent_is_sent_once():
    sent, send = copies()

    def spin(until, what, timeout, future=None):
        raise PeerTimeout(f"timed out after {timeout:g} s waiting for {what}")

    client = stub(spin, 1.0)
    with pytest.raises(PeerTimeout, match=r"^timed out after 1 s waiting for the plant to "
                                          r"answer start$"):
        RigClient.answered(client, send, "the plant to answer start", resend=False)
    assert len(sent) == 1
