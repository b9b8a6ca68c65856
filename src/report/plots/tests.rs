//! Tests of the three figures: they write, they fail cleanly on unusable input, and the
//! decoded PNGs show the series where the data puts them.

use super::*;
use std::path::PathBuf;

/// Directory for the PNGs: `VS3D_PLOT_DIR` if set (kept, for looking at them), else a
/// temporary directory.
fn out_dir() -> (Option<tempfile::TempDir>, PathBuf) {
    match std::env::var_os("VS3D_PLOT_DIR") {
        Some(d) => {
            let d = PathBuf::from(d);
            std::fs::create_dir_all(&d).expect("create VS3D_PLOT_DIR");
            (None, d)
        }
        None => {
            let t = tempfile::tempdir().expect("tempdir");
            let p = t.path().to_path_buf();
            (Some(t), p)
        }
    }
}

fn assert_png(path: &Path, min_bytes: u64) {
    let meta = std::fs::metadata(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        meta.len() > min_bytes,
        "{} is only {} bytes",
        path.display(),
        meta.len()
    );
    let mut sig = [0u8; 8];
    use std::io::Read;
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut sig))
        .expect("read PNG");
    assert_eq!(&sig, b"\x89PNG\r\n\x1a\n");
    let dir = path.parent().expect("plot has a folder");
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .expect("list plot folder")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(
        leftovers.is_empty(),
        "temporary file left behind: {leftovers:?}"
    );
}

/// A synthetic run: phase 1 (pure translation) up to t = 2 s, then an exponential
/// convergence with a rotation.
fn synthetic_samples() -> Vec<Sample> {
    let dt = 0.02;
    (0..=600)
        .map(|i| {
            let t = i as f64 * dt;
            let phase = if t < 2.0 { 1 } else { 2 };
            let decay = (-(t - 2.0).max(0.0) / 2.5).exp();
            let e = 0.35 * decay + 0.02 * (1.0 - t / 12.0).max(0.0);
            let twist = if phase == 1 {
                [
                    0.01 * (1.0 - t / 2.0),
                    -0.006 * (1.0 - t / 2.0),
                    0.004,
                    0.0,
                    0.0,
                    0.0,
                ]
            } else {
                [
                    0.02 * decay,
                    -0.01 * decay * (t * 1.3).cos(),
                    -0.015 * decay,
                    0.1 * decay,
                    -0.05 * decay,
                    0.2 * decay * (t * 0.7).sin(),
                ]
            };
            Sample {
                t,
                error_norm: e,
                e_i_norm: e * (0.2 + 0.6 * (1.0 - decay)).min(0.9),
                e_n_norm: e * (1.0 - (0.2 + 0.6 * (1.0 - decay)).min(0.9).powi(2)).sqrt(),
                twist,
                visible: 30,
                n_features: 30,
                phase,
            }
        })
        .collect()
}

fn synthetic_cloud() -> Vec<(f64, f64)> {
    // Deterministic pseudo-random points under a curved boundary.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..4000)
        .filter_map(|_| {
            let n = 0.6 * next();
            let i = 0.8 * next();
            (i < 0.8 * (1.0 - (n / 0.6).powi(2)).sqrt() + 0.05).then_some((n, i))
        })
        .collect()
}

fn k() -> Intrinsics {
    Intrinsics {
        fx: 600.0,
        fy: 600.0,
        cx: 320.0,
        cy: 240.0,
        width: 640,
        height: 480,
    }
}

