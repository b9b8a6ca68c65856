//! The raw cxx bridge to the C++ wrappers in `cpp/` (ViSP 3.5 + OpenCV 4.6).
//!
//! Only [`super`] (the safe wrappers in `vision/mod.rs`) uses this module. Conventions:
//! - every C++ function returns `Result`: the C++ side catches `vpException`, `cv::Exception` and
//!   `std::exception` and rethrows `std::runtime_error` with the original message, which cxx maps
//!   to `Err(cxx::Exception)` (an exception escaping a non-`Result` function would abort);
//! - images cross as `&[u8]` + width, height, stride (8-bit grey, row-major); depth comes back as
//!   `Vec<f32>` in metres (0 = no surface); no `vpImage`/`cv::Mat` ever crosses;
//! - poses are row-major 4×4 homogeneous matrices `[f64; 16]`;
//! - opaque C++ objects live in `UniquePtr` and are pimpls (`cpp/include/vs3d/bridge.h` includes
//!   no ViSP/OpenCV header).

#[cxx::bridge(namespace = "vs3d")]
pub(crate) mod bridge {
    // ---------------------------------------------------------------------------------------
    // Shared structs and enums: plain data, identical layout on both sides.
    // ---------------------------------------------------------------------------------------

    /// Pinhole intrinsics in pixels (`vpCameraParameters(px, py, u0, v0)`, no distortion).
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct CameraIntrinsics {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    }

    /// Row-major homogeneous matrix `[R t; 0 0 0 1]` (a `vpHomogeneousMatrix`).
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct Pose {
        m: [f64; 16],
    }

    /// Camera body twist `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s) in the camera frame.
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct CameraTwist {
        v: [f64; 6],
    }

    /// An image point with an id (KLT id, or reference-keypoint index for the matcher).
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct Keypoint {
        id: i64,
        u: f64,
        v: f64,
    }

    /// One filtered `cv::DMatch` of `vpKeyPoint` with the coordinates of both ends.
    /// `query_index` indexes the *filtered* query keypoints of that call (ViSP's
    /// `getQueryKeyPoints(matches = true)`), `train_index` the reference keypoints (stable for a
    /// given reference, so it can serve as the reference point's id).
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct Match {
        query_index: u32,
        train_index: u32,
        distance: f32,
        query_u: f64,
        query_v: f64,
        train_u: f64,
        train_v: f64,
    }

    /// A point tracked backward (current image → previous image).
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct BackTrack {
        id: i64,
        u: f64,
        v: f64,
        /// LK status: false when the backward track failed (then `u, v` are meaningless).
        ok: bool,
    }

    /// All the parameters of `vpKltOpencv` (see `KltParams::default` for ViSP's defaults).
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct KltParams {
        max_features: i32,
        window_size: i32,
        quality: f64,
        min_distance: f64,
        harris_k: f64,
        block_size: i32,
        pyramid_levels: i32,
        min_eig_threshold: f64,
    }

    /// Construction parameters of the `vpKeyPoint` matcher.
    #[derive(Debug, Clone, PartialEq)]
    struct KeypointMatcherParams {
        detector: String,
        extractor: String,
        matcher: String,
        /// Lowe ratio test threshold in ]0, 1] (`vpKeyPoint::ratioDistanceThreshold`).
        ratio: f64,
        /// Keep at most this many keypoints per image (strongest response), > 0; the C++ side
        /// throws `std::invalid_argument` on 0 or on a cap whose oversampling overflows `int`.
        max_features: u32,
    }

    /// A textured planar rectangle: world corners `[TL, TR, BR, BL]` as `x, y, z` triples.
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct Quad {
        corners: [f64; 12],
    }

    /// One rendered view: grey image (stride = width) and depth in metres (0 = no surface).
    #[derive(Debug, Clone, PartialEq)]
    struct RenderedFrame {
        width: u32,
        height: u32,
        grey: Vec<u8>,
        depth: Vec<f32>,
    }

    /// `vpServo::vpServoIteractionMatrixType` (USER_DEFINED left out).
    #[derive(Debug)]
    enum InteractionMatrixKind {
        /// `L(s)`, the paper's choice (eq. 9).
        Current,
        /// `L(s*)`: ViSP's default, computed once and cached.
        Desired,
        /// `(L(s) + L(s*)) / 2`.
        Mean,
    }

