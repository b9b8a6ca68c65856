#![cfg(feature = "vision")]
//! The scene renderer (`vpImageSimulator` with its z-buffer as depth) against Rust ray casting.
//!
//! Tolerances and why:
//! - rendered depth vs Rust ray casting: 1e-5 m (f32 storage of the z-buffer, ~1e-7 relative);
//!   up to 1% of the pixels may disagree, on quad borders where ViSP's triangle test and the
//!   Rust rectangle test round differently.

mod common;

use common::*;
use nalgebra::Vector3;

use vs3d::vision::{look_at, SceneRenderer, Texture, TexturedQuad, VisionError};

#[test]
fn rendered_depth_covers_the_view_and_matches_the_planes() {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let c_w = cam_from_world(&ref_pose);
    assert_eq!((reference.width, reference.height), (640, 480));
    let valid = reference.valid_depth_fraction();
    assert!(
        valid > 0.97,
        "only {:.1}% of the pixels have depth",
        100.0 * valid
    );

    let (mut checked, mut mismatched) = (0usize, 0usize);
    let (mut zmin, mut zmax) = (f64::INFINITY, 0.0f64);
    for v in (0..480).step_by(3) {
        for u in (0..640).step_by(3) {
            let rendered = reference.depth_at(u, v).map(f64::from);
            let cast = scene.ray_cast_depth(&k, &c_w, u as f64, v as f64);
            checked += 1;
            match (rendered, cast) {
                (Some(a), Some(b)) if (a - b).abs() < 1e-5 => {
                    zmin = zmin.min(a);
                    zmax = zmax.max(a);
                }
                _ => mismatched += 1,
            }
        }
    }
    let frac = mismatched as f64 / checked as f64;
    assert!(
        frac < 0.01,
        "{mismatched}/{checked} pixels disagree with ray casting"
    );
    // Not one plane: the depths span the boxes and the floor.
    assert!(
        zmax - zmin > 0.15,
        "depth range {zmin}..{zmax} m is too flat"
    );
    // Textured, not blank.
    let mean = reference.grey.iter().map(|&g| g as f64).sum::<f64>() / reference.grey.len() as f64;
    let var = reference
        .grey
        .iter()
        .map(|&g| (g as f64 - mean).powi(2))
        .sum::<f64>()
        / reference.grey.len() as f64;
    assert!(var.sqrt() > 20.0, "grey std dev {} too low", var.sqrt());
}

#[test]
fn renderer_clips_quads_that_extend_behind_the_camera() {
    // A grazing view: the floor starts behind the camera (vpImageSimulator's near clipping).
    let scene = SceneRenderer::table_top().expect("scene");
    let k = d435i();
    let pose = look_at(
        &Vector3::new(0.0, -0.3, 0.08),
        &Vector3::new(0.0, 0.4, 0.02),
        &Vector3::z(),
    )
    .expect("pose");
    let c_w = cam_from_world(&pose);
    let f = scene.render(&k, &c_w).expect("render");
    assert!(
        f.valid_depth_fraction() > 0.3,
        "grazing view sees too little: {}",
        f.valid_depth_fraction()
    );
    let (mut checked, mut bad) = (0, 0);
    for v in (0..480).step_by(4) {
        for u in (0..640).step_by(4) {
            checked += 1;
            let a = f.depth_at(u, v).map(f64::from);
            let b = scene.ray_cast_depth(&k, &c_w, u as f64, v as f64);
            match (a, b) {
                (Some(a), Some(b)) if (a - b).abs() < 1e-5 * b.max(1.0) => {}
                (None, None) => {}
                _ => bad += 1,
            }
        }
    }
    assert!(
        (bad as f64) < 0.01 * checked as f64,
        "{bad}/{checked} pixels disagree with ray casting"
    );
}

#[test]
fn renderer_draws_quads_from_the_front_only_and_reports_missing_textures() {
    let mut scene = SceneRenderer::new().expect("renderer");
    let tex = Texture::Pixels {
        data: vs3d::vision::procedural_texture(64, 64, 9),
        width: 64,
        height: 64,
    };
    // Floor at z = 0 seen from above: right = +x, down = −y.
    scene
        .add_quad(TexturedQuad::rectangle(
            Vector3::new(-1.0, 1.0, 0.0),
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::new(0.0, -2.0, 0.0),
            tex.clone(),
        ))
        .expect("add");
    let k = d435i();
    let above = look_at(
        &Vector3::new(0.0, 0.0, 0.5),
        &Vector3::zeros(),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .expect("pose");
    let f = scene.render(&k, &cam_from_world(&above)).expect("render");
    let z = f.depth_at(315, 246).expect("centre has depth") as f64;
    assert!((z - 0.5).abs() < 1e-6, "depth at the principal point {z}");
    let below = look_at(
        &Vector3::new(0.0, 0.0, -0.5),
        &Vector3::zeros(),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .expect("pose");
    let f = scene.render(&k, &cam_from_world(&below)).expect("render");
    assert_eq!(
        f.valid_depth_fraction(),
        0.0,
        "the back side must not be drawn"
    );

    let missing = TexturedQuad::rectangle(
        Vector3::zeros(),
        Vector3::x(),
        -Vector3::y(),
        Texture::File("/nonexistent/tex.pgm".into()),
    );
    assert!(matches!(
        scene.add_quad(missing),
        Err(VisionError::MissingTexture(_))
    ));
    let skewed = TexturedQuad {
        corners: [
            Vector3::zeros(),
            Vector3::x(),
            Vector3::new(1.5, 1.0, 0.0),
            Vector3::y(),
        ],
        texture: tex,
    };
    assert!(matches!(
        scene.add_quad(skewed),
        Err(VisionError::InvalidArgument(_))
    ));
}
