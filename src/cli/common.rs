//! CLI pieces shared by several subcommands: the simulation flags (`simulate`, `record`), the
//! vision flags, the detector choice and its matcher configuration, the progress bar.

use super::args::*;
use clap::Args;
use std::path::PathBuf;
use vs3d::frontend::ransac::RIGID_INLIER_M;
use vs3d::sim::Pivot;
#[cfg(feature = "vision")]
use vs3d::vision::MatcherConfig;

/// The message of a command that needs the vision bridge in a build without it (`CMD` is
/// replaced by the command).
#[cfg_attr(feature = "vision", allow(dead_code))]
pub(super) const NO_VISION: &str = "`vs3d CMD` needs the vision bridge (ViSP and OpenCV), and this vs3d was built without it (cargo --no-default-features). Install ViSP and OpenCV (scripts/setup) and rebuild with the default features: cargo build --release";
/// A progress bar on stderr; indicatif hides it when stderr is not a terminal.
#[cfg(feature = "vision")]
pub fn progress(len: u64, unit: &str) -> indicatif::ProgressBar {
    let tpl = format!("{{bar:40}} {{pos}}/{{len}} {unit}  {{elapsed}} (eta {{eta}})");
    if super::out::capturing() {
        return indicatif::ProgressBar::hidden();
    }
    indicatif::ProgressBar::new(len).with_style(
        indicatif::ProgressStyle::with_template(&tpl)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    )
}

/// The run-length checks of `simulate` (both modes) and `record`, made before anything is
/// allocated or created: `dt > 0`, `duration > 0`, `duration / dt ≤ MAX_STEPS`
/// ([`vs3d::sim::checked_steps`]) and, in vision mode (the only one that writes key frames),
/// `--keyframes ≤ steps + 1` (a key frame is one of the `steps + 1` frames). Returns the number
/// of control steps.
pub fn checked_steps(s: &SimArgs) -> anyhow::Result<usize> {
    let steps = vs3d::sim::checked_steps(s.dt, s.duration)?;
    if s.fov_blend < 0.0 {
        anyhow::bail!(
            "--fov-blend must be ≥ 0 s (0 = the paper's switch in one period), got {}",
            vs3d::numfmt::Num(s.fov_blend)
        );
    }
    let frames = steps.saturating_add(1);
    if !s.geometry && s.vision.keyframes > frames {
        anyhow::bail!(
            "--keyframes {} is more than the {frames} frames of this run (--duration {} / --dt {})",
            s.vision.keyframes,
            s.duration,
            s.dt
        );
    }
    Ok(steps)
}

