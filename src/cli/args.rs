//! Shared argument parsing and loading.

use anyhow::{anyhow, bail, Context};
use nalgebra::Vector3;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use vs3d::camera::Intrinsics;
use vs3d::numfmt::Num;

/// The bundled 37-feature table-top target (like the paper's Fig. 2).
pub const PAPER_TARGET: &str = include_str!("../../datasets/paper_target_37.json");

/// Parse `X,Y,Z` into a vector (negative components allowed: `--translation=-0.01,0,-0.12`).
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected three comma-separated numbers X,Y,Z, got '{s}'"
        ));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .map_err(|_| format!("'{p}' is not a number (in '{s}')"))?;
        if !o.is_finite() {
            return Err(format!("'{p}' is not finite"));
        }
    }
    Ok(out)
}

/// Parse `A,B` into two finite numbers.
pub fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!(
            "expected two comma-separated numbers A,B, got '{s}'"
        ));
    }
    Ok([parse_finite(parts[0])?, parse_finite(parts[1])?])
}

/// Parse a finite number.
pub fn parse_finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    if !v.is_finite() {
        return Err(format!("'{s}' is not finite"));
    }
    Ok(v)
}

/// Parse a strictly positive finite number.
pub fn parse_positive(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v <= 0.0 {
        return Err(format!("must be > 0, got {}", Num(v)));
    }
    Ok(v)
}

/// `--interaction`: which interaction matrix the law inverts (ViSP's `vpServo` choices).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InteractionArg {
    /// L(s), the paper's law (9).
    Current,
    /// L(s*), constant (vpServo::DESIRED, ViSP's default).
    Desired,
    /// (L(s) + L(s*))/2 (vpServo::MEAN).
    Mean,
}

impl From<InteractionArg> for vs3d::control::Interaction {
    fn from(a: InteractionArg) -> Self {
        match a {
            InteractionArg::Current => vs3d::control::Interaction::Current,
            InteractionArg::Desired => vs3d::control::Interaction::Desired,
            InteractionArg::Mean => vs3d::control::Interaction::Mean,
        }
    }
}

/// Parse `--adaptive-gain L0,LINF,SLOPE0` (ViSP's `vpAdaptiveGain(λ0, λ∞, λ'0)`).
pub fn parse_adaptive_gain(s: &str) -> Result<vs3d::control::AdaptiveGain, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected L0,LINF,SLOPE0 (three numbers, e.g. 4,0.4,30), got {s:?}"
        ));
    }
    let mut v = [0.0; 3];
    for (x, p) in v.iter_mut().zip(&parts) {
        *x = parse_finite(p)?;
    }
    vs3d::control::AdaptiveGain::new(v[0], v[1], v[2]).map_err(|e| e.to_string())
}

/// The law's three flags, as `simulate`, `diagnose`, `basin` and the Python `law()` spell them
/// (`replay`/`live` have their own: each defaults to the recording's settings).
#[derive(Debug, Clone, clap::Args)]
pub struct LawArgs {
    /// Gain λ > 0 of the law v = −λ L⁺ e (1/s).
    #[arg(long, default_value = "0.2", value_parser = parse_finite, allow_hyphen_values = true)]
    pub lambda: f64,
    /// The interaction matrix the law inverts: current L(s) (the paper's law), desired L(s*)
    /// (constant; ViSP's default) or mean (L(s) + L(s*))/2. All three share the paper's
    /// equilibria; see the README ("Interaction matrix and gain").
    #[arg(long, value_enum, default_value_t = InteractionArg::Current)]
    pub interaction: InteractionArg,
    /// ViSP's adaptive gain λ(x) = (λ0 − λ∞) exp(−λ'0 x / (λ0 − λ∞)) + λ∞ evaluated at
    /// x = ‖L⁺e‖∞, as L0,LINF,SLOPE0 (e.g. 4,0.4,30), instead of the constant --lambda.
    #[arg(long, value_name = "L0,LINF,SLOPE0", value_parser = parse_adaptive_gain, conflicts_with = "lambda")]
    pub adaptive_gain: Option<vs3d::control::AdaptiveGain>,
}

impl LawArgs {
    /// The law of `--interaction`, `--lambda` / `--adaptive-gain`.
    pub fn law(&self) -> anyhow::Result<vs3d::control::Law> {
        law_from(self.interaction, self.lambda, self.adaptive_gain)
    }
}

/// The law from the gain flags: `--adaptive-gain` if given, else the constant `--lambda`.
pub fn law_from(
    interaction: InteractionArg,
    lambda: f64,
    adaptive: Option<vs3d::control::AdaptiveGain>,
) -> anyhow::Result<vs3d::control::Law> {
    let gain = match adaptive {
        Some(a) => vs3d::control::Gain::Adaptive(a),
        None => {
            vs3d::control::check_gain(lambda)?;
            vs3d::control::Gain::Constant { lambda }
        }
    };
    Ok(vs3d::control::Law {
        interaction: interaction.into(),
        gain,
    })
}

/// Parse a finite number ≥ 0.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v < 0.0 {
        return Err(format!("must be ≥ 0, got {}", Num(v)));
    }
    Ok(v)
}

/// The largest `--max-keypoints`: the vision front end's own bound
/// (`vs3d::vision::MAX_FEATURES_LIMIT`), also here for the build without ViSP.
pub const MAX_KEYPOINTS: u32 = 100_000;
#[cfg(feature = "vision")]
const _: () = assert!(MAX_KEYPOINTS == vs3d::vision::MAX_FEATURES_LIMIT);

