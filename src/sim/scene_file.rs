//! Scene files for the vision simulation: textured rectangles and the target view, as JSON.
//!
//! ```json
//! {
//!   "quads": [
//!     {"top_left": [-0.6, 0.45, 0.0], "right": [1.2, 0, 0], "down": [0, -0.9, 0],
//!      "texture": "Klimt/Klimt.pgm"},
//!     {"top_left": [...], "right": [...], "down": [...], "texture": {"procedural": 7}},
//!     {"top_left": [...], "right": [...], "down": [...], "texture": {"uniform": 128}}
//!   ],
//!   "view": {"eye": [0, -0.18, 0.7], "target": [0, 0.03, 0], "up": [0, 1, 0]}
//! }
//! ```
//! World frame in metres. A texture path is relative to the scene file's directory, else to
//! ViSP's image directory (`visp-images-data`). `{"procedural": seed}` is a generated pattern,
//! `{"uniform": grey}` a flat (featureless) surface.

use super::SimError;
use crate::geometry::Rigid;
use crate::vision::{
    look_at, procedural_texture, visp_images_dir, SceneRenderer, Texture, TexturedQuad,
};
use nalgebra::Vector3;
use serde::Deserialize;
use std::path::Path;

/// Bound on every coordinate of a scene file, metres.
pub const MAX_COORD_M: f64 = 1e6;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    quads: Vec<QuadSpec>,
    view: ViewSpec,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct QuadSpec {
    top_left: [f64; 3],
    right: [f64; 3],
    down: [f64; 3],
    texture: TextureSpec,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum TextureSpec {
    Path(String),
    Procedural { procedural: u64 },
    Uniform { uniform: u8 },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ViewSpec {
    eye: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
}

/// Load a scene file: the renderer and the target view `world_from_cam`.
pub fn load_scene(path: &Path) -> Result<(SceneRenderer, Rigid), SimError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        SimError::Invalid(format!("cannot read scene file {}: {e}", path.display()))
    })?;
    let spec: SceneFile = serde_json::from_str(&text)
        .map_err(|e| SimError::Invalid(format!("scene file {}: {e}", path.display())))?;
    if spec.quads.is_empty() {
        return Err(SimError::Invalid(format!(
            "scene file {}: no quads",
            path.display()
        )));
    }
    // World coordinates in metres: anything beyond this is a typo, and the view's `look_at`
    // (cross products of these vectors) would overflow into a degenerate rotation.
    let bounded = |v: &[f64; 3]| v.iter().all(|x| x.is_finite() && x.abs() <= MAX_COORD_M);
    for (i, q) in spec.quads.iter().enumerate() {
        for (name, v) in [
            ("top_left", &q.top_left),
            ("right", &q.right),
            ("down", &q.down),
        ] {
            if !bounded(v) {
                return Err(SimError::Invalid(format!(
                    "scene file {}: quad {i}: {name} {v:?} is not finite or beyond ±{MAX_COORD_M:e} m",
                    path.display()
                )));
            }
        }
    }
    let v = &spec.view;
    for (name, x) in [("eye", &v.eye), ("target", &v.target), ("up", &v.up)] {
        if !bounded(x) {
            return Err(SimError::Invalid(format!(
                "scene file {}: view: {name} {x:?} is not finite or beyond ±{MAX_COORD_M:e} m",
                path.display()
            )));
        }
    }
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut r = SceneRenderer::new()?;
    for (i, q) in spec.quads.iter().enumerate() {
        let texture = match &q.texture {
            TextureSpec::Path(p) => {
                let local = base.join(p);
                Texture::File(if local.is_file() {
                    local
                } else {
                    visp_images_dir().join(p)
                })
            }
            TextureSpec::Procedural { procedural } => Texture::Pixels {
                data: procedural_texture(512, 512, *procedural),
                width: 512,
                height: 512,
            },
            TextureSpec::Uniform { uniform } => Texture::Pixels {
                data: vec![*uniform; 64 * 64],
                width: 64,
                height: 64,
            },
        };
        let quad = TexturedQuad::rectangle(
            Vector3::from(q.top_left),
            Vector3::from(q.right),
            Vector3::from(q.down),
            texture,
        );
        r.add_quad(quad).map_err(|e| {
            SimError::Invalid(format!("scene file {}: quad {i}: {e}", path.display()))
        })?;
    }
    let v = &spec.view;
    let view = look_at(
        &Vector3::from(v.eye),
        &Vector3::from(v.target),
        &Vector3::from(v.up),
    )
    .map_err(|e| SimError::Invalid(format!("scene file {}: view: {e}", path.display())))?;
    Ok((r, view.to_rigid()))
}
