//! [`SceneRenderer`]: textured planar rectangles rendered by `vpImageSimulator` with a z-buffer,
//! giving a grey image and an exact depth map (metres, 0 = no surface) for any camera pose.
//!
//! A quad is given by its world corners `[TL, TR, BR, BL]`; the texture's first row runs from
//! TL to TR and its first column from TL to BL. ViSP draws a quad from one side only: the side
//! from which the corners appear clockwise in the image (x right, y down), i.e. the camera must
//! be on the side opposite to `n = (TR − TL) × (BL − TL)` ([`TexturedQuad::back_normal`]). The
//! texture mapping is orthogonal, so quads must be rectangles.
//!
//! [`SceneRenderer::table_top`] builds a small non-planar table-top scene: a floor, two box tops
//! at different heights, a box side and a tilted ramp, textured with ViSP's images
//! (`visp-images-data`) and generated patterns. [`SceneRenderer::ray_cast_depth`] recomputes
//! the depth of a pixel by ray/rectangle intersection in Rust, as an independent check.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::ffi::bridge as ffi;
use super::{check_pose, non_null, to_ffi_intrinsics, GreyImage, Pose, RenderedFrame, VisionError};
use crate::camera::Intrinsics;
use crate::geometry::Rigid;

/// Environment variable overriding [`visp_images_dir`].
pub const VISP_IMAGES_ENV: &str = "VS3D_VISP_IMAGES";
/// Where Debian's `visp-images-data` installs ViSP's test images.
pub const VISP_IMAGES_DEFAULT: &str = "/usr/share/visp-images-data/ViSP-images";
/// Relative tolerance of the rectangle check (same as the C++ side): corners written with about
/// seven significant digits pass.
pub const RECTANGLE_TOL: f64 = 1e-6;

/// ViSP's image directory: `$VS3D_VISP_IMAGES`, else [`VISP_IMAGES_DEFAULT`].
pub fn visp_images_dir() -> PathBuf {
    std::env::var_os(VISP_IMAGES_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(VISP_IMAGES_DEFAULT))
}

/// A texture: an image file (any format `vpImageIo::read` knows: pgm, ppm, png, jpeg), or grey
/// pixels (packed, `width × height`).
#[derive(Debug, Clone, PartialEq)]
pub enum Texture {
    File(PathBuf),
    Pixels {
        data: Vec<u8>,
        width: u32,
        height: u32,
    },
}

/// A textured rectangle in the world frame; corners `[TL, TR, BR, BL]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TexturedQuad {
    pub corners: [Vector3<f64>; 4],
    pub texture: Texture,
}

impl TexturedQuad {
    /// The rectangle `TL, TL + right, TL + right + down, TL + down`.
    pub fn rectangle(
        top_left: Vector3<f64>,
        right: Vector3<f64>,
        down: Vector3<f64>,
        texture: Texture,
    ) -> Self {
        TexturedQuad {
            corners: [
                top_left,
                top_left + right,
                top_left + right + down,
                top_left + down,
            ],
            texture,
        }
    }

    fn right(&self) -> Vector3<f64> {
        self.corners[1] - self.corners[0]
    }
    fn down(&self) -> Vector3<f64> {
        self.corners[3] - self.corners[0]
    }

    /// `n = (TR − TL) × (BL − TL)`, normalised: points *away* from the cameras that see the quad.
    pub fn back_normal(&self) -> Vector3<f64> {
        self.right().cross(&self.down()).normalize()
    }

