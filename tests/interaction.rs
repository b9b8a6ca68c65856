//! `simulate --geometry --interaction current|desired|mean [--adaptive-gain …]` against an
//! independent computation of the same law, written here from the formulas:
//!
//! - the twist: `−λ(‖x‖∞) x`, `x = L̂⁺ e` with `L̂` built row by row as ViSP builds it (`L(s)`,
//!   `L(s*)`, `(L(s) + L(s*))/2`) and inverted by nalgebra's SVD pseudo-inverse (not vs3d's
//!   closed form);
//! - the sampled-data loop: the twist held for `dt`, the points moved by `ṡ = −v − ω × s`
//!   integrated with RK4 (50 sub-steps, ~1e-12 against the exact exponential map).
//!
//! Tolerances: 1e-6 (relative) on the initial twist (the CSV keeps 10 significant digits and the
//! SVD agrees with the closed form to ~1e-10), and one control period on the time to 1 %.

use nalgebra::{DMatrix, DVector, Rotation3, Unit, Vector3};
use std::path::Path;
use std::process::Command;

const DT: f64 = 1.0 / 30.0;

fn bin() -> std::path::PathBuf {
    assert_cmd::cargo::cargo_bin("vs3d")
}

fn target() -> Vec<Vector3<f64>> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/paper_target_37.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    v["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            Vector3::new(
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            )
        })
        .collect()
}

fn l_of(points: &[Vector3<f64>]) -> DMatrix<f64> {
    let mut l = DMatrix::zeros(3 * points.len(), 6);
    for (i, s) in points.iter().enumerate() {
        // ṡ_i = −v + s_i × ω: row block [−I, S(s_i)] (vpFeaturePoint3D's interaction matrix).
        let r = 3 * i;
        for k in 0..3 {
            l[(r + k, k)] = -1.0;
        }
        let sx = s.cross_matrix();
        for a in 0..3 {
            for b in 0..3 {
                l[(r + a, 3 + b)] = sx[(a, b)];
            }
        }
    }
    l
}

#[derive(Clone, Copy)]
enum Gain {
    Constant(f64),
    Adaptive(f64, f64, f64),
}

impl Gain {
    fn at(self, x: f64) -> f64 {
        match self {
            Gain::Constant(l) => l,
            Gain::Adaptive(l0, li, s0) => (l0 - li) * (-s0 * x / (l0 - li)).exp() + li,
        }
    }
}

/// The law, from the formula.
fn twist(kind: &str, gain: Gain, cur: &[Vector3<f64>], tgt: &[Vector3<f64>]) -> [f64; 6] {
    let l = match kind {
        "current" => l_of(cur),
        "desired" => l_of(tgt),
        "mean" => (l_of(cur) + l_of(tgt)) * 0.5,
        _ => unreachable!(),
    };
    let e = DVector::from_iterator(
        3 * cur.len(),
        cur.iter().zip(tgt).flat_map(|(a, b)| {
            let d = a - b;
            [d.x, d.y, d.z]
        }),
    );
    let x = l.pseudo_inverse(1e-12).unwrap() * e;
    let lam = gain.at(x.amax());
    let mut t = [0.0; 6];
    for i in 0..6 {
        t[i] = -lam * x[i];
    }
    t
}

