//! Tests of the three figures: they write, they fail cleanly on unusable input, and the
//! decoded PNGs show the series where the data puts them.

use super::*;
use crate::camera::Intrinsics;
use crate::trace::{FeatureTrack, Sample};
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
    decode(path).assert_not_blank(&path.display().to_string());
    // Temporaries of this plot (`.<name>.<random>`; other tests may be writing theirs into a
    // shared `VS3D_PLOT_DIR` at the same time).
    let dir = path.parent().expect("plot has a folder");
    let name = path.file_name().expect("plot has a name").to_string_lossy();
    let prefix = format!(".{name}.");
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .expect("list plot folder")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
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
                state: Default::default(),
                features_added: 0,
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
        state: Default::default(),
        features_added: 0,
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

// ------------------------------------------------------------------------------------------
// Content checks on the decoded PNGs
// ------------------------------------------------------------------------------------------

/// A decoded PNG, RGB.
struct Png {
    w: u32,
    h: u32,
    img: image::RgbImage,
}

fn decode(path: &Path) -> Png {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("decode {}: {e}", path.display()))
        .to_rgb8();
    Png {
        w: img.width(),
        h: img.height(),
        img,
    }
}

fn rgb(c: RGBColor) -> [u8; 3] {
    [c.0, c.1, c.2]
}

/// `c` over `bg`, as the bitmap backend blends (8-bit fixed-point alpha).
fn over(c: RGBAColor, bg: RGBColor) -> [u8; 3] {
    let a = (256.0 * c.3).floor() as u32;
    let b = |src: u8, dst: u8| ((u32::from(dst) * (256 - a) + u32::from(src) * a) >> 8) as u8;
    [b(c.0, bg.0), b(c.1, bg.1), b(c.2, bg.2)]
}

/// A matcher for the translucent `c` over white or any grid colour.
fn translucent(c: RGBAColor) -> impl Fn([u8; 3]) -> bool + Copy {
    let bgs = [
        over(c, WHITE),
        over(c, C_GRID),
        over(c, C_GRID_BOLD),
        over(c, RGBColor(242, 242, 242)),
    ];
    move |p| bgs.iter().any(|&b| close(p, b, 2))
}

fn close(a: [u8; 3], b: [u8; 3], tol: u8) -> bool {
    a.iter().zip(b).all(|(x, y)| x.abs_diff(y) <= tol)
}

/// Anti-aliased text and black strokes.
fn dark(p: [u8; 3]) -> bool {
    p.iter().all(|&v| v < 110)
}

impl Png {
    fn px(&self, x: i64, y: i64) -> Option<[u8; 3]> {
        (x >= 0 && y >= 0 && x < i64::from(self.w) && y < i64::from(self.h))
            .then(|| self.img.get_pixel(x as u32, y as u32).0)
    }

    /// Pixels in `[x0, x1) × [y0, y1)` (clamped to the image) satisfying `f`.
    fn count(&self, x0: i64, x1: i64, y0: i64, y1: i64, f: impl Fn([u8; 3]) -> bool) -> usize {
        (y0.max(0)..y1.min(i64::from(self.h)))
            .flat_map(|y| (x0.max(0)..x1.min(i64::from(self.w))).map(move |x| (x, y)))
            .filter(|&(x, y)| self.px(x, y).is_some_and(&f))
            .count()
    }

    /// Whether colour `c` (±`tol`) occurs within `r` px of `(x, y)`.
    fn near(&self, x: f64, y: f64, r: i64, c: [u8; 3], tol: u8) -> bool {
        let (x, y) = (x.round() as i64, y.round() as i64);
        self.count(x - r, x + r + 1, y - r, y + r + 1, |p| close(p, c, tol)) > 0
    }

    /// Not blank: over 1 % of the pixels not white, and some
    /// variety of colours.
    fn assert_not_blank(&self, what: &str) {
        let total = (self.w * self.h) as usize;
        let inked = self.count(0, self.w.into(), 0, self.h.into(), |p| p != [255; 3]);
        assert!(
            inked * 100 > total,
            "{what}: only {inked} of {total} pixels are not white"
        );
        let mut colours: Vec<[u8; 3]> = self.img.pixels().map(|p| p.0).collect();
        colours.sort_unstable();
        colours.dedup();
        assert!(colours.len() > 50, "{what}: only {} colours", colours.len());
    }

