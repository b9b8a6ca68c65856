//! What the stages share ([`Ctx`]: the output directory, the Markdown being written, the table,
//! the commands, the runs kept for later stages), how a stage runs a `simulate`/`basin` command
//! line in-process, and the assembly of the whole report. Below the stages: they use it, it
//! does not know them (`mod.rs` lists them).

use super::super::common::SimArgs;
use super::kept;
use super::scenario::Scenario;
use super::text::{self, *};
use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;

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
    /// The vision run from a start where the FoV condition holds (Section III-A).
    pub vision_holds: f64,
}

impl Budget {
    pub fn of(quick: bool) -> Self {
        if quick {
            Budget {
                cloud: 10_000,
                basin_trials: 2_000,
                vision_fig3: 12.0,
                vision_122: 8.0,
                vision_noise: 4.0,
                vision_fig8: 0.0,
                vision_holds: 5.0,
            }
        } else {
            Budget {
                cloud: 60_000,
                basin_trials: 10_000,
                vision_fig3: 60.0,
                vision_122: 40.0,
                vision_noise: 30.0,
                vision_fig8: 15.0,
                vision_holds: 10.0,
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
    args: super::super::basin::Basin,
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
    ) -> anyhow::Result<super::super::simulate::GeometryRun> {
        let mut full = vec!["--geometry".to_string()];
        full.extend_from_slice(sc.words());
        let a = self.simulate_line(figure, name, &full)?;
        super::super::simulate::run_geometry(&a).with_context(|| format!("{figure}: run {name}"))
    }

    /// Run a vision-mode `simulate` command in-process.
    pub fn vision(
        &mut self,
        figure: &str,
        name: &str,
        sc: &Scenario,
    ) -> anyhow::Result<(vs3d::sim::vision::VisionResult, serde_json::Value)> {
        let a = self.simulate_line(figure, name, sc.words())?;
        super::super::simulate_vision::execute(&a).with_context(|| format!("{figure}: run {name}"))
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

/// The whole report: header, scene, table, the stages' sections, every command, timings.
pub fn assemble(ctx: &Ctx, body: &str, total_s: f64) -> String {
    let mode = if ctx.quick { "`--quick`" } else { "full" };
    let mut md = format!(
        "# vs3d paper report\n\nReproduction of M. Costanzo, G. De Maria, C. Natale, A. Russo, “Stability and Convergence Analysis of 3D Feature-Based Visual Servoing”, IEEE RA-L 2022, from fresh vs3d runs ({mode} mode, seed {}). **Run time of this report: {total_s:.1} s** ({} commands). Generated by `vs3d paper --out {}{}`.\n\n",
        ctx.seed,
        ctx.commands.len(),
        ctx.out.display(),
        if ctx.quick { " --quick" } else { "" }
    );
    md.push_str("## Set-up\n\n");
    md.push_str("- **Camera**: the D435i of Table I (f = 1.88 mm, l_x = 3.0732 µm, l_y = 3.0731 µm, c = (314.7, 246.49) px, 640×480 px), control period dt = 1/30 s (a 30 fps camera), twist held for dt and applied by the exact SE(3) exponential; saturation 1 m/s, 90 °/s unless stated.\n");
    md.push_str("- **Geometric runs**: the bundled 37-feature table-top target `datasets/paper_target_37.json` (the paper's Fig. 2 has 37 matched features), gain λ = 0.2 s⁻¹ (the paper does not state λ; no single λ reproduces both of its initial speeds, 2 cm/s and 0.5 °/s: see rows 1–2). Features leaving the image are lost unless stated.\n");
    md.push_str("- **Vision-in-the-loop runs**: a rendered table-top scene (five textured planes, ViSP `vpImageSimulator` with a z-buffer depth image), SIFT matching once at t = 0 with RANSAC, KLT tracking with anchoring; the paper's match-once-then-track with `--no-reacquire`, re-acquisition (vs3d's default) in the \"beyond\" runs.\n");
    md.push_str("- **eq. (11)**: `--pivot camera` is s_i(0) = R s*_i + p literally (the paper's r = z starts); `--pivot centroid` rotates about the target centroid (the 122° start, whose literal reading takes the object out of view).\n");
    md.push_str(&format!(
        "- **Seeds**: {} for the Fig. 1 cloud, the basin and the D435i noise.\n\n",
        ctx.seed
    ));
    md.push_str("## Paper vs vs3d\n\nVerdicts: **agrees**, **agrees qualitatively**, **differs**, **paper inconsistent** (the printed text or equation contradicts itself or exact computation), **not computed in quick mode** (the `--quick` run is too short to decide; the full report decides). Each verdict follows from the numeric rule printed in the *rule* column, applied to the run named in the row; the evidence column gives the numbers the rule reads.\n\n");
    md.push_str(&table(&ctx.rows));
    md.push('\n');
    md.push_str(body);
    md.push_str("\n## Every command\n\nEach figure's runs, in the order run (the report parses exactly these lines with the subcommands' own flags and runs them in-process; each writes `trajectory.csv`, `summary.json` and its plots into its `--out`).\n\n```sh\n");
    for (fig, c) in &ctx.commands {
        md.push_str(&format!("# {fig}\n{c}\n"));
    }
    md.push_str("```\n\n## Run time\n\n| stage | wall time (s) |\n|---|---:|\n");
    for (s, t) in &ctx.timings {
        md.push_str(&format!("| {} | {:.1} |\n", cell(s), t));
    }
    md.push_str(&format!("| **total** | **{total_s:.1}** |\n"));
    md
}
