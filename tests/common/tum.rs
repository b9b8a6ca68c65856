//! A converter to the TUM RGB-D format for the tests: writes a TUM-format copy of any sequence
//! vs3d reads (here ViSP's castel and Castle-simu), frame by frame as vs3d loads them.
//!
//! * Colour: the grey image vs3d reads, as an 8-bit grey PNG (lossless: the same pixels).
//! * Depth: the depth vs3d reads *registered into the colour frame* (TUM depth is registered;
//!   the ViSP sequences have a separate depth sensor and are registered on reading), as a
//!   16-bit PNG of `round(z · depth_factor)`. Whether that is exact depends on the sequence:
//!   see [`Copied::inexact`].
//! * Stamps: `BASE_STAMP + t` printed with 6 decimals as TUM does; depth stamps
//!   [`DEPTH_LAG_S`] later (associated back within 0.02 s); ground truth at the colour stamps
//!   (same text, so interpolation returns the recorded pose).
//! * Ground truth: each frame's `world_from_cam` as `tx ty tz qx qy qz qw`, every digit
//!   (`{}` of f64 round-trips).
//! * `camera.yaml`: the colour intrinsics, every digit; `depth_factor` when not 5000.
//! * `leading`: that many colour-only lines before the first frame (1 s apart, so no depth
//!   is within 0.02 s): TUM frames are numbered by their line in rgb.txt from 0, so a
//!   sequence numbered from 1 (Castle-simu) keeps its numbers with `leading = 1`.

use std::fmt::Write as _;
use std::path::Path;
use vs3d::dataset::tum::{CAMERA_YAML, TUM_DEPTH_FACTOR};
use vs3d::dataset::Sequence;
use vs3d::imageio::{write_grey_png, write_u16_png};

/// Stamps of the copies start here (a TUM-like Unix time: freiburg1_xyz's first second).
pub const BASE_STAMP: f64 = 1305031102.0;
/// Depth stamps follow the colour stamps by this much (TUM's Kinect: up to ~20 ms).
pub const DEPTH_LAG_S: f64 = 0.005;

pub struct Copied {
    pub frames: usize,
    /// Depth pixels whose value as the copy stores it (`n / depth_factor`, as f32) is not the
    /// original's bit for bit.
    pub inexact: usize,
    /// Largest |copy − original| depth, metres.
    pub max_depth_err_m: f64,
}

/// A depth factor `f` with `1 / f == scale` exactly in f64 (so that `n · (1/f)` is `n · scale`),
/// searched among the f64 next to `1 / scale`.
pub fn exact_factor(scale: f64) -> f64 {
    let f0 = 1.0 / scale;
    for k in 0..64i64 {
        for s in [k, -k] {
            let f = f64::from_bits((f0.to_bits() as i64 + s) as u64);
            if 1.0 / f == scale {
                return f;
            }
        }
    }
    panic!("no f64 factor inverts {scale} exactly")
}

pub fn write_tum_copy(src: &Path, out: &Path, depth_factor: f64, leading: usize) -> Copied {
    let seq = Sequence::open(src, None).unwrap_or_else(|e| panic!("{}: {e}", src.display()));
    for d in ["rgb", "depth"] {
        std::fs::create_dir_all(out.join(d)).unwrap();
    }
    let stamp = |t: f64| format!("{:.6}", BASE_STAMP + t);
    let (mut rgb, mut depth, mut gt) = (
        String::from("# color images\n# file: 'vs3d TUM copy'\n# timestamp filename\n"),
        String::from("# depth maps\n# file: 'vs3d TUM copy'\n# timestamp filename\n"),
        String::from("# ground truth trajectory\n# file: 'vs3d TUM copy'\n# timestamp tx ty tz qx qy qz qw\n"),
    );
    let k = seq.colour;
    let (w, h) = (k.width, k.height);
    let mut c = Copied {
        frames: 0,
        inexact: 0,
        max_depth_err_m: 0.0,
    };
    let scale = 1.0 / depth_factor;
    for (i, meta) in seq.frames.iter().enumerate() {
        let f = seq.load(meta, "frame").unwrap();
        if i == 0 {
            for l in 0..leading {
                let s = stamp(f.t - (leading - l) as f64);
                let name = format!("rgb/{s}.png");
                write_grey_png(&out.join(&name), &f.grey, w, h).unwrap();
                writeln!(rgb, "{s} {name}").unwrap();
            }
        }
        let s = stamp(f.t);
        let name = format!("rgb/{s}.png");
        write_grey_png(&out.join(&name), &f.grey, w, h).unwrap();
        writeln!(rgb, "{s} {name}").unwrap();
        let raw: Vec<u16> = f
            .depth
            .data
            .iter()
            .map(|&z| {
                let n = (z as f64 * depth_factor).round();
                assert!(
                    (0.0..=65535.0).contains(&n),
                    "depth {z} m does not fit 16 bits at factor {depth_factor}"
                );
                let back = (n * scale) as f32;
                if back != z {
                    c.inexact += 1;
                    c.max_depth_err_m = c.max_depth_err_m.max((back as f64 - z as f64).abs());
                }
                n as u16
            })
            .collect();
        let ds = stamp(f.t + DEPTH_LAG_S);
        let dname = format!("depth/{ds}.png");
        write_u16_png(&out.join(&dname), &raw, w, h).unwrap();
        writeln!(depth, "{ds} {dname}").unwrap();
        if let Some(p) = f.world_from_cam {
            let q = nalgebra::UnitQuaternion::from_rotation_matrix(
                &nalgebra::Rotation3::from_matrix_unchecked(*p.rot()),
            );
            let t = p.trans();
            writeln!(
                gt,
                "{s} {} {} {} {} {} {} {}",
                t.x, t.y, t.z, q.i, q.j, q.k, q.w
            )
            .unwrap();
        }
        c.frames += 1;
    }
    std::fs::write(out.join("rgb.txt"), rgb).unwrap();
    std::fs::write(out.join("depth.txt"), depth).unwrap();
    if seq.frames.iter().any(|f| f.world_from_cam.is_some()) {
        std::fs::write(out.join("groundtruth.txt"), gt).unwrap();
    }
    let mut yaml = format!(
        "# vs3d TUM copy of {}\nfx: {}\nfy: {}\ncx: {}\ncy: {}\nwidth: {w}\nheight: {h}\n",
        src.display(),
        k.fx,
        k.fy,
        k.cx,
        k.cy
    );
    if depth_factor != TUM_DEPTH_FACTOR {
        writeln!(yaml, "depth_factor: {depth_factor}").unwrap();
    }
    std::fs::write(out.join(CAMERA_YAML), yaml).unwrap();
    c
}