/// Flags of the closed-loop simulation of the paper's experiment (default θ0 = 178° about r = [0,0,1],
/// p = [0,0,−0.12] m). `--geometry` runs the geometric loop on 3D points: the initial features
/// are s_i(0) = R(r, θ) s*_i + p (eq. 11 literally, `--pivot camera`) or a rotation about the
/// target centroid (`--pivot centroid`).
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Geometric simulation on 3D points (no images).
    #[arg(long)]
    pub geometry: bool,
    /// Target features s* (JSON points file); default: the bundled 37-point table-top target.
    #[arg(long)]
    pub target: Option<PathBuf>,
    /// Initial features s(0) (JSON points file, in the target's order) instead of the
    /// displacement (--axis/--angle/--translation/--pivot are then not used); `--geometry` only.
    /// E.g. the matched points a vision run writes, to simulate from its e(0).
    #[arg(long)]
    pub initial: Option<PathBuf>,
    /// Rotation axis r of the initial displacement, X,Y,Z (normalised).
    #[arg(long, default_value = "0,0,1", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub axis: [f64; 3],
    /// Rotation angle θ of the initial displacement (degrees).
    #[arg(long, default_value = "178", value_parser = parse_finite, allow_hyphen_values = true)]
    pub angle: f64,
    /// Translation p of the initial displacement, X,Y,Z (m).
    #[arg(long, default_value = "0,0,-0.12", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub translation: [f64; 3],
    /// Which point the initial rotation is about: the camera centre (eq. 11 literally) or the
    /// target centroid.
    #[arg(long, value_enum, default_value_t = PivotArg::Camera)]
    pub pivot: PivotArg,
    #[command(flatten)]
    pub law: LawArgs,
    /// Control period: the twist is held for dt seconds.
    #[arg(long, default_value = "0.0333333333333", value_parser = parse_finite, allow_hyphen_values = true)]
    pub dt: f64,
    /// Simulated time (s).
    #[arg(long, default_value = "60", value_parser = parse_finite, allow_hyphen_values = true)]
    pub duration: f64,
    /// Two-phase FoV recovery of Section III-B (phase 1 switches to the law in one control
    /// period, as in the paper).
    #[arg(long, conflicts_with = "ignore_fov")]
    pub fov_guard: bool,
    /// With --fov-guard: blend phase 1 into the law with this time constant (s) instead of
    /// switching in one period (continuous sequencing: the twist is continuous at the switch,
    /// the difference to the law decays as e^(−t/T)). 0 = the paper's switch.
    #[arg(long, value_name = "T", default_value = "0", value_parser = parse_finite, requires = "fov_guard", allow_hyphen_values = true)]
    pub fov_blend: f64,
    /// Ignore image bounds: no feature is ever lost (Section II's idealised setting).
    #[arg(long)]
    pub ignore_fov: bool,
    /// Pixel margin kept by the FoV condition and guard.
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    pub margin: f64,
    /// Camera preset.
    #[arg(long, default_value = "d435i")]
    pub camera: String,
    /// Linear velocity limit (m/s); the twist is scaled uniformly.
    #[arg(long, default_value = "1.0", value_parser = parse_positive)]
    pub max_linear: f64,
    /// Angular velocity limit (deg/s); the twist is scaled uniformly.
    #[arg(long, default_value = "90", value_parser = parse_positive)]
    pub max_angular: f64,
    /// Pixel noise standard deviation (px).
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    pub pixel_noise: f64,
    /// Depth noise standard deviation (m).
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    pub depth_noise: f64,
    /// Seed of the noise generator.
    #[arg(long, default_value = "0")]
    pub seed: u64,
    /// Output directory: trajectory.csv, summary.json and the plots.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip the PNG plots (CSV and JSON only).
    #[arg(long)]
    pub no_plots: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub vision: VisionArgs,
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Set by callers that run the loop in-process (`paper`): no per-run progress bar and no
    /// slow-start warning on stderr.
    #[arg(skip)]
    pub quiet: bool,
}

/// Where `simulate` streams its commands (one message per trajectory.csv row, paced to the wall
/// clock at --dt, stamped with the wall clock), behind the same rules as `live servo`:
/// saturated, a watchdog, zero twist last.
#[derive(Debug, Args)]
pub struct RobotArgs {
    /// Robot output: none | udp:HOST:PORT | ros2:TOPIC (geometry_msgs/msg/TwistStamped; a build
    /// with --features ros2). With anything but none the run is paced to the wall clock, and
    /// each command is stamped with the wall-clock time it is sent at (Unix epoch; `stamp` of
    /// the JSON message, `header.stamp` of the TwistStamped): the first at the start of the
    /// stream, then the row's t later (summary → robot.stamp_origin).
    #[arg(long, default_value = "none", help_heading = "Robot output")]
    pub robot: String,
    /// ROS 2 domain id for ros2:TOPIC (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long, help_heading = "Robot output")]
    pub ros_domain: Option<u32>,
    /// No command within this many ms → a zero twist is sent (the loop fell behind real time).
    #[arg(long, default_value = "500", help_heading = "Robot output")]
    pub watchdog_ms: u64,
    /// Before the first command, wait up to this many seconds for a subscriber (outputs that
    /// can tell: ros2:TOPIC); none by then is an error. 0: do not wait.
    #[arg(long, default_value = "0", value_parser = parse_non_negative, help_heading = "Robot output")]
    pub wait_subscriber: f64,
}

