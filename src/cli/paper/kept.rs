//! The runs one stage keeps for later stages, carried in [`super::Ctx`].
//!
//! Each stage declares the runs it keeps and the runs it needs ([`super::Stage`]); a unit test
//! checks that every needed run is kept by an earlier stage, so the order of the stages is
//! stated and checked, not hidden.

use anyhow::Context;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use vs3d::trace::{FeatureTrack, Sample};

/// A geometric run: initial and target points, samples, dt and summary.
#[derive(Clone)]
pub struct Geom {
    pub initial: Vec<Vector3<f64>>,
    pub target: Vec<Vector3<f64>>,
    pub samples: Vec<Sample>,
    pub dt: f64,
    pub summary: vs3d::sim::Summary,
}

impl Geom {
    pub fn of(r: &super::super::simulate::GeometryRun) -> Self {
        Geom {
            initial: r.initial.clone(),
            target: r.target.clone(),
            samples: r.result.samples.clone(),
            dt: r.summary["dt"].as_f64().unwrap_or(1.0 / 30.0),
            summary: r.result.summary.clone(),
        }
    }

    pub fn inflections(&self) -> &[f64] {
        &self.summary.inflection_times
    }
}

/// A vision run: samples, inflection times, final pose error, matched points, tracks and the
/// control period.
#[derive(Clone)]
pub struct Vision {
    pub samples: Vec<Sample>,
    pub tracks: Vec<FeatureTrack>,
    pub dt: f64,
    pub inflections: Vec<f64>,
    /// Final pose error (deg, m).
    pub pose: (f64, f64),
    pub initial: Vec<Vector3<f64>>,
    pub target: Vec<Vector3<f64>>,
}

impl Vision {
    pub fn of(r: &vs3d::sim::vision::VisionResult) -> Self {
        let dt = match r.samples.as_slice() {
            [a, b, ..] if b.t > a.t => b.t - a.t,
            _ => 1.0 / 30.0,
        };
        Vision {
            samples: r.samples.clone(),
            tracks: r.tracks.clone(),
            dt,
            inflections: r.summary.base.inflection_times.clone(),
            pose: (r.summary.final_pose_error_deg, r.summary.final_pose_error_m),
            initial: r.initial_points.clone(),
            target: r.target_points.clone(),
        }
    }
}

/// The kept runs by name.
#[derive(Default)]
pub struct Kept {
    geom: BTreeMap<&'static str, Geom>,
    vision: BTreeMap<&'static str, Vision>,
}

impl Kept {
    pub fn keep_geom(&mut self, name: &'static str, r: &super::super::simulate::GeometryRun) {
        self.geom.insert(name, Geom::of(r));
    }

    pub fn keep_vision(&mut self, name: &'static str, r: &vs3d::sim::vision::VisionResult) {
        self.vision.insert(name, Vision::of(r));
    }

    pub fn geom(&self, name: &str) -> anyhow::Result<&Geom> {
        self.geom.get(name).with_context(|| {
            format!("internal: geometric run {name} was not kept by an earlier stage")
        })
    }

    pub fn vision(&self, name: &str) -> anyhow::Result<&Vision> {
        self.vision.get(name).with_context(|| {
            format!("internal: vision run {name} was not kept by an earlier stage")
        })
    }
}