    /// Rows where more than `min` pixels satisfy `f`, as blocks `[start, end)`; gaps of a few
    /// rows (grid lines, horizontal series drawn over the colour) do not split a block.
    fn row_blocks(&self, min: usize, f: impl Fn([u8; 3]) -> bool + Copy) -> Vec<(i64, i64)> {
        let mut blocks: Vec<(i64, i64)> = Vec::new();
        for y in 0..i64::from(self.h) {
            if self.count(0, self.w.into(), y, y + 1, f) > min {
                match blocks.last_mut() {
                    Some(b) if b.1 + 6 >= y => b.1 = y + 1,
                    _ => blocks.push((y, y + 1)),
                }
            }
        }
        blocks
    }

    /// Leftmost and rightmost columns in rows `[y0, y1)` satisfying `f`.
    fn col_extent(&self, y0: i64, y1: i64, f: impl Fn([u8; 3]) -> bool) -> (i64, i64) {
        let mut lo = i64::MAX;
        let mut hi = i64::MIN;
        for y in y0..y1 {
            for x in 0..i64::from(self.w) {
                if self.px(x, y).is_some_and(&f) {
                    lo = lo.min(x);
                    hi = hi.max(x);
                }
            }
        }
        assert!(lo <= hi, "no matching pixel in rows {y0}..{y1}");
        (lo, hi)
    }
}

/// A clean exponentially decaying run (no NaN), as [`synthetic_samples`].
#[test]
fn error_and_twist_draws_the_data_where_it_is() {
    let (_keep, dir) = out_dir();
    let p = dir.join("error_and_twist_content.png");
    let samples = synthetic_samples();
    error_and_twist(&p, &samples, "Velocities and error norm (content)").expect("plot");
    let png = decode(&p);
    assert_eq!((png.w, png.h), (1200, 900));
    png.assert_not_blank("error_and_twist");

    // The phase-1 shade spans the whole height of both plotting areas, from t = 0 to the
    // first phase-2 sample: its long rows give each panel's plotting area.
    let is_shade = translucent(PHASE1_SHADE);
    let panels = png.row_blocks(60, is_shade);
    assert_eq!(panels.len(), 2, "shaded row blocks {panels:?}");
    let (top_y0, top_y1) = panels[0];
    let (bot_y0, bot_y1) = panels[1];
    assert!(top_y1 - top_y0 > 200 && bot_y1 - bot_y0 > 200, "{panels:?}");
    assert!(bot_y0 > top_y1);
    let (x_left, x_shade) = png.col_extent(top_y0, top_y1, is_shade);
    let t_end = samples.iter().find(|s| s.phase == 2).expect("phase 2").t;
    let t_max = samples.last().expect("samples").t;
    let px_per_s = (x_shade - x_left) as f64 / t_end;
    let x_of = |t: f64| x_left as f64 + t * px_per_s;
    let x_right = x_of(t_max);
    assert!(
        (1000.0..1200.0).contains(&x_right),
        "time axis ends at x = {x_right}"
    );

    // ‖e‖ (black) on the secondary axis [0, 1.06 max‖e‖] of the top panel.
    let (_, e1) = axes::zero_based(
        axes::extent(samples.iter().map(|s| s.error_norm)).map(|e| e.1),
        0.06,
        1.0,
    );
    let y_of_e = |e: f64| top_y1 as f64 - 1.0 - e / e1 * (top_y1 - top_y0 - 1) as f64;
    let black = rgb(BLACK);
    for s in [25, 75, 150, 250, 400].map(|i| &samples[i]) {
        assert!(
            png.near(x_of(s.t), y_of_e(s.error_norm), 4, black, 0),
            "‖e‖ = {} not drawn at t = {}",
            s.error_norm,
            s.t
        );
    }
    // The error decays: present in the upper-left of the panel, absent from its upper-right
    // (large errors late), and low in the lower-right.
    let inset = 6;
    let (mid_x, mid_y) = (x_of(0.5 * t_max) as i64, (top_y0 + top_y1) / 2);
    let is_black = |p: [u8; 3]| p == black;
    assert!(png.count(x_left + inset, mid_x, top_y0 + inset, mid_y, is_black) > 50);
    assert_eq!(
        png.count(
            mid_x,
            x_right as i64 - inset,
            top_y0 + inset,
            mid_y,
            is_black
        ),
        0,
        "a large error is drawn late"
    );
    let low = y_of_e(0.1) as i64;
    assert!(png.count(mid_x, x_right as i64 - inset, low, top_y1 - inset, is_black) > 50);

    // vx (red), vy (green), vz (blue) in cm/s on the primary axis, as the code pads it.
    let lin: Vec<f64> = samples
        .iter()
        .flat_map(|s| (0..3).map(move |k| s.twist[k] * 100.0))
        .collect();
    let (lo, hi) = axes::extent(lin.iter().copied()).expect("finite");
    let (y0, y1) = axes::pad_range(lo.min(0.0), hi.max(0.0), 0.06, 1.0);
    let y_of_v = |v: f64| top_y1 as f64 - 1.0 - (v - y0) / (y1 - y0) * (top_y1 - top_y0 - 1) as f64;
    for s in [50, 200, 350].map(|i| &samples[i]) {
        for (k, c) in [C_RED, C_GREEN, C_BLUE].into_iter().enumerate() {
            let v = s.twist[k] * 100.0;
            assert!(
                png.near(x_of(s.t), y_of_v(v), 4, rgb(c), 0),
                "v[{k}] = {v} cm/s not drawn at t = {}",
                s.t
            );
        }
    }
    // Angular velocities in the bottom panel, same colours.
    for c in [C_RED, C_GREEN, C_BLUE] {
        assert!(
            png.count(x_left, x_right as i64, bot_y0, bot_y1, |p| p == rgb(c)) > 100,
            "{c:?} missing from the angular panel"
        );
    }
    // No series colour leaks left of the time axis.
    assert_eq!(
        png.count(0, x_left - 2, top_y0, bot_y1, |p| p == rgb(C_RED)
            || p == rgb(C_BLUE)),
        0
    );

    // The legend strip above each plotting area: text plus the glyphs of every entry.
    for (y, with_e) in [(top_y0, true), (bot_y0, false)] {
        let (a, b) = (y - 8 - 36, y - 8);
        let n_dark = png.count(0, 1200, a, b, dark);
        assert!(n_dark > 150, "legend above row {y}: {n_dark} text pixels");
        for c in [C_RED, C_GREEN, C_BLUE] {
            assert!(
                png.count(0, 1200, a, b, |p| p == rgb(c)) > 20,
                "legend {c:?}"
            );
        }
        assert!(
            png.count(0, 1200, a, b, is_shade) > 100,
            "legend shade glyph"
        );
        if with_e {
            assert!(png.count(0, 1200, a, b, is_black) > 20, "legend ‖e‖ glyph");
        }
    }
}

