// ServoReference: ViSP's own v = -lambda L^+ (s - s*) with n vpFeaturePoint3D features, used as
// the parity reference of vs3d::control::law and in benchmarks.
//
// ViSP 3.5 behaviour worth knowing:
// - vpServo's default interaction matrix type is DESIRED, and with DESIRED (or MEAN) L is
//   computed once and cached (unless setForceInteractionMatrixComputation(true)); the paper uses
//   the CURRENT one, which is recomputed at every call. The kind is explicit here, and the
//   DESIRED/MEAN variants force recomputation so that changing s* between calls is honoured.
// - vpServo keeps pointers to the features passed to addFeature(): they live in this object, at
//   stable addresses (unique_ptr), and the task is rebuilt whenever n changes.
// - vpFeaturePoint3D::interaction() throws when Z <= 0 ("Point is behind the camera"), so this
//   reference only covers points in front of the camera.
// - the pseudo-inverse is vpMatrix::pseudoInverse with vpServo's default singular-value
//   threshold (1e-6, relative).
#include "common.h"

#include <cmath>

#include <visp3/visual_features/vpFeaturePoint3D.h>
#include <visp3/vs/vpAdaptiveGain.h>
#include <visp3/vs/vpServo.h>

namespace vs3d {

struct ServoReference::Impl {
  InteractionMatrixKind kind;
  bool adaptive = false;
  vpAdaptiveGain gain;
  // Declared before `task` so that they outlive it: ~vpServo() (kill()) still reads the features.
  std::vector<std::unique_ptr<vpFeaturePoint3D>> s, s_star;
  std::unique_ptr<vpServo> task;

  explicit Impl(InteractionMatrixKind k) : kind(k) {}

  vpServo::vpServoIteractionMatrixType visp_kind() const
  {
    switch (kind) {
    case InteractionMatrixKind::Current:
      return vpServo::CURRENT;
    case InteractionMatrixKind::Desired:
      return vpServo::DESIRED;
    case InteractionMatrixKind::Mean:
      return vpServo::MEAN;
    }
    throw std::invalid_argument("unknown interaction matrix kind");
  }

  void rebuild(std::size_t n)
  {
    task.reset(); // before the features it points to
    s.clear();
    s_star.clear();
    task.reset(new vpServo());
    task->setServo(vpServo::EYEINHAND_CAMERA);
    task->setInteractionMatrixType(visp_kind(), vpServo::PSEUDO_INVERSE);
    if (kind != InteractionMatrixKind::Current)
      task->setForceInteractionMatrixComputation(true);
    for (std::size_t i = 0; i < n; ++i) {
      s.emplace_back(new vpFeaturePoint3D());
      s_star.emplace_back(new vpFeaturePoint3D());
      s.back()->buildFrom(0.0, 0.0, 1.0);
      s_star.back()->buildFrom(0.0, 0.0, 1.0);
      task->addFeature(*s.back(), *s_star.back());
    }
  }
};

ServoReference::ServoReference(InteractionMatrixKind kind) : impl_(new Impl(kind))
{
  (void)impl_->visp_kind(); // validate
}
ServoReference::~ServoReference() = default;

std::unique_ptr<ServoReference> new_servo_reference(InteractionMatrixKind kind)
{
  return detail::guarded("ServoReference::new",
                         [&] { return std::unique_ptr<ServoReference>(new ServoReference(kind)); });
}

CameraTwist ServoReference::compute(rust::Slice<const double> current, rust::Slice<const double> target,
                                    double lambda)
{
  return detail::guarded("ServoReference::compute", [&] {
    if (current.size() != target.size())
      throw std::invalid_argument("current and target differ in length: " + std::to_string(current.size()) +
                                  " vs " + std::to_string(target.size()));
    if (current.size() % 3 != 0 || current.empty())
      throw std::invalid_argument("points must be given as x, y, z triples (length a non-zero multiple of 3)");
    if (!(lambda > 0.0 && std::isfinite(lambda)))
      throw std::invalid_argument("lambda must be finite and > 0");
    for (std::size_t k = 0; k < current.size(); ++k)
      if (!std::isfinite(current[k]) || !std::isfinite(target[k]))
        throw std::invalid_argument("non-finite coordinate at index " + std::to_string(k));
    const std::size_t n = current.size() / 3;
    if (!impl_->task || impl_->s.size() != n)
      impl_->rebuild(n);
    for (std::size_t i = 0; i < n; ++i) {
      impl_->s[i]->buildFrom(current[3 * i], current[3 * i + 1], current[3 * i + 2]);
      impl_->s_star[i]->buildFrom(target[3 * i], target[3 * i + 1], target[3 * i + 2]);
    }
    if (impl_->adaptive)
      impl_->task->setLambda(impl_->gain);
    else
      impl_->task->setLambda(lambda);
    const vpColVector v = impl_->task->computeControlLaw();
    if (v.size() != 6)
      throw std::runtime_error("vpServo returned a velocity of size " + std::to_string(v.size()));
    CameraTwist t{};
    for (unsigned int i = 0; i < 6; ++i)
      t.v[i] = v[i];
    return t;
  });
}

void ServoReference::set_adaptive_gain(double at_zero, double at_infinity, double slope_at_zero)
{
  detail::guarded("ServoReference::set_adaptive_gain", [&] {
    if (!(std::isfinite(at_zero) && std::isfinite(at_infinity) && std::isfinite(slope_at_zero) &&
          at_infinity > 0.0 && at_zero >= at_infinity && slope_at_zero > 0.0))
      throw std::invalid_argument("adaptive gain needs finite lambda(0) >= lambda(inf) > 0 and slope > 0");
    impl_->gain.initStandard(at_zero, at_infinity, slope_at_zero);
    impl_->adaptive = true;
    return 0;
  });
}

rust::Vec<double> ServoReference::interaction_matrix() const
{
  return detail::guarded("ServoReference::interaction_matrix", [&] {
    rust::Vec<double> out;
    if (!impl_->task)
      return out;
    const vpMatrix L = impl_->task->getInteractionMatrix();
    out.reserve(static_cast<std::size_t>(L.getRows()) * L.getCols());
    for (unsigned int r = 0; r < L.getRows(); ++r)
      for (unsigned int c = 0; c < L.getCols(); ++c)
        out.push_back(L[r][c]);
    return out;
  });
}

rust::Vec<double> ServoReference::error() const
{
  return detail::guarded("ServoReference::error", [&] {
    rust::Vec<double> out;
    if (!impl_->task)
      return out;
    const vpColVector e = impl_->task->getError();
    out.reserve(e.size());
    for (unsigned int i = 0; i < e.size(); ++i)
      out.push_back(e[i]);
    return out;
  });
}

} // namespace vs3d
