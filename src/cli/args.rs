//! Shared argument parsing and loading.

use anyhow::{bail, Context};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use vs3d::camera::Intrinsics;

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
        return Err(format!("must be > 0, got {v}"));
    }
    Ok(v)
}

/// Parse a finite number ≥ 0.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v < 0.0 {
        return Err(format!("must be ≥ 0, got {v}"));
    }
    Ok(v)
}

/// Parse points JSON text.
pub fn parse_points(text: &str, origin: &str) -> anyhow::Result<Vec<Vector3<f64>>> {
    let v: serde_json::Value =
        serde_json::from_str(text).with_context(|| format!("{origin}: not valid JSON"))?;
    let arr = v
        .get("points")
        .and_then(|p| p.as_array())
        .with_context(|| {
            format!("{origin}: expected an object {{\"points\": [[x, y, z], ...]}}")
        })?;
    let mut out = Vec::with_capacity(arr.len());
    for (i, p) in arr.iter().enumerate() {
        let xs = p
            .as_array()
            .filter(|a| a.len() == 3)
            .with_context(|| format!("{origin}: point {i} is not an array of 3 numbers: {p}"))?;
        let mut q = [0.0; 3];
        for (k, x) in xs.iter().enumerate() {
            q[k] = x.as_f64().with_context(|| {
                format!("{origin}: point {i} component {k} is not a number: {x}")
            })?;
            if !q[k].is_finite() {
                bail!("{origin}: point {i} component {k} is not finite");
            }
        }
        out.push(Vector3::from(q));
    }
    if out.is_empty() {
        bail!("{origin}: no points");
    }
    Ok(out)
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
}
