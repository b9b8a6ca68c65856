//! `vs3d diagnose`: the law, projections, rigid fit, equilibria, slow-start and FoV for one pair.

use super::args::*;
use anyhow::Context;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use vs3d::analysis::variants::ChoiceEquilibrium;
use vs3d::analysis::{equilibria, slow_start, Equilibrium, SlowStart};
use vs3d::control::projection_norms;
use vs3d::features::FeatureSet;
use vs3d::fov;
use vs3d::fov::FovReport;
use vs3d::geometry::RigidFit;

/// Diagnose one current/target feature pair: twist of the law (9), ‖e‖, ‖e_I‖, ‖e_N‖, the rigid
/// fit s ≈ R s* + p (11), the three undesired equilibria (13)–(16), a slow-start warning
/// (Section II-C) and the FoV condition (Section III-A).
#[derive(Debug, Args)]
pub struct Diagnose {
    /// Target features s* (JSON points file).
    #[arg(long)]
    target: PathBuf,
    /// Current features s (JSON points file, matched to the target by order).
    #[arg(long)]
    current: PathBuf,
    #[command(flatten)]
    law: LawArgs,
    /// Camera preset for the FoV analysis.
    #[arg(long, default_value = "d435i")]
    camera: String,
    /// Margin in pixels kept from the image border by the FoV condition.
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    margin: f64,
    /// Print one JSON object instead of the readable report.
    #[arg(long)]
    json: bool,
}

/// Everything `diagnose` reports, computed once; printed as JSON or as text.
struct Diagnosis {
    n: usize,
    law: vs3d::control::Law,
    twist: vs3d::control::Twist,
    /// ‖e‖, ‖e_I‖, ‖e_N‖.
    norms: (f64, f64, f64),
    fit: RigidFit,
    eqs: [Equilibrium; 3],
    slow: SlowStart,
    per_choice: Vec<(vs3d::control::Interaction, Vec<ChoiceEquilibrium>)>,
    fov: FovReport,
    margin: f64,
}

impl Diagnose {
    pub fn run(self) -> anyhow::Result<i32> {
        let d = self.diagnose()?;
        if self.json {
            outln!(
                "{}",
                serde_json::to_string_pretty(&d.json(self.law.lambda))?
            );
        } else {
            d.print();
        }
        Ok(0)
    }

