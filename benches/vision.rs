//! Benchmarks of the vision path against ViSP (cargo feature `vision`).
//!
//! - `law_vs_vpservo/n37`: `vs3d::control::law` (closed form, O(n)) against `vpServo`
//!   (`vpFeaturePoint3D` × 37, `CURRENT`, `PSEUDO_INVERSE`, through `ServoReference`) on the same
//!   37 features; the outputs are compared once, outside the timing (1e-9 relative to ‖v‖∞).
//! - `frame_pipeline/640x480`: the per-frame work on real rendered frames (the table-top scene,
//!   D435i intrinsics, a slow camera motion pre-rendered outside the timing), from the same KLT
//!   initialisation over the same frames:
//!   - `vs3d`: `KltTracker::track` + `DepthImage::lookup` per feature + `law` + `projection_norms`;
//!   - `cpp_visp`: the same in one C++ call per frame (`BenchReference`: `vpKltOpencv::track`,
//!     the same depth rule, `vpFeaturePoint3D` + `vpServo::computeControlLaw`, and
//!     `e_I = L L⁺ e` with `vpMatrix::pseudoInverse`);
//!   - `vs3d_klt_only`: `KltTracker::track` alone (where the time goes);
//!   - `vs3d_sim_path`: what `sim::vision` does per frame: forward–backward-gated KLT (1 px),
//!     `FeatureBook::frame` (border, depth, 5 mm rigid-consistency pruning, rigid fit), law and
//!     projections. No C++ counterpart; for scale.
//! - `front_end/640x480`: the whole front end per frame (`VisualTracker::step`: KLT with the
//!   forward–backward gate, anchoring against each feature's reference window, depth, book)
//!   with re-acquisition off, on with the defaults (never triggered on this sequence) and on
//!   every frame: the difference of the last two is the cost of one re-acquisition (masked
//!   SIFT detection and matching against the target reference, the 3D pairs, the gate).
//!
//! Both main variants are checked against each other once, outside the timing; then (benchmark
//! mode only) an interleaved A/B run outside criterion alternates them sequence by sequence, so
//! that both see the same machine load, and prints the median time of each stage.
//!
//! Each timed iteration is one frame; the tracker is re-initialised on frame 0 (untimed) when
//! the sequence is exhausted. Run: `cargo bench --bench vision`. Under `cargo test` (no
//! `--bench` argument) criterion runs every routine once and only 4 frames are rendered.

mod common;
use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use vs3d::camera::Intrinsics;
use vs3d::control::{law, law_unchecked, projection_norms};
use vs3d::depth_image::{DepthImage, DEPTH_EDGE_ABS, DEPTH_EDGE_REL, MAX_DEPTH, MIN_DEPTH};
use vs3d::frontend::tracker::{ReacquireConfig, TrackingConfig, VisualTracker};
use vs3d::frontend::tracks::{FeatureBook, TrackedPixel};
use vs3d::geometry::{rotation_from_axis_angle, Rigid};
use vs3d::vision::bench::{BenchDepthRule, BenchFrame, BenchReference};
use vs3d::vision::{
    GreyImage, Keypoint, KltParams, KltTracker, MatcherConfig, Pose, SceneRenderer, ServoReference,
};

const LAMBDA: f64 = 0.5;
/// The front end's depth rule, handed to the C++ loop.
const DEPTH_RULE: BenchDepthRule = BenchDepthRule {
    min_depth: MIN_DEPTH,
    max_depth: MAX_DEPTH,
    edge_abs: DEPTH_EDGE_ABS,
    edge_rel: DEPTH_EDGE_REL,
};
/// Features in the control, as in the paper's experiment (Fig. 2: 37 matched features).
const N_FEATURES: usize = 37;
/// Frames of the pre-rendered sequence (benchmark mode; 4 under `cargo test`).
const N_FRAMES: usize = 30;
const N_FRAMES_TEST: usize = 4;

