//! Drift-free tracking: re-align each KLT track against its *first-frame* appearance.
//!
//! # Why
//!
//! Frame-to-frame KLT (`vpKltOpencv`) matches each window against the previous frame, so its
//! errors accumulate. Worse, the pyramidal LK model is a pure translation: when the view turns
//! about the optical axis (the paper's 178° start turns the image by ~1°/frame at its fastest),
//! the translation that best aligns a rotated window is the motion of the window's
//! gradient-weighted centre, not of its centre pixel, and the tracked point creeps towards that
//! centre, up to half a window away. Measured against ground truth on the paper's main run
//! (`tests/drop_diagnosis.rs`), every one of the 176 "inconsistent" drops was a real drift of
//! 0.7–7.5 px (median 3.5 px, never more than the 7 px half window) giving 3.4–7.4 mm of 3D
//! error, while the depth at the true pixel was exact: the consistency check was right, the
//! tracker was wrong.
//!
//! # What
//!
//! This is the classical cure of the template-update problem (Matthews, Ishikawa & Baker,
//! PAMI 2004: track frame to frame for the large motion, then re-align against the first
//! template to remove the drift). The template is the feature's window in the first frame; its
//! geometric warp into the current image is predicted from the rigid motion of the feature set
//! since the first frame and the local surface (the first depth image): the linear part `A` of
//! pixel ↦ back-project ↦ rigid motion ↦ project at the feature. With `A` fixed, only the
//! translation (and a brightness offset, for real images) are estimated by Gauss–Newton, from
//! the KLT position. The warp's linear part comes from ~all features' rigid fit, where drifts of
//! single tracks average out; a 1° error in it moves the edge of a 15 px window by 0.12 px.
//! A track whose alignment does not converge keeps its KLT position, and the book's rigid
//! consistency check still judges it.

use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::geometry::Rigid;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Gauss–Newton iterations of the anchored alignment, and its convergence step (px): 0.01 px is
/// well below the 0.1 px KLT noise, so more iterations would not change the result.
pub const ANCHOR_ITERATIONS: usize = 15;
pub const ANCHOR_EPS_PX: f64 = 0.01;

/// A correction larger than this (px) is not accepted: the anchored alignment starts at the KLT
/// position and its basin is about half the window; the largest drift measured on the paper's
/// run is 7.5 px after the whole run, and with anchoring every frame a track never drifts more
/// than a frame's worth, so a larger jump is a wrong local minimum (repeated texture).
pub const ANCHOR_MAX_SHIFT_PX: f64 = 3.0;

/// An 8-bit grey image (packed rows).
#[derive(Debug, Clone, Copy)]
pub struct Grey<'a> {
    pub data: &'a [u8],
    pub width: u32,
    pub height: u32,
}

impl Grey<'_> {
    /// Bilinear intensity at `(x, y)`, for a point the caller has checked to lie in
    /// `[0, width − 1) × [0, height − 1)` (then it equals [`sample`](Self::sample)). Outside,
    /// the indices are clamped into the image rather than read out of bounds.
    #[inline(always)]
    fn sample_inside(&self, x: f64, y: f64) -> f64 {
        let w = self.width as i32;
        // `as` saturates (NaN gives 0) and truncates, which is the floor for x, y ≥ 0; the
        // clamps keep the 2×2 neighbourhood inside the image whatever the caller checked.
        let x0 = (x as i32).clamp(0, w - 2);
        let y0 = (y as i32).clamp(0, self.height as i32 - 2);
        let (a, b) = (x - x0 as f64, y - y0 as f64);
        let i = (y0 * w + x0) as usize;
        let w = w as usize;
        let d = self.data;
        let (p00, p10) = (d[i] as f64, d[i + 1] as f64);
        let (p01, p11) = (d[i + w] as f64, d[i + w + 1] as f64);
        let top = p00 + a * (p10 - p00);
        let bottom = p01 + a * (p11 - p01);
        top + b * (bottom - top)
    }

    /// Bilinear intensity at `(x, y)` (pixel centres at integers); `None` outside.
    #[inline]
    fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        // x, y ≥ 0 here, so truncation is the floor (and needs no libm call).
        let (x0, y0) = (x as usize, y as usize);
        let (w, h) = (self.width as usize, self.height as usize);
        if x0 + 1 >= w || y0 + 1 >= h {
            return None;
        }
        let (a, b) = (x - x0 as f64, y - y0 as f64);
        let p = |u: usize, v: usize| self.data[v * w + u] as f64;
        Some(
            p(x0, y0) * (1.0 - a) * (1.0 - b)
                + p(x0 + 1, y0) * a * (1.0 - b)
                + p(x0, y0 + 1) * (1.0 - a) * b
                + p(x0 + 1, y0 + 1) * a * b,
        )
    }
}

