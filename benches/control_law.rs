//! Benchmarks: the law (9) in closed form vs the SVD reference at n = 4, 37, 1 000, 10 000,
//! the e_I/e_N projections, and one geometric simulation step.
//! Run: `cargo bench --bench control_law`.

mod common;
use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use std::time::Duration;
use vs3d::control::{law, law_svd, projection_norms};
use vs3d::geometry::se3_exp;

use common::points;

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