/// Wait until `sink` has a listener, at most `seconds` (0: do not wait).
pub fn wait_for_listener(sink: &dyn vs3d::robot::TwistSink, seconds: f64) -> anyhow::Result<()> {
    if seconds <= 0.0 {
        return Ok(());
    }
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
    loop {
        match sink.listeners() {
            None => anyhow::bail!(
                "--wait-subscriber: {} cannot tell whether anyone listens",
                sink.describe()
            ),
            Some(n) if n > 0 => return Ok(()),
            Some(_) if std::time::Instant::now() >= deadline => anyhow::bail!(
                "no subscriber on {} within {seconds} s (--wait-subscriber): is the receiver running, on the same ROS domain and CYCLONEDDS_URI?",
                sink.describe()
            ),
            Some(_) => std::thread::sleep(std::time::Duration::from_millis(20)),
        }
    }
}

/// The ROS 2 domain: `--ros-domain`, else `$ROS_DOMAIN_ID`, else 0.
pub fn ros_domain(flag: Option<u32>) -> anyhow::Result<u32> {
    if let Some(d) = flag {
        return Ok(d);
    }
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => v.trim().parse().map_err(|_| {
            anyhow::anyhow!(
                "ROS_DOMAIN_ID={v:?} is not a domain id (0–232); unset it or pass --ros-domain"
            )
        }),
        _ => Ok(0),
    }
}

/// Open a robot output ([`vs3d::robot::open_sink_in_domain`]: `ros2:TOPIC` on `ros_domain`).
pub fn open_robot(spec: &str, ros_domain: u32) -> anyhow::Result<Box<dyn vs3d::robot::TwistSink>> {
    Ok(vs3d::robot::open_sink_in_domain(spec, ros_domain)?)
}

/// Streams a simulation's commands to a robot output at the pace of the simulated clock.
///
/// Each command is stamped with the wall clock (seconds since the Unix epoch) at which it is
/// due: [`RobotStream::stamp_origin`] plus its simulated time since the first command, so a
/// ROS 2 node sees current stamps (not `sec: 0`, which it may drop as stale) while stamp
/// differences stay the simulated ones.
pub struct RobotStream {
    out: std::sync::Arc<std::sync::Mutex<vs3d::robot::SafeOutput>>,
    dog: vs3d::robot::Watchdog,
    start: std::time::Instant,
    /// Wall-clock time of the first command (s since the Unix epoch): the stamp of the
    /// command of simulated time `t` is `stamp_origin + (t − t_first)`.
    pub stamp_origin: f64,
    /// Simulated time of the first command.
    t0: Option<f64>,
    pub sent: usize,
    pub describe: String,
}

impl RobotStream {
    /// `None` for `--robot none`.
    pub fn open(
        r: &RobotArgs,
        saturation: vs3d::control::Saturation,
    ) -> anyhow::Result<Option<RobotStream>> {
        if r.robot == "none" {
            return Ok(None);
        }
        if r.robot == "stdout" {
            anyhow::bail!("--robot stdout is for live servo (simulate prints its summary there): use udp:HOST:PORT or ros2:TOPIC");
        }
        if r.watchdog_ms == 0 {
            anyhow::bail!("--watchdog-ms must be > 0");
        }
        // INT, TERM, HUP and QUIT from here on stop the stream with a zero twist.
        vs3d::robot::signals::install()
            .map_err(|e| anyhow::anyhow!("cannot install the signal handlers: {e}"))?;
        let sink = open_robot(&r.robot, ros_domain(r.ros_domain)?)?;
        wait_for_listener(sink.as_ref(), r.wait_subscriber)?;
        let describe = sink.describe();
        let out = std::sync::Arc::new(std::sync::Mutex::new(vs3d::robot::SafeOutput::new(
            sink, saturation, None,
        )));
        let dog = vs3d::robot::Watchdog::start(
            out.clone(),
            std::time::Duration::from_millis(r.watchdog_ms),
        );
        let stamp_origin = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_err(|e| anyhow::anyhow!("the system clock is before 1970: {e}"))?
            .as_secs_f64();
        Ok(Some(RobotStream {
            out,
            dog,
            start: std::time::Instant::now(),
            stamp_origin,
            t0: None,
            sent: 0,
            describe,
        }))
    }

