//! The command line run in-process, for the Python package (`python/`): the same parse (clap,
//! `--config` expansion) and the same functions as the `vs3d` binary, with what the command
//! prints kept in memory ([`super::out::capture`]) instead of written to the process's streams.
//! Nothing here prints, exits or panics on bad input: every failure is an [`ApiError`] with the
//! message the CLI would print after `error: `.

use super::args::LawArgs;
use clap::Parser;
use nalgebra::Vector3;

/// Why a command did not run to its end.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// A flag the command does not have, a bad value, a missing required flag (clap's message,
    /// with its usage line).
    #[error("{0}")]
    Usage(String),
    /// A file the command was given does not exist.
    #[error("{0}")]
    NotFound(String),
    /// A stop signal ended the run (its exit code, 128 + the signal).
    #[error("{0}")]
    Interrupted(String, i32),
    /// Anything else the CLI reports as `error: …` (exit 1).
    #[error("{0}")]
    Failed(String),
}

/// A command that ran: its exit code (0, or the command's own non-zero code for a run that
/// finished without reaching its goal, e.g. 3 for a `simulate` stopped early) and what it printed.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

/// The [`ApiError`] of an error returned by a command: the CLI's message (`{e:#}`), classified
/// by the first cause that says more (a missing file, a stop signal).
fn classify(e: anyhow::Error) -> ApiError {
    let msg = format!("{e:#}");
    for c in e.chain() {
        if let Some(i) = c.downcast_ref::<vs3d::robot::signals::Interrupted>() {
            return ApiError::Interrupted(msg, i.exit_code());
        }
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            if io.kind() == std::io::ErrorKind::NotFound {
                return ApiError::NotFound(msg);
            }
        }
    }
    // Inputs checked by `vs3d::inputs` carry its text instead of the io::Error.
    if msg.contains(vs3d::inputs::MISSING) {
        return ApiError::NotFound(msg);
    }
    ApiError::Failed(msg)
}

/// Run `vs3d ARGV…` (without the program name) as the binary does, on this thread. A panic in
/// the command (a bug) becomes [`ApiError::Failed`] instead of crossing into the caller.
pub fn run(argv: Vec<String>) -> Result<Outcome, ApiError> {
    let argv: Vec<std::ffi::OsString> = std::iter::once("vs3d".into())
        .chain(argv.into_iter().map(Into::into))
        .collect();
    let argv = super::expand_config(argv).map_err(classify)?;
    let cli =
        super::Cli::try_parse_from(argv).map_err(|e| ApiError::Usage(e.render().to_string()))?;
    let (r, printed) = super::out::capture(|| {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| cli.run()))
    });
    match r {
        Ok(Ok(code)) => Ok(Outcome {
            code,
            stdout: printed.stdout,
            stderr: printed.stderr,
        }),
        Ok(Err(e)) => Err(classify(e)),
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into());
            Err(ApiError::Failed(format!(
                "internal error (a bug in vs3d, please report it): {what}"
            )))
        }
    }
}

/// The law's flags, as `diagnose` and `simulate` spell them.
#[derive(Debug, Parser)]
#[command(name = "law", no_binary_name = true)]
struct LawFlags {
    #[command(flatten)]
    law: LawArgs,
}

/// Eq. (9) (or the chosen interaction matrix and gain): the twist `[v; ω]` for the current
/// features `current` matched by order to `target`. `flags` are `--lambda`, `--interaction`
/// and `--adaptive-gain` as on the command line; the points are checked as `diagnose` checks
/// them (finite, in front of the camera, at least 3 and not collinear).
pub fn law(
    target: &[[f64; 3]],
    current: &[[f64; 3]],
    flags: Vec<String>,
) -> Result<[f64; 6], ApiError> {
    let f = LawFlags::try_parse_from(flags).map_err(|e| ApiError::Usage(e.render().to_string()))?;
    let law = f.law.law().map_err(classify)?;
    let v = |p: &[[f64; 3]]| p.iter().map(|x| Vector3::from(*x)).collect::<Vec<_>>();
    let fs = vs3d::features::FeatureSet::from_matched(v(current), v(target))
        .map_err(|e| ApiError::Failed(format!("invalid feature pair: {e}")))?;
    let tw = law
        .twist(&fs.current, &fs.target)
        .map_err(|e| ApiError::Failed(e.to_string()))?;
    Ok(tw.to_array())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_runs_with_its_output_captured() {
        let o = run(vec![
            "simulate".into(),
            "--geometry".into(),
            "--duration".into(),
            "2".into(),
            "--json".into(),
        ])
        .unwrap();
        assert_eq!(o.code, 0);
        let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
        assert_eq!(v["mode"], "geometry");
        // The default start (178°) is near an undesired equilibrium: its slow-start warning
        // was captured too, not printed.
        assert!(o.stderr.contains("warning:"), "{}", o.stderr);
    }

    #[test]
    fn errors_are_classified_with_the_cli_message() {
        match run(vec!["simulate".into(), "--no-such-flag".into()]) {
            Err(ApiError::Usage(m)) => assert!(m.contains("--no-such-flag"), "{m}"),
            r => panic!("{r:?}"),
        }
        match run(vec![
            "diagnose".into(),
            "--target".into(),
            "/nonexistent/t.json".into(),
            "--current".into(),
            "/nonexistent/c.json".into(),
        ]) {
            Err(ApiError::NotFound(m)) => {
                assert!(
                    m.contains("cannot read points file /nonexistent/t.json"),
                    "{m}"
                )
            }
            r => panic!("{r:?}"),
        }
        match run(vec![
            "simulate".into(),
            "--geometry".into(),
            "--lambda".into(),
            "-1".into(),
        ]) {
            Err(ApiError::Failed(m)) => assert!(m.contains("λ"), "{m}"),
            r => panic!("{r:?}"),
        }
    }

    #[test]
    fn the_law_equals_diagnose_twist() {
        let t = [
            [0.1, 0.0, 0.5],
            [0.0, 0.1, 0.6],
            [-0.1, -0.05, 0.55],
            [0.05, -0.1, 0.5],
        ];
        let c: Vec<[f64; 3]> = t.iter().map(|p| [p[0] + 0.01, p[1], p[2] + 0.02]).collect();
        let tw = law(&t, &c, vec!["--lambda".into(), "0.5".into()]).unwrap();
        // A pure translation p: e = s − s* = p at every point, L = [−I, [s]×] gives L⁺e =
        // [−p; 0], so v = λ p and ω = 0 (a static point moves as ṡ = −v − ω × s = −λ e).
        let want = [0.5 * 0.01, 0.0, 0.5 * 0.02, 0.0, 0.0, 0.0];
        for (a, b) in tw.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{tw:?} vs {want:?}");
        }
        match law(&t, &c[..2], vec![]) {
            Err(ApiError::Failed(m)) => assert!(m.contains("invalid feature pair"), "{m}"),
            r => panic!("{r:?}"),
        }
        match law(&t, &c, vec!["--adaptive-gain".into(), "0.1,1,3".into()]) {
            Err(ApiError::Usage(m)) => assert!(m.contains("adaptive"), "{m}"),
            r => panic!("{r:?}"),
        }
    }
}