/// `cargo bench` passes `--bench`; `cargo test` does not (criterion then runs each routine once).
fn bench_mode() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Relative difference `max |a − b| / max |a|` (∞-norms).
fn rel_diff(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    let d = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    d / a.iter().map(|x| x.abs()).fold(f64::MIN_POSITIVE, f64::max)
}

// ---------------------------------------------------------------------------------------------
// a. law vs vpServo
// ---------------------------------------------------------------------------------------------

use common::points;

fn bench_law_vs_vpservo(c: &mut Criterion) {
    let (cur, tgt) = points(N_FEATURES);
    let flat = |p: &[Vector3<f64>]| p.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<f64>>();
    let (cur_flat, tgt_flat) = (flat(&cur), flat(&tgt));
    let mut servo = ServoReference::current().expect("vpServo (ServoReference)");

    // Agreement, once, outside the timing.
    let ours = law(&cur, &tgt, LAMBDA).expect("vs3d law").to_array();
    let visp = servo
        .compute_flat(&cur_flat, &tgt_flat, LAMBDA)
        .expect("vpServo compute");
    let max_abs = ours
        .iter()
        .zip(&visp)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let rel = rel_diff(&ours, &visp);
    println!(
        "law_vs_vpservo/n{N_FEATURES}: max |vs3d − vpServo| = {max_abs:.3e} ({rel:.3e} relative to ‖v‖∞ = {:.4})",
        ours.iter().map(|x| x.abs()).fold(0.0, f64::max)
    );
    assert!(
        rel < 1e-9,
        "vs3d law and vpServo disagree: {rel:e} relative\n vs3d    {ours:?}\n vpServo {visp:?}"
    );

    let mut g = c.benchmark_group(format!("law_vs_vpservo/n{N_FEATURES}"));
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    g.bench_function("vs3d_law", |b| {
        b.iter(|| law(black_box(&cur), black_box(&tgt), LAMBDA).expect("law"))
    });
    g.bench_function("vpServo", |b| {
        b.iter(|| {
            servo
                .compute_flat(black_box(&cur_flat), black_box(&tgt_flat), LAMBDA)
                .expect("vpServo")
        })
    });
    g.finish();
}