/// The linear part `A` (2×2, columns = image of the pixel axes) of the warp reference image →
/// current image at pixel `x0` of the reference, for the rigid motion `cur_from_ref`. The local
/// surface is taken from `depth_at` (reference depth, full-image pixel coordinates) at
/// `x0 ± h` along each axis (h = half window, for a baseline that averages depth noise),
/// falling back to a fronto-parallel patch at `z0`.
pub fn local_warp(
    k: &Intrinsics,
    depth_at: &dyn Fn(f64, f64) -> Option<f64>,
    x0: (f64, f64),
    z0: f64,
    cur_from_ref: &Rigid,
    h: f64,
) -> Option<Matrix2<f64>> {
    let proj = |u: f64, v: f64| -> Option<Vector2<f64>> {
        let z = depth_at(u, v).unwrap_or(z0);
        let p = k.back_project(u, v, z).ok()?;
        let (a, b) = k.project(&cur_from_ref.apply(&p))?;
        Some(Vector2::new(a, b))
    };
    let cu = (proj(x0.0 + h, x0.1)? - proj(x0.0 - h, x0.1)?) / (2.0 * h);
    let cv = (proj(x0.0, x0.1 + h)? - proj(x0.0, x0.1 - h)?) / (2.0 * h);
    let a = Matrix2::from_columns(&[cu, cv]);
    (a.determinant().abs() > 1e-3).then_some(a)
}

/// A feature's reference appearance: the grey and depth patch around it in the frame where it
/// was matched (the first frame, or a re-acquisition frame), with the pose of that frame. Only
/// the patch is kept, so the memory is bounded by the number of live features however many
/// re-acquisitions a long run makes.
#[derive(Debug, Clone)]
pub struct Template {
    /// Top-left pixel of the patch in the full image.
    origin: (i64, i64),
    depth: DepthImage,
    /// The alignment template ([`template_samples`]), `None` when the window leaves the image.
    samples: Option<AlignTemplate>,
    /// The feature's pixel (full image) and depth in the reference frame.
    pub x0: (f64, f64),
    pub z0: f64,
    /// `ref_from_des`: the reference frame's rigid motion from the target (the drift fit of
    /// the tracked set, on offset-corrected targets), so that `cur_from_ref = cur_from_des ∘
    /// ref_from_des⁻¹` for every feature whatever frame it was matched in.
    pub ref_from_des: Rigid,
}

impl Template {
    /// The patch of `grey`/`depth` (full images, `width × height`) around `x0`: the window of
    /// half size `half`, plus the margin the alignment's gradients and bilinear samples need.
    pub fn cut(
        grey: &[u8],
        depth: &DepthImage,
        x0: (f64, f64),
        z0: f64,
        half: i32,
        ref_from_des: Rigid,
    ) -> Template {
        let (w, h) = (depth.width as i64, depth.height as i64);
        let r = half as i64 + 4;
        let (cu, cv) = (x0.0.round() as i64, x0.1.round() as i64);
        let (u0, v0) = ((cu - r).clamp(0, w), (cv - r).clamp(0, h));
        let (u1, v1) = ((cu + r + 1).clamp(0, w), (cv + r + 1).clamp(0, h));
        let (pw, ph) = ((u1 - u0).max(0) as u32, (v1 - v0).max(0) as u32);
        let mut g = Vec::with_capacity((pw * ph) as usize);
        let mut d = Vec::with_capacity((pw * ph) as usize);
        for y in v0..v1 {
            for x in u0..u1 {
                let i = (y * w + x) as usize;
                g.push(grey[i]);
                d.push(depth.data[i]);
            }
        }
        let samples = template_samples(
            &Grey {
                data: &g,
                width: pw,
                height: ph,
            },
            (x0.0 - u0 as f64, x0.1 - v0 as f64),
            half,
        );
        Template {
            origin: (u0, v0),
            depth: DepthImage::new(pw, ph, d).expect("patch size matches its data"),
            samples,
            x0,
            z0,
            ref_from_des,
        }
    }

