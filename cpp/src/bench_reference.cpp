// BenchReference: the per-frame work of the vs3d vision loop written as a plain ViSP program, in
// one C++ call per frame, for benches/vision.rs ("frame_pipeline"). Not used by the library.
//
// One step():
//   1. vpKltOpencv::track(I) (the image is wrapped, vpKltOpencv copies it, as KltTracker does);
//   2. for each surviving point (vpKltOpencv::getFeature, no copy of the point list): bilinear
//      depth over the 4 neighbours with the validity rule of vs3d's DepthImage::lookup (inside
//      the image, all four depths finite and in [min_depth, max_depth], no depth edge:
//      max - min <= edge_abs + edge_rel * min), then back-projection p = ((u-cx) z/fx, (v-cy) z/fy, z);
//   3. one vpFeaturePoint3D per valid point (s) and its target (s*), vpServo EYEINHAND_CAMERA,
//      CURRENT, PSEUDO_INVERSE; computeControlLaw();
//   4. e_I = L L^+ e with L = getInteractionMatrix(), e = getError() and
//      L^+ = vpMatrix::pseudoInverse() (default threshold 1e-6), e_N = e - e_I, and the norms.
//
// The four stages are timed with std::chrono::steady_clock (five clock reads per call, as the
// Rust side of the bench does) and returned in BenchFrame, for the breakdown of where time goes.
//
// The vpServo task keeps pointers to its features, so it is rebuilt only when the number of
// valid points changes (as ServoReference does); otherwise the features are updated in place
// with buildFrom(), which is what a ViSP servo loop does.
#include "common.h"

#include <chrono>
#include <cmath>
#include <vector>

#include <visp3/klt/vpKltOpencv.h>
#include <visp3/visual_features/vpFeaturePoint3D.h>
#include <visp3/vs/vpServo.h>

namespace vs3d {

struct BenchReference::Impl {
  BenchParams p;
  vpKltOpencv klt;
  std::vector<double> targets; // 3 per id
  bool initialised = false;
  std::vector<double> cur, tgt; // per-frame scratch, 3 per valid point
  // Declared before `task` so that they outlive it (~vpServo reads the features).
  std::vector<std::unique_ptr<vpFeaturePoint3D>> s, s_star;
  std::unique_ptr<vpServo> task;

  explicit Impl(const BenchParams &params) : p(params)
  {
    const KltParams &k = p.klt;
    if (k.max_features <= 0 || k.window_size < 1 || !(k.quality > 0.0 && k.quality < 1.0) ||
        !(k.min_distance >= 0.0) || k.block_size < 1 || k.pyramid_levels < 0 || !(k.min_eig_threshold >= 0.0))
      throw std::invalid_argument("invalid KLT parameters");
    if (!(p.intrinsics.fx > 0.0 && p.intrinsics.fy > 0.0) || p.intrinsics.width < 2 || p.intrinsics.height < 2)
      throw std::invalid_argument("invalid intrinsics");
    if (!(p.lambda > 0.0 && std::isfinite(p.lambda)))
      throw std::invalid_argument("lambda must be finite and > 0");
    if (!(p.min_depth > 0.0 && p.max_depth > p.min_depth && p.edge_abs >= 0.0 && p.edge_rel >= 0.0))
      throw std::invalid_argument("invalid depth validity rule");
    klt.setMaxFeatures(k.max_features);
    klt.setWindowSize(k.window_size);
    klt.setQuality(k.quality);
    klt.setMinDistance(k.min_distance);
    klt.setHarrisFreeParameter(k.harris_k);
    klt.setBlockSize(k.block_size);
    klt.setPyramidLevels(k.pyramid_levels);
    klt.setMinEigThreshold(k.min_eig_threshold);
  }

  void rebuild(std::size_t n)
  {
    task.reset();
    s.clear();
    s_star.clear();
    task.reset(new vpServo());
    task->setServo(vpServo::EYEINHAND_CAMERA);
    task->setInteractionMatrixType(vpServo::CURRENT, vpServo::PSEUDO_INVERSE);
    task->setLambda(p.lambda);
    for (std::size_t i = 0; i < n; ++i) {
      s.emplace_back(new vpFeaturePoint3D());
      s_star.emplace_back(new vpFeaturePoint3D());
      s.back()->buildFrom(0.0, 0.0, 1.0);
      s_star.back()->buildFrom(0.0, 0.0, 1.0);
      task->addFeature(*s.back(), *s_star.back());
    }
  }