#[test]
fn projection_plane_draws_the_data_where_it_is() {
    let (_keep, dir) = out_dir();
    let p = dir.join("projection_plane_content.png");
    let samples = synthetic_samples();
    let cloud = synthetic_cloud();
    let eq = vec![("ρa".to_string(), 0.42), ("ρb".to_string(), 0.55)];
    projection_plane(&p, &samples, &eq, &cloud, "Projection plane (content)").expect("plot");
    let png = decode(&p);
    assert_eq!((png.w, png.h), (1000, 800));
    png.assert_not_blank("projection_plane");

    // The equilibria are dashed verticals over the whole plotting area: their columns give
    // the ‖e_N‖ scale, their extent the plotting area's height.
    let eqc = rgb(C_EQUILIBRIUM);
    let cols: Vec<i64> = (0..1000)
        .filter(|&x| png.count(x, x + 1, 0, 800, |p| p == eqc) > 200)
        .collect();
    assert!(cols.len() >= 2, "equilibrium columns {cols:?}");
    let split = cols
        .windows(2)
        .position(|w| w[1] - w[0] > 5)
        .expect("two lines");
    let mean = |c: &[i64]| c.iter().sum::<i64>() as f64 / c.len() as f64;
    let (xa, xb) = (mean(&cols[..=split]), mean(&cols[split + 1..]));
    let x_of = |n: f64| xa + (n - 0.42) / (0.55 - 0.42) * (xb - xa);
    // The plotting area's height: a vertical grid line right of the data (grid lines span the
    // whole plotting area; there the cloud and the trajectory cover none of it).
    let is_grid = |p: [u8; 3]| p == rgb(C_GRID_BOLD) || p == rgb(C_GRID);
    let grid_col = (x_of(0.58) as i64..1000)
        .find(|&x| png.count(x, x + 1, 0, 800, is_grid) > 300)
        .expect("a vertical grid line right of the data");
    let rows: Vec<i64> = (0..800)
        .filter(|&y| png.count(grid_col, grid_col + 1, y, y + 1, is_grid) > 0)
        .collect();
    let (top, bottom) = (rows[0], *rows.last().expect("rows"));
    assert!(
        bottom - top > 400,
        "plotting area spans rows {top}..{bottom}"
    );
    assert!(
        (x_of(0.0) - 95.0).abs() < 8.0,
        "‖e_N‖ = 0 at x = {}",
        x_of(0.0)
    );

    let (_, y1) = axes::zero_based(
        axes::extent(
            samples
                .iter()
                .map(|s| s.e_i_norm)
                .chain(cloud.iter().map(|c| c.1)),
        )
        .map(|e| e.1),
        0.08,
        1.0,
    );
    let y_of = |i: f64| bottom as f64 - i / y1 * (bottom - top) as f64;
    // The trajectory (blue) passes through its samples, with the start circle and end marker.
    let blue = rgb(C_BLUE);
    for s in samples.iter().step_by(50) {
        assert!(
            png.near(x_of(s.e_n_norm), y_of(s.e_i_norm), 4, blue, 0),
            "trajectory not drawn at ({}, {})",
            s.e_n_norm,
            s.e_i_norm
        );
    }
    // The cloud (grey dots) where the cloud is, none where there is no point.
    let grey = rgb(C_CLOUD);
    let (cx, cy) = (x_of(0.15).round() as i64, y_of(0.2).round() as i64);
    assert!(png.count(cx - 30, cx + 30, cy - 30, cy + 30, |p| p == grey) > 100);
    let (fx, fy) = (x_of(0.6) as i64, y_of(y1 * 0.97) as i64);
    assert_eq!(png.count(fx - 10, fx + 10, fy, fy + 10, |p| p == grey), 0);

    // Legend above the plotting area: text and the glyphs of cloud, trajectory, equilibria.
    let (a, b) = (top - 8 - 36, top - 8);
    assert!(png.count(0, 1000, a, b, dark) > 150, "legend text");
    for c in [grey, blue, eqc] {
        assert!(
            png.count(0, 1000, a, b, |p| p == c) > 3,
            "legend glyph {c:?}"
        );
    }
}