    /// Send the command of simulated time `t` (s) once the wall clock has reached it, stamped
    /// with that wall-clock time. A stop signal during the wait is an
    /// [`vs3d::robot::signals::Interrupted`] error (the watchdog thread has sent the zero twist
    /// by then; [`RobotStream::finish`] makes sure).
    pub fn send(
        &mut self,
        t: f64,
        frame: u64,
        state: vs3d::robot::OutputState,
        twist: &[f64; 6],
    ) -> anyhow::Result<()> {
        let t0 = *self.t0.get_or_insert(t);
        let due = self.start + std::time::Duration::from_secs_f64((t - t0).max(0.0));
        let now = std::time::Instant::now();
        if due > now {
            vs3d::robot::signals::sleep(due - now)?;
        }
        vs3d::robot::signals::check()?;
        self.dog.feed();
        self.out
            .lock()
            .map_err(|_| anyhow::anyhow!("robot output lock poisoned"))?
            .command(
                self.stamp_origin + (t - t0),
                frame,
                state,
                &vs3d::control::Twist::from_array(*twist),
            )?;
        self.sent += 1;
        Ok(())
    }

    /// The final zero twist; the stream's report for summary.json (`commands_sent` counts
    /// every message the output accepted: commands, watchdog zeros and the final zero).
    pub fn finish(self) -> anyhow::Result<serde_json::Value> {
        let (stamp, frame) = {
            let o = self
                .out
                .lock()
                .map_err(|_| anyhow::anyhow!("robot output lock poisoned"))?;
            o.last().map(|m| (m.stamp, m.frame)).unwrap_or((0.0, 0))
        };
        let fired = self.dog.fired();
        drop(self.dog);
        let mut o = self
            .out
            .lock()
            .map_err(|_| anyhow::anyhow!("robot output lock poisoned"))?;
        o.stop(stamp, frame)?;
        Ok(serde_json::json!({
            "output": self.describe,
            "commands_sent": o.delivered(),
            "commands_from_steps": self.sent,
            "watchdog_zeros": o.watchdog_zeros(),
            "watchdog_fired": fired,
            "stamp_origin": self.stamp_origin,
            "interrupted": vs3d::robot::signals::received()
                .map(|i| vs3d::robot::signals::signal_name(i.signal)),
        }))
    }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum PivotArg {
    Camera,
    Centroid,
}

impl SimArgs {
    /// The law of `--interaction`, `--lambda` / `--adaptive-gain`.
    pub fn law(&self) -> anyhow::Result<vs3d::control::Law> {
        self.law.law()
    }
}

impl From<PivotArg> for Pivot {
    fn from(p: PivotArg) -> Pivot {
        match p {
            PivotArg::Camera => Pivot::Camera,
            PivotArg::Centroid => Pivot::Centroid,
        }
    }
}

/// Vision-mode options (ignored with --geometry).
#[derive(Debug, Args)]
pub struct VisionArgs {
    /// Keypoint detector/extractor for matching the target to the initial image (matched
    /// pairs are refined onto the target's windows). The default, sift+orb (SIFT's blobs and
    /// ORB's corners, matched separately and merged before one RANSAC), passes the 178° run,
    /// castel and the textureless Castle-simu (see README, "Detectors").
    #[arg(long, value_enum, default_value_t = Detector::SiftOrb, help_heading = "Vision mode")]
    pub detector: Detector,
    /// Lowe ratio-test threshold of the matcher, in ]0, 1].
    #[arg(long, default_value = "0.85", value_parser = parse_positive, help_heading = "Vision mode")]
    pub ratio: f64,
    /// Keypoints kept per image (strongest), 1 to 100000.
    #[arg(long, default_value = "500", value_parser = parse_max_keypoints, help_heading = "Vision mode")]
    pub max_keypoints: u32,
    /// RANSAC inlier threshold on the matched 3D pairs (mm).
    #[arg(long, default_value_t = RIGID_INLIER_M * 1e3, value_parser = parse_positive, help_heading = "Vision mode")]
    pub ransac_mm: f64,
    /// Per-frame rigid-consistency threshold for tracks (mm); 0 disables the check.
    #[arg(long, default_value = "5", value_parser = parse_non_negative, help_heading = "Vision mode")]
    pub consistency_mm: f64,
    /// KLT forward–backward gate (px); 0 disables it.
    #[arg(long, default_value = "1.0", value_parser = parse_non_negative, help_heading = "Vision mode")]
    pub fb_gate: f64,
    /// KLT window size (px).
    #[arg(long, default_value = "15", help_heading = "Vision mode")]
    pub klt_window: i32,
    /// KLT pyramid levels.
    #[arg(long, default_value = "3", help_heading = "Vision mode")]
    pub klt_levels: i32,
    /// Border (px): a tracked feature closer to the image edge counts as lost.
    #[arg(long, default_value = "8", value_parser = parse_non_negative, help_heading = "Vision mode")]
    pub border: f64,
    /// D435i-like depth noise (σ ∝ z², 1 mm quantisation), seeded by --seed.
    #[arg(long, help_heading = "Vision mode")]
    pub d435i_noise: bool,
    /// Number of key frames written to OUT/frames/ (camera view with the features drawn).
    #[arg(long, default_value = "6", help_heading = "Vision mode")]
    pub keyframes: usize,
    /// Also write OUT/camera.avi (MJPG) with every frame.
    #[arg(long, help_heading = "Vision mode")]
    pub video: bool,
    /// Fault injection: an untextured occluder without depth, a vertical band of WIDTH (fraction
    /// of the image width) sweeping left to right across the view from T0 to T1 s: `T0,T1,WIDTH`.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, help_heading = "Faults (the loop sees them; record writes them)")]
    pub fault_occluder: Option<[f64; 3]>,
    /// Fault injection: the left FRACTION of the image (full height) covered, flat grey and no
    /// depth, from T0 to T1 s (a hand over the lens; 1 covers everything): `T0,T1,FRACTION`.
    #[arg(long, value_parser = parse_vec3, help_heading = "Faults (the loop sees them; record writes them)")]
    pub fault_cover: Option<[f64; 3]>,
    /// Fault injection: from T0 s on, every grey level times GAIN: `T0,GAIN`.
    #[arg(long, value_parser = parse_pair, help_heading = "Faults (the loop sees them; record writes them)")]
    pub fault_brightness: Option<[f64; 2]>,
    /// Fault injection: a horizontal motion blur of PX pixels from T0 to T1 s: `T0,T1,PX`.
    #[arg(long, value_parser = parse_vec3, help_heading = "Faults (the loop sees them; record writes them)")]
    pub fault_blur: Option<[f64; 3]>,
    /// Fault injection: frame steps whose depth gets a 120×90 px hole (zeros) at the image
    /// centre, e.g. `10,11,12`.
    #[arg(
        long,
        value_delimiter = ',',
        help_heading = "Faults (the loop sees them; record writes them)"
    )]
    pub fault_holes: Vec<u64>,
    /// Fault injection: frame steps the camera does not deliver (dropped frames), e.g.
    /// `20,21,40`: the loop gets no image there and the last command stays in force; `record`
    /// leaves them out of the files.
    #[arg(
        long,
        value_delimiter = ',',
        help_heading = "Faults (the loop sees them; record writes them)"
    )]
    pub fault_drop: Vec<u64>,
    /// Scene file (JSON: textured quads and the target view; see README). Default: the built-in
    /// table-top scene.
    #[arg(long, help_heading = "Vision mode")]
    pub scene: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub reacquire: ReacquireArgs,
    /// Re-align each KLT track against its reference window every N frames (round robin by
    /// id); 1 = every frame.
    #[arg(long, default_value = "1", value_parser = clap::value_parser!(u64).range(1..), help_heading = "Vision mode")]
    pub anchor_every: u64,
    /// With fewer than 3 usable features the camera holds still (zero twist) while the front
    /// end re-acquires; after this many seconds of holding the run stops with the reason.
    #[arg(long, default_value_t = vs3d::sim::DEFAULT_REACQUIRE_TIMEOUT_S, value_parser = parse_non_negative, help_heading = "Re-acquisition")]
    pub reacquire_timeout: f64,
}