  // Depth at pixel (u, v) if valid (DepthImage::at).
  bool at(const float *depth, std::uint32_t u, std::uint32_t v, double &z) const
  {
    z = static_cast<double>(depth[static_cast<std::size_t>(v) * p.intrinsics.width + u]);
    return std::isfinite(z) && z >= p.min_depth && z <= p.max_depth;
  }

  // DepthImage::lookup: bilinear over the 4 neighbours, same rule and same arithmetic.
  bool lookup(const float *depth, double u, double v, double &z) const
  {
    const std::uint32_t w = p.intrinsics.width, h = p.intrinsics.height;
    if (!(std::isfinite(u) && std::isfinite(v) && u >= 0.0 && v >= 0.0 && u <= double(w - 1) && v <= double(h - 1)))
      return false;
    const std::uint32_t u0 = static_cast<std::uint32_t>(std::floor(u)), v0 = static_cast<std::uint32_t>(std::floor(v));
    const std::uint32_t u1 = std::min(u0 + 1, w - 1), v1 = std::min(v0 + 1, h - 1);
    const double a = u - u0, b = v - v0;
    double z00, z10, z01, z11;
    if (!(at(depth, u0, v0, z00) && at(depth, u1, v0, z10) && at(depth, u0, v1, z01) && at(depth, u1, v1, z11)))
      return false;
    const double lo = std::min(std::min(z00, z10), std::min(z01, z11));
    const double hi = std::max(std::max(z00, z10), std::max(z01, z11));
    if (hi - lo > p.edge_abs + p.edge_rel * lo)
      return false;
    z = z00 * (1.0 - a) * (1.0 - b) + z10 * a * (1.0 - b) + z01 * (1.0 - a) * b + z11 * a * b;
    return true;
  }
};

BenchReference::BenchReference(const BenchParams &params) : impl_(new Impl(params)) {}
BenchReference::~BenchReference() = default;

std::unique_ptr<BenchReference> new_bench_reference(const BenchParams &params)
{
  return detail::guarded("BenchReference::new",
                         [&] { return std::unique_ptr<BenchReference>(new BenchReference(params)); });
}

void BenchReference::init(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                          std::uint32_t stride, rust::Slice<const Keypoint> points, rust::Slice<const double> targets)
{
  detail::guarded("BenchReference::init", [&] {
    if (width != impl_->p.intrinsics.width || height != impl_->p.intrinsics.height)
      throw std::invalid_argument("image size differs from the intrinsics");
    const cv::Mat I = detail::to_cv_header(grey, width, height, stride);
    const std::size_t n = points.size();
    if (targets.size() != 3 * n)
      throw std::invalid_argument("targets must hold 3 values per point");
    std::vector<bool> seen(n, false);
    std::vector<cv::Point2f> pts;
    std::vector<long> ids;
    for (const Keypoint &k : points) {
      if (k.id < 0 || static_cast<std::size_t>(k.id) >= n || seen[static_cast<std::size_t>(k.id)])
        throw std::invalid_argument("point ids must be 0..n-1, each once");
      if (!std::isfinite(k.u) || !std::isfinite(k.v))
        throw std::invalid_argument("non-finite point coordinates");
      seen[static_cast<std::size_t>(k.id)] = true;
      pts.emplace_back(static_cast<float>(k.u), static_cast<float>(k.v));
      ids.push_back(static_cast<long>(k.id));
    }
    for (double t : targets)
      if (!std::isfinite(t))
        throw std::invalid_argument("non-finite target coordinate");
    impl_->targets.assign(targets.begin(), targets.end());
    impl_->klt.initTracking(I, pts, ids);
    impl_->initialised = true;
  });
}

BenchFrame BenchReference::step(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                                std::uint32_t stride, rust::Slice<const float> depth)
{
  return detail::guarded("BenchReference::step", [&] {
    Impl &m = *impl_;
    if (!m.initialised)
      throw std::runtime_error("step() before init()");
    if (width != m.p.intrinsics.width || height != m.p.intrinsics.height)
      throw std::invalid_argument("image size differs from the intrinsics");
    if (depth.size() != static_cast<std::size_t>(width) * height)
      throw std::invalid_argument("depth must hold width x height values");
    const cv::Mat I = detail::to_cv_header(grey, width, height, stride);

    using clock = std::chrono::steady_clock;
    const auto secs = [](clock::time_point a, clock::time_point b) { return std::chrono::duration<double>(b - a).count(); };
    const clock::time_point t0 = clock::now();

    // 1. KLT.
    m.klt.track(I);
    const int tracked = m.klt.getNbFeatures();

    const clock::time_point t1 = clock::now();

    // 2. Depth lookup and back-projection of the points with a target.
    const CameraIntrinsics &k = m.p.intrinsics;
    std::vector<double> &cur = m.cur, &tgt = m.tgt;
    cur.clear();
    tgt.clear();
    for (int i = 0; i < tracked; ++i) {
      long id;
      float x, y;
      m.klt.getFeature(i, id, x, y);
      if (id < 0 || static_cast<std::size_t>(id) * 3 >= m.targets.size())
        continue;
      const double u = x, v = y;
      double z;
      if (!m.lookup(depth.data(), u, v, z) || !(z > 0.0))
        continue;
      cur.push_back((u - k.cx) * z / k.fx);
      cur.push_back((v - k.cy) * z / k.fy);
      cur.push_back(z);
      const std::size_t t = static_cast<std::size_t>(id) * 3;
      tgt.insert(tgt.end(), m.targets.begin() + t, m.targets.begin() + t + 3);
    }
    const std::size_t n = cur.size() / 3;
    if (n < 3)
      throw std::runtime_error("fewer than 3 points with valid depth");

    const clock::time_point t2 = clock::now();

    // 3. vpServo.
    if (!m.task || m.s.size() != n)
      m.rebuild(n);
    for (std::size_t i = 0; i < n; ++i) {
      m.s[i]->buildFrom(cur[3 * i], cur[3 * i + 1], cur[3 * i + 2]);
      m.s_star[i]->buildFrom(tgt[3 * i], tgt[3 * i + 1], tgt[3 * i + 2]);
    }
    const vpColVector vel = m.task->computeControlLaw();
    if (vel.size() != 6)
      throw std::runtime_error("vpServo returned a velocity of size " + std::to_string(vel.size()));

    const clock::time_point t3 = clock::now();

    // 4. e_I = L L^+ e, e_N = e - e_I.
    const vpMatrix L = m.task->getInteractionMatrix();
    const vpColVector e = m.task->getError();
    const vpMatrix Lp = L.pseudoInverse();
    const vpColVector e_i = L * (Lp * e);
    const vpColVector e_n = e - e_i;
    const double e_norm = e.frobeniusNorm(), e_i_norm = e_i.frobeniusNorm(), e_n_norm = e_n.frobeniusNorm();
    const clock::time_point t4 = clock::now();

    BenchFrame out{};
    for (unsigned int j = 0; j < 6; ++j)
      out.twist[j] = vel[j];
    out.tracked = static_cast<std::uint32_t>(tracked);
    out.valid = static_cast<std::uint32_t>(n);
    out.e_norm = e_norm;
    out.e_i_norm = e_i_norm;
    out.e_n_norm = e_n_norm;
    out.t_track = secs(t0, t1);
    out.t_depth = secs(t1, t2);
    out.t_servo = secs(t2, t3);
    out.t_projections = secs(t3, t4);
    return out;
  });
}

rust::Vec<Keypoint> BenchReference::features() const
{
  return detail::guarded("BenchReference::features", [&] {
    rust::Vec<Keypoint> out;
    const int n = impl_->klt.getNbFeatures();
    for (int i = 0; i < n; ++i) {
      long id;
      float x, y;
      impl_->klt.getFeature(i, id, x, y);
      out.push_back(Keypoint{static_cast<std::int64_t>(id), x, y});
    }
    return out;
  });
}

} // namespace vs3d