    /// Settings of [`BenchReference`] (benchmarks only): the KLT parameters, the camera, the
    /// depth validity rule of `depth_image::DepthImage::lookup` (passed from the Rust
    /// constants so that both sides apply the same rule) and the gain.
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct BenchParams {
        klt: KltParams,
        intrinsics: CameraIntrinsics,
        min_depth: f64,
        max_depth: f64,
        edge_abs: f64,
        edge_rel: f64,
        lambda: f64,
    }

    /// What one [`BenchReference`] frame produced: the twist of `vpServo`, how many points KLT
    /// still tracks and how many of them had valid depth (the features of the law), and the norms
    /// `‖e‖, ‖e_I‖, ‖e_N‖` with `e_I = L L⁺ e` from `vpMatrix::pseudoInverse`, and where the time
    /// went.
    #[derive(Debug, Clone, Copy, PartialEq)]
    struct BenchFrame {
        twist: [f64; 6],
        tracked: u32,
        valid: u32,
        e_norm: f64,
        e_i_norm: f64,
        e_n_norm: f64,
        /// Wall-clock seconds (`std::chrono::steady_clock`) of the four stages of this call:
        /// KLT, depth lookup + back-projection, vpServo, e_I/e_N.
        t_track: f64,
        t_depth: f64,
        t_servo: f64,
        t_projections: f64,
    }

    // ---------------------------------------------------------------------------------------
    // extern "Rust": nothing — C++ never calls back into Rust.
    // ---------------------------------------------------------------------------------------

