// CameraSubscriber: sensor_msgs/msg/Image and CameraInfo through Cyclone DDS's C API.
#include "vs3d/dds.h"

#include <stdexcept>
#include <string>

#include <dds/dds.h>

#include "vs3d/src/ros/dds.rs.h" // RosImage, RosCameraInfo (shared structs of the bridge)
#include "vs3d_ros2.h"

namespace vs3d {

namespace {

dds_entity_t check(dds_entity_t e, const std::string &what)
{
  if (e < 0)
    throw std::runtime_error(what + ": " + dds_strretcode(e));
  return e;
}

constexpr int kBatch = 8;

} // namespace

struct CameraSubscriber::Impl {
  dds_entity_t participant = 0;
  dds_entity_t readers[3] = {0, 0, 0}; // colour, depth, info
  ~Impl()
  {
    if (participant > 0)
      dds_delete(participant);
  }
};

CameraSubscriber::CameraSubscriber(std::uint32_t domain, rust::Str colour_topic, rust::Str depth_topic,
                                   rust::Str info_topic)
    : impl_(new Impl())
{
  impl_->participant = check(dds_create_participant(static_cast<dds_domainid_t>(domain), nullptr, nullptr),
                             "DDS participant (check CYCLONEDDS_URI and --ros-domain)");
  dds_qos_t *qos = dds_create_qos();
  dds_qset_reliability(qos, DDS_RELIABILITY_BEST_EFFORT, 0);
  dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 5);
  dds_qset_durability(qos, DDS_DURABILITY_VOLATILE);
  const std::string names[3] = {std::string(colour_topic), std::string(depth_topic), std::string(info_topic)};
  try {
    for (int i = 0; i < 3; ++i) {
      const dds_topic_descriptor_t *desc =
          i < 2 ? &sensor_msgs_msg_dds__Image__desc : &sensor_msgs_msg_dds__CameraInfo__desc;
      const dds_entity_t t =
          check(dds_create_topic(impl_->participant, desc, names[i].c_str(), nullptr, nullptr), "DDS topic " + names[i]);
      impl_->readers[i] = check(dds_create_reader(impl_->participant, t, qos, nullptr), "DDS reader " + names[i]);
    }
  } catch (...) {
    dds_delete_qos(qos);
    throw;
  }
  dds_delete_qos(qos);
}

CameraSubscriber::~CameraSubscriber() = default;

std::unique_ptr<CameraSubscriber> new_camera_subscriber(std::uint32_t domain, rust::Str colour_topic,
                                                        rust::Str depth_topic, rust::Str info_topic)
{
  try {
    return std::unique_ptr<CameraSubscriber>(new CameraSubscriber(domain, colour_topic, depth_topic, info_topic));
  } catch (const std::exception &e) {
    throw std::runtime_error(std::string("ROS 2 camera subscriber: ") + e.what());
  }
}

rust::Vec<RosImage> CameraSubscriber::take_images(std::uint32_t which)
{
  if (which > 1)
    throw std::invalid_argument("take_images: 0 (colour) or 1 (depth)");
  rust::Vec<RosImage> out;
  for (;;) {
    void *samples[kBatch] = {nullptr};
    dds_sample_info_t infos[kBatch];
    const dds_return_t n = dds_take(impl_->readers[which], samples, infos, kBatch, kBatch);
    if (n < 0)
      throw std::runtime_error(std::string("DDS take: ") + dds_strretcode(n));
    for (int i = 0; i < n; ++i) {
      if (!infos[i].valid_data)
        continue;
      const auto *m = static_cast<const sensor_msgs_msg_dds__Image_ *>(samples[i]);
      RosImage r{};
      r.sec = m->header.stamp.sec;
      r.nanosec = m->header.stamp.nanosec;
      r.frame_id = rust::String(m->header.frame_id ? m->header.frame_id : "");
      r.height = m->height;
      r.width = m->width;
      r.encoding = rust::String(m->encoding ? m->encoding : "");
      r.is_bigendian = m->is_bigendian;
      r.step = m->step;
      r.data.reserve(m->data._length);
      for (std::uint32_t k = 0; k < m->data._length; ++k)
        r.data.push_back(m->data._buffer[k]);
      out.push_back(std::move(r));
    }
    if (n > 0)
      dds_return_loan(impl_->readers[which], samples, n);
    if (n < kBatch)
      break;
  }
  return out;
}

rust::Vec<RosCameraInfo> CameraSubscriber::take_infos()
{
  rust::Vec<RosCameraInfo> out;
  for (;;) {
    void *samples[kBatch] = {nullptr};
    dds_sample_info_t infos[kBatch];
    const dds_return_t n = dds_take(impl_->readers[2], samples, infos, kBatch, kBatch);
    if (n < 0)
      throw std::runtime_error(std::string("DDS take: ") + dds_strretcode(n));
    for (int i = 0; i < n; ++i) {
      if (!infos[i].valid_data)
        continue;
      const auto *m = static_cast<const sensor_msgs_msg_dds__CameraInfo_ *>(samples[i]);
      RosCameraInfo r{};
      r.sec = m->header.stamp.sec;
      r.nanosec = m->header.stamp.nanosec;
      r.height = m->height;
      r.width = m->width;
      r.distortion_model = rust::String(m->distortion_model ? m->distortion_model : "");
      for (std::uint32_t k = 0; k < m->d._length; ++k)
        r.d.push_back(m->d._buffer[k]);
      for (int k = 0; k < 9; ++k)
        r.k[k] = m->k[k];
      out.push_back(std::move(r));
    }
    if (n > 0)
      dds_return_loan(impl_->readers[2], samples, n);
    if (n < kBatch)
      break;
  }
  return out;
}

rust::Vec<std::uint32_t> CameraSubscriber::matched() const
{
  rust::Vec<std::uint32_t> out;
  for (dds_entity_t r : impl_->readers) {
    dds_subscription_matched_status_t st{};
    const dds_return_t rc = dds_get_subscription_matched_status(r, &st);
    if (rc < 0)
      throw std::runtime_error(std::string("DDS matched status: ") + dds_strretcode(rc));
    out.push_back(st.current_count);
  }
  return out;
}

} // namespace vs3d