    /// Check the corners are finite and form a non-degenerate rectangle.
    pub fn validate(&self) -> Result<(), VisionError> {
        if self
            .corners
            .iter()
            .any(|c| c.iter().any(|x| !x.is_finite()))
        {
            return Err(VisionError::InvalidArgument(
                "quad corner is not finite".into(),
            ));
        }
        let (u, v) = (self.right(), self.down());
        let (lu, lv) = (u.norm(), v.norm());
        if lu == 0.0 || lv == 0.0 {
            return Err(VisionError::InvalidArgument(
                "quad has a zero-length edge".into(),
            ));
        }
        let closure =
            (self.corners[0] + self.corners[2] - self.corners[1] - self.corners[3]).norm();
        if (u.dot(&v) / (lu * lv)).abs() > RECTANGLE_TOL || closure > RECTANGLE_TOL * lu.max(lv) {
            return Err(VisionError::InvalidArgument(
                "quad corners [TL, TR, BR, BL] must form a rectangle (vpImageSimulator maps textures orthogonally)"
                    .into(),
            ));
        }
        if let Texture::Pixels {
            data,
            width,
            height,
        } = &self.texture
        {
            GreyImage::packed(data, *width, *height)?;
            if *width < 2 || *height < 2 {
                return Err(VisionError::InvalidArgument(
                    "texture must be at least 2x2".into(),
                ));
            }
        }
        Ok(())
    }

    /// Ray `o + t d` (world frame) against the rectangle, from its visible side only (as ViSP
    /// draws it): the ray parameter `t > 0` of the hit, if any.
    pub fn intersect(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        let n = self.right().cross(&self.down());
        let denom = n.dot(dir);
        if denom <= 0.0 {
            return None; // parallel, or seen from the back
        }
        let t = n.dot(&(self.corners[0] - origin)) / denom;
        if !(t > 0.0) {
            return None;
        }
        let q = origin + dir * t - self.corners[0];
        let a = q.dot(&self.right()) / self.right().norm_squared();
        let b = q.dot(&self.down()) / self.down().norm_squared();
        (a > 0.0 && a < 1.0 && b > 0.0 && b < 1.0).then_some(t)
    }

    fn to_ffi(&self) -> ffi::Quad {
        let mut corners = [0.0; 12];
        for (k, c) in self.corners.iter().enumerate() {
            corners[3 * k..3 * k + 3].copy_from_slice(c.as_slice());
        }
        ffi::Quad { corners }
    }
}

/// A deterministic grey pattern with corners and blobs at several scales (good for KLT and
/// ORB): a smooth background plus random rectangles and discs of random grey levels.
pub fn procedural_texture(width: u32, height: u32, seed: u64) -> Vec<u8> {
    // SplitMix64: small, deterministic across platforms and crate versions.
    let mut state = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut next = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (w, h) = (width as usize, height as usize);
    let mut img: Vec<u8> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            (96.0 + 40.0 * (x / w.max(1) as f64) + 30.0 * (y / h.max(1) as f64)) as u8
        })
        .collect();
    let scale = w.min(h) as f64;
    for k in 0..(w * h / 900).max(40) {
        let cx = next() * w as f64;
        let cy = next() * h as f64;
        let size = scale * (0.01 + 0.08 * next() * next());
        let grey = (next() * 255.0) as u8;
        let disc = k % 3 == 0;
        let (x0, x1) = ((cx - size).max(0.0) as usize, ((cx + size) as usize).min(w));
        let (y0, y1) = ((cy - size).max(0.0) as usize, ((cy + size) as usize).min(h));
        let aspect = 0.4 + next();
        for y in y0..y1 {
            for x in x0..x1 {
                let (dx, dy) = ((x as f64 - cx) / size, (y as f64 - cy) / (size * aspect));
                let inside = if disc {
                    dx * dx + dy * dy <= 1.0
                } else {
                    dy.abs() <= 1.0
                };
                if inside {
                    img[y * w + x] = grey;
                }
            }
        }
    }
    img
}

