#!/usr/bin/env python3
"""An independent DDS client for vs3d's ROS 2 tests: receives geometry_msgs/msg/TwistStamped
on a ROS 2 topic through the PyPI `cyclonedds` binding (its own Cyclone DDS build, not the one
vs3d links) and prints one JSON line per message on standard output.

The message types are declared in scripts/ros2_msgs.py from the official ROS 2 definitions
with ROS 2's DDS names (`pkg::msg::dds_::Name_`); the ROS topic `/a/b` is the DDS topic `rt/a/b`.

Network rule: it refuses to run unless CYCLONEDDS_URI names a configuration file (the tests
pass ros2/loopback.xml: loopback only, no multicast). It stops by itself: after --count
messages, after --idle seconds without one (once the first arrived), or after --timeout.

Run with the venv of `scripts/setup --ros2`: .venv-ros2/bin/python scripts/ros2_twist_echo.py
"""
import argparse
import json
import sys
import time
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros2_msgs import TwistStamped, require_loopback_config


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("topic", help="ROS 2 topic, e.g. /vs3d/twist")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--count", type=int, default=100000, help="stop after this many messages")
    ap.add_argument("--idle", type=float, default=3.0, help="stop after this long without a message (s)")
    ap.add_argument("--timeout", type=float, default=120.0, help="stop after this long in all (s)")
    a = ap.parse_args()
    if not require_loopback_config("ros2_twist_echo"):
        return 2
    name = a.topic.lstrip("/")
    dp = DomainParticipant(a.domain)
    topic = Topic(dp, "rt/" + name, TwistStamped)
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100),
              Policy.Durability.Volatile)
    reader = DataReader(dp, topic, qos=qos)
    print(json.dumps({"ready": True, "dds_topic": "rt/" + name}), file=sys.stderr, flush=True)
    start = time.monotonic()
    last = None
    n = 0
    while n < a.count:
        now = time.monotonic()
        if now - start > a.timeout or (last is not None and now - last > a.idle):
            break
        got = reader.take(N=256)
        if not got:
            time.sleep(0.002)
            continue
        for m in got:
            if not isinstance(m, TwistStamped):
                continue  # an instance-state change (the writer went away), not data
            t = m.twist
            print(json.dumps({
                "sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec,
                "frame_id": m.header.frame_id,
                "twist": [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z],
            }), flush=True)
            n += 1
        last = time.monotonic()
    return 0


if __name__ == "__main__":
    sys.exit(main())
