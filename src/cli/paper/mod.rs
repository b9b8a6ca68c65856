//! `vs3d paper`: regenerate the paper's figures and claims from fresh runs, in-process, into
//! `DIR/report.md` (relative image links), `DIR/report.html` (self-contained) and the PNGs.
//!
//! Every run is a `vs3d simulate` (or `basin`) command line: the report parses that very
//! command with the subcommand's own clap parser and calls the same library functions, so the
//! command printed next to each figure reproduces it exactly (each run also writes its usual
//! `trajectory.csv`, `summary.json` and plots under `DIR/runs/NAME`). One file per figure
//! group (`fig1.rs` … `beyond.rs`, listed in [`stages`]); the starts are built by
//! `scenario.rs`, the runs one stage keeps for another are carried in [`Ctx::kept`]
//! (`kept.rs`), shared helpers are in `common.rs`, the table and Markdown helpers in `text.rs`.

mod beyond;
mod claims;
mod common;
mod ctx;
mod equations;
mod fig1;
mod fig3;
mod fig4;
mod fig6;
mod fov;
mod kept;
mod prop3;
pub(crate) mod scenario;
mod section3;
mod text;
mod variants;

use anyhow::Context;
use clap::Args;
pub(crate) use ctx::{Budget, Ctx};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Regenerate the paper's evidence (Figs. 1, 3, 4, 6–9, Proposition 3, eqs. 27–33) from fresh
/// runs, with a paper-vs-vs3d table and verdicts, the command behind every figure and, beyond
/// the paper, D435i-noise/re-acquisition runs and a λ·dt sweep. Writes DIR/report.md,
/// DIR/report.html (self-contained) and the PNG figures.
#[derive(Debug, Args)]
pub struct Paper {
    /// Output directory (created).
    #[arg(long)]
    out: PathBuf,
    /// Fewer samples and shorter vision runs (well under 90 s on 2 cores); the figures are the
    /// same, the vision runs stop early.
    #[arg(long)]
    quick: bool,
    /// Seed of the random parts (cloud, basin, noise).
    #[arg(long, default_value = "1")]
    seed: u64,
}

/// One stage of the report: a figure group or a set of claims.
pub(crate) struct Stage {
    pub name: &'static str,
    pub run: fn(&mut Ctx) -> anyhow::Result<()>,
    /// Runs it keeps in [`Ctx::kept`] for later stages.
    pub keeps: &'static [&'static str],
    /// Runs of earlier stages it reads from [`Ctx::kept`].
    pub needs: &'static [&'static str],
}

/// Check that every run a stage reads from [`Ctx::kept`] is kept by an earlier stage, and that
/// no two stages keep the same name.
fn check_order(stages: &[Stage]) -> anyhow::Result<()> {
    let mut kept: Vec<&str> = Vec::new();
    for s in stages {
        for n in s.needs {
            anyhow::ensure!(
                kept.contains(n),
                "internal: stage “{}” needs run {n}, which no earlier stage keeps",
                s.name
            );
        }
        for k in s.keeps {
            anyhow::ensure!(!kept.contains(k), "internal: run {k} is kept twice");
            kept.push(k);
        }
    }
    Ok(())
}

/// The stages in the order they run (and appear in the report).
pub(crate) fn stages() -> Vec<Stage> {
    let st = |name, run, keeps, needs| Stage {
        name,
        run,
        keeps,
        needs,
    };
    vec![
        st("Fig. 1: rigid-displacement cloud", fig1::fig1, &[], &[]),
        st(
            "Fig. 3: 178° geometric and vision",
            fig3::fig3,
            fig3::KEEPS,
            &[],
        ),
        st(
            "Fig. 4: 170°, 160°, 180°, 122°",
            fig4::fig4,
            fig4::KEEPS,
            fig4::NEEDS,
        ),
        st(
            "Fig. 6: image plane, swept region",
            fig6::fig6,
            fig6::KEEPS,
            &[],
        ),
        st("Figs. 7–9: FoV violation and recovery", fov::fig7, &[], &[]),
        st("Proposition 3: basin Monte-Carlo", prop3::prop3, &[], &[]),
        st("Eqs. (13), (27)–(33)", equations::equations, &[], &[]),
        st(
            "Claims: Lemma 1, Props. 1–2, Section III-A, two slips",
            claims::claims,
            &[],
            claims::NEEDS,
        ),
        st(
            "Beyond: D435i noise, re-acquisition",
            beyond::noise,
            &[],
            beyond::NOISE_NEEDS,
        ),
        st("Beyond: λ·dt sweep", beyond::lambda_sweep, &[], &[]),
        st(
            "Beyond: interaction matrix and gain",
            variants::variants,
            &[],
            &[],
        ),
    ]
}

impl Paper {
    pub fn run(self) -> anyhow::Result<i32> {
        let t0 = Instant::now();
        super::args::ensure_dir(&self.out)?;
        super::args::ensure_dir(&self.out.join("runs"))?;
        let mut ctx = Ctx {
            out: self.out.clone(),
            quick: self.quick,
            seed: self.seed,
            budget: Budget::of(self.quick),
            md: String::new(),
            rows: Vec::new(),
            commands: Vec::new(),
            timings: Vec::new(),
            kept: kept::Kept::default(),
        };
        let stages = stages();
        check_order(&stages)?;
        let pb = indicatif::ProgressBar::new(stages.len() as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} stages  {elapsed}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        let mut body = String::new();
        for Stage { name, run, .. } in stages {
            pb.set_message(name);
            let ts = Instant::now();
            ctx.md.clear();
            run(&mut ctx).with_context(|| format!("stage “{name}”"))?;
            body.push_str(&ctx.md);
            ctx.timings
                .push((name.to_string(), ts.elapsed().as_secs_f64()));
            pb.inc(1);
        }
        pb.finish_and_clear();
        let total = t0.elapsed().as_secs_f64();
        let md = ctx::assemble(&ctx, &body, total);
        write_report(&self.out, &md)?;
        outln!(
            "report: {} and {} ({} rows, {:.1} s)",
            self.out.join("report.md").display(),
            self.out.join("report.html").display(),
            ctx.rows.len(),
            total
        );
        Ok(0)
    }
}

fn write_report(dir: &Path, md: &str) -> anyhow::Result<()> {
    vs3d::report::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    let html = vs3d::report::markdown::to_html(md, "vs3d paper report", &|src| {
        std::fs::read(dir.join(src)).ok()
    });
    vs3d::report::write_atomic(&dir.join("report.html"), html.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_needed_run_is_kept_by_an_earlier_stage() {
        check_order(&stages()).unwrap();
        // The check is real: Fig. 4 before Fig. 3 fails, naming what is missing.
        let mut s = stages();
        s.swap(1, 2);
        let e = check_order(&s).unwrap_err().to_string();
        assert!(e.contains("needs run 178"), "{e}");
    }
}
