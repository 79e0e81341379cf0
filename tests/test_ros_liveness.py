"""Which registered nodes count as dead (and are unregistered from the master): only those
whose XML-RPC port refuses a connection, never a live node too busy to answer in time."""

from __future__ import annotations

import socket

from ros1_bridge.live_msgs import node_alive


class _Master:
    """The one master call ``node_alive`` makes: a node's XML-RPC URI."""

    def __init__(self, uri: str) -> None:
        self.uri = uri

    def lookupNode(self, node: str) -> str:  # noqa: N802 - rosgraph's name
        return self.uri


def test_a_busy_node_that_never_answers_is_alive():
    # a listening socket that accepts (the kernel does) but never replies: a sim holding the
    # GIL in a long PyBullet call under load. The old check asked for an XML-RPC answer within
    # 2 s and unregistered such a node, which then waited for its subscribers forever.
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        port = listener.getsockname()[1]
        assert node_alive(_Master(f"http://127.0.0.1:{port}/"), "/busy", timeout_s=0.5)


def test_a_killed_node_whose_port_is_closed_is_dead():
    with socket.socket() as s:  # a port that nothing listens on any more
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert not node_alive(_Master(f"http://127.0.0.1:{port}/"), "/killed", timeout_s=0.5)