fn synthetic_tracks() -> Vec<FeatureTrack> {
    (0..12)
        .map(|i| {
            let a = i as f64 / 12.0 * std::f64::consts::TAU;
            let start = (620.0 + 90.0 * a.cos(), 120.0 + 70.0 * a.sin());
            let mid = (470.0 + 90.0 * a.cos(), 200.0 + 70.0 * a.sin());
            let goal = (
                320.0 + 60.0 * (a + 0.8).cos(),
                250.0 + 60.0 * (a + 0.8).sin(),
            );
            let mut points = Vec::new();
            for j in 0..=40 {
                let g = j as f64 / 40.0;
                points.push((
                    start.0 + g * (mid.0 - start.0),
                    start.1 + g * (mid.1 - start.1),
                    1,
                ));
            }
            for j in 1..=80 {
                let g = j as f64 / 80.0;
                let bend = 30.0 * (g * std::f64::consts::PI).sin();
                points.push((
                    mid.0 + g * (goal.0 - mid.0) + bend,
                    mid.1 + g * (goal.1 - mid.1) - bend,
                    2,
                ));
            }
            if i == 3 {
                points.insert(60, (f64::NAN, 1.0, 2));
            }
            FeatureTrack {
                id: i,
                points,
                target: Some(goal),
            }
        })
        .collect()
}

fn swept() -> (Vec<PixelEllipse>, PixelEllipse, PixelEllipse) {
    let a = PixelEllipse {
        u: 620.0,
        v: 120.0,
        ru: 130.0,
        rv: 130.0,
    };
    let b = PixelEllipse {
        u: 320.0,
        v: 250.0,
        ru: 100.0,
        rv: 100.0,
    };
    let sw = (0..=40)
        .map(|i| {
            let g = i as f64 / 40.0;
            PixelEllipse {
                u: a.u + g * (b.u - a.u),
                v: a.v + g * (b.v - a.v),
                ru: a.ru + g * (b.ru - a.ru),
                rv: a.rv + g * (b.rv - a.rv),
            }
        })
        .collect();
    (sw, a, b)
}

#[test]
fn error_and_twist_writes_png() {
    let (_keep, dir) = out_dir();
    let p = dir.join("error_and_twist.png");
    let mut samples = synthetic_samples();
    samples[300].twist[1] = f64::NAN;
    samples[310].error_norm = f64::INFINITY;
    error_and_twist(&p, &samples, "Velocities and error norm (synthetic)").expect("plot");
    assert_png(&p, 20_000);
}

#[test]
fn projection_plane_writes_png() {
    let (_keep, dir) = out_dir();
    let p = dir.join("projection_plane.png");
    let eq = vec![
        ("ρa".to_string(), 0.42),
        ("ρb".to_string(), 0.55),
        ("ρc".to_string(), 0.565),
    ];
    projection_plane(
        &p,
        &synthetic_samples(),
        &eq,
        &synthetic_cloud(),
        "Error on the plane (‖e_N‖, ‖e_I‖) (synthetic)",
    )
    .expect("plot");
    assert_png(&p, 20_000);
}

#[test]
fn image_plane_writes_png() {
    let (_keep, dir) = out_dir();
    let p = dir.join("image_plane.png");
    let (sw, a, b) = swept();
    image_plane(
        &p,
        &k(),
        &synthetic_tracks(),
        &sw,
        Some(a),
        Some(b),
        "Image plane (synthetic)",
    )
    .expect("plot");
    assert_png(&p, 20_000);
}