    // ---------------------------------------------------------------------------------------
    // extern "C++": the wrappers of cpp/include/vs3d/bridge.h.
    // ---------------------------------------------------------------------------------------
    unsafe extern "C++" {
        include!("vs3d/bridge.h");

        // 1. vpKeyPoint
        type KeypointMatcher;
        fn new_keypoint_matcher(
            params: &KeypointMatcherParams,
        ) -> Result<UniquePtr<KeypointMatcher>>;
        fn build_reference(
            self: Pin<&mut KeypointMatcher>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
            mask: &[u8],
        ) -> Result<u32>;
        fn match_image(
            self: Pin<&mut KeypointMatcher>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
            mask: &[u8],
        ) -> Result<Vec<Match>>;
        fn reference_keypoints(self: &KeypointMatcher) -> Result<Vec<Keypoint>>;
        fn last_query_keypoints(self: &KeypointMatcher) -> u32;

        // 2. vpKltOpencv
        type KltTracker;
        fn new_klt_tracker(params: &KltParams) -> Result<UniquePtr<KltTracker>>;
        fn set_params(self: Pin<&mut KltTracker>, params: &KltParams) -> Result<()>;
        fn params(self: &KltTracker) -> Result<KltParams>;
        fn init_detect(
            self: Pin<&mut KltTracker>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
        ) -> Result<Vec<Keypoint>>;
        fn init_with_points(
            self: Pin<&mut KltTracker>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
            points: &[Keypoint],
        ) -> Result<()>;
        fn add_points(self: Pin<&mut KltTracker>, points: &[Keypoint]) -> Result<()>;
        fn track(
            self: Pin<&mut KltTracker>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
        ) -> Result<Vec<Keypoint>>;
        fn track_backward(
            self: Pin<&mut KltTracker>,
            points: &[Keypoint],
        ) -> Result<Vec<BackTrack>>;
        fn set_points(self: Pin<&mut KltTracker>, points: &[Keypoint]) -> Result<()>;
        fn set_points_with_guess(
            self: Pin<&mut KltTracker>,
            points: &[Keypoint],
            guesses: &[Keypoint],
            levels: i32,
        ) -> Result<()>;
        fn retrack(self: Pin<&mut KltTracker>, ids: &[i64]) -> Result<Vec<Keypoint>>;
        fn track_forward_backward(
            self: Pin<&mut KltTracker>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
            max_fb_error_px: f64,
        ) -> Result<Vec<Keypoint>>;
        fn drop_backward_failures(
            self: Pin<&mut KltTracker>,
            ids: &[i64],
            max_fb_error_px: f64,
        ) -> Result<Vec<i64>>;
        fn features(self: &KltTracker) -> Result<Vec<Keypoint>>;

        // 3. vpSimulatorCamera
        type SimCamera;
        fn new_sim_camera() -> Result<UniquePtr<SimCamera>>;
        fn set_sampling_time(self: Pin<&mut SimCamera>, dt: f64) -> Result<()>;
        fn sampling_time(self: &SimCamera) -> Result<f64>;
        fn set_max_translation_velocity(self: Pin<&mut SimCamera>, v_max: f64) -> Result<()>;
        fn set_max_rotation_velocity(self: Pin<&mut SimCamera>, w_max: f64) -> Result<()>;
        fn max_translation_velocity(self: &SimCamera) -> Result<f64>;
        fn max_rotation_velocity(self: &SimCamera) -> Result<f64>;
        fn set_position(self: Pin<&mut SimCamera>, world_from_cam: &Pose) -> Result<()>;
        fn position(self: &SimCamera) -> Result<Pose>;
        fn set_velocity(self: Pin<&mut SimCamera>, twist: &CameraTwist) -> Result<()>;

        // 4. vpImageSimulator
        type SceneRenderer;
        fn new_scene_renderer() -> Result<UniquePtr<SceneRenderer>>;
        fn add_quad_from_file(self: Pin<&mut SceneRenderer>, quad: &Quad, path: &str)
            -> Result<()>;
        fn add_quad_from_pixels(
            self: Pin<&mut SceneRenderer>,
            quad: &Quad,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
        ) -> Result<()>;
        fn num_quads(self: &SceneRenderer) -> Result<u32>;
        fn set_bilinear(self: Pin<&mut SceneRenderer>, on: bool) -> Result<()>;
        fn set_background(self: Pin<&mut SceneRenderer>, grey: u8) -> Result<()>;
        fn render(
            self: &SceneRenderer,
            intrinsics: &CameraIntrinsics,
            cam_from_world: &Pose,
        ) -> Result<RenderedFrame>;

        // 5. vpServo + vpFeaturePoint3D
        type ServoReference;
        fn new_servo_reference(kind: InteractionMatrixKind) -> Result<UniquePtr<ServoReference>>;
        fn compute(
            self: Pin<&mut ServoReference>,
            current: &[f64],
            target: &[f64],
            lambda: f64,
        ) -> Result<CameraTwist>;
        fn set_adaptive_gain(
            self: Pin<&mut ServoReference>,
            at_zero: f64,
            at_infinity: f64,
            slope_at_zero: f64,
        ) -> Result<()>;
        fn interaction_matrix(self: &ServoReference) -> Result<Vec<f64>>;
        fn error(self: &ServoReference) -> Result<Vec<f64>>;

        // vpExponentialMap::direct
        fn vp_exponential_map(twist: &CameraTwist, dt: f64) -> Result<Pose>;
        fn vp_velocity_twist(b_from_cam: &Pose, twist: &CameraTwist) -> Result<CameraTwist>;

        // 6. Benchmark reference: a plain ViSP per-frame loop in one call (cpp/src/bench_reference.cpp)
        type BenchReference;
        fn new_bench_reference(params: &BenchParams) -> Result<UniquePtr<BenchReference>>;
        fn init(
            self: Pin<&mut BenchReference>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
            points: &[Keypoint],
            targets: &[f64],
        ) -> Result<()>;
        fn step(
            self: Pin<&mut BenchReference>,
            grey: &[u8],
            width: u32,
            height: u32,
            stride: u32,
            depth: &[f32],
        ) -> Result<BenchFrame>;
        fn features(self: &BenchReference) -> Result<Vec<Keypoint>>;

        // 7. A highgui window (cpp/src/viewer.cpp)
        type Viewer;
        fn new_viewer(title: &str) -> Result<UniquePtr<Viewer>>;
        fn show(self: Pin<&mut Viewer>, bgr: &[u8], width: u32, height: u32) -> Result<i32>;
        fn is_open(self: &Viewer) -> Result<bool>;
    }
}

// SAFETY: each of these objects exclusively owns its ViSP/OpenCV state (no thread-local or
// shared global state is involved), so it may move to another thread. They are deliberately not
// `Sync`: some `&self` methods mutate internal C++ state (`SceneRenderer::render` sets each quad's
// camera pose), and none is guarded by a lock.
unsafe impl Send for bridge::KeypointMatcher {}
unsafe impl Send for bridge::KltTracker {}
unsafe impl Send for bridge::SimCamera {}
unsafe impl Send for bridge::SceneRenderer {}
unsafe impl Send for bridge::ServoReference {}
unsafe impl Send for bridge::BenchReference {}
