//! Helpers shared by the integration tests that exercise the vision bridge: camera, random
//! geometry, pose arithmetic and the rendered table-top views. Each test binary uses a part.
#![allow(dead_code)]

use nalgebra::{Rotation3, Unit, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use vs3d::camera::Intrinsics;
use vs3d::geometry::Rigid;
use vs3d::vision::{Pose, RenderedFrame, SceneRenderer};

pub mod tum;

/// ViSP's RGB-D tracking sequences (Debian's visp-images-data).
pub const VISP_MBT: &str = "/usr/share/visp-images-data/ViSP-images/mbt-depth";

/// A ViSP `mbt-depth` sequence (`castel`, `Castle-simu`), asserted present.
pub fn visp(name: &str) -> std::path::PathBuf {
    let p = std::path::Path::new(VISP_MBT).join(name);
    assert!(p.is_dir(), "ViSP sequence {} is missing: install the Debian package visp-images-data (scripts/setup does)", p.display());
    p
}

/// D435i colour intrinsics (paper, Table I).
pub fn d435i() -> Intrinsics {
    Intrinsics::new(611.7402, 611.7601, 314.7, 246.49, 640, 480).expect("valid intrinsics")
}

pub fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

pub fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(
        &Unit::new_normalize(random_unit(rng)),
        rng.gen_range(-max_angle..max_angle),
    )
}

/// Points in front of the camera, `z ∈ [0.3, 1.5]` m.
pub fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| {
            Vector3::new(
                rng.gen_range(-0.4..0.4),
                rng.gen_range(-0.3..0.3),
                rng.gen_range(0.3..1.5),
            )
        })
        .collect()
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

pub fn inf_norm(a: &[f64]) -> f64 {
    a.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

pub fn pose_diff(a: &Pose, b: &Pose) -> f64 {
    max_abs_diff(&a.m, &b.m)
}

pub fn cam_from_world(world_from_cam: &Pose) -> Pose {
    world_from_cam.inverse()
}

/// Offset a `world_from_cam` pose by a motion expressed in the camera frame.
pub fn moved(
    world_from_cam: &Pose,
    rot_axis_cam: Vector3<f64>,
    angle: f64,
    trans_cam: Vector3<f64>,
) -> Pose {
    let delta = Rigid::new(
        *Rotation3::from_axis_angle(&Unit::new_normalize(rot_axis_cam), angle).matrix(),
        trans_cam,
    );
    Pose::from_rigid(&world_from_cam.to_rigid().compose(&delta))
}

/// The pose `from` moved by a motion in the camera frame ([`moved`]) and `scene` rendered there.
pub fn render_moved(
    scene: &SceneRenderer,
    k: &Intrinsics,
    from: &Pose,
    rot_axis_cam: Vector3<f64>,
    angle: f64,
    trans_cam: Vector3<f64>,
) -> (Pose, RenderedFrame) {
    let pose = moved(from, rot_axis_cam, angle, trans_cam);
    let frame = scene.render(k, &cam_from_world(&pose)).expect("render");
    (pose, frame)
}

pub struct Views {
    pub scene: SceneRenderer,
    pub k: Intrinsics,
    pub ref_pose: Pose, // world_from_cam
    pub reference: RenderedFrame,
}

pub fn table_top_reference() -> Views {
    let scene = SceneRenderer::table_top().expect("table-top scene (needs visp-images-data)");
    let k = d435i();
    let ref_pose = SceneRenderer::table_top_view().expect("view");
    let reference = scene
        .render(&k, &cam_from_world(&ref_pose))
        .expect("render reference");
    Views {
        scene,
        k,
        ref_pose,
        reference,
    }
}

/// Where a pixel of view A (with its depth) appears in view B: `None` if no depth or behind.
pub fn transfer(
    k: &Intrinsics,
    depth_a: &RenderedFrame,
    a: &Pose,
    b: &Pose,
    u: f64,
    v: f64,
) -> Option<(f64, f64)> {
    let z = depth_a.depth_at(u.round() as u32, v.round() as u32)? as f64;
    let p_a = k.back_project(u, v, z).ok()?;
    let b_from_a = b.to_rigid().inverse().compose(&a.to_rigid());
    k.project(&b_from_a.apply(&p_a))
}

/// Copy a directory tree (a dataset) into `to`.
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

/// A loopback robot (`--robot udp:…`): the socket that receives its datagrams and the spec.
pub fn udp_robot() -> (std::net::UdpSocket, String) {
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let spec = format!("udp:127.0.0.1:{}", rx.local_addr().unwrap().port());
    (rx, spec)
}

/// The robot output's next datagram on a loopback socket, parsed (it must come from loopback
/// and be JSON); `None` when none came within `timeout`.
pub fn receive_one(
    rx: &std::net::UdpSocket,
    timeout: std::time::Duration,
) -> Option<serde_json::Value> {
    rx.set_read_timeout(Some(timeout)).unwrap();
    let mut buf = [0u8; 4096];
    let (n, from) = rx.recv_from(&mut buf).ok()?;
    assert!(from.ip().is_loopback());
    Some(serde_json::from_slice(&buf[..n]).expect("a JSON datagram"))
}

/// The robot output's datagrams on a loopback socket (tests of `vs3d live`).
/// Every datagram until the final `stopped` one (at most `max`, 5 s timeout each).
pub fn receive_all(rx: &std::net::UdpSocket, max: usize) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    while out.len() < max {
        let Some(v) = receive_one(rx, std::time::Duration::from_secs(5)) else {
            break;
        };
        let stop = v["state"] == "stopped";
        out.push(v);
        if stop {
            break;
        }
    }
    out
}