/// The points after holding `tw` for `dt`: RK4 on ṡ = −v − ω × s.
fn step(points: &mut [Vector3<f64>], tw: &[f64; 6], dt: f64) {
    let v = Vector3::new(tw[0], tw[1], tw[2]);
    let w = Vector3::new(tw[3], tw[4], tw[5]);
    let f = |s: &Vector3<f64>| -v - w.cross(s);
    let n = 50;
    let h = dt / n as f64;
    for s in points.iter_mut() {
        for _ in 0..n {
            let k1 = f(s);
            let k2 = f(&(*s + k1 * (h / 2.0)));
            let k3 = f(&(*s + k2 * (h / 2.0)));
            let k4 = f(&(*s + k3 * h));
            *s += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
    }
}

fn norm(cur: &[Vector3<f64>], tgt: &[Vector3<f64>]) -> f64 {
    cur.iter()
        .zip(tgt)
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        .sqrt()
}

/// The independent loop's time to 1 % (s), at most `duration`.
fn time_to_1pct(
    kind: &str,
    gain: Gain,
    init: &[Vector3<f64>],
    tgt: &[Vector3<f64>],
    duration: f64,
) -> Option<f64> {
    let mut s = init.to_vec();
    let e0 = norm(&s, tgt);
    let steps = (duration / DT).round() as usize;
    for k in 0..=steps {
        if norm(&s, tgt) <= 0.01 * e0 {
            return Some(k as f64 * DT);
        }
        let tw = twist(kind, gain, &s, tgt);
        step(&mut s, &tw, DT);
    }
    None
}

fn points_json(p: &[Vector3<f64>]) -> String {
    serde_json::json!({"points": p.iter().map(|v| [v.x, v.y, v.z]).collect::<Vec<_>>()}).to_string()
}

#[test]
fn each_interaction_and_gain_matches_an_independent_law_and_loop() {
    let tgt = target();
    let rot = Rotation3::from_axis_angle(
        &Unit::new_normalize(Vector3::new(0.2, -0.3, 1.0)),
        120f64.to_radians(),
    );
    let p = Vector3::new(0.02, -0.01, -0.12);
    let init: Vec<Vector3<f64>> = tgt.iter().map(|s| rot * s + p).collect();
    let dir = tempfile::tempdir().unwrap();
    let ip = dir.path().join("initial.json");
    std::fs::write(&ip, points_json(&init)).unwrap();
    let duration = 60.0;
    let cases: [(&str, Gain); 5] = [
        ("desired", Gain::Constant(0.5)),
        ("mean", Gain::Constant(0.5)),
        ("desired", Gain::Adaptive(4.0, 0.4, 30.0)),
        ("mean", Gain::Adaptive(4.0, 0.4, 30.0)),
        ("current", Gain::Adaptive(2.0, 0.3, 10.0)),
    ];
    for (kind, gain) in cases {
        let out = dir
            .path()
            .join(format!("{kind}-{}", matches!(gain, Gain::Adaptive(..))));
        let mut c = Command::new(bin());
        c.args(["simulate", "--geometry", "--ignore-fov", "--no-plots"])
            .args([
                "--interaction",
                kind,
                "--dt",
                &DT.to_string(),
                "--duration",
                &duration.to_string(),
            ])
            .args(["--max-linear", "1000", "--max-angular", "1000000"])
            .arg("--initial")
            .arg(&ip)
            .arg("--out")
            .arg(&out);
        match gain {
            Gain::Constant(l) => c.args(["--lambda", &l.to_string()]),
            Gain::Adaptive(a, b, s) => c.args(["--adaptive-gain", &format!("{a},{b},{s}")]),
        };
        let o = c.output().unwrap();
        assert!(
            o.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        // The initial twist.
        let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        let got: Vec<f64> = ["vx", "vy", "vz", "wx", "wy", "wz"]
            .iter()
            .map(|n| {
                row[header.iter().position(|h| h == n).unwrap()]
                    .parse()
                    .unwrap()
            })
            .collect();
        let want = twist(kind, gain, &init, &tgt);
        let scale = want.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        for i in 0..6 {
            assert!(
                (got[i] - want[i]).abs() <= 1e-6 * scale,
                "{kind} {i}: {} vs {}",
                got[i],
                want[i]
            );
        }
        // The time to 1 %.
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(s["law"]["interaction"], kind);
        let t_vs3d = s["time_to_1pct"].as_f64();
        let t_ind = time_to_1pct(kind, gain, &init, &tgt, duration);
        match (t_vs3d, t_ind) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= DT + 1e-9, "{kind}: {a} vs {b}"),
            other => panic!("{kind}: time to 1 % {other:?}"),
        }
        eprintln!(
            "{kind} {:?}: time to 1 % {t_vs3d:?} (independent {t_ind:?})",
            matches!(gain, Gain::Adaptive(..))
        );
    }
}

/// Bad adaptive gains are refused as ViSP refuses them, with a clear message (exit 1/2, no run).
#[test]
fn bad_adaptive_gains_are_refused() {
    for bad in [
        "0.4,4,30",
        "4,0,30",
        "4,0.4,0",
        "4,0.4",
        "a,b,c",
        "4,0.4,inf",
    ] {
        let o = Command::new(bin())
            .args([
                "simulate",
                "--geometry",
                "--duration",
                "1",
                "--adaptive-gain",
                bad,
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{bad}");
        assert!(err.contains("--adaptive-gain"), "{bad}: {err}");
        assert!(!err.contains("panicked"), "{bad}: {err}");
    }
    // --lambda and --adaptive-gain together is ambiguous.
    let o = Command::new(bin())
        .args([
            "simulate",
            "--geometry",
            "--lambda",
            "0.3",
            "--adaptive-gain",
            "4,0.4,30",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
}
