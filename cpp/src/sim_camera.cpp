// SimCamera: a thin wrapper over vpSimulatorCamera (free-flying camera, wMc <- wMc * exp(v dt)).
//
// ViSP 3.5 behaviour worth knowing:
// - setVelocity() saturates the twist with vpRobot::saturateVelocities(v, v_max, verbose = true):
//   one common scale factor for all six components (direction preserved) so that no component
//   exceeds its limit, and it prints "Excess velocity ..." on stdout when it does. The limits
//   default to 1 m/s (each of vx, vy, vz) and 90 deg/s (each of wx, wy, wz); they are set
//   explicitly here and exposed.
// - the default sampling time is 0.04 s; it is set explicitly too.
#include "common.h"

#include <visp3/core/vpVelocityTwistMatrix.h>

#include <cmath>

#include <visp3/core/vpExponentialMap.h>
#include <visp3/core/vpMath.h>
#include <visp3/robot/vpSimulatorCamera.h>

namespace vs3d {

struct SimCamera::Impl {
  vpSimulatorCamera robot;
};

SimCamera::SimCamera() : impl_(new Impl())
{
  impl_->robot.setSamplingTime(0.04);
  impl_->robot.setMaxTranslationVelocity(1.0);
  impl_->robot.setMaxRotationVelocity(vpMath::rad(90.0));
}
SimCamera::~SimCamera() = default;

std::unique_ptr<SimCamera> new_sim_camera()
{
  return detail::guarded("SimCamera::new", [&] { return std::unique_ptr<SimCamera>(new SimCamera()); });
}

void SimCamera::set_sampling_time(double dt)
{
  detail::guarded("SimCamera::set_sampling_time", [&] {
    if (!(dt > 0.0 && std::isfinite(dt)))
      throw std::invalid_argument("sampling time must be finite and > 0");
    impl_->robot.setSamplingTime(dt);
  });
}

double SimCamera::sampling_time() const
{
  return detail::guarded("SimCamera::sampling_time", [&] { return impl_->robot.getSamplingTime(); });
}

void SimCamera::set_max_translation_velocity(double v_max)
{
  detail::guarded("SimCamera::set_max_translation_velocity", [&] {
    if (!(v_max > 0.0))
      throw std::invalid_argument("max translation velocity must be > 0 (use f64::INFINITY for none)");
    impl_->robot.setMaxTranslationVelocity(v_max);
  });
}

void SimCamera::set_max_rotation_velocity(double w_max)
{
  detail::guarded("SimCamera::set_max_rotation_velocity", [&] {
    if (!(w_max > 0.0))
      throw std::invalid_argument("max rotation velocity must be > 0 (use f64::INFINITY for none)");
    impl_->robot.setMaxRotationVelocity(w_max);
  });
}

double SimCamera::max_translation_velocity() const
{
  return detail::guarded("SimCamera::max_translation_velocity",
                         [&] { return impl_->robot.getMaxTranslationVelocity(); });
}

double SimCamera::max_rotation_velocity() const
{
  return detail::guarded("SimCamera::max_rotation_velocity", [&] { return impl_->robot.getMaxRotationVelocity(); });
}

void SimCamera::set_position(const Pose &world_from_cam)
{
  detail::guarded("SimCamera::set_position", [&] { impl_->robot.setPosition(detail::to_vp(world_from_cam)); });
}

Pose SimCamera::position() const
{
  return detail::guarded("SimCamera::position", [&] { return detail::from_vp(impl_->robot.getPosition()); });
}

void SimCamera::set_velocity(const CameraTwist &twist)
{
  detail::guarded("SimCamera::set_velocity", [&] {
    vpColVector v(6);
    for (unsigned int i = 0; i < 6; ++i) {
      if (!std::isfinite(twist.v[i]))
        throw std::invalid_argument("non-finite twist component " + std::to_string(i));
      v[i] = twist.v[i];
    }
    impl_->robot.setVelocity(vpRobot::CAMERA_FRAME, v);
  });
}

Pose vp_exponential_map(const CameraTwist &twist, double dt)
{
  return detail::guarded("vp_exponential_map", [&] {
    vpColVector v(6);
    for (unsigned int i = 0; i < 6; ++i)
      v[i] = twist.v[i];
    return detail::from_vp(vpExponentialMap::direct(v, dt));
  });
}

CameraTwist vp_velocity_twist(const Pose &b_from_cam, const CameraTwist &twist)
{
  return detail::guarded("vp_velocity_twist", [&] {
    const vpVelocityTwistMatrix bVc(detail::to_vp(b_from_cam));
    vpColVector v(6);
    for (unsigned int i = 0; i < 6; ++i)
      v[i] = twist.v[i];
    const vpColVector out = bVc * v;
    CameraTwist r{};
    for (unsigned int i = 0; i < 6; ++i)
      r.v[i] = out[i];
    return r;
  });
}

} // namespace vs3d