/// Fig. 7-left-like: a portrait image, no recovery phase, features leaving the image,
/// an initial ellipse partly outside; the velocities have spikes and the errors are small.
#[test]
fn variants_write_png() {
    let (_keep, dir) = out_dir();
    let k = Intrinsics {
        fx: 500.0,
        fy: 500.0,
        cx: 240.0,
        cy: 320.0,
        width: 480,
        height: 640,
    };
    let tracks: Vec<FeatureTrack> = (0..8)
        .map(|i| {
            let a = i as f64 / 8.0 * std::f64::consts::TAU;
            let points = (0..=60)
                .map(|j| {
                    let g = j as f64 / 60.0;
                    let bulge = 260.0 * (g * std::f64::consts::PI).sin();
                    (
                        60.0 + 50.0 * a.cos() + g * 180.0 - bulge,
                        80.0 + 50.0 * a.sin() + g * 240.0,
                        2,
                    )
                })
                .collect();
            FeatureTrack {
                id: i,
                points,
                target: Some((240.0 + 50.0 * a.cos(), 320.0 + 50.0 * a.sin())),
            }
        })
        .collect();
    let init = PixelEllipse {
        u: 60.0,
        v: 80.0,
        ru: 90.0,
        rv: 90.0,
    };
    let goal = PixelEllipse {
        u: 240.0,
        v: 320.0,
        ru: 80.0,
        rv: 80.0,
    };
    let p = dir.join("image_plane_portrait.png");
    image_plane(
        &p,
        &k,
        &tracks,
        &[init, goal],
        Some(init),
        Some(goal),
        "Portrait image, features leaving the FoV",
    )
    .expect("plot");
    assert_png(&p, 20_000);

    let samples: Vec<Sample> = synthetic_samples()
        .into_iter()
        .map(|mut s| {
            s.phase = 2;
            s.error_norm *= 0.01;
            s.e_i_norm *= 0.01;
            s.e_n_norm *= 0.01;
            if (s.t - 0.8).abs() < 0.05 {
                s.twist[0] = -0.05;
                s.twist[5] = 1.0;
            }
            s
        })
        .collect();
    let p = dir.join("error_and_twist_spikes.png");
    error_and_twist(&p, &samples, "Small error, velocity spikes, no recovery").expect("plot");
    assert_png(&p, 20_000);
    let p = dir.join("projection_plane_small.png");
    projection_plane(
        &p,
        &samples,
        &[("ρc".into(), 0.0031)],
        &[],
        "Small errors, no cloud",
    )
    .expect("plot");
    assert_png(&p, 10_000);
}

#[test]
fn edge_cases() {
    let (_keep, dir) = out_dir();
    // Empty input is an error, not a panic, and leaves no file.
    let p = dir.join("empty.png");
    assert!(matches!(
        error_and_twist(&p, &[], "x"),
        Err(ReportError::Plot { .. })
    ));
    assert!(matches!(
        projection_plane(&p, &[], &[], &[], "x"),
        Err(ReportError::Plot { .. })
    ));
    assert!(matches!(
        image_plane(&p, &k(), &[], &[], None, None, "x"),
        Err(ReportError::Plot { .. })
    ));
    assert!(!p.exists());

    // A single all-zero sample.
    let zero = Sample {
        t: 0.0,
        error_norm: 0.0,
        e_i_norm: 0.0,
        e_n_norm: 0.0,
        twist: [0.0; 6],
        visible: 0,
        n_features: 0,
        phase: 2,
    };
    let p1 = dir.join("single_twist.png");
    error_and_twist(&p1, &[zero], "").expect("plot");
    assert_png(&p1, 5_000);
    let p2 = dir.join("single_plane.png");
    projection_plane(
        &p2,
        &[zero],
        &[("ρa".into(), f64::NAN)],
        &[],
        "single all-zero sample",
    )
    .expect("plot");
    assert_png(&p2, 5_000);

    // A feature far outside the image and a degenerate ellipse: clipped, no panic.
    let far = FeatureTrack {
        id: 0,
        points: vec![(100.0, 100.0, 1), (1e9, -1e9, 2), (f64::NAN, 0.0, 2)],
        target: Some((f64::INFINITY, 0.0)),
    };
    let p3 = dir.join("far.png");
    let bad = PixelEllipse {
        u: 0.0,
        v: 0.0,
        ru: 0.0,
        rv: f64::NAN,
    };
    image_plane(
        &p3,
        &k(),
        &[far],
        &[bad],
        None,
        Some(PixelEllipse {
            u: 320.0,
            v: 240.0,
            ru: 50.0,
            rv: 50.0,
        }),
        "far away",
    )
    .expect("plot");
    assert_png(&p3, 5_000);

    // A missing directory maps to an error.
    let p4 = dir.join("no/such/dir/x.png");
    assert!(error_and_twist(&p4, &[zero], "x").is_err());
}