#[test]
fn image_plane_fills_the_swept_region() {
    let (_keep, dir) = out_dir();
    let p = dir.join("image_plane_content.png");
    let (sw, a, b) = swept();
    let tracks = synthetic_tracks();
    image_plane(
        &p,
        &k(),
        &tracks,
        &sw,
        Some(a),
        Some(b),
        "Image plane (content)",
    )
    .expect("plot");
    let png = decode(&p);
    assert_eq!(png.w, 1000);
    png.assert_not_blank("image_plane");

    // The swept fill (translucent orange) spans the union of the circles from a to b; its
    // rows wider than the legend glyph give the pixel mapping (square pixels).
    let is_fill = translucent(SWEPT_FILL);
    let blocks = png.row_blocks(40, is_fill);
    assert_eq!(blocks.len(), 1, "swept fill rows {blocks:?}");
    let (y_top, y_bot) = blocks[0];
    let (x_lo, x_hi) = png.col_extent(y_top, y_bot, is_fill);
    let (u_lo, u_hi) = (b.u - b.ru, a.u + a.ru);
    let (v_lo, v_hi) = (a.v - a.rv, b.v + b.rv);
    let sx = (x_hi - x_lo) as f64 / (u_hi - u_lo);
    let sy = (y_bot - 1 - y_top) as f64 / (v_hi - v_lo);
    assert!(
        (sx - sy).abs() < 0.02 * sx,
        "pixels not square: {sx} vs {sy}"
    );
    let to_px = |u: f64, v: f64| {
        (
            x_lo as f64 + (u - u_lo) * sx,
            y_top as f64 + (v - v_lo) * sy,
        )
    };

    // Inside each ellipse of the sweep: filled; far from it (bottom-left of the image): not.
    for e in [&sw[0], &sw[20], &sw[40]] {
        let (x, y) = to_px(e.u + 0.5 * e.ru, e.v + 0.3 * e.rv);
        let (x, y) = (x as i64, y as i64);
        assert!(
            png.count(x - 5, x + 6, y - 5, y + 6, is_fill) > 30,
            "no fill inside the ellipse at ({}, {})",
            e.u,
            e.v
        );
    }
    let (x, y) = to_px(60.0, 420.0);
    let (x, y) = (x as i64, y as i64);
    assert_eq!(png.count(x - 10, x + 11, y - 10, y + 11, is_fill), 0);

    // Initial (orange) and target (green) ellipses are dashed outlines on their circles.
    let ring = |e: &PixelEllipse, c: RGBColor| {
        (0..16)
            .filter(|i| {
                let t = std::f64::consts::TAU * f64::from(*i) / 16.0;
                let (x, y) = to_px(e.u + e.ru * t.cos(), e.v + e.rv * t.sin());
                png.near(x, y, 6, rgb(c), 0)
            })
            .count()
    };
    assert!(ring(&a, C_ORANGE_EDGE) >= 12, "initial ellipse outline");
    assert!(ring(&b, C_TARGET) >= 12, "target ellipse outline");
    // Tracks: red in phase 1, blue in phase 2, where their points are.
    for t in &tracks {
        let p1 = t.points[20];
        let p2 = t.points[100];
        let (x, y) = to_px(p1.0, p1.1);
        assert!(
            png.near(x, y, 4, rgb(C_RED), 0),
            "phase 1 of track {}",
            t.id
        );
        let (x, y) = to_px(p2.0, p2.1);
        assert!(
            png.near(x, y, 4, rgb(C_BLUE), 0),
            "phase 2 of track {}",
            t.id
        );
    }
    // The image border (black) at the image corners.
    for (u, v) in [(0.0, 0.0), (640.0, 0.0), (0.0, 480.0), (640.0, 480.0)] {
        let (x, y) = to_px(u, v);
        assert!(png.near(x, y, 3, rgb(BLACK), 0), "image corner ({u}, {v})");
    }

    // The legend strip at the bottom: text and the glyphs of fill, ellipses and phases.
    // Below the plotting area's x labels (the strip is one or more 24-px rows; the last one
    // ends 6 + 4 px above the bottom).
    let h = i64::from(png.h);
    assert!(png.count(0, 1000, h - 36, h, dark) > 150, "legend text");
    let (ya, yb) = (h - 110, h);
    assert!(
        png.count(0, 1000, ya, yb, is_fill) > 100,
        "legend fill glyph"
    );
    for c in [C_ORANGE_EDGE, C_TARGET, C_RED, C_BLUE] {
        assert!(
            png.count(0, 1000, ya, yb, |p| p == rgb(c)) > 10,
            "legend {c:?}"
        );
    }
}