/// The pose of a camera at `eye` looking at `target` (ViSP axes: x right, y down, z forward),
/// `up` giving the image's upward direction: `world_from_cam`.
pub fn look_at(
    eye: &Vector3<f64>,
    target: &Vector3<f64>,
    up: &Vector3<f64>,
) -> Result<Pose, VisionError> {
    let z = target - eye;
    if !(z.norm() > 0.0) {
        return Err(VisionError::InvalidArgument(
            "look_at: eye and target coincide".into(),
        ));
    }
    let z = z.normalize();
    let x = z.cross(up);
    if !(x.norm() > 1e-9) {
        return Err(VisionError::InvalidArgument(
            "look_at: up is parallel to the viewing direction".into(),
        ));
    }
    let x = x.normalize();
    let y = z.cross(&x);
    Ok(Pose::from_rigid(&Rigid::new(
        Matrix3::from_columns(&[x, y, z]),
        *eye,
    )))
}

/// `vpImageSimulator` scene of textured quads.
pub struct SceneRenderer {
    inner: cxx::UniquePtr<ffi::SceneRenderer>,
    quads: Vec<TexturedQuad>,
}

impl SceneRenderer {
    /// An empty scene (bilinear texture interpolation, black background).
    pub fn new() -> Result<Self, VisionError> {
        Ok(SceneRenderer {
            inner: non_null(ffi::new_scene_renderer()?, "SceneRenderer")?,
            quads: Vec::new(),
        })
    }

    pub fn add_quad(&mut self, quad: TexturedQuad) -> Result<(), VisionError> {
        quad.validate()?;
        let q = quad.to_ffi();
        match &quad.texture {
            Texture::File(path) => {
                if !path.is_file() {
                    return Err(VisionError::MissingTexture(path.clone()));
                }
                let s = path.to_str().ok_or_else(|| {
                    VisionError::InvalidArgument(format!(
                        "texture path {} is not UTF-8",
                        path.display()
                    ))
                })?;
                self.inner.pin_mut().add_quad_from_file(&q, s)?;
            }
            Texture::Pixels {
                data,
                width,
                height,
            } => {
                self.inner
                    .pin_mut()
                    .add_quad_from_pixels(&q, data, *width, *height, *width)?;
            }
        }
        self.quads.push(quad);
        Ok(())
    }

    pub fn quads(&self) -> &[TexturedQuad] {
        &self.quads
    }

    /// Bilinear (default) or nearest-neighbour texture sampling.
    pub fn set_bilinear(&mut self, on: bool) -> Result<(), VisionError> {
        Ok(self.inner.pin_mut().set_bilinear(on)?)
    }

    /// Grey level of pixels that see no quad (default 0).
    pub fn set_background(&mut self, grey: u8) -> Result<(), VisionError> {
        Ok(self.inner.pin_mut().set_background(grey)?)
    }

    /// Render the view of a camera with `intrinsics` at `cam_from_world` (ViSP's `cMw`).
    pub fn render(
        &self,
        intrinsics: &Intrinsics,
        cam_from_world: &Pose,
    ) -> Result<RenderedFrame, VisionError> {
        let k = to_ffi_intrinsics(intrinsics)?;
        check_pose(cam_from_world, "cam_from_world")?;
        let on_cpp_side = self.inner.num_quads()? as usize;
        if on_cpp_side != self.quads.len() {
            return Err(VisionError::Cpp(format!(
                "{on_cpp_side} quads on the C++ side, {} here",
                self.quads.len()
            )));
        }
        let frame = self.inner.render(&k, cam_from_world)?;
        let n = intrinsics.width as usize * intrinsics.height as usize;
        if frame.grey.len() != n || frame.depth.len() != n {
            return Err(VisionError::Cpp(format!(
                "render returned {} grey / {} depth values for {n} pixels",
                frame.grey.len(),
                frame.depth.len()
            )));
        }
        Ok(frame)
    }

