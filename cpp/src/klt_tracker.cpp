// KltTracker: a thin wrapper over vpKltOpencv (pyramidal Lucas-Kanade, OpenCV).
//
// ViSP 3.5 behaviour worth knowing:
// - track() erases lost points *and their ids* from its arrays (indices shift): ids are the only
//   stable link between frames, so everything here returns (id, u, v) from getFeatures() and
//   getFeaturesId();
// - track() throws when there is no feature; we return an empty list instead (and still take the
//   image, so the next frame tracks against it);
// - initTracking(I, mask) always calls goodFeaturesToTrack with useHarrisDetector = false:
//   setUseHarris() has no effect, harris_k is unused by detection;
// - the forward-backward check is not part of vpKltOpencv; we derive a class to reach the
//   protected previous/current images and point lists;
// - vpKltOpencv::track passes two images to calcOpticalFlowPyrLK, which then builds both
//   pyramids (and the previous image's derivatives) on every call, although the previous image's
//   pyramid was built on the call before. lk_track() below is vpKltOpencv::track step for step,
//   with one pyramid (and its Scharr derivatives) built per image by buildOpticalFlowPyramid and
//   shared by the forward pass, the backward pass and the next frame's forward pass. OpenCV's LK
//   computes exactly the same levels and derivatives internally (same borders, same window), so
//   the tracks are bit-identical to vpKltOpencv's (tests/bridge_tracking.rs checks it against a
//   plain vpKltOpencv).
#include "common.h"

#include <algorithm>
#include <map>
#include <string>
#include <cmath>

#include <opencv2/video/tracking.hpp>
#include <visp3/klt/vpKltOpencv.h>

namespace vs3d {

namespace {

void apply(vpKltOpencv &klt, const KltParams &p)
{
  if (p.max_features <= 0)
    throw std::invalid_argument("max_features must be > 0");
  if (p.window_size < 1)
    throw std::invalid_argument("window_size must be >= 1");
  if (!(p.quality > 0.0 && p.quality < 1.0))
    throw std::invalid_argument("quality must be in ]0, 1[");
  if (!(p.min_distance >= 0.0))
    throw std::invalid_argument("min_distance must be >= 0");
  if (p.block_size < 1)
    throw std::invalid_argument("block_size must be >= 1");
  if (p.pyramid_levels < 0)
    throw std::invalid_argument("pyramid_levels must be >= 0");
  if (!(p.min_eig_threshold >= 0.0))
    throw std::invalid_argument("min_eig_threshold must be >= 0");
  klt.setMaxFeatures(p.max_features);
  klt.setWindowSize(p.window_size);
  klt.setQuality(p.quality);
  klt.setMinDistance(p.min_distance);
  klt.setHarrisFreeParameter(p.harris_k);
  klt.setBlockSize(p.block_size);
  klt.setPyramidLevels(p.pyramid_levels);
  klt.setMinEigThreshold(p.min_eig_threshold);
}

// (id, u, v) points → OpenCV points and ViSP ids; non-finite coordinates are an error.
void split_points(rust::Slice<const Keypoint> points, std::vector<cv::Point2f> &pts, std::vector<long> &ids)
{
  pts.clear();
  ids.clear();
  pts.reserve(points.size());
  ids.reserve(points.size());
  for (const Keypoint &k : points) {
    if (!std::isfinite(k.u) || !std::isfinite(k.v))
      throw std::invalid_argument("non-finite point coordinates (id " + std::to_string(k.id) + ")");
    pts.emplace_back(static_cast<float>(k.u), static_cast<float>(k.v));
    ids.push_back(static_cast<long>(k.id));
  }
}

} // namespace

// Derived to reach m_gray / m_prevGray / m_points / m_points_id (protected in vpKltOpencv).
struct KltTracker::Impl : public vpKltOpencv {
  KltParams params{};
  bool has_image = false;
  // set_points_with_guess: the pyramid levels the next track() searches the points over from
  // their guesses; < 0 or >= m_pyrMaxLevel: all of them.
  int guess_levels = -1;
  // The guesses of the last track() that searched the finest levels only, by id: retrack()
  // starts from them.
  std::map<long, cv::Point2f> last_guess;

  // Current points with their ids, as ViSP reports them (getFeatures() / getFeaturesId()).
  rust::Vec<Keypoint> current() const
  {
    const std::vector<cv::Point2f> pts = getFeatures();
    const std::vector<long> ids = getFeaturesId();
    if (pts.size() != ids.size())
      throw std::runtime_error("vpKltOpencv: features and ids differ in size");
    rust::Vec<Keypoint> out;
    out.reserve(pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i)
      out.push_back(Keypoint{static_cast<std::int64_t>(ids[i]), pts[i].x, pts[i].y});
    return out;
  }

  // Pyramids of m_gray and m_prevGray (levels with derivatives, as buildOpticalFlowPyramid lays
  // them out), built lazily and at most once per image.
  std::vector<cv::Mat> pyr_gray, pyr_prev;
  bool pyr_gray_ok = false, pyr_prev_ok = false;

  void build_pyramid(const cv::Mat &img, std::vector<cv::Mat> &pyr) const
  {
    cv::buildOpticalFlowPyramid(img, pyr, cv::Size(m_winSize, m_winSize), m_pyrMaxLevel, true, cv::BORDER_REFLECT_101,
                                cv::BORDER_CONSTANT, false);
  }
  const std::vector<cv::Mat> &gray_pyramid()
  {
    if (!pyr_gray_ok) {
      build_pyramid(m_gray, pyr_gray);
      pyr_gray_ok = true;
    }
    return pyr_gray;
  }
  const std::vector<cv::Mat> &prev_pyramid()
  {
    if (!pyr_prev_ok) {
      build_pyramid(m_prevGray, pyr_prev);
      pyr_prev_ok = true;
    }
    return pyr_prev;
  }
  // m_gray or m_prevGray changed outside lk_track (init*, new parameters).
  void invalidate_pyramids() { pyr_gray_ok = pyr_prev_ok = false; }

  // The current image becomes the previous one, with its pyramid.
  void shift_images()
  {
    cv::swap(m_prevGray, m_gray);
    std::swap(pyr_prev, pyr_gray);
    std::swap(pyr_prev_ok, pyr_gray_ok);
    pyr_gray_ok = false;
  }

  // Track without features: keep vpKltOpencv's image bookkeeping consistent.
  void take_image(const cv::Mat &I)
  {
    shift_images();
    I.copyTo(m_gray);
    m_points[0].clear();
  }

  // vpKltOpencv::track (ViSP 3.5, modules/klt/src/vpKltOpencv.cpp) on shared pyramids.
  void lk_track(const cv::Mat &I)
  {
    if (m_points[1].empty())
      throw std::runtime_error("lk_track: no point to track");
    int flags = 0;
    const bool had_image = !m_gray.empty();
    if (had_image)
      gray_pyramid(); // the current image's pyramid, kept as the previous one's below
    shift_images();
    if (m_initial_guess) {
      flags |= cv::OPTFLOW_USE_INITIAL_FLOW;
      m_initial_guess = false;
    } else {
      std::swap(m_points[1], m_points[0]);
    }
    I.copyTo(m_gray);
    if (!had_image) {
      m_gray.copyTo(m_prevGray);
      pyr_prev_ok = false;
    }
    std::vector<uchar> status;
    const int levels = guess_levels;
    guess_levels = -1;
    last_guess.clear(); // only this track()'s guesses (lk_predicted) are retrack()'s starts
    if ((flags & cv::OPTFLOW_USE_INITIAL_FLOW) && levels >= 0 && levels < m_pyrMaxLevel)
      lk_predicted(levels, status);
    else
      lk(m_points[0], m_points[1], status, m_pyrMaxLevel, flags);
    for (int i = static_cast<int>(status.size()) - 1; i >= 0; --i) {
      if (status[static_cast<std::size_t>(i)] == 0) {
        m_points[0].erase(m_points[0].begin() + i);
        m_points[1].erase(m_points[1].begin() + i);
        m_points_id.erase(m_points_id.begin() + i);
      }
    }
  }

  // LK from `from` (previous image) to `to` (current image; with OPTFLOW_USE_INITIAL_FLOW, the
  // start of each search) over `max_level` levels of the shared pyramids. The error output is
  // not asked for: OpenCV then skips its extra pass over each window (the tracks and the status
  // are the same).
  void lk(const std::vector<cv::Point2f> &from, std::vector<cv::Point2f> &to, std::vector<uchar> &status,
          int max_level, int flags)
  {
    status.assign(from.size(), 0);
    if (from.empty())
      return;
    cv::calcOpticalFlowPyrLK(prev_pyramid(), gray_pyramid(), from, to, status, cv::noArray(),
                             cv::Size(m_winSize, m_winSize), max_level, m_termcrit, flags, m_minEigThreshold);
  }

  // The forward pass when the points have guesses (m_points[1]) and guess_levels is below the
  // tracker's levels: every point is searched from its guess over `levels` levels; a point LK
  // loses there is searched again over all levels from its guess, as a full search would.
  void lk_predicted(int levels, std::vector<uchar> &status)
  {
    for (std::size_t k = 0; k < m_points_id.size() && k < m_points[1].size(); ++k)
      last_guess[m_points_id[k]] = m_points[1][k];
    lk(m_points[0], m_points[1], status, levels, cv::OPTFLOW_USE_INITIAL_FLOW);
    std::vector<std::size_t> lost;
    std::vector<cv::Point2f> from, to;
    for (std::size_t k = 0; k < status.size(); ++k)
      if (!status[k]) {
        lost.push_back(k);
        from.push_back(m_points[0][k]);
        to.push_back(last_guess[m_points_id[k]]);
      }
    if (lost.empty())
      return;
    std::vector<uchar> st;
    lk(from, to, st, m_pyrMaxLevel, cv::OPTFLOW_USE_INITIAL_FLOW);
    for (std::size_t j = 0; j < lost.size(); ++j) {
      m_points[1][lost[j]] = to[j];
      status[lost[j]] = st[j];
    }
  }

  // The indices (in m_points_id order) of the points whose id is in `only`, after a track()
  // and before the points are replaced (`what` names the caller in the error).
  std::vector<std::size_t> indices_of(const std::vector<long> &only, const char *what) const
  {
    std::vector<std::size_t> idx;
    if (m_points[1].empty() || only.empty())
      return idx;
    if (m_points[0].size() != m_points[1].size() || m_points_id.size() != m_points[1].size())
      throw std::runtime_error(std::string(what) +
                               " needs the point lists of a track() (call it before set_points)");
    std::vector<long> wanted(only);
    std::sort(wanted.begin(), wanted.end());
    for (std::size_t k = 0; k < m_points_id.size(); ++k)
      if (std::binary_search(wanted.begin(), wanted.end(), m_points_id[k]))
        idx.push_back(k);
    return idx;
  }

  // Remove the points flagged in `drop` (m_points_id order) from the tracker; returns their ids.
  std::vector<long> erase_flagged(const std::vector<bool> &drop)
  {
    std::vector<long> dropped;
    for (int i = static_cast<int>(m_points_id.size()) - 1; i >= 0; --i) {
      const std::size_t k = static_cast<std::size_t>(i);
      if (drop[k]) {
        dropped.push_back(m_points_id[k]);
        m_points[0].erase(m_points[0].begin() + i);
        m_points[1].erase(m_points[1].begin() + i);
        m_points_id.erase(m_points_id.begin() + i);
      }
    }
    return dropped;
  }

  // Search the points whose id is in `only` again over all levels, from the guesses of the last
  // track() (from their positions in the previous image when it had none), as a track() over
  // all levels would (after a track(), before the points are replaced); their current positions
  // become the new ones, and those LK loses leave the tracker. Returns the new positions of the
  // points found.
  std::vector<std::pair<long, cv::Point2f>> retrack_of(const std::vector<long> &only)
  {
    std::vector<std::pair<long, cv::Point2f>> out;
    const std::vector<std::size_t> idx = indices_of(only, "retrack");
    if (idx.empty())
      return out;
    std::vector<cv::Point2f> from, to;
    for (std::size_t k : idx) {
      from.push_back(m_points[0][k]);
      const auto g = last_guess.find(m_points_id[k]);
      to.push_back(g == last_guess.end() ? m_points[0][k] : g->second);
    }
    std::vector<uchar> st;
    lk(from, to, st, m_pyrMaxLevel, cv::OPTFLOW_USE_INITIAL_FLOW);
    std::vector<bool> drop(m_points_id.size(), false);
    for (std::size_t j = 0; j < idx.size(); ++j) {
      if (st[j]) {
        m_points[1][idx[j]] = to[j];
        out.emplace_back(m_points_id[idx[j]], to[j]);
      } else {
        drop[idx[j]] = true;
      }
    }
    erase_flagged(drop);
    return out;
  }

  void do_track(const cv::Mat &I)
  {
    if (m_points[1].empty())
      take_image(I);
    else
      lk_track(I);
    has_image = true;
  }

  // Replace the tracked points (positions in the current image) and their ids, keeping the
  // images and their pyramids: what initTracking(m_gray, pts, ids) does, without the copy.
  void replace_points(const std::vector<cv::Point2f> &pts, const std::vector<long> &ids)
  {
    m_initial_guess = false;
    guess_levels = -1;
    last_guess.clear();
    m_points[1] = pts;
    m_points[0].clear();
    m_points_id = ids;
    long max = 0;
    for (long id : ids)
      max = std::max(max, id);
    m_next_points_id = ids.empty() ? 0 : max + 1;
  }

  // replace_points, then vpKltOpencv::setInitialGuess: the next track() starts each point's
  // search at its guess (OPTFLOW_USE_INITIAL_FLOW) from its position in the current image.
  void replace_points_with_guess(const std::vector<cv::Point2f> &pts, const std::vector<cv::Point2f> &guess,
                                 const std::vector<long> &ids, int levels)
  {
    replace_points(pts, ids);
    guess_levels = levels;
    if (!pts.empty()) {
      m_points[0] = pts;
      m_points[1] = guess;
      m_initial_guess = true;
    }
  }

  // After init*(): there is no previous frame to track backward into. The new image's pyramid
  // is built now (the first track() needs it as its previous image), and the other pyramid's
  // buffers are sized too (the first track() builds the next image into them), so that the
  // first frame after an initialisation costs what every later frame costs: no second pyramid
  // and no fresh allocation (page faults) on the frame the robot waits for.
  void forget_previous()
  {
    m_initial_guess = false;
    guess_levels = -1;
    last_guess.clear();
    m_prevGray.release();
    invalidate_pyramids();
    if (!m_gray.empty()) {
      build_pyramid(m_gray, pyr_prev); // buffers only: pyr_prev_ok stays false
      gray_pyramid();
    }
  }

  // Drop the points whose backward track (current -> previous image) fails or ends farther than
  // `max_fb` pixels from where they were in the previous image. After vpKltOpencv::track,
  // m_points[0] (previous positions) and m_points[1] (current) hold the surviving points in the
  // same order as m_points_id.
  void drop_forward_backward_failures(double max_fb)
  {
    if (m_points[0].size() != m_points[1].size() || m_points_id.size() != m_points[1].size())
      throw std::runtime_error("unexpected vpKltOpencv state: point lists differ in size");
    std::vector<cv::Point2f> back;
    std::vector<uchar> status;
    backward(m_points[1], back, status);
    for (int i = static_cast<int>(m_points[1].size()) - 1; i >= 0; --i) {
      const std::size_t k = static_cast<std::size_t>(i);
      const double du = back[k].x - m_points[0][k].x, dv = back[k].y - m_points[0][k].y;
      if (!status[k] || !(std::sqrt(du * du + dv * dv) <= max_fb)) {
        m_points[0].erase(m_points[0].begin() + i);
        m_points[1].erase(m_points[1].begin() + i);
        m_points_id.erase(m_points_id.begin() + i);
      }
    }
  }

  // The forward-backward gate of drop_forward_backward_failures on the points whose id is in
  // `only` (after a track(), before the points are replaced): the backward pass runs on those
  // points alone (LK tracks each point independently of the others, so each result is the one
  // the full pass gives). Returns the ids dropped.
  std::vector<long> drop_forward_backward_failures_of(const std::vector<long> &only, double max_fb)
  {
    const std::vector<std::size_t> idx = indices_of(only, "drop_backward_failures");
    if (idx.empty())
      return {};
    std::vector<cv::Point2f> from;
    for (std::size_t k : idx)
      from.push_back(m_points[1][k]);
    std::vector<cv::Point2f> back;
    std::vector<uchar> status;
    backward(from, back, status);
    std::vector<bool> drop(m_points_id.size(), false);
    for (std::size_t j = 0; j < idx.size(); ++j) {
      const std::size_t k = idx[j];
      const double du = back[j].x - m_points[0][k].x, dv = back[j].y - m_points[0][k].y;
      if (!status[j] || !(std::sqrt(du * du + dv * dv) <= max_fb))
        drop[k] = true;
    }
    return erase_flagged(drop);
  }

  // LK from the current image back to the previous one, starting at `from`.
  void backward(const std::vector<cv::Point2f> &from, std::vector<cv::Point2f> &to, std::vector<uchar> &status)
  {
    to = from;
    status.assign(from.size(), 0);
    if (from.empty())
      return;
    if (m_prevGray.empty() || m_gray.empty())
      throw std::runtime_error("backward tracking needs two frames (call track() first)");
    cv::calcOpticalFlowPyrLK(gray_pyramid(), prev_pyramid(), from, to, status, cv::noArray(), cv::Size(m_winSize, m_winSize),
                             m_pyrMaxLevel, m_termcrit, cv::OPTFLOW_USE_INITIAL_FLOW, m_minEigThreshold);
  }
};

KltTracker::KltTracker(const KltParams &params) : impl_(new Impl())
{
  apply(*impl_, params);
  impl_->params = params;
}
KltTracker::~KltTracker() = default;

std::unique_ptr<KltTracker> new_klt_tracker(const KltParams &params)
{
  return detail::guarded("KltTracker::new", [&] { return std::unique_ptr<KltTracker>(new KltTracker(params)); });
}

void KltTracker::set_params(const KltParams &params)
{
  detail::guarded("KltTracker::set_params", [&] {
    apply(*impl_, params);
    impl_->params = params;
    impl_->invalidate_pyramids();
  });
}

KltParams KltTracker::params() const
{
  return detail::guarded("KltTracker::params", [&] {
    KltParams p = impl_->params;
    // Read back what ViSP holds (the getters exist for all but min_eig_threshold).
    p.max_features = impl_->getMaxFeatures();
    p.window_size = impl_->getWindowSize();
    p.quality = impl_->getQuality();
    p.min_distance = impl_->getMinDistance();
    p.harris_k = impl_->getHarrisFreeParameter();
    p.block_size = impl_->getBlockSize();
    p.pyramid_levels = impl_->getPyramidLevels();
    return p;
  });
}

rust::Vec<Keypoint> KltTracker::init_detect(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                            std::uint32_t height, std::uint32_t stride)
{
  return detail::guarded("KltTracker::init_detect", [&] {
    const cv::Mat I = detail::to_cv_header(grey, width, height, stride);
    impl_->initTracking(I);
    impl_->forget_previous();
    impl_->has_image = true;
    return impl_->current();
  });
}

void KltTracker::init_with_points(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                                  std::uint32_t stride, rust::Slice<const Keypoint> points)
{
  detail::guarded("KltTracker::init_with_points", [&] {
    const cv::Mat I = detail::to_cv_header(grey, width, height, stride);
    std::vector<cv::Point2f> pts;
    std::vector<long> ids;
    split_points(points, pts, ids);
    // With ids.size() == pts.size() ViSP keeps our ids and sets the next free id to max + 1.
    impl_->initTracking(I, pts, ids);
    impl_->forget_previous();
    impl_->has_image = true;
  });
}

void KltTracker::add_points(rust::Slice<const Keypoint> points)
{
  detail::guarded("KltTracker::add_points", [&] {
    if (!impl_->has_image)
      throw std::runtime_error("add_points() needs an initialised tracker (init_* or track first)");
    for (const Keypoint &k : points) {
      if (!std::isfinite(k.u) || !std::isfinite(k.v))
        throw std::invalid_argument("non-finite point coordinates (id " + std::to_string(k.id) + ")");
      impl_->addFeature(static_cast<long>(k.id), static_cast<float>(k.u), static_cast<float>(k.v));
    }
  });
}

void KltTracker::set_points(rust::Slice<const Keypoint> points)
{
  detail::guarded("KltTracker::set_points", [&] {
    if (!impl_->has_image)
      throw std::runtime_error("set_points() needs an initialised tracker (init_* or track first)");
    std::vector<cv::Point2f> pts;
    std::vector<long> ids;
    split_points(points, pts, ids);
    impl_->replace_points(pts, ids);
  });
}

void KltTracker::set_points_with_guess(rust::Slice<const Keypoint> points, rust::Slice<const Keypoint> guesses,
                                       std::int32_t levels)
{
  detail::guarded("KltTracker::set_points_with_guess", [&] {
    if (!impl_->has_image)
      throw std::runtime_error("set_points_with_guess() needs an initialised tracker (init_* or track first)");
    if (guesses.size() != points.size())
      throw std::invalid_argument("set_points_with_guess: " + std::to_string(points.size()) + " points but " +
                                  std::to_string(guesses.size()) + " guesses");
    std::vector<cv::Point2f> pts, guess;
    std::vector<long> ids, guess_ids;
    split_points(points, pts, ids);
    split_points(guesses, guess, guess_ids);
    if (guess_ids != ids)
      throw std::invalid_argument("set_points_with_guess: the guesses' ids differ from the points' ids");
    impl_->replace_points_with_guess(pts, guess, ids, levels);
  });
}

rust::Vec<Keypoint> KltTracker::track(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                      std::uint32_t height, std::uint32_t stride)
{
  return detail::guarded("KltTracker::track", [&] {
    const cv::Mat I = detail::to_cv_header(grey, width, height, stride);
    impl_->do_track(I);
    return impl_->current();
  });
}

rust::Vec<BackTrack> KltTracker::track_backward(rust::Slice<const Keypoint> points)
{
  return detail::guarded("KltTracker::track_backward", [&] {
    std::vector<cv::Point2f> from, to;
    from.reserve(points.size());
    for (const Keypoint &k : points)
      from.emplace_back(static_cast<float>(k.u), static_cast<float>(k.v));
    std::vector<uchar> status;
    impl_->backward(from, to, status);
    rust::Vec<BackTrack> out;
    out.reserve(points.size());
    for (std::size_t i = 0; i < points.size(); ++i)
      out.push_back(BackTrack{points[i].id, to[i].x, to[i].y, status[i] != 0});
    return out;
  });
}

rust::Vec<Keypoint> KltTracker::track_forward_backward(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                                       std::uint32_t height, std::uint32_t stride,
                                                       double max_fb_error_px)
{
  return detail::guarded("KltTracker::track_forward_backward", [&] {
    if (!(max_fb_error_px >= 0.0))
      throw std::invalid_argument("max_fb_error_px must be >= 0");
    const cv::Mat I = detail::to_cv_header(grey, width, height, stride);
    impl_->do_track(I);
    impl_->drop_forward_backward_failures(max_fb_error_px);
    return impl_->current();
  });
}

rust::Vec<std::int64_t> KltTracker::drop_backward_failures(rust::Slice<const std::int64_t> ids, double max_fb_error_px)
{
  return detail::guarded("KltTracker::drop_backward_failures", [&] {
    if (!(max_fb_error_px >= 0.0))
      throw std::invalid_argument("max_fb_error_px must be >= 0");
    std::vector<long> only;
    only.reserve(ids.size());
    for (std::int64_t id : ids)
      only.push_back(static_cast<long>(id));
    rust::Vec<std::int64_t> out;
    for (long id : impl_->drop_forward_backward_failures_of(only, max_fb_error_px))
      out.push_back(static_cast<std::int64_t>(id));
    return out;
  });
}

rust::Vec<Keypoint> KltTracker::retrack(rust::Slice<const std::int64_t> ids)
{
  return detail::guarded("KltTracker::retrack", [&] {
    std::vector<long> only;
    only.reserve(ids.size());
    for (std::int64_t id : ids)
      only.push_back(static_cast<long>(id));
    rust::Vec<Keypoint> out;
    for (const auto &p : impl_->retrack_of(only))
      out.push_back(Keypoint{static_cast<std::int64_t>(p.first), p.second.x, p.second.y});
    return out;
  });
}

rust::Vec<Keypoint> KltTracker::features() const
{
  return detail::guarded("KltTracker::features", [&] { return impl_->current(); });
}

} // namespace vs3d