/// Run `cmd` on a thread, given a loopback robot's `--robot` spec, while this thread receives
/// the robot output ([`receive_all`], at most `max`): the command's output and the datagrams.
pub fn run_with_udp_robot(
    max: usize,
    cmd: impl FnOnce(&str) -> std::process::Output + Send + 'static,
) -> (std::process::Output, Vec<serde_json::Value>) {
    let (rx, spec) = udp_robot();
    let child = std::thread::spawn(move || cmd(&spec));
    let msgs = receive_all(&rx, max);
    (child.join().unwrap(), msgs)
}

/// The `twist` array of a robot-output message (UDP/stdout JSON, or the ROS 2 echo's line).
pub fn twist(m: &serde_json::Value) -> Vec<f64> {
    m["twist"]
        .as_array()
        .unwrap_or_else(|| panic!("no twist in {m}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The named numeric columns of a CSV file with a header (trajectory.csv, replay.csv,
/// live.csv), one `Vec` per row in the order of `names`.
pub fn csv_columns(path: &std::path::Path, names: &[&str]) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header line").split(',').collect();
    let cols: Vec<usize> = names
        .iter()
        .map(|n| {
            header
                .iter()
                .position(|h| h == n)
                .unwrap_or_else(|| panic!("{} has no column {n}: {header:?}", path.display()))
        })
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            cols.iter().map(|c| f[*c].parse().unwrap()).collect()
        })
        .collect()
}

/// The twist columns of trajectory.csv / replay.csv / live.csv.
pub const TWIST_COLUMNS: [&str; 6] = ["vx", "vy", "vz", "wx", "wy", "wz"];

/// Where `vs3d regress --keep ROOT` keeps the replay of `seq` (as `keep_dir` in
/// src/cli/regress.rs: ROOT joined with the sequence's path, its root left out).
pub fn keep_path(root: &std::path::Path, seq: &std::path::Path) -> std::path::PathBuf {
    let mut d = root.to_path_buf();
    for c in seq.components() {
        match c {
            std::path::Component::Normal(n) => d.push(n),
            std::path::Component::ParentDir => d.push("_parent"),
            _ => {}
        }
    }
    d
}

/// The rows of a CSV file the binary wrote (`replay.csv`, `live.csv`, `trajectory.csv`): the
/// header, then the fields of each row (no quoting: vs3d writes none).
pub fn csv_table(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

/// The paper's main job as the ground-truth diagnoses run it (tests/drop_diagnosis.rs,
/// tests/detector_diagnosis.rs): 178° about z, p = (0, 0, −0.12) m, 60 s at λ = 0.2 in the
/// rendered table-top, `simulate`'s front-end settings (ratio 0.85, 500 keypoints, KLT 15 px /
/// 3 levels, 1 px forward–backward gate, 5 mm RANSAC and consistency, 8 px border) with
/// `matcher`, re-acquisition on (`--reacquire-timeout 5`), no depth noise, no tracks recorded.
pub fn main_job_config(
    mut matcher: vs3d::vision::MatcherConfig,
) -> vs3d::sim::vision::VisionConfig {
    use vs3d::frontend::ransac::RIGID_INLIER_M;
    matcher.ratio = 0.85;
    matcher.max_features = 500;
    vs3d::sim::vision::VisionConfig {
        base: vs3d::sim::SimConfig {
            camera: Intrinsics::d435i(),
            law: vs3d::control::Law::paper(0.2),
            dt: 0.0333333333333,
            duration: 60.0,
            ignore_fov: false,
            fov_guard: false,
            fov_blend_s: 0.0,
            margin_px: 0.0,
            saturation: vs3d::control::Saturation::new(1.0, 90f64.to_radians()).unwrap(),
            noise: None,
            stop_when_converged: false,
            record_tracks: false,
        },
        matcher,
        tracking: vs3d::frontend::tracker::TrackingConfig {
            klt: vs3d::vision::KltParams {
                window_size: 15,
                pyramid_levels: 3,
                ..vs3d::vision::KltParams::default()
            },
            fb_gate_px: Some(1.0),
            ransac_threshold: RIGID_INLIER_M,
            consistency: Some(0.005),
            border_px: 8.0,
            reacquire: Some(Default::default()),
            anchor_every: 1,
        },
        depth_noise_seed: None,
        faults: Default::default(),
        axis: Vector3::z(),
        angle: 178f64.to_radians(),
        translation: Vector3::new(0.0, 0.0, -0.12),
        pivot: vs3d::sim::Pivot::Camera,
        reacquire_timeout: 5.0,
    }
}
