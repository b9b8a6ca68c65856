"""ROS 2 message types for vs3d's independent DDS test clients (scripts/ros2_twist_echo.py,
scripts/ros2_camera_pub.py), declared for the PyPI `cyclonedds` binding from the official ROS 2
definitions (builtin_interfaces/Time, std_msgs/Header, geometry_msgs/Vector3, Twist,
TwistStamped, sensor_msgs/Image, RegionOfInterest, CameraInfo), with ROS 2's DDS type names
(`pkg::msg::dds_::Name_`). Nothing here is taken from vs3d's own generated types.

ROS 2's `uint8` is declared as `byte` (IDL octet, which is what rosidl maps `uint8` to on the
wire): the binding's `uint8` sends XTypes TK_UINT8 type objects, which crash Debian's Cyclone
DDS 0.10.2 (the one vs3d links).

Also the network rule every client follows: refuse to run unless CYCLONEDDS_URI is set (the
tests pass ros2/loopback.xml: loopback only, no multicast).
"""
import os
import sys
from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
import cyclonedds.idl.annotations as annotate
from cyclonedds.idl.types import array, byte, float64, int32, sequence, uint32


def require_loopback_config(prog: str) -> bool:
    """False (with a message) unless CYCLONEDDS_URI names a configuration."""
    if os.environ.get("CYCLONEDDS_URI"):
        return True
    print(f"{prog}: CYCLONEDDS_URI is not set: pass the loopback configuration "
          "(CYCLONEDDS_URI=file://$PWD/ros2/loopback.xml)", file=sys.stderr)
    return False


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


@dataclass
@annotate.final
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: byte
    step: uint32
    data: sequence[byte]


@dataclass
@annotate.final
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
@annotate.final
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest
