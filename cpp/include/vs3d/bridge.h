// The C++ side of the vs3d vision bridge (see src/vision/ffi.rs).
//
// This is the only header the cxx bridge includes. It must stay free of ViSP and OpenCV
// headers: every wrapper is a pimpl whose implementation lives in cpp/src/*.cpp. Shared structs
// (CameraIntrinsics, Pose, Keypoint, ...) are defined by the cxx-generated header
// "vs3d/src/vision/ffi.rs.h" and only forward-declared here.
//
// Error convention: every function may throw; the implementation catches vpException,
// cv::Exception and std::exception and rethrows std::runtime_error carrying ViSP's message, which
// cxx turns into a Rust `Err(cxx::Exception)` (all bridge functions return `Result`).
#pragma once

#include <cstdint>
#include <memory>

#include "rust/cxx.h"

namespace vs3d {

struct CameraIntrinsics;
struct Pose;
struct CameraTwist;
struct Keypoint;
struct Match;
struct BackTrack;
struct KltParams;
struct KeypointMatcherParams;
struct RenderedFrame;
struct Quad;
enum class InteractionMatrixKind : std::uint8_t;

// ---------------------------------------------------------------------------------------------
// 1. vpKeyPoint: detect + describe + match (ratio test) of the current image against a reference.
class KeypointMatcher {
public:
  explicit KeypointMatcher(const KeypointMatcherParams &params);
  ~KeypointMatcher();
  KeypointMatcher(const KeypointMatcher &) = delete;
  KeypointMatcher &operator=(const KeypointMatcher &) = delete;

  // `mask`: empty (detect everywhere) or width*height bytes, non-zero where keypoints may be
  // detected (vpKeyPoint::detect's OpenCV mask).
  std::uint32_t build_reference(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                                std::uint32_t stride, rust::Slice<const std::uint8_t> mask);
  rust::Vec<Match> match_image(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                               std::uint32_t stride, rust::Slice<const std::uint8_t> mask);
  rust::Vec<Keypoint> reference_keypoints() const;
  // The keypoints detected (within the mask) and described in the last match_image() image
  // (0 before the first), whether or not they matched.
  std::uint32_t last_query_keypoints() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<KeypointMatcher> new_keypoint_matcher(const KeypointMatcherParams &params);

// ---------------------------------------------------------------------------------------------
// 2. vpKltOpencv: pyramidal Lucas-Kanade with stable ids.
class KltTracker {
public:
  explicit KltTracker(const KltParams &params);
  ~KltTracker();
  KltTracker(const KltTracker &) = delete;
  KltTracker &operator=(const KltTracker &) = delete;

  void set_params(const KltParams &params);
  KltParams params() const;
  rust::Vec<Keypoint> init_detect(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                                  std::uint32_t stride);
  void init_with_points(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                        std::uint32_t stride, rust::Slice<const Keypoint> points);
  void add_points(rust::Slice<const Keypoint> points);
  rust::Vec<Keypoint> track(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                            std::uint32_t stride);
  rust::Vec<BackTrack> track_backward(rust::Slice<const Keypoint> points);
  void set_points(rust::Slice<const Keypoint> points);
  void set_points_with_guess(rust::Slice<const Keypoint> points, rust::Slice<const Keypoint> guesses,
                             std::int32_t levels);
  rust::Vec<Keypoint> retrack(rust::Slice<const std::int64_t> ids);
  rust::Vec<Keypoint> track_forward_backward(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                             std::uint32_t height, std::uint32_t stride, double max_fb_error_px);
  rust::Vec<std::int64_t> drop_backward_failures(rust::Slice<const std::int64_t> ids, double max_fb_error_px);
  rust::Vec<Keypoint> features() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<KltTracker> new_klt_tracker(const KltParams &params);

// ---------------------------------------------------------------------------------------------
// 3. vpSimulatorCamera: a free-flying camera integrated with the exponential map.
class SimCamera {
public:
  SimCamera();
  ~SimCamera();
  SimCamera(const SimCamera &) = delete;
  SimCamera &operator=(const SimCamera &) = delete;

