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
mod equations;
mod fig1;
mod fig3;
mod fig4;
mod fig6;
mod fov;
mod kept;
mod prop3;
pub(crate) mod scenario;
mod text;
mod variants;

use super::common::SimArgs;
use anyhow::Context;
use clap::{Args, Parser};
use scenario::Scenario;
use std::path::{Path, PathBuf};
use std::time::Instant;
use text::Row;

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

/// Sizes of the runs, by mode.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Budget {
    pub cloud: usize,
    pub basin_trials: usize,
    /// Vision-loop durations (s): Fig. 3, Fig. 6 (122°), the noisy runs, the Fig. 8 pair
    /// (0 = skipped).
    pub vision_fig3: f64,
    pub vision_122: f64,
    pub vision_noise: f64,
    pub vision_fig8: f64,
}

impl Budget {
    fn of(quick: bool) -> Self {
        if quick {
            Budget {
                cloud: 10_000,
                basin_trials: 2_000,
                vision_fig3: 12.0,
                vision_122: 8.0,
                vision_noise: 6.0,
                vision_fig8: 0.0,
            }
        } else {
            Budget {
                cloud: 60_000,
                basin_trials: 10_000,
                vision_fig3: 60.0,
                vision_122: 40.0,
                vision_noise: 30.0,
                vision_fig8: 15.0,
            }
        }
    }
}

/// A `simulate` command line parsed by `simulate`'s own flags.
#[derive(Debug, Parser)]
#[command(name = "vs3d simulate")]
struct SimulateLine {
    #[command(flatten)]
    args: SimArgs,
}

/// A `basin` command line parsed by `basin`'s own flags.
#[derive(Debug, Parser)]
#[command(name = "vs3d basin")]
struct BasinLine {
    #[command(flatten)]
    args: super::basin::Basin,
}

/// What the stages share: the output directory, the Markdown being written, the table, the
/// commands and the stage timings.
pub(crate) struct Ctx {
    pub out: PathBuf,
    pub quick: bool,
    pub seed: u64,
    pub budget: Budget,
    pub md: String,
    pub rows: Vec<Row>,
    /// `(figure, command)` in the order run.
    pub commands: Vec<(String, String)>,
    pub timings: Vec<(String, f64)>,
    /// Runs kept by one stage for later ones (each stage's `keeps`/`needs`).
    pub kept: kept::Kept,
}

impl Ctx {
    /// `DIR/rel` as a string for a command line.
    pub fn path(&self, rel: &str) -> String {
        self.out.join(rel).display().to_string()
    }

    /// Parse `vs3d simulate ARGS --out DIR/runs/NAME` and return the parsed flags, recording
    /// the command under `figure`.
    fn simulate_line(
        &mut self,
        figure: &str,
        name: &str,
        args: &[String],
    ) -> anyhow::Result<SimArgs> {
        let out = self.path(&format!("runs/{name}"));
        let mut argv: Vec<String> = vec!["vs3d simulate".into()];
        argv.extend(args.iter().cloned());
        argv.push("--out".into());
        argv.push(out);
        let mut a = SimulateLine::try_parse_from(&argv)
            .with_context(|| format!("internal: the command of {figure} does not parse"))?
            .args;
        a.quiet = true;
        self.commands.push((figure.into(), text::shell_line(&argv)));
        Ok(a)
    }

    /// Run a `simulate --geometry` command in-process.
    pub fn geometry(
        &mut self,
        figure: &str,
        name: &str,
        sc: &Scenario,
    ) -> anyhow::Result<super::simulate::GeometryRun> {
        let mut full = vec!["--geometry".to_string()];
        full.extend_from_slice(sc.words());
        let a = self.simulate_line(figure, name, &full)?;
        super::simulate::run_geometry(&a).with_context(|| format!("{figure}: run {name}"))
    }

    /// Run a vision-mode `simulate` command in-process.
    pub fn vision(
        &mut self,
        figure: &str,
        name: &str,
        sc: &Scenario,
    ) -> anyhow::Result<(vs3d::sim::vision::VisionResult, serde_json::Value)> {
        let a = self.simulate_line(figure, name, sc.words())?;
        super::simulate_vision::execute(&a).with_context(|| format!("{figure}: run {name}"))
    }

    /// Run a `basin` command in-process.
    pub fn basin(
        &mut self,
        figure: &str,
        sc: &Scenario,
    ) -> anyhow::Result<vs3d::sim::basin::BasinResult> {
        let mut argv: Vec<String> = vec!["vs3d basin".into()];
        argv.extend_from_slice(sc.words());
        let b = BasinLine::try_parse_from(&argv)
            .with_context(|| format!("internal: the command of {figure} does not parse"))?
            .args;
        self.commands.push((figure.into(), text::shell_line(&argv)));
        let (cfg, target) = b.config()?;
        Ok(vs3d::sim::basin::run_basin(&cfg, &target, &|| {})?)
    }

    pub fn push(&mut self, s: &str) {
        self.md.push_str(s);
        if !s.ends_with('\n') {
            self.md.push('\n');
        }
    }

    /// An image line with its caption (path relative to DIR).
    pub fn figure(&mut self, rel: &str, caption: &str) {
        self.push(&format!("\n![{caption}]({rel})\n"));
    }

    /// The commands recorded for `figure`, as a code block.
    pub fn commands_of(&mut self, figure: &str) {
        let lines: Vec<String> = self
            .commands
            .iter()
            .filter(|(f, _)| f == figure)
            .map(|(_, c)| c.clone())
            .collect();
        if !lines.is_empty() {
            self.push(&format!(
                "\nCommands ({figure}):\n\n```sh\n{}\n```\n",
                lines.join("\n")
            ));
        }
    }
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
        let md = text::assemble(&ctx, &body, total);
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
