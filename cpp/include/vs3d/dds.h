// vs3d's ROS 2 side (cargo feature `ros2`): DDS entities of Eclipse Cyclone DDS (C API) with
// the ROS 2 message types that idlc generated from ros2/msg. Topic names follow ROS 2's DDS
// mapping (`/a/b` is the DDS topic `rt/a/b`); the Rust side checks names before calling here.
// Cyclone DDS reads its configuration from CYCLONEDDS_URI; nothing here sets it.
#pragma once

#include <cstdint>
#include <memory>

#include "rust/cxx.h"

namespace vs3d {

// A DDS writer of geometry_msgs/msg/TwistStamped on one topic, in its own participant.
// QoS as a ROS 2 publisher's default: reliable, keep last 10, volatile.
class TwistPublisher {
public:
  TwistPublisher(std::uint32_t domain, rust::Str dds_topic);
  ~TwistPublisher();
  TwistPublisher(const TwistPublisher &) = delete;
  TwistPublisher &operator=(const TwistPublisher &) = delete;

  // One message: header.stamp (sec, nanosec), header.frame_id, twist [vx vy vz wx wy wz].
  void publish(std::int32_t sec, std::uint32_t nanosec, rust::Str frame_id, rust::Slice<const double> twist);
  // Block until every reader has acknowledged what was written, at most `timeout_s`;
  // false on timeout.
  bool wait_for_acks(double timeout_s) const;
  // Readers currently matched.
  std::uint32_t matched() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<TwistPublisher> new_twist_publisher(std::uint32_t domain, rust::Str dds_topic);

struct RosImage;
struct RosCameraInfo;

// DDS readers of a RealSense-style camera: colour and aligned depth (sensor_msgs/msg/Image) and
// the colour camera_info (sensor_msgs/msg/CameraInfo), in one participant. QoS best effort,
// keep last 5, volatile: it matches reliable publishers and the sensor-data QoS of
// realsense2_camera alike.
class CameraSubscriber {
public:
  CameraSubscriber(std::uint32_t domain, rust::Str colour_topic, rust::Str depth_topic, rust::Str info_topic);
  ~CameraSubscriber();
  CameraSubscriber(const CameraSubscriber &) = delete;
  CameraSubscriber &operator=(const CameraSubscriber &) = delete;

  // Take every image waiting on the colour (which = 0) or depth (which = 1) reader, oldest first.
  rust::Vec<RosImage> take_images(std::uint32_t which);
  // Take the camera_info messages waiting, oldest first.
  rust::Vec<RosCameraInfo> take_infos();
  // Writers matched on the colour, depth and info readers.
  rust::Vec<std::uint32_t> matched() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<CameraSubscriber> new_camera_subscriber(std::uint32_t domain, rust::Str colour_topic,
                                                        rust::Str depth_topic, rust::Str info_topic);

} // namespace vs3d