    /// Depth (camera z, metres) of pixel `(u, v)` by ray casting the quads in Rust: the nearest
    /// visible hit, or `None`. Pixel `(u, v)` is sampled at its integer coordinates, as ViSP does.
    pub fn ray_cast_depth(
        &self,
        intrinsics: &Intrinsics,
        cam_from_world: &Pose,
        u: f64,
        v: f64,
    ) -> Option<f64> {
        let world_from_cam = cam_from_world.to_rigid().inverse();
        let d_cam = Vector3::new(
            (u - intrinsics.cx) / intrinsics.fx,
            (v - intrinsics.cy) / intrinsics.fy,
            1.0,
        );
        let dir = world_from_cam.rot() * d_cam;
        let origin = world_from_cam.trans();
        // With d_cam.z = 1 the ray parameter is the camera-frame depth.
        self.quads
            .iter()
            .filter_map(|q| q.intersect(origin, &dir))
            .min_by(|a, b| a.total_cmp(b))
    }

    /// The quads of [`table_top`](Self::table_top), with textures from `images_dir` (ViSP's
    /// image directory). World frame: floor `z = 0`, `z` up; metres.
    pub fn table_top_quads(images_dir: &Path) -> Vec<TexturedQuad> {
        let file = |rel: &str| Texture::File(images_dir.join(rel));
        let pattern = |seed: u64| Texture::Pixels {
            data: procedural_texture(512, 512, seed),
            width: 512,
            height: 512,
        };
        let (c, s) = (25f64.to_radians().cos(), 25f64.to_radians().sin());
        vec![
            // Floor 1.2 m × 0.9 m, seen from above (right = +x, down = −y).
            TexturedQuad::rectangle(
                Vector3::new(-0.6, 0.45, 0.0),
                Vector3::new(1.2, 0.0, 0.0),
                Vector3::new(0.0, -0.9, 0.0),
                file("Solvay/Solvay_conference_1927_Version2_1280x881.png"),
            ),
            // Box A: top at 12 cm, and its front side (facing −y).
            TexturedQuad::rectangle(
                Vector3::new(-0.25, 0.155, 0.12),
                Vector3::new(0.20, 0.0, 0.0),
                Vector3::new(0.0, -0.15, 0.0),
                file("Klimt/Klimt.pgm"),
            ),
            TexturedQuad::rectangle(
                Vector3::new(-0.25, 0.005, 0.12),
                Vector3::new(0.20, 0.0, 0.0),
                Vector3::new(0.0, 0.0, -0.12),
                pattern(1),
            ),
            // Box B: a higher, smaller top at 20 cm.
            TexturedQuad::rectangle(
                Vector3::new(0.12, 0.32, 0.20),
                Vector3::new(0.14, 0.0, 0.0),
                Vector3::new(0.0, -0.12, 0.0),
                file("Solvay/Solvay_conference_1927_Version2_640x440.png"),
            ),
            // A ramp tilted 25° about x, from 10 cm down towards −y.
            TexturedQuad::rectangle(
                Vector3::new(0.05, 0.05, 0.10),
                Vector3::new(0.25, 0.0, 0.0),
                Vector3::new(0.0, -0.20 * c, -0.20 * s),
                pattern(2),
            ),
        ]
    }

    /// The table-top scene of [`table_top_quads`](Self::table_top_quads) with ViSP's images from
    /// [`visp_images_dir`]. Fails with [`VisionError::MissingTexture`] if they are not installed.
    pub fn table_top() -> Result<Self, VisionError> {
        let mut r = Self::new()?;
        for q in Self::table_top_quads(&visp_images_dir()) {
            r.add_quad(q)?;
        }
        Ok(r)
    }

    /// A view of the table-top scene from 70 cm above the floor, slightly in front (−y) so that
    /// the box side and the ramp are seen obliquely: `world_from_cam`.
    pub fn table_top_view() -> Result<Pose, VisionError> {
        look_at(
            &Vector3::new(0.0, -0.18, 0.70),
            &Vector3::new(0.0, 0.03, 0.0),
            &Vector3::new(0.0, 1.0, 0.0),
        )
    }
}
