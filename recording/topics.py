"""Topic names and message types: one table shared by the runner's bags and the live bridge.

All types are standard (std_msgs, sensor_msgs, rosgraph_msgs), so ``rosbag``, ``rostopic``
and rqt read them without custom packages. Per decision, each ``PER_DECISION`` topic carries
one message, in decision order. The value topics do not carry the decision's index; the
:data:`DECISION` record does: one JSON message per decision holding its index and every value
the analysis reads, so offline analysis joins by index and sees a gap or a shifted topic
instead of mis-joining rows by position (``recording.reader``).

These are the architecture's topics, the same for every task. A task's own topics (the
conveyor's blocks, belt speed, camera and joint states; the two-step task's trials) are
declared by its plugin (:attr:`tasks.base.TaskPlugin.topics`, all of them through
:func:`tasks.registry.task_topics`) and written with the type they carry.
"""

from __future__ import annotations

NAMESPACE = "/habitbench"

CLOCK = "/clock"
RUN_INFO = f"{NAMESPACE}/run_info"  # std_msgs/String, JSON: task, controller, case, seed, ...
STATE = f"{NAMESPACE}/state"  # std_msgs/UInt8MultiArray: memories, modality-major
ACTION = f"{NAMESPACE}/action"  # std_msgs/String: executed action name (DN, LC, PA)
EXPERT = f"{NAMESPACE}/expert"  # std_msgs/String: role that chose the action
LATENCY = f"{NAMESPACE}/decision_latency"  # std_msgs/Float64: sim seconds charged
EXPERT_COST = f"{NAMESPACE}/expert_cost"  # std_msgs/Float64MultiArray: per role, −1 = idle
PERCEPTION = f"{NAMESPACE}/perception"  # std_msgs/UInt8MultiArray: (p_bs, p_bt)
REWARD = f"{NAMESPACE}/reward"  # std_msgs/Float64
#: std_msgs/String, JSON: one decision's record (its index ``i``, episode, reward, action,
#: expert, latency, cost and roles, state, perception, the task's small numeric data)
DECISION = f"{NAMESPACE}/decision"
ACTION_CMD = f"{NAMESPACE}/action_cmd"  # std_msgs/String: actions requested by a controller
# live bridge only (see docs/ros.md)
STEP = f"{NAMESPACE}/step"  # std_msgs/Float64MultiArray: (kind, episode, decision, terminal, ...)
CONTROLLER_INFO = f"{NAMESPACE}/controller_info"  # std_msgs/String, JSON: the decide node
#: visualization_msgs/MarkerArray (latched): belt, zones and one cube per cube on the belt
MARKERS = f"{NAMESPACE}/markers"
#: the ROS parameter the sim sets to the URDF its world loads (PyBullet backend)
ROBOT_DESCRIPTION = "robot_description"

# services of the live sim node (std_srvs)
RESET_SERVICE = f"{NAMESPACE}/reset"  # std_srvs/Trigger: restart the episode (clock continues)
PAUSE_SERVICE = f"{NAMESPACE}/pause"  # std_srvs/SetBool: true pauses, false resumes

TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    RUN_INFO: "std_msgs/msg/String",
    STATE: "std_msgs/msg/UInt8MultiArray",
    ACTION: "std_msgs/msg/String",
    EXPERT: "std_msgs/msg/String",
    LATENCY: "std_msgs/msg/Float64",
    EXPERT_COST: "std_msgs/msg/Float64MultiArray",
    PERCEPTION: "std_msgs/msg/UInt8MultiArray",
    REWARD: "std_msgs/msg/Float64",
    DECISION: "std_msgs/msg/String",
    ACTION_CMD: "std_msgs/msg/String",
    STEP: "std_msgs/msg/Float64MultiArray",
    CONTROLLER_INFO: "std_msgs/msg/String",
}

#: topics with exactly one message per decision
PER_DECISION = (
    DECISION,
    STATE,
    ACTION,
    EXPERT,
    LATENCY,
    EXPERT_COST,
    PERCEPTION,
    REWARD,
)