/// Parse `--max-keypoints`: a whole number in 1..=[`MAX_KEYPOINTS`].
pub fn parse_max_keypoints(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u64>() {
        Ok(n) if (1..=u64::from(MAX_KEYPOINTS)).contains(&n) => Ok(n as u32),
        _ => Err(format!(
            "must be a whole number from 1 to {MAX_KEYPOINTS} (keypoints kept per image)"
        )),
    }
}

/// A points file: `{"points": [[x, y, z], ...]}` (other keys, e.g. `description`, are allowed).
#[derive(Debug, Deserialize)]
struct PointsFile {
    points: Vec<[f64; 3]>,
}

/// Parse points JSON text (`origin` names it in errors).
pub fn parse_points(text: &str, origin: &str) -> anyhow::Result<Vec<Vector3<f64>>> {
    let file: PointsFile = serde_json::from_str(text).map_err(|e| points_error(text, origin, e))?;
    if file.points.is_empty() {
        bail!("{origin}: no points");
    }
    for (i, p) in file.points.iter().enumerate() {
        // serde_json reads only finite numbers; checked anyway (the contract of the caller).
        if let Some(k) = p.iter().position(|x| !x.is_finite()) {
            bail!("{origin}: point {i} component {k} is not finite");
        }
    }
    Ok(file.points.into_iter().map(Vector3::from).collect())
}

/// A helpful error for points JSON that does not deserialise: bad JSON, or the first point
/// that is not 3 numbers, or the wrong shape overall.
fn points_error(text: &str, origin: &str, e: serde_json::Error) -> anyhow::Error {
    // Whether the text is JSON at all (serde's own error may be a syntax error for a point
    // of 4 numbers, e.g. "trailing characters").
    let v: serde_json::Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(_) => return anyhow::Error::new(e).context(format!("{origin}: not valid JSON")),
    };
    if let Some(arr) = v.get("points").and_then(|p| p.as_array()) {
        for (i, p) in arr.iter().enumerate() {
            if serde_json::from_value::<[f64; 3]>(p.clone()).is_err() {
                let shown = p.to_string();
                let shown = if shown.len() > 80 {
                    let cut = (0..=80)
                        .rev()
                        .find(|&i| shown.is_char_boundary(i))
                        .unwrap_or(0);
                    format!("{}…", &shown[..cut])
                } else {
                    shown
                };
                return anyhow!("{origin}: point {i} is not an array of 3 numbers: {shown}");
            }
        }
    }
    anyhow::Error::new(e).context(format!(
        "{origin}: expected an object {{\"points\": [[x, y, z], ...]}}"
    ))
}

/// Load a points file.
pub fn load_points(path: &Path) -> anyhow::Result<Vec<Vector3<f64>>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read points file {}", path.display()))?;
    parse_points(&text, &path.display().to_string())
}

/// The target: a file, or the bundled paper target.
pub fn load_target(path: &Option<PathBuf>) -> anyhow::Result<Vec<Vector3<f64>>> {
    match path {
        Some(p) => load_points(p),
        None => parse_points(PAPER_TARGET, "bundled paper target"),
    }
}

/// A camera preset.
pub fn camera(name: &str) -> anyhow::Result<Intrinsics> {
    Ok(Intrinsics::preset(name)?)
}

/// Create the output directory.
pub fn ensure_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))
}

pub fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::from(a)
}

pub fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn vec3_parsing() {
        assert_eq!(parse_vec3("-0.01,0,-0.12").unwrap(), [-0.01, 0.0, -0.12]);
        assert!(parse_vec3("1,2").is_err());
        assert!(parse_vec3("1,x,2").is_err());
        assert!(parse_vec3("1,inf,2").is_err());
    }

    #[test]
    fn bundled_target_parses() {
        let p = parse_points(PAPER_TARGET, "bundled").unwrap();
        assert_eq!(p.len(), 37);
        assert_eq!(p[0], Vector3::new(0.0114, -0.0007, 0.5592));
    }

    #[test]
    fn points_errors_name_the_problem() {
        let e = |t: &str| format!("{:#}", parse_points(t, "f.json").unwrap_err());
        assert!(e("{\"points\": [[0, 0, 1], ").contains("f.json: not valid JSON"));
        assert!(e("{\"points\": [[NaN, 0, 1]]}").contains("not valid JSON"));
        assert_eq!(e("{\"points\": []}"), "f.json: no points");
        let m = e("{\"points\": [[0, 0, 1], [1, 2]]}");
        assert!(
            m.starts_with("f.json: point 1 is not an array of 3 numbers: [1,2]"),
            "{m}"
        );
        let m = e("{\"points\": [[0, 0, 1], [1, 2, 3, 4]]}");
        assert!(m.contains("point 1 is not an array of 3 numbers"), "{m}");
        let m = e("{\"points\": [[0, \"x\", 1]]}");
        assert!(m.contains("point 0 is not an array of 3 numbers"), "{m}");
        let m = e("{\"pts\": []}");
        assert!(
            m.contains("expected an object {\"points\": [[x, y, z], ...]}"),
            "{m}"
        );
        assert!(m.contains("missing field `points`"), "{m}");
        let m = e("[[0, 0, 1]]");
        assert!(m.contains("expected an object"), "{m}");
        // Out of f64 range: not finite, rejected by the JSON reader.
        assert!(parse_points("{\"points\": [[1e400, 0, 1]]}", "f").is_err());
    }
}
