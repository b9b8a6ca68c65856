// KeypointMatcher: a thin wrapper over vpKeyPoint (detect, describe, kNN match + ratio test).
//
// ViSP 3.5 quirks handled here:
// - getMatchQueryToTrainKeyPoints() returns 2N pairs, the first N default-constructed (it sizes
//   the vector and then push_backs); we use getMatches() with getQueryKeyPoints(matches = true)
//   and getTrainKeyPoints() instead.
// - setMaxFeatures() only affects ORB and SIFT and only when the detector is (re)created, so we
//   call it before re-initialising the detector, and additionally keep max_features keypoints of
//   every detector, so that max_features means the same for FAST/AKAZE (the extractor may still
//   drop a few keypoints near the border afterwards): the strongest responses, or for the corner
//   detectors (ORB, FAST) the strongest spread over a grid (spread_over_grid).
#include "common.h"

#include <algorithm>
#include <limits>
#include <utility>
#include <vector>

#include <opencv2/features2d.hpp>
#include <visp3/core/vpImageConvert.h>
#include <visp3/vision/vpKeyPoint.h>

namespace vs3d {

namespace {

// Corner detectors (FAST, and ORB's FAST-on-a-pyramid) put their strongest responses where the
// texture is busiest: on the main job ORB's 500 strongest sat mostly on the two boxes, so the
// features constrained the motion badly (the law turned the camera about x). For these the
// detector is asked for SPREAD_OVERSAMPLE times the cap and the cap is then taken spread over a
// grid of cells (spread_over_grid).
constexpr int SPREAD_OVERSAMPLE = 4;
constexpr int SPREAD_CELL_PX = 40;
bool spreads(const std::string &detector) { return detector == "ORB" || detector == "FAST"; }

// The largest keypoint cap whose detector request (the cap, times SPREAD_OVERSAMPLE for the
// corner detectors) fits an int: vpKeyPoint::setMaxFeatures takes an int.
std::uint32_t max_cap(bool spread)
{
  return static_cast<std::uint32_t>(std::numeric_limits<int>::max() / (spread ? SPREAD_OVERSAMPLE : 1));
}

// Keep `n` keypoints spread over cells of SPREAD_CELL_PX: every cell's strongest first, then
// every cell's second strongest, and so on (strongest first within a round). A textureless cell
// gives its quota to the others, so the cap is always filled when there are enough keypoints.
void spread_over_grid(std::vector<cv::KeyPoint> &kps, std::size_t n, unsigned width, unsigned height)
{
  if (kps.size() <= n)
    return;
  std::stable_sort(kps.begin(), kps.end(),
                   [](const cv::KeyPoint &a, const cv::KeyPoint &b) { return a.response > b.response; });
  const int cols = std::max(1, static_cast<int>((width + SPREAD_CELL_PX - 1) / SPREAD_CELL_PX));
  const int rows = std::max(1, static_cast<int>((height + SPREAD_CELL_PX - 1) / SPREAD_CELL_PX));
  std::vector<std::size_t> in_cell(static_cast<std::size_t>(cols) * static_cast<std::size_t>(rows), 0);
  std::vector<std::pair<std::size_t, std::size_t>> order; // (rank in its cell, index by response)
  order.reserve(kps.size());
  for (std::size_t i = 0; i < kps.size(); ++i) {
    const int cx = std::min(cols - 1, std::max(0, static_cast<int>(kps[i].pt.x) / SPREAD_CELL_PX));
    const int cy = std::min(rows - 1, std::max(0, static_cast<int>(kps[i].pt.y) / SPREAD_CELL_PX));
    order.emplace_back(in_cell[static_cast<std::size_t>(cy) * cols + cx]++, i);
  }
  std::sort(order.begin(), order.end());
  std::vector<cv::KeyPoint> kept;
  kept.reserve(n);
  for (std::size_t j = 0; j < n; ++j)
    kept.push_back(kps[order[j].second]);
  kps.swap(kept);
}

} // namespace

struct KeypointMatcher::Impl {
  vpKeyPoint kp;
  std::uint32_t max_features;
  bool spread;
  bool has_reference = false;
  std::size_t last_query = 0; // keypoints of the last match_image() image

  explicit Impl(const KeypointMatcherParams &p)
    : kp(std::string(p.detector), std::string(p.extractor), std::string(p.matcher),
         vpKeyPoint::ratioDistanceThreshold),
      max_features(p.max_features), spread(spreads(std::string(p.detector)))
  {
    // Be explicit: ratio filtering needs the kNN (k = 2) matcher.
    kp.setFilterMatchingType(vpKeyPoint::ratioDistanceThreshold);
    kp.setMatchingRatioThreshold(p.ratio);
    // new_keypoint_matcher() checked 0 < max_features <= max_cap(): the product fits an int.
    kp.setMaxFeatures(static_cast<int>(max_features) * (spread ? SPREAD_OVERSAMPLE : 1));
    kp.setDetector(std::string(p.detector));
    kp.setExtractor(std::string(p.extractor));
  }