/// Unusable input is an error (`ReportError::Plot`), not a panic, and leaves no file; input
/// that is merely partly unusable still gives a plot, as documented.
#[test]
fn unusable_input_is_an_error() {
    let (_keep, dir) = out_dir();
    let p = dir.join("nan.png");
    let nan_samples: Vec<Sample> = synthetic_samples()
        .into_iter()
        .map(|mut s| {
            s.t = f64::NAN;
            s.error_norm = f64::NAN;
            s.e_i_norm = f64::NAN;
            s.e_n_norm = f64::NAN;
            s.twist = [f64::NAN; 6];
            s
        })
        .collect();
    let is_plot_err = |r: Result<(), ReportError>| matches!(r, Err(ReportError::Plot { .. }));
    assert!(is_plot_err(error_and_twist(&p, &nan_samples, "x")));
    assert!(is_plot_err(error_and_twist(&p, &[], "x")));
    // Infinite or absurdly large times count as unusable too.
    let mut huge = nan_samples.clone();
    huge.iter_mut().for_each(|s| s.t = 1e300);
    assert!(is_plot_err(error_and_twist(&p, &huge, "x")));
    assert!(is_plot_err(projection_plane(
        &p,
        &nan_samples,
        &[("ρa".into(), 0.4)],
        &synthetic_cloud(),
        "x"
    )));
    assert!(is_plot_err(projection_plane(&p, &[], &[], &[], "x")));
    let nan_track = FeatureTrack {
        id: 0,
        points: vec![(f64::NAN, 1.0, 1), (2.0, f64::INFINITY, 2)],
        target: Some((f64::NAN, f64::NAN)),
    };
    let nan_ellipse = PixelEllipse {
        u: f64::NAN,
        v: 1.0,
        ru: 1.0,
        rv: 1.0,
    };
    assert!(is_plot_err(image_plane(
        &p,
        &k(),
        &[nan_track],
        &[nan_ellipse],
        Some(nan_ellipse),
        None,
        "x"
    )));
    assert!(is_plot_err(image_plane(
        &p,
        &k(),
        &[],
        &[],
        None,
        None,
        "x"
    )));
    let empty_image = Intrinsics { width: 0, ..k() };
    assert!(is_plot_err(image_plane(
        &p,
        &empty_image,
        &synthetic_tracks(),
        &[],
        None,
        None,
        "x"
    )));
    assert!(!p.exists());

    // Finite times with all-NaN values: the documented behaviour is a plot with empty axes.
    let mut blank = nan_samples;
    for (i, s) in blank.iter_mut().enumerate() {
        s.t = i as f64 * 0.02;
    }
    let q = dir.join("nan_values.png");
    error_and_twist(&q, &blank, "all values NaN").expect("axes only");
    let png = decode(&q);
    for c in [C_RED, C_GREEN, C_BLUE] {
        // Only the two legend glyphs (30 px lines, 2 px wide) carry the series colours.
        let n = png.count(0, 1200, 0, 900, |p| p == rgb(c));
        assert!(n <= 2 * 31 * 3, "{c:?}: {n} pixels without data");
    }
}