    fn diagnose(&self) -> anyhow::Result<Diagnosis> {
        let law = self.law.law()?;
        let k = camera(&self.camera)?;
        let target = load_points(&self.target)?;
        let current = load_points(&self.current)?;
        let fs = FeatureSet::from_matched(current, target).context("invalid feature pair")?;
        let twist = law.twist(&fs.current, &fs.target)?;
        let norms = projection_norms(&fs.current, &fs.target)?;
        let eqs = equilibria(&fs.target)?;
        // The slow start of Section II-C (its λ is the gain near the equilibrium, λ(0)); it
        // does not apply to the mean matrix (analysis::variants).
        let (fit, mut slow) = slow_start(&fs.current, &fs.target, law.gain.at(0.0), &eqs)?;
        if law.interaction == vs3d::control::Interaction::Mean {
            slow.warning = false;
            slow.message = "no slow-start warning for the mean interaction matrix: near θ = π it turns at ‖ω‖ = 2λ tan(θ/2), fastest there (Section II-C does not apply)".into();
        }
        let per_choice = vs3d::control::Interaction::ALL
            .iter()
            .map(|&k| {
                let l = vs3d::control::Law {
                    interaction: k,
                    gain: law.gain,
                };
                vs3d::analysis::variants::equilibria_for(&l, &fs.target).map(|e| (k, e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Diagnosis {
            n: fs.len(),
            law,
            twist,
            norms,
            fit,
            eqs,
            slow,
            per_choice,
            fov: fov::analyse(&k, &fs.current, &fs.target, self.margin),
            margin: self.margin,
        })
    }
}

impl Diagnosis {
    fn json(&self, lambda: f64) -> serde_json::Value {
        let (en, ei, enn) = self.norms;
        let fit = &self.fit;
        json!({
            "n": self.n,
            "lambda": lambda,
            "law": self.law,
            "twist": self.twist.to_array(),
            "error_norm": en,
            "e_I_norm": ei,
            "e_N_norm": enn,
            "rigid": {
                "rotation_angle_deg": fit.angle.to_degrees(),
                "rotation_axis": arr(&fit.axis),
                "translation": arr(fit.cur_from_des.trans()),
                "rms_residual": fit.rms_residual,
            },
            "equilibria": self.eqs.iter().map(|e| json!({
                "name": e.name.to_string(),
                "axis": e.axis,
                "eigenvalue": e.eigenvalue,
                "error_norm": e.error_norm,
                "translation": e.translation,
                "kind": e.kind,
            })).collect::<Vec<_>>(),
            "slow_start": self.slow,
            "equilibria_per_interaction": self.per_choice.iter().map(|(k, e)| json!({
                "interaction": k.name(), "equilibria": e,
            })).collect::<Vec<_>>(),
            "fov": self.fov,
        })
    }

    fn print(&self) {
        self.print_law();
        self.print_equilibria();
        outln!(
            "{}{}",
            if self.slow.warning { "WARNING: " } else { "" },
            self.slow.message
        );
        outln!();
        self.print_fov();
    }

    /// The twist, the error norms and the rigid fit.
    fn print_law(&self) {
        let (tw, fit) = (&self.twist, &self.fit);
        let (en, ei, enn) = self.norms;
        let t = tw.to_array();
        outln!(
            "vs3d diagnose — {} matched features, law: {}",
            self.n,
            self.law.describe()
        );
        outln!();
        outln!(
            "twist           v = [{:+.5}, {:+.5}, {:+.5}] m/s   ω = [{:+.5}, {:+.5}, {:+.5}] rad/s",
            t[0],
            t[1],
            t[2],
            t[3],
            t[4],
            t[5]
        );
        outln!(
            "                ‖v‖ = {:.2} cm/s, ‖ω‖ = {:.3} °/s",
            tw.v.norm() * 100.0,
            tw.w.norm().to_degrees()
        );
        outln!("error           ‖e‖ = {en:.6} m   ‖e_I‖ = {ei:.6} m   ‖e_N‖ = {enn:.6} m");
        outln!(
            "rigid fit (11)  θ = {:.3}°  r = [{:+.4}, {:+.4}, {:+.4}]  p = [{:+.4}, {:+.4}, {:+.4}] m  RMS residual = {:.3} mm",
            fit.angle.to_degrees(), fit.axis.x, fit.axis.y, fit.axis.z,
            fit.cur_from_des.trans().x, fit.cur_from_des.trans().y, fit.cur_from_des.trans().z, fit.rms_residual * 1e3
        );
        outln!();
    }

    /// The three undesired equilibria, and their kinds under each interaction matrix.
    fn print_equilibria(&self) {
        outln!("undesired equilibria (13)–(16), θ̂ = π, r̂ eigenvector of M̂:");
        for e in &self.eqs {
            outln!(
                "  {}  μ = {:.6e} m²  r̂ = [{:+.4}, {:+.4}, {:+.4}]  ‖ê‖ = {:.6} m  ({})",
                e.name,
                e.eigenvalue,
                e.axis[0],
                e.axis[1],
                e.axis[2],
                e.error_norm,
                e.kind.describe()
            );
        }
        outln!();
        outln!(
            "the same equilibria under each interaction matrix (kinds from the linearised loop):"
        );
        for (k, es) in &self.per_choice {
            let mark = if *k == self.law.interaction { "*" } else { " " };
            let kinds: Vec<String> = es
                .iter()
                .map(|e| format!("{}: {}", e.name, e.kind))
                .collect();
            let slow_txt = if es.iter().all(|e| e.slow_start) {
                "slow start near them"
            } else {
                "no slow start"
            };
            outln!("  {mark}{:<8} {}; {slow_txt}", k.name(), kinds.join(", "));
        }
        outln!();
    }

    /// The FoV condition of Section III-A.
    fn print_fov(&self) {
        let f = &self.fov;
        let yn = |b: bool| if b { "yes" } else { "NO" };
        let mm = |m: Option<f64>| {
            m.map(|m| format!("{m:+.1} px"))
                .unwrap_or_else(|| "sphere reaches the camera plane".into())
        };
        outln!("FoV (Section III-A, margin {} px):", self.margin);
        outln!(
            "  every current feature in the image:  {}  (min margin {})",
            yn(f.features_in_image),
            mm(f.features_margin_px)
        );
        outln!(
            "  initial ellipse (42) inside:         {}  ({})",
            yn(f.initial_inside),
            mm(f.initial_margin_px)
        );
        outln!(
            "  target ellipse (42) inside:          {}  ({})",
            yn(f.target_inside),
            mm(f.target_margin_px)
        );
        outln!(
            "  sufficient condition holds:          {}",
            yn(f.guaranteed)
        );
        outln!(
            "  whole swept region inside:           {}",
            yn(f.swept_inside)
        );
    }
}