  void detect_describe(const vpImage<unsigned char> &I, rust::Slice<const std::uint8_t> mask,
                       std::vector<cv::KeyPoint> &kps, cv::Mat &desc)
  {
    kps.clear();
    if (mask.empty()) {
      kp.detect(I, kps);
    } else {
      if (mask.size() != static_cast<std::size_t>(I.getWidth()) * I.getHeight())
        throw std::invalid_argument("detection mask is " + std::to_string(mask.size()) + " bytes, expected " +
                                    std::to_string(I.getWidth()) + "x" + std::to_string(I.getHeight()));
      cv::Mat img;
      vpImageConvert::convert(I, img);
      // cv::Mat header over the caller's bytes: detect() only reads it, within this call.
      const cv::Mat m(static_cast<int>(I.getHeight()), static_cast<int>(I.getWidth()), CV_8UC1,
                      const_cast<std::uint8_t *>(mask.data()));
      kp.detect(img, kps, m);
    }
    if (spread) {
      spread_over_grid(kps, max_features, I.getWidth(), I.getHeight());
    } else if (kps.size() > max_features) {
      // Strongest responses first; a strict cap (cv::KeyPointsFilter::retainBest keeps ties,
      // and SIFT returns one keypoint per orientation with equal responses).
      std::stable_sort(kps.begin(), kps.end(),
                       [](const cv::KeyPoint &a, const cv::KeyPoint &b) { return a.response > b.response; });
      kps.resize(max_features);
    }
    // The extractor may drop keypoints (e.g. too close to the border): kps is updated in place.
    kp.extract(I, kps, desc);
  }
};

KeypointMatcher::KeypointMatcher(const KeypointMatcherParams &params) : impl_(new Impl(params)) {}
KeypointMatcher::~KeypointMatcher() = default;

std::unique_ptr<KeypointMatcher> new_keypoint_matcher(const KeypointMatcherParams &params)
{
  return detail::guarded("KeypointMatcher::new", [&] {
    if (!(params.ratio > 0.0 && params.ratio <= 1.0))
      throw std::invalid_argument("ratio must be in ]0, 1], got " + std::to_string(params.ratio));
    const std::uint32_t cap = max_cap(spreads(std::string(params.detector)));
    if (params.max_features == 0 || params.max_features > cap)
      throw std::invalid_argument("max_features must be in [1, " + std::to_string(cap) + "], got " +
                                  std::to_string(params.max_features));
    return std::unique_ptr<KeypointMatcher>(new KeypointMatcher(params));
  });
}

std::uint32_t KeypointMatcher::build_reference(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                               std::uint32_t height, std::uint32_t stride,
                                               rust::Slice<const std::uint8_t> mask)
{
  return detail::guarded("KeypointMatcher::build_reference", [&] {
    const vpImage<unsigned char> I = detail::to_vp_image(grey, width, height, stride);
    std::vector<cv::KeyPoint> kps;
    cv::Mat desc;
    impl_->detect_describe(I, mask, kps, desc);
    if (kps.empty())
      throw std::runtime_error("no keypoint found in the reference image");
    // No 3D model: vpKeyPoint only needs 3D points for its pose/RANSAC functions.
    const std::vector<cv::Point3f> no_3d(kps.size(), cv::Point3f(0.f, 0.f, 0.f));
    const unsigned int n = impl_->kp.buildReference(I, kps, desc, no_3d, false, -1);
    impl_->has_reference = true;
    return static_cast<std::uint32_t>(n);
  });
}

rust::Vec<Match> KeypointMatcher::match_image(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                              std::uint32_t height, std::uint32_t stride,
                                              rust::Slice<const std::uint8_t> mask)
{
  return detail::guarded("KeypointMatcher::match_image", [&] {
    if (!impl_->has_reference)
      throw std::runtime_error("build_reference() must be called before match_image()");
    const vpImage<unsigned char> I = detail::to_vp_image(grey, width, height, stride);
    std::vector<cv::KeyPoint> kps;
    cv::Mat desc;
    impl_->last_query = 0;
    impl_->detect_describe(I, mask, kps, desc);
    impl_->last_query = kps.size();
    rust::Vec<Match> out;
    if (kps.empty())
      return out;
    impl_->kp.matchPoint(kps, desc);

    const std::vector<cv::DMatch> matches = impl_->kp.getMatches();
    std::vector<cv::KeyPoint> query, train;
    impl_->kp.getQueryKeyPoints(query, true); // filtered query keypoints, indexed by queryIdx
    impl_->kp.getTrainKeyPoints(train);
    out.reserve(matches.size());
    for (const cv::DMatch &m : matches) {
      if (m.queryIdx < 0 || static_cast<std::size_t>(m.queryIdx) >= query.size() || m.trainIdx < 0 ||
          static_cast<std::size_t>(m.trainIdx) >= train.size())
        throw std::runtime_error("vpKeyPoint returned a match index out of range");
      const cv::KeyPoint &q = query[static_cast<std::size_t>(m.queryIdx)];
      const cv::KeyPoint &t = train[static_cast<std::size_t>(m.trainIdx)];
      Match r{};
      r.query_index = static_cast<std::uint32_t>(m.queryIdx);
      r.train_index = static_cast<std::uint32_t>(m.trainIdx);
      r.distance = m.distance;
      r.query_u = q.pt.x;
      r.query_v = q.pt.y;
      r.train_u = t.pt.x;
      r.train_v = t.pt.y;
      out.push_back(r);
    }
    return out;
  });
}

std::uint32_t KeypointMatcher::last_query_keypoints() const
{
  return static_cast<std::uint32_t>(std::min<std::size_t>(impl_->last_query, UINT32_MAX));
}

rust::Vec<Keypoint> KeypointMatcher::reference_keypoints() const
{
  return detail::guarded("KeypointMatcher::reference_keypoints", [&] {
    std::vector<cv::KeyPoint> train;
    impl_->kp.getTrainKeyPoints(train);
    rust::Vec<Keypoint> out;
    out.reserve(train.size());
    for (std::size_t i = 0; i < train.size(); ++i)
      out.push_back(Keypoint{static_cast<std::int64_t>(i), train[i].pt.x, train[i].pt.y});
    return out;
  });
}

} // namespace vs3d