/// Re-acquisition settings (shared by simulate, record and replay).
#[derive(Debug, Clone, Args)]
pub struct ReacquireArgs {
    /// Never match again after the first frame (the paper's match once, then track).
    #[arg(long, help_heading = "Re-acquisition")]
    pub no_reacquire: bool,
    /// Match the current image to the target again when fewer than this fraction of the
    /// initially matched features are tracked (in [0, 1]) …
    #[arg(long, default_value = "0.5", value_parser = parse_non_negative, help_heading = "Re-acquisition")]
    pub reacquire_fraction: f64,
    /// … or fewer than this many.
    #[arg(long, default_value = "40", help_heading = "Re-acquisition")]
    pub reacquire_below: usize,
    /// Also match again every N frames (0: only when the set thins out or while holding).
    #[arg(long, default_value = "0", help_heading = "Re-acquisition")]
    pub reacquire_every: u64,
}

#[cfg(feature = "vision")]
impl ReacquireArgs {
    pub fn config(&self) -> anyhow::Result<Option<vs3d::frontend::tracks::ReacquireConfig>> {
        if !(0.0..=1.0).contains(&self.reacquire_fraction) {
            anyhow::bail!(
                "--reacquire-fraction must be in [0, 1], got {}",
                vs3d::numfmt::Num(self.reacquire_fraction)
            );
        }
        Ok(
            (!self.no_reacquire).then_some(vs3d::frontend::tracks::ReacquireConfig {
                below_fraction: self.reacquire_fraction,
                below_count: self.reacquire_below,
                every: self.reacquire_every,
                // Simulation and replay match inline: deterministic, so `regress` stays exact.
                background: false,
            }),
        )
    }
}

