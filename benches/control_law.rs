//! Benchmarks: the law (9) in closed form vs the SVD reference at n = 4, 37, 1 000, 10 000,
//! the e_I/e_N projections, and one geometric simulation step.
//! Run: `cargo bench --bench control_law`.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::Vector3;
use std::time::Duration;
use vs3d::control::{law, law_svd, projection_norms};
use vs3d::geometry::{rotation_from_axis_angle, se3_exp};

fn points(n: usize) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    // Deterministic pseudo-random table-top points (LCG), rigidly displaced plus a little noise.
    let mut s = 12345u64;
    let mut r = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let tgt: Vec<_> = (0..n)
        .map(|_| Vector3::new(0.25 * r(), 0.2 * r(), 0.55 + 0.1 * r()))
        .collect();
    let rot = rotation_from_axis_angle(&Vector3::new(0.2, -0.05, -0.98), 2.0).unwrap();
    let cur: Vec<_> = tgt
        .iter()
        .map(|p| rot * p + Vector3::new(0.01, 0.0, -0.12) + Vector3::new(r(), r(), r()) * 0.002)
        .collect();
    (cur, tgt)
}

fn bench_law(c: &mut Criterion) {
    let mut g = c.benchmark_group("law");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    for n in [4usize, 37, 1000, 10000] {
        let (cur, tgt) = points(n);
        g.bench_with_input(BenchmarkId::new("closed_form", n), &n, |b, _| {
            b.iter(|| law(black_box(&cur), black_box(&tgt), 0.5).unwrap())
        });
        if n <= 10000 {
            g.bench_with_input(BenchmarkId::new("svd", n), &n, |b, _| {
                b.iter(|| law_svd(black_box(&cur), black_box(&tgt), 0.5).unwrap())
            });
        }
        g.bench_with_input(BenchmarkId::new("projections", n), &n, |b, _| {
            b.iter(|| projection_norms(black_box(&cur), black_box(&tgt)).unwrap())
        });
    }
    g.finish();
}

fn bench_sim_step(c: &mut Criterion) {
    let (cur, tgt) = points(37);
    let k = vs3d::camera::Intrinsics::d435i();
    c.bench_function("sim_step_n37", |b| {
        b.iter(|| {
            let mut pts = cur.clone();
            let vis = pts.iter().filter(|p| k.sees(p, 0.0)).count();
            let (_e, _ei, _en) = projection_norms(&pts, &tgt).unwrap();
            let tw = vs3d::control::law_unchecked(&pts, &tgt, 0.5).unwrap();
            let m = se3_exp(&tw.v, &tw.w, 1.0 / 30.0).inverse();
            for p in pts.iter_mut() {
                *p = m.apply(p);
            }
            black_box((vis, pts))
        })
    });
}

criterion_group!(benches, bench_law, bench_sim_step);
criterion_main!(benches);