/// `law_kinds/<kind>/n37`: vs3d's law for each interaction matrix (and ViSP's adaptive gain)
/// beside `vpServo` with the same type and gain, on the same 37 points.
fn bench_law_kinds(c: &mut Criterion) {
    use vs3d::control::{AdaptiveGain, Gain, Interaction, Law};
    use vs3d::vision::InteractionMatrixKind;
    let (cur, tgt) = points(N_FEATURES);
    let flat = |p: &[Vector3<f64>]| p.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<f64>>();
    let (cur_flat, tgt_flat) = (flat(&cur), flat(&tgt));
    let adaptive = AdaptiveGain::new(4.0, 0.4, 30.0).expect("gain");
    for (kind, vk) in [
        (Interaction::Current, InteractionMatrixKind::Current),
        (Interaction::Desired, InteractionMatrixKind::Desired),
        (Interaction::Mean, InteractionMatrixKind::Mean),
    ] {
        for (gain_name, gain) in [
            ("constant", Gain::Constant { lambda: LAMBDA }),
            ("adaptive", Gain::Adaptive(adaptive)),
        ] {
            let law = Law {
                interaction: kind,
                gain,
            };
            let mut servo = ServoReference::new(vk).expect("vpServo");
            if let Gain::Adaptive(a) = gain {
                servo
                    .set_adaptive_gain(a.at_zero, a.at_infinity, a.slope_at_zero)
                    .expect("vpAdaptiveGain");
            }
            let ours = law.twist(&cur, &tgt).expect("law").to_array();
            let visp = servo
                .compute_flat(&cur_flat, &tgt_flat, LAMBDA)
                .expect("vpServo");
            assert!(rel_diff(&ours, &visp) < 1e-9, "{kind:?} {gain_name}");
            let mut g = c.benchmark_group(format!(
                "law_kinds/{}_{gain_name}/n{N_FEATURES}",
                kind.name()
            ));
            g.measurement_time(Duration::from_secs(1))
                .warm_up_time(Duration::from_millis(300));
            g.bench_function("vs3d", |b| {
                b.iter(|| law.twist(black_box(&cur), black_box(&tgt)).expect("law"))
            });
            g.bench_function("vpServo", |b| {
                b.iter(|| {
                    servo
                        .compute_flat(black_box(&cur_flat), black_box(&tgt_flat), LAMBDA)
                        .expect("vpServo")
                })
            });
            g.finish();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// b. frame pipeline
// ---------------------------------------------------------------------------------------------

struct Frame {
    grey: Vec<u8>,
    depth: DepthImage,
}

struct Sequence {
    k: Intrinsics,
    klt: KltParams,
    frames: Vec<Frame>,
    /// KLT initialisation on frame 0 (ids 0..n) and the target feature of each id.
    points: Vec<Keypoint>,
    targets: Vec<Vector3<f64>>,
    /// Frame 0 back-projections (for the rigid-consistency offsets of the sim path).
    initial: Vec<Vector3<f64>>,
    cam0_from_target: Rigid,
}

impl Sequence {
    fn image(&self, i: usize) -> GreyImage<'_> {
        GreyImage::packed(&self.frames[i].grey, self.k.width, self.k.height).expect("packed image")
    }
}

/// D435i colour intrinsics (Table I), 640×480.
fn d435i() -> Intrinsics {
    Intrinsics::new(611.7402, 611.7601, 314.7, 246.49, 640, 480).expect("intrinsics")
}

/// Renders `n` frames of a slow approach to `SceneRenderer::table_top_view()` (frame `i` at
/// `γ = i / 29` of the way: 8° about a tilted axis and 5 cm, i.e. ≈ 0.28°/frame and 1.9 mm/frame,
/// a few pixels of image motion per frame at 30 Hz), detects KLT features on frame 0 and keeps
/// the `N_FEATURES` strongest whose whole KLT window has valid depth (as the sim's matching
/// does). Targets are their ground-truth 3D points in the final (target) view.
fn sequence(n: usize) -> Result<Sequence, String> {
    let k = d435i();
    let klt = KltParams {
        window_size: 15,
        ..KltParams::default()
    }; // the sim's default window
    let renderer = SceneRenderer::table_top().map_err(|e| e.to_string())?;
    let world_from_target = SceneRenderer::table_top_view()
        .map_err(|e| e.to_string())?
        .to_rigid();
    let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
    let trans0 = Vector3::new(0.03, -0.02, 0.035);
    let world_from_cam = |i: usize| -> Rigid {
        let rest = 1.0 - i as f64 / (N_FRAMES - 1) as f64;
        let target_from_cam = Rigid::new(
            rotation_from_axis_angle(&axis, 8f64.to_radians() * rest).expect("rotation"),
            trans0 * rest,
        );
        world_from_target.compose(&target_from_cam)
    };
    let mut frames = Vec::with_capacity(n);
    for i in 0..n {
        let f = renderer
            .render(&k, &Pose::from_rigid(&world_from_cam(i).inverse()))
            .map_err(|e| e.to_string())?;
        let depth = DepthImage::new(f.width, f.height, f.depth).map_err(|e| e.to_string())?;
        frames.push(Frame {
            grey: f.grey,
            depth,
        });
    }
    let mut detector = KltTracker::new(&klt).map_err(|e| e.to_string())?;
    let img0 = GreyImage::packed(&frames[0].grey, k.width, k.height).map_err(|e| e.to_string())?;
    let detected = detector.init_detect(&img0).map_err(|e| e.to_string())?;
    let target_from_world = world_from_target.inverse();
    let cam0 = world_from_cam(0);
    let r = (klt.window_size / 2) as u32;
    let (mut points, mut targets, mut initial) = (Vec::new(), Vec::new(), Vec::new());
    for kp in &detected {
        if points.len() == N_FEATURES {
            break;
        }
        let d0 = &frames[0].depth;
        if !d0.window_ok(kp.u, kp.v, r, &k) {
            continue;
        }
        let Some(p0) = d0
            .lookup(kp.u, kp.v)
            .ok()
            .and_then(|z| k.back_project(kp.u, kp.v, z).ok())
        else {
            continue;
        };
        points.push(Keypoint {
            id: points.len() as i64,
            u: kp.u,
            v: kp.v,
        });
        initial.push(p0);
        targets.push(target_from_world.apply(&cam0.apply(&p0)));
    }
    if points.len() < N_FEATURES {
        return Err(format!(
            "only {} of {} detected features have valid depth",
            points.len(),
            detected.len()
        ));
    }
    Ok(Sequence {
        k,
        klt,
        frames,
        points,
        targets,
        initial,
        cam0_from_target: cam0.inverse().compose(&world_from_target),
    })
}

/// The vs3d per-frame work: track, depth, law, projections. Returns the twist, the number of
/// features in the law and `(‖e‖, ‖e_I‖, ‖e_N‖)`; `times` receives the seconds spent in the
/// four stages (KLT, depth + back-projection, law, projections), as the C++ loop reports them.
fn vs3d_frame(
    klt: &mut KltTracker,
    seq: &Sequence,
    i: usize,
    cur: &mut Vec<Vector3<f64>>,
    tgt: &mut Vec<Vector3<f64>>,
    times: &mut [f64; 4],
) -> ([f64; 6], usize, (f64, f64, f64)) {
    let t0 = Instant::now();
    let tracked = klt.track(&seq.image(i)).expect("KLT track");
    let t1 = Instant::now();
    let depth = &seq.frames[i].depth;
    cur.clear();
    tgt.clear();
    for kp in &tracked {
        let Some(t) = usize::try_from(kp.id)
            .ok()
            .and_then(|id| seq.targets.get(id))
        else {
            continue;
        };
        let Some(p) = depth
            .lookup(kp.u, kp.v)
            .ok()
            .and_then(|z| seq.k.back_project(kp.u, kp.v, z).ok())
        else {
            continue;
        };
        cur.push(p);
        tgt.push(*t);
    }
    let t2 = Instant::now();
    let tw = law(cur, tgt, LAMBDA).expect("law");
    let t3 = Instant::now();
    let norms = projection_norms(cur, tgt).expect("projections");
    let t4 = Instant::now();
    *times = [t1 - t0, t2 - t1, t3 - t2, t4 - t3].map(|d| d.as_secs_f64());
    (tw.to_array(), cur.len(), norms)
}

fn new_vs3d_tracker(seq: &Sequence) -> KltTracker {
    let mut klt = KltTracker::new(&seq.klt).expect("KltTracker");
    klt.init_with_points(&seq.image(0), &seq.points)
        .expect("KLT init");
    klt
}

fn new_cpp_reference(seq: &Sequence) -> BenchReference {
    let mut r = BenchReference::new(&seq.klt, &seq.k, DEPTH_RULE, LAMBDA).expect("BenchReference");
    r.init(&seq.image(0), &seq.points, &seq.targets)
        .expect("BenchReference init");
    r
}

fn new_book(seq: &Sequence) -> FeatureBook {
    let ids: Vec<u64> = (0..seq.points.len() as u64).collect();
    let mut book = FeatureBook::new(&ids, &seq.targets, Some(0.005), 8.0);
    book.set_offsets(&ids, &seq.initial, &seq.cam0_from_target);
    book
}

/// Runs both variants once over the sequence and compares them frame by frame.
fn check_agreement(seq: &Sequence) {
    let mut klt = new_vs3d_tracker(seq);
    let mut cpp = new_cpp_reference(seq);
    let (mut cur, mut tgt) = (Vec::new(), Vec::new());
    let (mut worst_twist, mut worst_norm) = (0.0f64, 0.0f64);
    let mut valid = Vec::new();
    for i in 1..seq.frames.len() {
        let (tw, n, (e, ei, en)) = vs3d_frame(&mut klt, seq, i, &mut cur, &mut tgt, &mut [0.0; 4]);
        let f: BenchFrame = cpp
            .step(&seq.image(i), &seq.frames[i].depth.data)
            .expect("BenchReference step");
        assert_eq!(
            n, f.valid as usize,
            "frame {i}: vs3d has {n} features with depth, the C++ loop {}",
            f.valid
        );
        // Identical tracks: the shared-pyramid KLT against vpKltOpencv, bit for bit.
        let ours = klt.features().expect("features");
        let theirs = cpp.features().expect("features");
        assert!(
            ours.len() == theirs.len()
                && ours.iter().zip(&theirs).all(|(a, b)| a.id == b.id
                    && a.u.to_bits() == b.u.to_bits()
                    && a.v.to_bits() == b.v.to_bits()),
            "frame {i}: vs3d's KLT tracks differ from vpKltOpencv's"
        );
        worst_twist = worst_twist.max(rel_diff(&tw, &f.twist));
        for (a, b) in [(e, f.e_norm), (ei, f.e_i_norm), (en, f.e_n_norm)] {
            worst_norm = worst_norm.max((a - b).abs() / e.max(f64::MIN_POSITIVE));
        }
        valid.push(n);
    }
    println!(
        "frame_pipeline: {} frames, {N_FEATURES} features at start, {}..{} with valid depth; vs3d vs C++ ViSP loop: \
         KLT tracks bit-identical, twist {worst_twist:.3e} relative, ‖e‖/‖e_I‖/‖e_N‖ {worst_norm:.3e} relative to ‖e‖",
        seq.frames.len(),
        valid.iter().min().copied().unwrap_or(0),
        valid.iter().max().copied().unwrap_or(0),
    );
    assert!(
        worst_twist < 1e-9,
        "vs3d and the C++ ViSP loop disagree on the twist: {worst_twist:e} relative"
    );
    assert!(
        worst_norm < 1e-9,
        "vs3d and the C++ ViSP loop disagree on the projections: {worst_norm:e}"
    );
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Interleaved A/B run outside criterion (benchmark mode only): `rounds` passes over the
/// sequence, alternating vs3d and the C++ loop (and which goes first), so that both see the same
/// machine load; prints the median per-frame time of each stage. On a shared machine this is
/// the more trustworthy ratio.
fn interleaved_breakdown(seq: &Sequence, rounds: usize) {
    // Per stage (KLT, depth, law/vpServo, projections) and total, per side.
    let mut rs: [Vec<f64>; 5] = Default::default();
    let mut cs: [Vec<f64>; 5] = Default::default();
    let (mut cur, mut tgt) = (Vec::new(), Vec::new());
    let run_vs3d =
        |rs: &mut [Vec<f64>; 5], cur: &mut Vec<Vector3<f64>>, tgt: &mut Vec<Vector3<f64>>| {
            let mut klt = new_vs3d_tracker(seq);
            let mut times = [0.0; 4];
            for i in 1..seq.frames.len() {
                let t = Instant::now();
                black_box(vs3d_frame(&mut klt, seq, i, cur, tgt, &mut times));
                rs[4].push(t.elapsed().as_secs_f64());
                for (v, x) in rs.iter_mut().zip(times) {
                    v.push(x);
                }
            }
        };
    let run_cpp = |cs: &mut [Vec<f64>; 5]| {
        let mut cpp = new_cpp_reference(seq);
        for i in 1..seq.frames.len() {
            let t = Instant::now();
            let f = black_box(
                cpp.step(&seq.image(i), &seq.frames[i].depth.data)
                    .expect("BenchReference step"),
            );
            cs[4].push(t.elapsed().as_secs_f64());
            for (v, x) in cs
                .iter_mut()
                .zip([f.t_track, f.t_depth, f.t_servo, f.t_projections])
            {
                v.push(x);
            }
        }
    };
    for r in 0..rounds {
        if r % 2 == 0 {
            run_vs3d(&mut rs, &mut cur, &mut tgt);
            run_cpp(&mut cs);
        } else {
            run_cpp(&mut cs);
            run_vs3d(&mut rs, &mut cur, &mut tgt);
        }
    }
    let us = |v: &mut Vec<f64>| median(v) * 1e6;
    let (r, c): (Vec<f64>, Vec<f64>) = (
        rs.iter_mut().map(us).collect(),
        cs.iter_mut().map(us).collect(),
    );
    println!(
        "frame_pipeline interleaved A/B ({} frames each, medians in µs): stage            vs3d      C++ ViSP",
        rs[4].len()
    );
    for (j, name) in [
        "KLT track",
        "depth + back-projection",
        "law / vpServo",
        "e_I, e_N projections",
        "whole frame",
    ]
    .iter()
    .enumerate()
    {
        println!("    {name:<26} {:>9.2} {:>9.2}", r[j], c[j]);
    }
    println!("    ratio vs3d / C++ (whole frame): {:.3}", r[4] / c[4]);

    // The depth stage again, on the same pixels, with the depth image just read (in cache): the
    // difference to the figure above is memory traffic, not arithmetic.
    let mut klt = new_vs3d_tracker(seq);
    let mut hot = Vec::new();
    for i in 1..seq.frames.len() {
        let tracked = klt.track(&seq.image(i)).expect("KLT track");
        let depth = &seq.frames[i].depth;
        let pass = |cur: &mut Vec<Vector3<f64>>| {
            cur.clear();
            for kp in &tracked {
                if let Some(p) = depth
                    .lookup(kp.u, kp.v)
                    .ok()
                    .and_then(|z| seq.k.back_project(kp.u, kp.v, z).ok())
                {
                    cur.push(p);
                }
            }
        };
        pass(&mut cur);
        let t = Instant::now();
        pass(black_box(&mut cur));
        hot.push(t.elapsed().as_secs_f64());
    }
    println!(
        "    depth + back-projection, depth image already in cache: {:.2} µs",
        median(&mut hot) * 1e6
    );
}

/// Time frames 1.. of the sequence, one frame per iteration; `reset` (untimed) restarts from
/// frame 0 when the sequence is exhausted, `frame(state, i)` is the timed work.
fn time_frames<S>(
    iters: u64,
    n_frames: usize,
    state: &mut S,
    reset: impl Fn(&mut S),
    mut frame: impl FnMut(&mut S, usize),
    next: &mut usize,
) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        if *next >= n_frames {
            reset(state);
            *next = 1;
        }
        let t = Instant::now();
        frame(state, *next);
        total += t.elapsed();
        *next += 1;
    }
    total
}

fn bench_frame_pipeline(c: &mut Criterion) {
    let n = if bench_mode() {
        N_FRAMES
    } else {
        N_FRAMES_TEST
    };
    let t0 = Instant::now();
    let seq = match sequence(n) {
        Ok(s) => s,
        Err(e) => {
            // The table-top scene needs ViSP's images (Debian package visp-images-data).
            eprintln!("frame_pipeline skipped: cannot build the rendered sequence: {e}");
            return;
        }
    };
    println!(
        "frame_pipeline: rendered {n} frames of 640x480 in {:.2} s (untimed)",
        t0.elapsed().as_secs_f64()
    );
    check_agreement(&seq);
    if bench_mode() {
        interleaved_breakdown(&seq, 40);
    }

    let mut g = c.benchmark_group("frame_pipeline/640x480");
    g.measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(40);

    g.bench_function("vs3d", |b| {
        b.iter_custom(|iters| {
            let mut st = (new_vs3d_tracker(&seq), Vec::new(), Vec::new(), [0.0; 4]);
            let mut next = 1;
            time_frames(
                iters,
                seq.frames.len(),
                &mut st,
                |st| st.0 = new_vs3d_tracker(&seq),
                |st, i| {
                    black_box(vs3d_frame(
                        &mut st.0, &seq, i, &mut st.1, &mut st.2, &mut st.3,
                    ));
                },
                &mut next,
            )
        })
    });
    g.bench_function("cpp_visp", |b| {
        b.iter_custom(|iters| {
            let mut st = new_cpp_reference(&seq);
            let mut next = 1;
            time_frames(
                iters,
                seq.frames.len(),
                &mut st,
                |st| *st = new_cpp_reference(&seq),
                |st, i| {
                    black_box(
                        st.step(&seq.image(i), &seq.frames[i].depth.data)
                            .expect("BenchReference step"),
                    );
                },
                &mut next,
            )
        })
    });
    g.bench_function("vs3d_klt_only", |b| {
        b.iter_custom(|iters| {
            let mut st = new_vs3d_tracker(&seq);
            let mut next = 1;
            time_frames(
                iters,
                seq.frames.len(),
                &mut st,
                |st| *st = new_vs3d_tracker(&seq),
                |st, i| {
                    black_box(st.track(&seq.image(i)).expect("KLT track"));
                },
                &mut next,
            )
        })
    });
    g.bench_function("vs3d_sim_path", |b| {
        b.iter_custom(|iters| {
            let mut st = (new_vs3d_tracker(&seq), new_book(&seq));
            let mut next = 1;
            time_frames(
                iters,
                seq.frames.len(),
                &mut st,
                |st| *st = (new_vs3d_tracker(&seq), new_book(&seq)),
                |st, i| {
                    let tracked =
                        st.0.track_forward_backward(&seq.image(i), 1.0)
                            .expect("KLT track");
                    let tp: Vec<TrackedPixel> = tracked
                        .iter()
                        .filter(|kp| kp.id >= 0)
                        .map(|kp| TrackedPixel {
                            id: kp.id as u64,
                            u: kp.u,
                            v: kp.v,
                        })
                        .collect();
                    let fr =
                        st.1.frame(&seq.k, &seq.frames[i].depth, &tp)
                            .expect("feature book");
                    let tw = law_unchecked(&fr.set.current, &fr.set.target, LAMBDA).expect("law");
                    let norms =
                        projection_norms(&fr.set.current, &fr.set.target).expect("projections");
                    black_box((tw, norms, fr.dropped.len()));
                },
                &mut next,
            )
        })
    });
    g.finish();
}

// ---------------------------------------------------------------------------------------------
// c. the whole front end, and one re-acquisition
// ---------------------------------------------------------------------------------------------

/// The front end as the simulator and replay run it (SIFT matching of the last frame, used as
/// the target, to frame 0; then per frame: forward–backward KLT, anchoring against each
/// feature's reference window, depth, book), with re-acquisition as configured.
fn new_front_end(seq: &Sequence, reacquire: Option<ReacquireConfig>) -> VisualTracker {
    new_front_end_anchoring(seq, reacquire, 1)
}

/// As [`new_front_end`], anchoring each track every `anchor_every` frames.
fn new_front_end_anchoring(
    seq: &Sequence,
    reacquire: Option<ReacquireConfig>,
    anchor_every: u64,
) -> VisualTracker {
    let cfg = TrackingConfig {
        klt: seq.klt,
        fb_gate_px: Some(1.0),
        ransac_threshold: vs3d::frontend::ransac::RIGID_INLIER_M,
        consistency: Some(0.005),
        border_px: 8.0,
        reacquire,
        anchor_every,
    };
    let last = seq.frames.last().expect("frames");
    let mut t = VisualTracker::new(
        &cfg,
        &seq.k,
        &MatcherConfig::sift(),
        &last.grey,
        &last.depth,
    )
    .expect("front end");
    t.start(&seq.frames[0].grey, &seq.frames[0].depth)
        .expect("first match");
    t.step(&seq.frames[0].grey, &seq.frames[0].depth)
        .expect("frame 0");
    t
}

fn bench_front_end(c: &mut Criterion) {
    let n = if bench_mode() {
        N_FRAMES
    } else {
        N_FRAMES_TEST
    };
    let Ok(seq) = sequence(n) else {
        eprintln!("front_end skipped: cannot build the rendered sequence");
        return;
    };
    // The thresholds are never reached on this slow approach (no feature is lost), so the
    // default configuration never re-acquires: it must cost what no re-acquisition costs.
    let never = Some(ReacquireConfig::default());
    let every_frame = Some(ReacquireConfig {
        every: 1,
        ..ReacquireConfig::default()
    });
    {
        let mut t = new_front_end(&seq, every_frame);
        let s = t
            .step(&seq.frames[1].grey, &seq.frames[1].depth)
            .expect("frame 1");
        println!(
            "front_end: {} features tracked; a re-acquisition on frame 1 added {}",
            t.live() - s.added.len(),
            s.added.len()
        );
    }
    if bench_mode() {
        // Frame in → twist out (front end, projections, law, saturation), as live mode runs it
        // without re-acquisition: p50 / p99 over 10 passes of the sequence.
        let sat = vs3d::control::Saturation::default();
        let mut times = Vec::new();
        // The first tracked frame after each match, apart (a live run has one such frame).
        let (mut first, mut later) = (Vec::new(), Vec::new());
        let mut stages: [Vec<f64>; 4] = Default::default();
        for _ in 0..10 {
            let mut t = new_front_end(&seq, None);
            for (j, f) in seq.frames[1..].iter().enumerate() {
                let t0 = Instant::now();
                let st = t.step(&f.grey, &f.depth).expect("step");
                let tm = st.timings;
                for (v, x) in stages
                    .iter_mut()
                    .zip([tm.klt, tm.anchor, tm.book, tm.reacquire])
                {
                    v.push(x * 1e6);
                }
                let fr = st.frame.as_ref().expect("features");
                let n = projection_norms(&fr.set.current, &fr.set.target).expect("norms");
                let tw = law_unchecked(&fr.set.current, &fr.set.target, LAMBDA).expect("law");
                black_box((n, sat.apply(&tw)));
                let us = t0.elapsed().as_secs_f64() * 1e6;
                times.push(us);
                if j == 0 {
                    first.push(us);
                } else {
                    later.push(us);
                }
            }
        }
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v
        };
        let q = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        let (times, first, later) = (sorted(times), sorted(first), sorted(later));
        println!(
            "front_end latency (frame in → twist out, {} frames, 219 features): p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; the first frame after each of the 10 matches: median {:.0} µs, max {:.0} µs; the {} others: p50 {:.0} µs, p99 {:.0} µs",
            times.len(),
            q(&times, 0.5),
            q(&times, 0.99),
            times.last().unwrap(),
            q(&first, 0.5),
            first.last().unwrap(),
            later.len(),
            q(&later, 0.5),
            q(&later, 0.99)
        );
        let med = |v: &mut Vec<f64>| median(v);
        let [a, b, c_, d] = &mut stages;
        println!(
            "front_end stages (medians, µs): KLT forward-backward {:.0}, anchoring {:.0}, book {:.0}, re-acquisition check {:.0}",
            med(a),
            med(b),
            med(c_),
            med(d)
        );
    }
    let mut g = c.benchmark_group("front_end/640x480");
    g.measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(30);
    for (name, cfg, every) in [
        ("step_reacquire_off", None, 1),
        ("step_reacquire_off_anchor_every_3", None, 3),
        ("step_reacquire_default_not_triggered", never, 1),
        ("step_with_one_reacquisition", every_frame, 1),
    ] {
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut st = new_front_end_anchoring(&seq, cfg, every);
                let mut next = 1;
                time_frames(
                    iters,
                    seq.frames.len(),
                    &mut st,
                    |st| *st = new_front_end_anchoring(&seq, cfg, every),
                    |st, i| {
                        let f = &seq.frames[i];
                        black_box(st.step(&f.grey, &f.depth).expect("step"));
                    },
                    &mut next,
                )
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_law_vs_vpservo,
    bench_law_kinds,
    bench_frame_pipeline,
    bench_front_end
);
criterion_main!(benches);
