#!/usr/bin/env python3
"""An independent DDS client for vs3d's ROS 2 tests: receives geometry_msgs/msg/TwistStamped
on a ROS 2 topic through the PyPI `cyclonedds` binding (its own Cyclone DDS build, not the one
vs3d links) and prints one JSON line per message on standard output.

The message types are declared here from the official ROS 2 definitions
(builtin_interfaces/Time, std_msgs/Header, geometry_msgs/Vector3, Twist, TwistStamped) with
ROS 2's DDS names (`pkg::msg::dds_::Name_`); the ROS topic `/a/b` is the DDS topic `rt/a/b`.

Network rule: it refuses to run unless CYCLONEDDS_URI names a configuration file (the tests
pass ros2/loopback.xml: loopback only, no multicast). It stops by itself: after --count
messages, after --idle seconds without one (once the first arrived), or after --timeout.

Run with the venv of `scripts/setup --ros2`: .venv-ros2/bin/python scripts/ros2_twist_echo.py
"""
import argparse
import json
import os
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
import cyclonedds.idl.annotations as annotate
from cyclonedds.idl.types import float64, int32, uint32
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
@annotate.final
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("topic", help="ROS 2 topic, e.g. /vs3d/twist")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--count", type=int, default=100000, help="stop after this many messages")
    ap.add_argument("--idle", type=float, default=3.0, help="stop after this long without a message (s)")
    ap.add_argument("--timeout", type=float, default=120.0, help="stop after this long in all (s)")
    a = ap.parse_args()
    uri = os.environ.get("CYCLONEDDS_URI", "")
    if not uri:
        print("ros2_twist_echo: CYCLONEDDS_URI is not set: pass the loopback configuration "
              "(CYCLONEDDS_URI=file://$PWD/ros2/loopback.xml)", file=sys.stderr)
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