    /// Re-align the track at `start` in `cur` against this template, for the motion
    /// `cur_from_ref`; `None` when the alignment fails (see [`align`]).
    pub fn realign(
        &self,
        k: &Intrinsics,
        cur_from_ref: &Rigid,
        cur: &Grey,
        start: (f64, f64),
        half: i32,
    ) -> Option<(f64, f64)> {
        self.realign_rms(k, cur_from_ref, cur, start, half)
            .map(|(p, _)| p)
    }

    /// [`realign`](Self::realign), with the RMS intensity residual of the aligned window (grey
    /// levels, after the brightness offset; see [`align_samples_rms`]).
    pub fn realign_rms(
        &self,
        k: &Intrinsics,
        cur_from_ref: &Rigid,
        cur: &Grey,
        start: (f64, f64),
        half: i32,
    ) -> Option<((f64, f64), f64)> {
        let (ox, oy) = (self.origin.0 as f64, self.origin.1 as f64);
        let depth_at = |u: f64, v: f64| self.depth.lookup(u - ox, v - oy).ok();
        let samples = self.samples.as_ref()?;
        let a = local_warp(k, &depth_at, self.x0, self.z0, cur_from_ref, half as f64)?;
        align_samples_rms(samples, &a, cur, start)
    }
}

/// The template of the alignment: for each pixel offset `d` of the `(2 half + 1)²` window, the
/// reference intensity `first(x0 + d)` and gradient `∇first(x0 + d)` (central differences,
/// bilinear), and the sums the Gauss–Newton matrix is made of. They do not change from frame to
/// frame, so a [`Template`] computes them once. `None` when the window (with its gradient
/// margin) leaves `first`.
pub fn template_samples(first: &Grey, x0: (f64, f64), half: i32) -> Option<AlignTemplate> {
    let side = (2 * half + 1).max(0) as usize;
    let stride = padded_row(side);
    let mut t = AlignTemplate {
        half,
        i0: vec![0.0; side * stride],
        gx: vec![0.0; side * stride],
        gy: vec![0.0; side * stride],
        sxx: 0.0,
        sxy: 0.0,
        syy: 0.0,
        sx: 0.0,
        sy: 0.0,
    };
    for (ky, dy) in (-half..=half).enumerate() {
        for (kx, dx) in (-half..=half).enumerate() {
            let (x, y) = (x0.0 + dx as f64, x0.1 + dy as f64);
            let i0 = first.sample(x, y)?;
            let gx = (first.sample(x + 1.0, y)? - first.sample(x - 1.0, y)?) / 2.0;
            let gy = (first.sample(x, y + 1.0)? - first.sample(x, y - 1.0)?) / 2.0;
            let i = ky * stride + kx;
            t.i0[i] = i0;
            t.gx[i] = gx;
            t.gy[i] = gy;
            t.sxx += gx * gx;
            t.sxy += gx * gy;
            t.syy += gy * gy;
            t.sx += gx;
            t.sy += gy;
        }
    }
    Some(t)
}

/// An alignment template ([`template_samples`]): per pixel of the window (row-major, offsets
/// `-half..=half` in x then y, each row padded with zeros to [`AlignTemplate::stride`], a multiple of
/// [`LANES`]) its intensity and gradient, and the gradient sums `Σ g gᵀ`, `Σ g` of the
/// Gauss–Newton matrix.
#[derive(Debug, Clone)]
pub struct AlignTemplate {
    half: i32,
    i0: Vec<f64>,
    gx: Vec<f64>,
    gy: Vec<f64>,
    sxx: f64,
    sxy: f64,
    syy: f64,
    sx: f64,
    sy: f64,
}

impl AlignTemplate {
    /// Pixels in the window.
    pub fn len(&self) -> usize {
        let side = (2 * self.half + 1).max(0) as usize;
        side * side
    }

    /// The length of a padded row of `i0`, `gx`, `gy`: the window's side rounded up to
    /// [`LANES`].
    pub fn stride(&self) -> usize {
        padded_row((2 * self.half + 1).max(0) as usize)
    }

