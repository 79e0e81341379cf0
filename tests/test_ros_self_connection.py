"""A node that records its own topics holds a connection to itself. Counting connections
took that one for the sim's: the decide node with ``--record`` then published its first
action before the sim's connection was up, ROS 1 dropped it, and both nodes waited for each
other forever (the intermittent hang of the bullet wire test and the ``kill -9`` join test).
Readiness is by name: every live subscriber (publisher) the master lists is connected."""

from __future__ import annotations

import json

from rosutil import PYTHON, SilentNode

from recording import topics as T

# a node recording its own /habitbench/expert, as `habitbench ros decide --record` does
SELF_RECORDING_NODE = """
import json, sys, time
import rospy
from ros1_bridge import live_msgs as L
from ros1_bridge.live_record import LiveRecorder
from recording import topics as T

rospy.init_node("self_recorder", disable_signals=True)
me = rospy.get_name()
recorder = LiveRecorder(rospy, sys.argv[1])
recorder.start()
pub = L.publisher(T.EXPERT, latch=True)
pub.publish(L.String(data="mf"))
deadline = time.monotonic() + 30
while me not in L.connected_subscribers(pub):  # our own connection: the event awaited
    assert time.monotonic() < deadline, "the node never connected to itself"
    time.sleep(0.02)
out = {
    "connections": pub.get_num_connections(),
    "to_connect": sorted(L.subscribers_to_connect(pub, T.EXPERT, me)),
    "recorder_ready": recorder.wait_connected(1.0),
}
recorder.close()
print(json.dumps(out))
"""


def test_a_self_connection_is_not_taken_for_a_remote_subscriber_or_publisher(ros_master, tmp_path):
    silent = SilentNode(ros_master.uri)
    try:
        silent.subscribe(T.EXPERT, "std_msgs/String")  # the sim, its connection not up
        silent.advertise(T.EXPERT, "std_msgs/String")
        r = ros_master.run([PYTHON, "-c", SELF_RECORDING_NODE, str(tmp_path / "x.bag")], 60)
    finally:
        silent.close()
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    # one connection (to itself) for one remote subscriber: the old count said "ready"
    assert out["connections"] == 1
    assert out["to_connect"] == ["/silent"]
    # nor is the recorder ready while a live publisher it must record is not connected
    assert out["recorder_ready"] is False
