"""Noticing that the ROS master went away, and registering again when it comes back.

In ROS 1 the master only introduces nodes to each other: connections already made keep
flowing when it dies, so a run in progress continues. What is lost is the registry: a new
master knows no topic, so nothing new (``rostopic echo``, a restarted controller) can find
the nodes. On its return, :class:`MasterWatch` registers every publication, subscription and
service of this node again through the master's and the node's own public XML-RPC APIs.
"""

from __future__ import annotations

import threading
import time
import xmlrpc.client
from collections.abc import Callable
from typing import Any, cast

#: a slave API answer of getPublications / getSubscriptions: [code, status message,
#: [[topic, type], ...]] (XML-RPC values are untyped, see ``register_again``)
_TopicsReply = tuple[int, str, list[list[str]]]

#: seconds between two checks of the master
POLL_S = 0.25


class MasterWatch:
    """A thread that checks the master, logs loss and return, re-registers, and gives up
    after ``give_up_s`` of absence (calling ``on_give_up``)."""

    def __init__(
        self,
        rospy: Any,
        services: Callable[[], list[Any]],
        log: Callable[[str], None],
        give_up_s: float,
        on_give_up: Callable[[], None],
    ) -> None:
        import rosgraph

        self._rospy = rospy
        self._services = services
        self._log = log
        self._give_up_s = give_up_s
        self._on_give_up = on_give_up
        self._caller = rospy.get_name()
        self._master = rosgraph.Master(self._caller)
        self._stop = threading.Event()
        self.lost_since: float | None = None
        self.reconnections = 0
        self._thread = threading.Thread(target=self._run, name="master-watch", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    @property
    def online(self) -> bool:
        return self.lost_since is None

    def _alive(self) -> bool:
        try:
            self._master.getPid()
            return True
        except Exception:  # refused, reset, timeout: all mean "not there"
            return False

    def _run(self) -> None:
        uri = self._master.master_uri
        while not self._stop.wait(POLL_S):
            alive = self._alive()
            if not alive and self.lost_since is None:
                self.lost_since = time.monotonic()
                self._log(
                    f"lost the ROS master at {uri}: connected nodes keep talking; "
                    f"waiting up to {self._give_up_s:g} s for it to return"
                )
            elif alive and self.lost_since is not None:
                try:
                    n = self.register_again()
                except Exception as exc:
                    self._log(
                        f"ROS master back at {uri} but registering failed "
                        f"({type(exc).__name__}: {exc}); retrying"
                    )
                    continue
                self.lost_since = None
                self.reconnections += 1
                self._log(f"ROS master back at {uri}: re-registered {n} topics and services")
            elif (
                not alive
                and self.lost_since is not None
                and time.monotonic() - self.lost_since > self._give_up_s
            ):
                self._log(f"ROS master gone for more than {self._give_up_s:g} s: stopping")
                self._stop.set()
                self._on_give_up()

    def register_again(self) -> int:
        """Register this node's topics and services with the (new) master; returns a count."""
        node_uri = self._rospy.get_node_uri()
        node = xmlrpc.client.ServerProxy(node_uri)
        # ServerProxy methods return any XML-RPC value; the ROS slave API answers these two
        # with [code, message, [[topic, type], ...]] (ROS wiki, Slave API)
        code, _, pubs = cast(_TopicsReply, node.getPublications(self._caller))
        code2, _, subs = cast(_TopicsReply, node.getSubscriptions(self._caller))
        if code != 1 or code2 != 1:
            raise RuntimeError("the node's own slave API refused to list its topics")
        for topic, msgtype in pubs:
            self._master.registerPublisher(topic, msgtype, node_uri)
        for topic, msgtype in subs:
            publishers = self._master.registerSubscriber(topic, msgtype, node_uri)
            # connect to publishers that appeared while we were unknown
            node.publisherUpdate("/master", topic, publishers)
        services = self._services()
        for srv in services:
            self._master.registerService(srv.resolved_name, srv.uri, node_uri)
        return len(pubs) + len(subs) + len(services)