    /// Whether the window is empty (never, for a template that was built).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Align the `(2 half + 1)²` window of `first` around `x0`, warped by `A`, to `cur`, starting
/// at `start`: minimise `Σ_d (cur(t + A d) + b − first(x0 + d))²` over `t` and `b`. Returns the
/// aligned position, or `None` when it does not converge, leaves the image, is ill-conditioned
/// or moves more than [`ANCHOR_MAX_SHIFT_PX`] from `start`.
pub fn align(
    first: &Grey,
    x0: (f64, f64),
    a: &Matrix2<f64>,
    cur: &Grey,
    start: (f64, f64),
    half: i32,
) -> Option<(f64, f64)> {
    align_samples(&template_samples(first, x0, half)?, a, cur, start)
}

/// [`align`] over a precomputed [`template_samples`].
pub fn align_samples(
    tmpl: &AlignTemplate,
    a: &Matrix2<f64>,
    cur: &Grey,
    start: (f64, f64),
) -> Option<(f64, f64)> {
    align_samples_rms(tmpl, a, cur, start).map(|(p, _)| p)
}

/// [`align_samples`], with the RMS residual `√(Σ_d r_d² / n)` of the last iteration (grey
/// levels; `r_d = cur(t + A d) + b − first(x0 + d)`, at the position before the last step,
/// which is shorter than [`ANCHOR_EPS_PX`]).
pub fn align_samples_rms(
    tmpl: &AlignTemplate,
    a: &Matrix2<f64>,
    cur: &Grey,
    start: (f64, f64),
) -> Option<((f64, f64), f64)> {
    // Inverse formulation (Hager & Belhumeur 1998): at alignment ∇cur(t + A d) = A⁻ᵀ ∇first(x0 + d),
    // so the Jacobian of pixel d is j_d = (A⁻ᵀ g_d, 1) with g_d the template's gradient. Then
    // the Gauss–Newton matrix Σ j jᵀ = [[A⁻ᵀ (Σ g gᵀ) A⁻¹, A⁻ᵀ Σ g], [·, n]] comes from the
    // template's sums, and the gradient Σ j r = (A⁻ᵀ Σ g r, Σ r) from two sums per iteration:
    // each iteration samples the current image once per pixel and does nothing else per pixel.
    let n = tmpl.len();
    if n == 0 {
        return None;
    }
    let ait = a.try_inverse()?.transpose();
    let sgg = Matrix2::new(tmpl.sxx, tmpl.sxy, tmpl.sxy, tmpl.syy);
    let m = ait * sgg * ait.transpose();
    let q = ait * Vector2::new(tmpl.sx, tmpl.sy);
    #[rustfmt::skip]
    let hm = Matrix3::new(
        m[(0, 0)], m[(0, 1)], q.x,
        m[(1, 0)], m[(1, 1)], q.y,
        q.x, q.y, n as f64,
    );
    let hinv = hm.try_inverse()?;
    let h = tmpl.half as f64;
    let (a00, a01, a10, a11) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    // The warped window's extent about t: its corners are its extreme points.
    let ex = h * (a00.abs() + a01.abs());
    let ey = h * (a10.abs() + a11.abs());
    let (w, hh) = (cur.width as usize, cur.height as usize);
    if w < 2 || hh < 2 || cur.data.len() < w * hh {
        return None;
    }
    let (xmax, ymax) = ((w - 1) as f64, (hh - 1) as f64);
    let start = Vector2::new(start.0, start.1);
    let mut t = start;
    let mut b = 0.0;
    for _ in 0..ANCHOR_ITERATIONS {
        // Every sample must be inside the image (with its bilinear neighbours): the window's
        // bounding box, with a margin for the rounding of the per-pixel positions.
        const MARGIN: f64 = 1e-9;
        if !(t.x - ex >= MARGIN
            && t.y - ey >= MARGIN
            && t.x + ex < xmax - MARGIN
            && t.y + ey < ymax - MARGIN)
        {
            return None;
        }
        let [sgx, sgy, sr, ss] = window_sums(tmpl, a, cur, t, b);
        let gt = ait * Vector2::new(sgx, sgy);
        let step = hinv * (-Vector3::new(gt.x, gt.y, sr));
        t += Vector2::new(step.x, step.y);
        b += step.z;
        if (t - start).norm() > ANCHOR_MAX_SHIFT_PX {
            return None;
        }
        if step.x.hypot(step.y) < ANCHOR_EPS_PX {
            return Some(((t.x, t.y), (ss / n as f64).sqrt()));
        }
    }
    None
}

/// Samples the vector kernel of [`window_sums`] handles at once (four `f64`s of AVX2); the
/// template's rows are padded to a multiple of it.
pub const LANES: usize = 4;

/// A row of `side` samples padded to a multiple of [`LANES`].
fn padded_row(side: usize) -> usize {
    side.div_ceil(LANES) * LANES
}

/// One Gauss–Newton iteration's sums over the window warped by `a` about `t`, brightness
/// offset `b`: `[Σ gx r, Σ gy r, Σ r, Σ r²]` with `r = cur(t + A d) + b − first(x0 + d)`.
/// The caller has checked that every sample (with its bilinear neighbours) lies inside `cur`
/// (outside, the reads are clamped into the image). On x86-64 with AVX2 and FMA (detected at
/// run time) [`LANES`] samples are computed at once; elsewhere one at a time. Both give the
/// same sums up to the order of the additions and FMA's rounding (≈ 1e-16 relative).
#[inline]
fn window_sums(
    tmpl: &AlignTemplate,
    a: &Matrix2<f64>,
    cur: &Grey,
    t: Vector2<f64>,
    b: f64,
) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        let (w, h) = (cur.width as usize, cur.height as usize);
        let sound = w >= 2 && h >= 2 && cur.data.len() >= w * h && w * h < i32::MAX as usize;
        if sound
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked just above), and `cur` is a w × h image
            // (w, h ≥ 2) whose offsets fit in an i32.
            return unsafe { window_sums_avx2(tmpl, a, cur, t, b) };
        }
    }
    window_sums_scalar(tmpl, a, cur, t, b)
}

