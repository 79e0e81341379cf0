"""``habitbench ros sim|decide``: the task and the decision layer as ROS 1 nodes.

ROS is optional: this module imports nothing from ROS; the nodes import rospy when they
start and, without it, stop with one line saying what to install. See docs/ros.md.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from typing import Any

from decision.timing import TIME_MODELS
from habitbench.errors import RunFailed
from habitbench.limits import (
    MAX_CLOCK_HZ,
    MAX_DECISIONS,
    MAX_QUEUE,
    MAX_RATE,
    MAX_TIME_SCALE,
    MAX_TIMEOUT_S,
)
from habitbench.loop.config import parse_assignments
from habitbench_cli.commands.common import (
    add_recording_options,
    add_set_option,
    add_timing_option,
    bounded_float,
    bounded_int,
    decisions_or_zero,
    nonneg_int,
    sets_of,
)

_LOOPBACK_NOTE = (
    "Nodes bind to 127.0.0.1 unless ROS_IP or ROS_HOSTNAME is set: ROS 1 has no "
    "authentication, so opening them to a network is the user's deliberate choice."
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ros",
        help="run the task or a controller as a ROS 1 node",
        description="Live ROS 1 nodes on a running rosmaster (ROS_MASTER_URI). " + _LOOPBACK_NOTE,
    )
    rsub = p.add_subparsers(dest="ros_command", metavar="NODE")
    rsub.required = True

    s = rsub.add_parser(
        "sim",
        help="the task as a node: publishes /clock and /habitbench/*, takes actions",
        description="The task as a ROS 1 node. Publishes /clock (sim time) and the state, "
        "perceptions, reward, blocks, belt speed, joint states, camera image and belt tracker "
        "under /habitbench; takes actions (std_msgs/String: an action name of the task, "
        "e.g. DN, LC or PA) on "
        "/habitbench/action_cmd; services /habitbench/reset (std_srvs/Trigger) and "
        "/habitbench/pause (std_srvs/SetBool). " + _LOOPBACK_NOTE,
    )
    s.add_argument("--task", default="conveyor", help="task (default: %(default)s)")
    s.add_argument(
        "--backend",
        default="reference",
        help="reference: the task's exact model; bullet: the PyBullet world (default: %(default)s)",
    )
    s.add_argument(
        "--case",
        default="regular",
        help="a case of the task, e.g. regular, speed-shift (the belt speed "
        "changes to task.shift_speed at decision task.shift_decision), devaluation, "
        "camera-shift or push-cost (default: %(default)s)",
    )
    s.add_argument(
        "--mode",
        default="lockstep",
        choices=("lockstep", "realtime"),
        help="lockstep: the sim waits for each action and charges the latency "
        "the controller reports (deterministic); realtime: sim time runs on its "
        "own at --rate, a slow controller misses blocks (default: %(default)s)",
    )
    s.add_argument(
        "--rate",
        type=bounded_float(MAX_RATE),
        default=1.0,
        help=f"realtime: sim seconds per wall second, at most {MAX_RATE:g} (default: %(default)s)",
    )
    s.add_argument(
        "--decisions",
        type=decisions_or_zero,
        default=0,
        help=f"stop after this many executed actions (at most {MAX_DECISIONS:,}); 0 runs "
        "until stopped (default: %(default)s)",
    )
    s.add_argument("--seed", type=nonneg_int, default=0, help="task seed (default: %(default)s)")
    add_set_option(
        s, "override a task parameter (task.belt_speed=10); repeatable", "task.KEY=VALUE"
    )
    add_timing_option(s)
    s.add_argument(
        "--record",
        metavar="FILE.bag",
        help="write the run to a new ROS 1 bag (same topics as `habitbench run`)",
    )
    add_recording_options(s, levels=False)
    s.add_argument(
        "--queue",
        type=bounded_int(MAX_QUEUE),
        default=16,
        help=f"actions that may wait while one executes (at most {MAX_QUEUE}); more are "
        "refused (default: %(default)s)",
    )
    s.add_argument(
        "--start-paused",
        action="store_true",
        help="publish nothing until /habitbench/pause is called with false",
    )
    s.add_argument(
        "--master-timeout",
        type=bounded_float(MAX_TIMEOUT_S),
        default=30.0,
        metavar="SECONDS",
        help="stop cleanly (bag closed) when the master stays away this long "
        "(default: %(default)s)",
    )
    s.add_argument(
        "--clock-hz",
        type=bounded_float(MAX_CLOCK_HZ),
        default=50.0,
        help=f"realtime: /clock messages per wall second between actions, at most "
        f"{MAX_CLOCK_HZ:g} (default: %(default)s)",
    )
    s.set_defaults(handler=main_sim)

    d = rsub.add_parser(
        "decide",
        help="the decision layer as a node: reads state and reward, sends actions",
        description="The decision layer as a ROS 1 node: any registered controller reads "
        "/habitbench/state and /habitbench/reward and publishes /habitbench/action_cmd, the "
        "chosen expert and the decision latency. " + _LOOPBACK_NOTE,
    )
    d.add_argument(
        "--controller",
        default="mf",
        help="meta-controller: mf, mb, random, or any registered plugin (default: %(default)s)",
    )
    add_set_option(d, "override a controller parameter (mf.alpha=0.1); repeatable")
    d.add_argument(
        "--seed", type=nonneg_int, default=0, help="controller seed (default: %(default)s)"
    )
    d.add_argument(
        "--time-model",
        default="modelled",
        choices=TIME_MODELS,
        help="lockstep: how a decision's latency is computed and charged "
        "(default: %(default)s); realtime always reports the real latency",
    )
    d.add_argument(
        "--time-scale",
        type=bounded_float(MAX_TIME_SCALE),
        default=1.0,
        help=f"measured time model: sim seconds per process second, at most "
        f"{MAX_TIME_SCALE:g} (default: %(default)s)",
    )
    d.add_argument(
        "--decision-timeout",
        type=bounded_float(MAX_TIMEOUT_S),
        default=30.0,
        metavar="SECONDS",
        help=f"wall-clock limit of one decision, at most {MAX_TIMEOUT_S:g} (default: %(default)s)",
    )
    d.add_argument(
        "--decisions",
        type=decisions_or_zero,
        default=0,
        help=f"stop after this many decisions (at most {MAX_DECISIONS:,}); 0: until the sim "
        "finishes (default: %(default)s)",
    )
    d.add_argument(
        "--record",
        metavar="FILE.bag",
        help="record every habitbench topic seen on the wire to a new bag",
    )
    add_recording_options(d, levels=False)
    d.add_argument(
        "--master-timeout",
        type=bounded_float(MAX_TIMEOUT_S),
        default=30.0,
        metavar="SECONDS",
        help="stop cleanly when the master stays away this long (default: %(default)s)",
    )
    d.add_argument(
        "--connect-timeout",
        type=bounded_float(MAX_TIMEOUT_S),
        default=30.0,
        metavar="SECONDS",
        help="how long to wait for a sim node (default: %(default)s)",
    )
    d.set_defaults(handler=main_decide)


def _stop_on_signals(node: Any) -> None:
    """SIGINT/SIGTERM end the run cleanly (bag closed); before the run started, at once."""

    def handler(signum: int, _frame: Any) -> None:
        already = node.stop_requested
        node.request_stop(f"interrupted by signal {signum}")
        if already or not node.looping:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _finish(summary: dict[str, Any], reason: str) -> int:
    print(json.dumps(summary, sort_keys=True, default=str), flush=True)
    if reason and not reason.startswith("interrupted"):
        raise RunFailed(reason)
    return 0


def main_sim(args: argparse.Namespace) -> int:
    from ros1_bridge.ros_env import require_ros
    from ros1_bridge.sim_node import SimNode, SimOptions

    opts = SimOptions(
        task=args.task,
        backend=args.backend,
        case=args.case,
        seed=args.seed,
        sets=sets_of(args),
        mode=args.mode,
        rate=args.rate,
        decisions=args.decisions,
        record=args.record,
        bag_compression=args.bag_compression,
        queue=args.queue,
        start_paused=args.start_paused,
        master_timeout_s=args.master_timeout,
        clock_hz=args.clock_hz,
    )
    opts.validate()
    require_ros()  # before building a (possibly heavy) world
    node = SimNode(opts)
    _stop_on_signals(node)
    try:
        summary = node.run()
    finally:
        node.close()
    return _finish(summary, node.stop_reason)


def main_decide(args: argparse.Namespace) -> int:
    from decision.errors import PluginFault
    from ros1_bridge.decide_node import DecideNode, DecideOptions
    from ros1_bridge.ros_env import require_ros

    opts = DecideOptions(
        controller=args.controller,
        sets=parse_assignments(args.sets),
        seed=args.seed,
        time_model=args.time_model,
        time_scale=args.time_scale,
        decision_timeout_s=args.decision_timeout,
        decisions=args.decisions,
        record=args.record,
        bag_compression=args.bag_compression,
        master_timeout_s=args.master_timeout,
        connect_timeout_s=args.connect_timeout,
    )
    node = DecideNode(opts)  # validates the controller and its settings
    require_ros()
    _stop_on_signals(node)
    try:
        summary = node.run()
    except PluginFault as exc:
        raise RunFailed(f"controller fault after {node.decisions} decisions: {exc}") from None
    if summary["status"] != "ok":
        print(f"habitbench decide: {summary['end']}", file=sys.stderr)
    return _finish(summary, node.stop_reason)
