#![cfg(feature = "vision")]
//! The live driver (`src/live/`) against `replay` and the FoV guard's blend: `live servo` on
//! a recording read as fast as it is processed re-acquires frame for frame as `replay` does
//! (the same rows on `occlusion-hold-recover`, which holds on frames 5–8 and recovers on 9),
//! and `--fov-blend T` decays the phase-1 twist by e^(−Δt/T) with Δt the measured interval
//! between the frames' stamps, not a nominal period.

mod common;

use assert_cmd::Command;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn seq(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("datasets/sequences")
        .join(name)
}

fn vs3d() -> Command {
    let mut c = Command::cargo_bin("vs3d").unwrap();
    c.timeout(Duration::from_secs(300));
    c
}

/// `live servo` on `occlusion-hold-recover` recovers where `replay` does (frame 9), with the
/// same rows in every replay column (live.csv adds `latency_ms`).
#[test]
fn live_recovers_from_the_occlusion_where_replay_does() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("occlusion-hold-recover");
    vs3d()
        .arg("replay")
        .arg(&s)
        .arg("--out")
        .arg(dir.path().join("replay"))
        .arg("--no-plots")
        .assert()
        .success();
    vs3d()
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", s.display()))
        .arg("--target")
        .arg(&s)
        .arg("--out")
        .arg(dir.path().join("live"))
        .assert()
        .success();
    let (rh, replay) = common::csv_table(&dir.path().join("replay/replay.csv"));
    let (lh, live) = common::csv_table(&dir.path().join("live/live.csv"));
    assert_eq!(&lh[..rh.len()], &rh[..]);
    assert_eq!(lh.last().map(String::as_str), Some("latency_ms"));
    let state = rh.iter().position(|h| h == "state").unwrap();
    let states: Vec<&str> = live.iter().map(|r| r[state].as_str()).collect();
    assert_eq!(states.len(), 16);
    assert!(states[5..9].iter().all(|s| *s == "holding"), "{states:?}");
    assert_eq!(states[9], "reacquired", "{states:?}");
    assert!(states[10..].iter().all(|s| *s == "tracking"), "{states:?}");
    assert_eq!(live.len(), replay.len());
    for (l, r) in live.iter().zip(&replay) {
        assert_eq!(&l[..r.len()], &r[..], "live row differs from replay's");
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("live/live.json")).unwrap()).unwrap();
    assert_eq!(summary["holding_frames"], 4);
    // One attempt per held frame (5–9, inline), the last one adding the 191 features (one per
    // reference keypoint and place: SIFT's second orientation of a point is not a new feature).
    assert_eq!(summary["reacquisition"]["attempts"], 5);
    assert_eq!(summary["reacquisition"]["successes"], 1);
    assert_eq!(summary["reacquisition"]["added"], 191);
}

/// Twists `(vx, vy, vz, wx, wy, wz)` and stamps of a live.csv.
fn twists(path: &Path) -> Vec<(f64, [f64; 6])> {
    let (h, rows) = common::csv_table(path);
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let (t, vx) = (col("t"), col("vx"));
    rows.iter()
        .map(|r| {
            let mut w = [0.0; 6];
            for (i, x) in w.iter_mut().enumerate() {
                *x = r[vx + i].parse().unwrap();
            }
            (r[t].parse().unwrap(), w)
        })
        .collect()
}

/// On a recording of the FoV guard's recovery (phase 2 from about t = 4.8 s), `--fov-blend T`
/// keeps the twist continuous at the switch and then decays the difference to the law by
/// e^(−Δt/T) per frame, Δt from the stamps: with the recording's stamps doubled (its nominal
/// rate unchanged) the decay per frame is e^(−0.4/T), not e^(−0.2/T).
#[test]
fn fov_blend_decays_by_the_measured_frame_interval() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    vs3d()
        .args(["record", "--scene"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/scenes/central_object.json"))
        .args([
            "--axis",
            "0,0,1",
            "--angle",
            "40",
            "--translation=0.3,0.18,-0.1",
        ])
        .args(["--pivot", "centroid", "--lambda", "0.5", "--fov-guard"])
        .args(["--dt", "0.2", "--duration", "6", "--out"])
        .arg(&rec)
        .assert()
        .success();
    // The stamps doubled: frames 0.4 s apart, the manifest's fps (5) as it was.
    let manifest = rec.join("sequence.json");
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    for f in m["frames"].as_array_mut().unwrap() {
        let t = f["t"].as_f64().unwrap();
        f["t"] = (2.0 * t).into();
    }
    std::fs::write(&manifest, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    let run = |blend: &str| {
        let out = dir.path().join(format!("blend-{blend}"));
        vs3d()
            .args(["live", "servo", "--source"])
            .arg(format!("dataset:{}", rec.display()))
            .arg("--target")
            .arg(&rec)
            .args(["--fov-guard", "--fov-blend", blend])
            .args(["--max-linear", "10", "--max-angular", "10000", "--out"])
            .arg(&out)
            .assert()
            .success();
        twists(&out.join("live.csv"))
    };
    let (switch, blend) = (run("0"), run("1"));
    assert_eq!(switch.len(), blend.len());
    // The first frame where they differ is the first of phase 2.
    let k = (0..switch.len())
        .find(|&i| switch[i].1 != blend[i].1)
        .expect("phase 2 within the recording");
    assert!(k > 3 && k + 3 < switch.len(), "switch at frame {k}");
    // Continuous at the switch: the blended twist is the last phase-1 twist.
    assert_eq!(blend[k].1, blend[k - 1].1);
    // The paper's switch jumps there (ω appears).
    let w = |t: &[f64; 6]| (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt();
    assert!(w(&switch[k].1) > 0.1 && w(&blend[k - 1].1) < 1e-9);
    // Then the difference to the law shrinks by e^(−Δt/T) per frame (the law is the same
    // in both runs: a recording is open loop), Δt = 0.4 s from the stamps.
    for i in k + 1..k + 3 {
        let dt = blend[i].0 - blend[i - 1].0;
        assert!((dt - 0.4).abs() < 1e-5, "stamps {dt}");
        for c in 0..6 {
            let (d1, d0) = (
                blend[i].1[c] - switch[i].1[c],
                blend[i - 1].1[c] - switch[i - 1].1[c],
            );
            if d0.abs() < 1e-4 {
                continue;
            }
            let ratio = d1 / d0;
            assert!(
                (ratio - (-0.4f64).exp()).abs() < 1e-4,
                "frame {i}, component {c}: decay {ratio}, e^(-0.4) = {}",
                (-0.4f64).exp()
            );
        }
    }
}

/// `--fov-blend` without `--fov-guard` is a usage error (exit 2), before anything is sent.
#[test]
fn fov_blend_needs_the_guard() {
    let s = seq("occlusion-hold-recover");
    let o = vs3d()
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", s.display()))
        .arg("--target")
        .arg(&s)
        .args(["--fov-blend", "0.5"])
        .assert()
        .code(2)
        .get_output()
        .clone();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--fov-guard"), "{e}");
}