  void set_sampling_time(double dt);
  double sampling_time() const;
  void set_max_translation_velocity(double v_max);
  void set_max_rotation_velocity(double w_max);
  double max_translation_velocity() const;
  double max_rotation_velocity() const;
  void set_position(const Pose &world_from_cam);
  Pose position() const;
  void set_velocity(const CameraTwist &twist);

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<SimCamera> new_sim_camera();

// ---------------------------------------------------------------------------------------------
// 4. vpImageSimulator: textured planar quads rendered with a z-buffer, plus the depth map.
class SceneRenderer {
public:
  SceneRenderer();
  ~SceneRenderer();
  SceneRenderer(const SceneRenderer &) = delete;
  SceneRenderer &operator=(const SceneRenderer &) = delete;

  void add_quad_from_file(const Quad &quad, rust::Str path);
  void add_quad_from_pixels(const Quad &quad, rust::Slice<const std::uint8_t> grey,
                            std::uint32_t width, std::uint32_t height, std::uint32_t stride);
  std::uint32_t num_quads() const;
  void set_bilinear(bool on);
  void set_background(std::uint8_t grey);
  RenderedFrame render(const CameraIntrinsics &intrinsics, const Pose &cam_from_world) const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<SceneRenderer> new_scene_renderer();

// ---------------------------------------------------------------------------------------------
// 5. vpServo + n x vpFeaturePoint3D: the reference control law v = -lambda L^+ e.
class ServoReference {
public:
  explicit ServoReference(InteractionMatrixKind kind);
  ~ServoReference();
  ServoReference(const ServoReference &) = delete;
  ServoReference &operator=(const ServoReference &) = delete;

  CameraTwist compute(rust::Slice<const double> current, rust::Slice<const double> target, double lambda);
  // From now on compute() uses vpAdaptiveGain(at_zero, at_infinity, slope_at_zero) and ignores
  // its lambda argument.
  void set_adaptive_gain(double at_zero, double at_infinity, double slope_at_zero);
  rust::Vec<double> interaction_matrix() const;
  rust::Vec<double> error() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<ServoReference> new_servo_reference(InteractionMatrixKind kind);

// ---------------------------------------------------------------------------------------------
// vpExponentialMap::direct(v, dt): cam_old_from_cam_new as a homogeneous matrix.
Pose vp_exponential_map(const CameraTwist &twist, double dt);

// vpVelocityTwistMatrix(bMc) * v: a camera-frame velocity twist expressed in frame b.
CameraTwist vp_velocity_twist(const Pose &b_from_cam, const CameraTwist &twist);

// ---------------------------------------------------------------------------------------------
// 6. Benchmark reference (benches/vision.rs only): what a plain ViSP program does per frame, in
// one call: vpKltOpencv::track, bilinear depth lookup with the validity rule of vs3d's
// DepthImage::lookup, n vpFeaturePoint3D, vpServo (CURRENT, PSEUDO_INVERSE) computeControlLaw,
// and e_I = L L^+ e through vpMatrix::pseudoInverse.
struct BenchParams;
struct BenchFrame;

class BenchReference {
public:
  explicit BenchReference(const BenchParams &params);
  ~BenchReference();
  BenchReference(const BenchReference &) = delete;
  BenchReference &operator=(const BenchReference &) = delete;

  // Start tracking `points` (ids 0..n-1, each once) in `grey`; `targets` holds s*_id as x, y, z
  // triples indexed by id (length 3n).
  void init(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height, std::uint32_t stride,
            rust::Slice<const Keypoint> points, rust::Slice<const double> targets);
  // One frame: `depth` is width x height metres, row-major (0 = no surface).
  BenchFrame step(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                  std::uint32_t stride, rust::Slice<const float> depth);
  // The points vpKltOpencv tracks now, (id, u, v).
  rust::Vec<Keypoint> features() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<BenchReference> new_bench_reference(const BenchParams &params);

// 7. A highgui window for `live servo --view`: shows BGR images, returns the key pressed.
class Viewer {
public:
  explicit Viewer(rust::Str title);
  ~Viewer();
  Viewer(const Viewer &) = delete;
  Viewer &operator=(const Viewer &) = delete;

  // Show `bgr` (width x height x 3 bytes, packed) and poll the window for 1 ms: the key code
  // pressed, or -1.
  std::int32_t show(rust::Slice<const std::uint8_t> bgr, std::uint32_t width, std::uint32_t height);
  // False once the user closed the window.
  bool is_open() const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

std::unique_ptr<Viewer> new_viewer(rust::Str title);

} // namespace vs3d