/// Keypoint detector/extractor of the matcher.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Detector {
    Orb,
    Fast,
    Sift,
    Akaze,
    /// SIFT and ORB keypoints, matched separately and merged before one RANSAC.
    #[value(name = "sift+orb")]
    SiftOrb,
}

#[cfg(feature = "vision")]
impl Detector {
    /// The matcher configuration of this detector (before the ratio/keypoint-count flags).
    pub fn matcher(self) -> MatcherConfig {
        match self {
            Detector::Orb => MatcherConfig::orb(),
            Detector::Fast => MatcherConfig::fast_orb(),
            Detector::Sift => MatcherConfig::sift(),
            Detector::Akaze => MatcherConfig::akaze(),
            Detector::SiftOrb => MatcherConfig::sift_orb(),
        }
    }
}

#[cfg(feature = "vision")]
impl VisionArgs {
    /// The faults these flags ask for, checked.
    pub fn faults(&self) -> anyhow::Result<vs3d::sim::faults::Faults> {
        use vs3d::sim::faults::{Faults, Span};
        let blur = match self.fault_blur {
            Some([t0, t1, px]) => {
                if !(px.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&px)) {
                    anyhow::bail!("--fault-blur: PX must be a whole number of pixels, got {px}");
                }
                Some((Span { t0, t1 }, px as u32))
            }
            None => None,
        };
        let f = Faults {
            occluder: self.fault_occluder.map(|[t0, t1, w]| (Span { t0, t1 }, w)),
            cover: self.fault_cover.map(|[t0, t1, f]| (Span { t0, t1 }, f)),
            brightness: self.fault_brightness.map(|[t0, g]| (t0, g)),
            blur,
            depth_holes: self.fault_holes.clone(),
            dropped: self.fault_drop.clone(),
        };
        f.validate()
            .map_err(|e| anyhow::anyhow!("--fault-*: {e}"))?;
        Ok(f)
    }
}
