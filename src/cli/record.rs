//! `vs3d record`: run the closed-loop vision simulation and record every frame (grey image,
//! depth, ground-truth pose, commanded twist) as a vs3d dataset.

use super::args::*;
use super::common::{progress, SimArgs};
use anyhow::bail;
use clap::Args;
use vs3d::dataset::SequenceWriter;
use vs3d::sim::vision::{run_vision, FrameView, VisionConfig};

/// Record the closed-loop vision simulation as a dataset (sequence.json, rgb/, depth/).
///
/// Records into a dataset directory (`--out DIR`, required, new or empty: a recording is never
/// written over another one or over any other files):
/// `sequence.json`, `rgb/NNNNNN.png` (8-bit grey), `depth/NNNNNN.png` (16-bit, 1 mm),
/// `target/`, with the ground-truth `world_from_cam` and the commanded twist of every frame.
/// Takes the flags of `vs3d simulate` (vision mode; `--no-plots`, `--json`, `--keyframes` and
/// `--video` are ignored). Faults: the `--fault-*` flags of `simulate` damage what the loop
/// sees, and the recording holds exactly that; `--fault-drop` steps reach neither the loop nor
/// the files (gaps in the frame indices). A run that stops early (exit 3) is recorded with
/// `"complete": false` and its `stop_reason` in sequence.json; its replay is then incomplete
/// too.
#[derive(Debug, Args)]
pub struct Record {
    #[command(flatten)]
    sim: SimArgs,
}

fn vision_config(s: &SimArgs) -> anyhow::Result<VisionConfig> {
    if s.geometry {
        bail!("record needs vision mode (images): --geometry has no frames to record");
    }
    if s.target.is_some() || s.ignore_fov || s.pixel_noise > 0.0 || s.depth_noise > 0.0 {
        bail!("--target/--ignore-fov/--pixel-noise/--depth-noise apply to --geometry only");
    }
    let mut cfg = super::simulate_vision::vision_config(s)?;
    cfg.base.record_tracks = false;
    Ok(cfg)
}

impl Record {
    pub fn run(self) -> anyhow::Result<i32> {
        let s = &self.sim;
        let Some(out) = s.out.clone() else {
            bail!("record needs --out DIR (the dataset directory)")
        };
        if s.robot.robot != "none" {
            bail!("record writes a dataset and drives no robot: drop --robot (simulate and live servo stream commands)");
        }
        // Every argument is checked (and the scene loaded) before anything is created.
        vs3d::dataset::writer::check_new_recording_dir(&out)?;
        let cfg = vision_config(s)?;
        let k = cfg.base.camera;
        let v = &s.vision;
        let steps = super::common::checked_steps(s)?;
        let (renderer, world_from_des) = super::simulate_vision::scene(v)?;
        let recording = serde_json::json!({
            "by": format!("vs3d record {}", env!("CARGO_PKG_VERSION")),
            "angle_deg": s.angle, "axis": s.axis, "translation": s.translation,
            "pivot": format!("{:?}", s.pivot).to_lowercase(),
            "lambda": s.law.lambda, "dt": s.dt, "duration": s.duration,
            "interaction": vs3d::control::Interaction::from(s.law.interaction).name(),
            "adaptive_gain": s.law.adaptive_gain.map(|g| [g.at_zero, g.at_infinity, g.slope_at_zero]),
            "fov_guard": s.fov_guard, "margin_px": s.margin,
            "max_linear": s.max_linear, "max_angular_deg": s.max_angular,
            "detector": clap::ValueEnum::to_possible_value(&v.detector).map(|p| p.get_name().to_string()).unwrap_or_default(), "ratio": v.ratio, "max_keypoints": v.max_keypoints,
            "ransac_mm": v.ransac_mm, "consistency_mm": v.consistency_mm, "fb_gate": v.fb_gate,
            "klt_window": v.klt_window, "klt_levels": v.klt_levels, "border": v.border,
            "d435i_noise": v.d435i_noise, "seed": s.seed,
            "scene": v.scene.as_ref().map(|p| p.display().to_string()),
            "faults": {"dropped_steps": &cfg.faults.dropped, "in_loop": &cfg.faults},
        });
        ensure_dir(&out)?;
        let mut writer = SequenceWriter::create(&out, k, 1.0 / s.dt, Some(recording))?;
        let pb = progress(steps as u64 + 1, "frames");
        let res = {
            let mut sink = |f: &FrameView| -> Result<(), vs3d::sim::SimError> {
                pb.set_position(f.step as u64);
                let err =
                    |e: vs3d::dataset::DatasetError| vs3d::sim::SimError::Invalid(e.to_string());
                if f.step == 0 {
                    writer
                        .write_target(f.target_grey, f.target_depth, Some(&f.world_from_target))
                        .map_err(err)?;
                }
                let step = f.step as u64;
                let twist = f.sample.map(|s| s.twist);
                writer
                    .push(step, f.t, f.grey, f.depth, Some(&f.world_from_cam), twist)
                    .map_err(err)
            };
            run_vision(&cfg, &renderer, &world_from_des, &mut sink)
        };
        pb.finish_and_clear();
        let res = res?;
        let sm = &res.summary;
        let n = writer.frames_written();
        // A run that stopped early is recorded as incomplete (replay then says so).
        let manifest = if sm.base.completed {
            writer.finish()?
        } else {
            writer.finish_incomplete(
                sm.base
                    .stop_reason
                    .as_deref()
                    .unwrap_or("the run stopped early"),
            )?
        };
        outln!("recorded:         {n} frames into {}", out.display());
        outln!("manifest:         {}", manifest.display());
        outln!("closed loop:      ‖e‖ {:.6} m → {:.3e} m, final pose error {:.3}° / {:.2} mm (ground truth)", sm.base.initial_error_norm, sm.base.final_error_norm, sm.final_pose_error_deg, sm.final_pose_error_m * 1e3);
        if let Some(r) = &sm.base.stop_reason {
            outln!("STOPPED:          {r}");
        }
        Ok(if sm.base.completed { 0 } else { 3 })
    }
}