/// [`window_sums`], one sample at a time.
fn window_sums_scalar(
    tmpl: &AlignTemplate,
    a: &Matrix2<f64>,
    cur: &Grey,
    t: Vector2<f64>,
    b: f64,
) -> [f64; 4] {
    let h = tmpl.half as f64;
    let side = (2 * tmpl.half + 1) as usize;
    let (a00, a01, a10, a11) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    let (mut sgx, mut sgy, mut sr, mut ss) = (0.0, 0.0, 0.0, 0.0);
    for ky in 0..side {
        let dy = ky as f64 - h;
        // The row's first position, then one column step (A's first column) per pixel.
        let (rx, ry) = (t.x + a01 * dy, t.y + a11 * dy);
        let row = ky * tmpl.stride();
        for kx in 0..side {
            let dx = kx as f64 - h;
            let (x, y) = (rx + a00 * dx, ry + a10 * dx);
            let i = row + kx;
            let r = cur.sample_inside(x, y) + b - tmpl.i0[i];
            sgx += tmpl.gx[i] * r;
            sgy += tmpl.gy[i] * r;
            sr += r;
            ss += r * r;
        }
    }
    [sgx, sgy, sr, ss]
}

/// [`window_sums`], [`LANES`] samples at a time (AVX2 + FMA).
///
/// # Safety
/// The CPU must have AVX2 and FMA, and `cur` must be a `width × height` image with width,
/// height ≥ 2, at least `width · height` bytes and offsets that fit in an `i32` (every read is
/// clamped into it).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn window_sums_avx2(
    tmpl: &AlignTemplate,
    a: &Matrix2<f64>,
    cur: &Grey,
    t: Vector2<f64>,
    b: f64,
) -> [f64; 4] {
    use std::arch::x86_64::*;
    let half = tmpl.half;
    let h = half as f64;
    let side = (2 * half + 1) as usize;
    let (a00, a01, a10, a11) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    let w = cur.width as i32;
    let data = cur.data.as_ptr();
    let (zero, xhi, yhi) = (
        _mm_setzero_si128(),
        _mm_set1_epi32(w - 2),
        _mm_set1_epi32(cur.height as i32 - 2),
    );
    let (va00, va10) = (_mm256_set1_pd(a00), _mm256_set1_pd(a10));
    let vb = _mm256_set1_pd(b);
    let vw = _mm_set1_epi32(w);
    let byte = _mm_set1_epi32(0xff);
    let (mut sgx, mut sgy, mut sr, mut ss) = (
        _mm256_setzero_pd(),
        _mm256_setzero_pd(),
        _mm256_setzero_pd(),
        _mm256_setzero_pd(),
    );
    let chunks = tmpl.stride() / LANES;
    // Per chunk of a row: the lanes' column offsets and which lanes are in the window. Padding
    // lanes (past the row's end) sample the row's last pixel and their r is masked to 0 (their
    // template entries are 0 too).
    const MAX_CHUNKS: usize = 8;
    let mut vdxs = [_mm256_setzero_pd(); MAX_CHUNKS];
    let mut masks = [_mm256_setzero_pd(); MAX_CHUNKS];
    if chunks > MAX_CHUNKS {
        return window_sums_scalar(tmpl, a, cur, t, b);
    }
    for c in 0..chunks {
        let k0 = c * LANES;
        let dx = |l: usize| ((k0 + l).min(side - 1) as f64) - h;
        vdxs[c] = _mm256_set_pd(dx(3), dx(2), dx(1), dx(0));
        let on = |l: usize| if k0 + l < side { -1i64 } else { 0 };
        masks[c] = _mm256_castsi256_pd(_mm256_set_epi64x(on(3), on(2), on(1), on(0)));
    }
    for ky in 0..side {
        let dy = ky as f64 - h;
        let (vrx, vry) = (
            _mm256_set1_pd(t.x + a01 * dy),
            _mm256_set1_pd(t.y + a11 * dy),
        );
        let row = ky * tmpl.stride();
        for c in 0..chunks {
            let k0 = c * LANES;
            let (vdx, mask) = (vdxs[c], masks[c]);
            let x = _mm256_fmadd_pd(va00, vdx, vrx);
            let y = _mm256_fmadd_pd(va10, vdx, vry);
            // Truncation is the floor for x, y ≥ 0; the clamps keep every read inside the image
            // whatever the caller checked (as `Grey::sample_inside` does).
            let xi = _mm_min_epi32(_mm_max_epi32(_mm256_cvttpd_epi32(x), zero), xhi);
            let yi = _mm_min_epi32(_mm_max_epi32(_mm256_cvttpd_epi32(y), zero), yhi);
            let fx = _mm256_sub_pd(x, _mm256_cvtepi32_pd(xi));
            let fy = _mm256_sub_pd(y, _mm256_cvtepi32_pd(yi));
            let idx = _mm_add_epi32(_mm_mullo_epi32(yi, vw), xi);
            // Each lane's 2×2 neighbourhood: two bytes from its row and two from the row below
            // (AVX2's gather is slower than four loads on CPUs with the gather-data-sampling
            // microcode fix).
            let mut ix = [0i32; LANES];
            _mm_storeu_si128(ix.as_mut_ptr() as *mut __m128i, idx);
            // SAFETY: xi ≤ w − 2 and yi ≤ h − 2 (clamped), so both bytes at o and o + w are
            // inside data, whose length is at least w·h.
            let pair =
                |o: i32| unsafe { (data.add(o as usize) as *const u16).read_unaligned() as i32 };
            let g0 = _mm_set_epi32(pair(ix[3]), pair(ix[2]), pair(ix[1]), pair(ix[0]));
            let g1 = _mm_set_epi32(
                pair(ix[3] + w),
                pair(ix[2] + w),
                pair(ix[1] + w),
                pair(ix[0] + w),
            );
            let p00 = _mm256_cvtepi32_pd(_mm_and_si128(g0, byte));
            let p10 = _mm256_cvtepi32_pd(_mm_and_si128(_mm_srli_epi32::<8>(g0), byte));
            let p01 = _mm256_cvtepi32_pd(_mm_and_si128(g1, byte));
            let p11 = _mm256_cvtepi32_pd(_mm_and_si128(_mm_srli_epi32::<8>(g1), byte));
            let top = _mm256_fmadd_pd(fx, _mm256_sub_pd(p10, p00), p00);
            let bottom = _mm256_fmadd_pd(fx, _mm256_sub_pd(p11, p01), p01);
            let val = _mm256_fmadd_pd(fy, _mm256_sub_pd(bottom, top), top);
            let i = row + k0;
            // Bounds-checked slices of LANES values (the rows are padded to a multiple of it).
            let lanes = |v: &[f64]| -> __m256d {
                let c = &v[i..i + LANES];
                // SAFETY: c holds LANES = 4 f64s; loadu has no alignment requirement.
                unsafe { _mm256_loadu_pd(c.as_ptr()) }
            };
            let (i0, gx, gy) = (lanes(&tmpl.i0), lanes(&tmpl.gx), lanes(&tmpl.gy));
            let r = _mm256_and_pd(_mm256_sub_pd(_mm256_add_pd(val, vb), i0), mask);
            sgx = _mm256_fmadd_pd(gx, r, sgx);
            sgy = _mm256_fmadd_pd(gy, r, sgy);
            sr = _mm256_add_pd(sr, r);
            ss = _mm256_fmadd_pd(r, r, ss);
        }
    }
    let hsum = |v: __m256d| {
        let mut o = [0.0f64; 4];
        // SAFETY: o has room for 4 f64.
        unsafe { _mm256_storeu_pd(o.as_mut_ptr(), v) };
        (o[0] + o[1]) + (o[2] + o[3])
    };
    [hsum(sgx), hsum(sgy), hsum(sr), hsum(ss)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth texture: sum of sines, rotated by `ang` about (cx, cy) and shifted.
    fn texture(w: u32, h: u32, ang: f64, c: (f64, f64), shift: (f64, f64)) -> Vec<u8> {
        let (s, co) = ang.sin_cos();
        let mut out = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            for x in 0..w {
                // Inverse map: current pixel → texture coordinates.
                let (dx, dy) = (x as f64 - c.0 - shift.0, y as f64 - c.1 - shift.1);
                let (u, v) = (co * dx + s * dy + c.0, -s * dx + co * dy + c.1);
                let i = 128.0
                    + 50.0 * (0.31 * u + 0.2 * v).sin()
                    + 40.0 * (0.17 * u - 0.37 * v).cos()
                    + 20.0 * (0.05 * u * v / 10.0).sin();
                out.push(i.clamp(0.0, 255.0) as u8);
            }
        }
        out
    }

    #[test]
    fn anchored_alignment_undoes_a_drift_under_rotation() {
        let (w, h) = (80u32, 80u32);
        let ang = 0.6f64;
        let c = (40.0, 40.0);
        let shift = (2.0, -1.0);
        let f0 = texture(w, h, 0.0, c, (0.0, 0.0));
        let f1 = texture(w, h, ang, c, shift);
        let (g0, g1) = (
            Grey {
                data: &f0,
                width: w,
                height: h,
            },
            Grey {
                data: &f1,
                width: w,
                height: h,
            },
        );
        let x0 = (45.0, 37.0);
        // True position of x0 in f1: rotate about c, then shift.
        let (s, co) = ang.sin_cos();
        let (dx, dy) = (x0.0 - c.0, x0.1 - c.1);
        let truth = (
            co * dx - s * dy + c.0 + shift.0,
            s * dx + co * dy + c.1 + shift.1,
        );
        let a = Matrix2::new(co, -s, s, co);
        // Start 2 px off (a drifted KLT position).
        let got = align(&g0, x0, &a, &g1, (truth.0 + 1.5, truth.1 - 1.2), 7).unwrap();
        let e = (got.0 - truth.0).hypot(got.1 - truth.1);
        assert!(e < 0.2, "error {e} px");
    }

    /// The straightforward formulation of the alignment (per-pixel Jacobians and Gauss–Newton
    /// matrix, every sample bounds-checked), to check the one that runs against.
    fn reference_align(
        first: &Grey,
        x0: (f64, f64),
        a: &Matrix2<f64>,
        cur: &Grey,
        start: (f64, f64),
        half: i32,
    ) -> Option<((f64, f64), f64)> {
        let ait = a.try_inverse()?.transpose();
        let mut tm = Vec::new();
        let mut hm = Matrix3::<f64>::zeros();
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (x0.0 + dx as f64, x0.1 + dy as f64);
                let i0 = first.sample(x, y)?;
                let g0 = Vector2::new(
                    (first.sample(x + 1.0, y)? - first.sample(x - 1.0, y)?) / 2.0,
                    (first.sample(x, y + 1.0)? - first.sample(x, y - 1.0)?) / 2.0,
                );
                let g = ait * g0;
                let j = Vector3::new(g.x, g.y, 1.0);
                hm += j * j.transpose();
                tm.push((a * Vector2::new(dx as f64, dy as f64), i0, j));
            }
        }
        let hinv = hm.try_inverse()?;
        let start = Vector2::new(start.0, start.1);
        let (mut t, mut b) = (start, 0.0);
        for _ in 0..ANCHOR_ITERATIONS {
            let (mut g, mut ss) = (Vector3::<f64>::zeros(), 0.0);
            for (ad, i0, j) in &tm {
                let p = t + ad;
                let r = cur.sample(p.x, p.y)? + b - i0;
                g += j * r;
                ss += r * r;
            }
            let step = hinv * (-g);
            t += Vector2::new(step.x, step.y);
            b += step.z;
            if (t - start).norm() > ANCHOR_MAX_SHIFT_PX {
                return None;
            }
            if step.x.hypot(step.y) < ANCHOR_EPS_PX {
                return Some(((t.x, t.y), (ss / tm.len() as f64).sqrt()));
            }
        }
        None
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(500))]
        /// The vector kernel of one iteration's sums (AVX2, when this CPU has it) gives the
        /// one-sample-at-a-time sums, for any warp, window size and position, including
        /// windows that reach past the image (where both clamp their reads the same way).
        #[test]
        fn vector_window_sums_equal_the_scalar_ones(
            ang in -3.2f64..3.2,
            scale in 0.5f64..2.0,
            shear in -0.3f64..0.3,
            half in 0i32..12,
            tx in -5.0f64..85.0,
            ty in -5.0f64..65.0,
            b in -30.0f64..30.0,
        ) {
            let (w, h) = (80u32, 60u32);
            let f0 = texture(w, h, 0.3, (40.0, 30.0), (0.0, 0.0));
            let f1 = texture(w, h, 0.0, (40.0, 30.0), (0.0, 0.0));
            let g0 = Grey { data: &f0, width: w, height: h };
            let g1 = Grey { data: &f1, width: w, height: h };
            let Some(t) = template_samples(&g0, (40.0, 30.0), half) else {
                return Ok(());
            };
            let (s, co) = ang.sin_cos();
            let a = Matrix2::new(co, -s, s, co) * Matrix2::new(scale, shear, 0.0, 1.0 / scale);
            let at = Vector2::new(tx, ty);
            let want = window_sums_scalar(&t, &a, &g1, at, b);
            let got = window_sums(&t, &a, &g1, at, b);
            for (x, y) in want.iter().zip(got) {
                proptest::prop_assert!((x - y).abs() <= 1e-9 * (1.0 + x.abs()), "{want:?} vs {got:?}");
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]
        /// The alignment that runs (Gauss–Newton matrix from the template's sums, one bounds
        /// check per iteration) gives the straightforward formulation's result: the same
        /// position and residual, and the same failures, near the border too.
        #[test]
        fn alignment_equals_the_per_pixel_formulation(
            ang in -3.2f64..3.2,
            scale in 0.7f64..1.4,
            shear in -0.2f64..0.2,
            sx in -2.0f64..2.0,
            sy in -2.0f64..2.0,
            px in 2.0f64..78.0,
            py in 2.0f64..78.0,
            ox in -2.5f64..2.5,
            oy in -2.5f64..2.5,
        ) {
            let (w, h) = (80u32, 80u32);
            let c = (40.0, 40.0);
            let f0 = texture(w, h, 0.0, c, (0.0, 0.0));
            let f1 = texture(w, h, ang, c, (sx, sy));
            let g0 = Grey { data: &f0, width: w, height: h };
            let g1 = Grey { data: &f1, width: w, height: h };
            let (s, co) = ang.sin_cos();
            let a = Matrix2::new(co, -s, s, co) * Matrix2::new(scale, shear, 0.0, 1.0 / scale);
            let x0 = (px, py);
            let start = (px + ox, py + oy);
            let want = reference_align(&g0, x0, &a, &g1, start, 7);
            let got = template_samples(&g0, x0, 7)
                .and_then(|t| align_samples_rms(&t, &a, &g1, start));
            match (want, got) {
                (None, None) => {}
                (Some((p, r)), Some((q, rq))) => {
                    proptest::prop_assert!((p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9, "{p:?} vs {q:?}");
                    proptest::prop_assert!((r - rq).abs() < 1e-9 * (1.0 + r), "{r} vs {rq}");
                }
                (w_, g_) => proptest::prop_assert!(false, "reference {w_:?}, fast {g_:?}"),
            }
        }
    }
}
