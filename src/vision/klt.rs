//! [`KltTracker`]: `vpKltOpencv` (pyramidal Lucas–Kanade) with stable ids.
//!
//! `vpKltOpencv` drops lost points together with their ids, so indices shift from one frame to
//! the next: the id is the only stable link, and every call here returns `(id, u, v)`.

use std::collections::HashSet;

use super::ffi::bridge as ffi;
use super::{non_null, BackTrack, GreyImage, Keypoint, KltParams, VisionError};

impl Default for KltParams {
    /// `vpKltOpencv`'s own defaults (ViSP 3.5).
    fn default() -> Self {
        KltParams {
            max_features: 500,
            window_size: 10,
            quality: 0.01,
            min_distance: 15.0,
            harris_k: 0.04,
            block_size: 3,
            pyramid_levels: 3,
            min_eig_threshold: 1e-4,
        }
    }
}

/// The smallest KLT window: `cv::calcOpticalFlowPyrLK` asserts `winSize > 2`.
pub const MIN_WINDOW: i32 = 3;
/// The largest KLT window accepted (px): larger than any useful patch, and small enough that
/// OpenCV's per-point buffers stay bounded.
pub const MAX_WINDOW: i32 = 255;
/// The most pyramid levels accepted: each halves the image, so level 8 of 640 px is 2.5 px; a
/// larger value only risks OpenCV's allocation (2³¹ − 1 levels failed inside it).
pub const MAX_PYRAMID_LEVELS: i32 = 8;

impl KltParams {
    /// Ranges accepted by OpenCV's `goodFeaturesToTrack` / `calcOpticalFlowPyrLK`.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |m: String| Err(VisionError::InvalidArgument(m));
        if self.max_features <= 0 {
            return bad(format!(
                "max_features must be > 0, got {}",
                self.max_features
            ));
        }
        if !(MIN_WINDOW..=MAX_WINDOW).contains(&self.window_size) {
            return bad(format!(
                "the KLT window (--klt-window) must be in [{MIN_WINDOW}, {MAX_WINDOW}] px (OpenCV's pyramidal Lucas–Kanade needs more than 2), got {}",
                self.window_size
            ));
        }
        if !(self.quality > 0.0 && self.quality < 1.0) {
            return bad(format!("quality must be in ]0, 1[, got {}", self.quality));
        }
        if !(self.min_distance >= 0.0 && self.min_distance.is_finite()) {
            return bad(format!(
                "min_distance must be finite and >= 0, got {}",
                self.min_distance
            ));
        }
        if !self.harris_k.is_finite() {
            return bad("harris_k must be finite".into());
        }
        if self.block_size < 1 {
            return bad(format!("block_size must be >= 1, got {}", self.block_size));
        }
        if !(0..=MAX_PYRAMID_LEVELS).contains(&self.pyramid_levels) {
            return bad(format!(
                "the KLT pyramid levels (--klt-levels) must be in [0, {MAX_PYRAMID_LEVELS}] (level {MAX_PYRAMID_LEVELS} of a 640-px image is 2.5 px wide), got {}",
                self.pyramid_levels
            ));
        }
        if !(self.min_eig_threshold >= 0.0 && self.min_eig_threshold.is_finite()) {
            return bad(format!(
                "min_eig_threshold must be finite and >= 0, got {}",
                self.min_eig_threshold
            ));
        }
        Ok(())
    }
}

fn check_points(points: &[Keypoint]) -> Result<(), VisionError> {
    let mut ids = HashSet::with_capacity(points.len());
    for p in points {
        if !(p.u.is_finite() && p.v.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "point id {} has non-finite coordinates",
                p.id
            )));
        }
        if !ids.insert(p.id) {
            return Err(VisionError::InvalidArgument(format!(
                "duplicate point id {}",
                p.id
            )));
        }
    }
    Ok(())
}

/// A KLT tracker over a sequence of grey images of one size.
pub struct KltTracker {
    inner: cxx::UniquePtr<ffi::KltTracker>,
    /// `(width, height)` of the first image; later images must match.
    size: Option<(u32, u32)>,
}

impl KltTracker {
    pub fn new(params: &KltParams) -> Result<Self, VisionError> {
        params.validate()?;
        Ok(KltTracker {
            inner: non_null(ffi::new_klt_tracker(params)?, "KltTracker")?,
            size: None,
        })
    }

    pub fn set_params(&mut self, params: &KltParams) -> Result<(), VisionError> {
        params.validate()?;
        Ok(self.inner.pin_mut().set_params(params)?)
    }

    pub fn params(&self) -> Result<KltParams, VisionError> {
        Ok(self.inner.params()?)
    }

    fn check_size(&self, image: &GreyImage<'_>) -> Result<(), VisionError> {
        match self.size {
            Some((w, h)) if (w, h) != (image.width(), image.height()) => {
                Err(VisionError::InvalidImage(format!(
                    "image is {}x{} but the tracker was initialised on {w}x{h}",
                    image.width(),
                    image.height()
                )))
            }
            _ => Ok(()),
        }
    }

    /// Detect good features to track (Shi–Tomasi) in `image` and start tracking them with fresh
    /// ids `0, 1, …`. Replaces any previous points.
    pub fn init_detect(&mut self, image: &GreyImage<'_>) -> Result<Vec<Keypoint>, VisionError> {
        let pts = self.inner.pin_mut().init_detect(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
        )?;
        self.size = Some((image.width(), image.height()));
        Ok(pts)
    }

    /// Start tracking the given points (ids must be unique) in `image`. Replaces any previous
    /// points; later automatically assigned ids continue from `max(id) + 1`.
    pub fn init_with_points(
        &mut self,
        image: &GreyImage<'_>,
        points: &[Keypoint],
    ) -> Result<(), VisionError> {
        check_points(points)?;
        self.inner.pin_mut().init_with_points(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            points,
        )?;
        self.size = Some((image.width(), image.height()));
        Ok(())
    }

    /// Add points to the current set (positions in the last image). Ids must be unique, also
    /// against the points already tracked.
    pub fn add_points(&mut self, points: &[Keypoint]) -> Result<(), VisionError> {
        let mut all = self.features()?;
        all.extend_from_slice(points);
        check_points(&all)?;
        Ok(self.inner.pin_mut().add_points(points)?)
    }

    /// Track into `image`; returns the surviving points. Lost points are gone for good.
    pub fn track(&mut self, image: &GreyImage<'_>) -> Result<Vec<Keypoint>, VisionError> {
        self.check_size(image)?;
        let pts = self.inner.pin_mut().track(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
        )?;
        self.size = Some((image.width(), image.height()));
        Ok(pts)
    }

    /// Track `points` (positions in the last image) backward into the previous image, with the
    /// tracker's window and pyramid. Needs at least one [`track`](Self::track) call.
    pub fn track_backward(&mut self, points: &[Keypoint]) -> Result<Vec<BackTrack>, VisionError> {
        check_points(points)?;
        Ok(self.inner.pin_mut().track_backward(points)?)
    }

    /// Replace the tracked points (positions in the last image; ids must be unique), keeping
    /// the last image and its pyramid: the same as [`init_with_points`](Self::init_with_points)
    /// with the last image, without copying it and building its pyramid again. Later
    /// automatically assigned ids continue from `max(id) + 1`.
    pub fn set_points(&mut self, points: &[Keypoint]) -> Result<(), VisionError> {
        check_points(points)?;
        Ok(self.inner.pin_mut().set_points(points)?)
    }

    /// [`set_points`](Self::set_points), and start the next [`track`](Self::track)'s search
    /// for each point at its guess (`guesses[i]`, the same id as `points[i]`: where it is
    /// expected in the next image) rather than at its current position
    /// (`OPTFLOW_USE_INITIAL_FLOW`, `vpKltOpencv::setInitialGuess`). A good guess saves LK
    /// iterations on every pyramid level.
    ///
    /// With `levels: Some(l)` below the tracker's pyramid levels, the points are searched from
    /// their guesses over pyramid levels `0..=l` only: the coarser levels are there to find a
    /// large motion, which a good guess has already taken up. A point LK loses there is
    /// searched again over all levels from its guess; one it misleads is the caller's to find
    /// and [`retrack`](Self::retrack). `None`: all levels.
    pub fn set_points_with_guess(
        &mut self,
        points: &[Keypoint],
        guesses: &[Keypoint],
        levels: Option<i32>,
    ) -> Result<(), VisionError> {
        check_points(points)?;
        check_points(guesses)?;
        if points.len() != guesses.len() || points.iter().zip(guesses).any(|(p, g)| p.id != g.id) {
            return Err(VisionError::InvalidArgument(
                "set_points_with_guess: one guess per point, in the points' order".into(),
            ));
        }
        if let Some(l) = levels.filter(|l| *l < 0) {
            return Err(VisionError::InvalidArgument(format!(
                "set_points_with_guess: levels must be >= 0, got {l}"
            )));
        }
        Ok(self
            .inner
            .pin_mut()
            .set_points_with_guess(points, guesses, levels.unwrap_or(-1))?)
    }

    /// After a [`track`](Self::track) and before the points are replaced: search the points
    /// with the given ids again over all pyramid levels, from that track's guesses (from their
    /// positions in the previous image when it had none), as a track over all levels does. Their new positions replace those of the track
    /// (also for [`drop_backward_failures`](Self::drop_backward_failures)); a point LK loses
    /// leaves the tracker. Returns the points found (unknown ids are ignored).
    pub fn retrack(&mut self, ids: &[i64]) -> Result<Vec<Keypoint>, VisionError> {
        Ok(self.inner.pin_mut().retrack(ids)?)
    }

    /// Track into `image`, then track the survivors back into the previous image and drop those
    /// that do not come back within `max_fb_error_px` pixels of where they started
    /// (forward–backward error, Kalal et al. 2010). Dropped points leave the tracker.
    pub fn track_forward_backward(
        &mut self,
        image: &GreyImage<'_>,
        max_fb_error_px: f64,
    ) -> Result<Vec<Keypoint>, VisionError> {
        if !(max_fb_error_px >= 0.0 && max_fb_error_px.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "max_fb_error_px must be finite and >= 0, got {max_fb_error_px}"
            )));
        }
        self.check_size(image)?;
        let pts = self.inner.pin_mut().track_forward_backward(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            max_fb_error_px,
        )?;
        self.size = Some((image.width(), image.height()));
        Ok(pts)
    }

    /// The forward–backward gate of [`track_forward_backward`](Self::track_forward_backward)
    /// on the points with the given ids only, after a [`track`](Self::track) and before the
    /// points are replaced: each is tracked back into the previous image and dropped when it
    /// does not come back within `max_fb_error_px` of where it started (or the backward track
    /// fails). A point's result is the one the full pass gives (LK tracks points
    /// independently). Returns the dropped ids; unknown ids are ignored.
    pub fn drop_backward_failures(
        &mut self,
        ids: &[i64],
        max_fb_error_px: f64,
    ) -> Result<Vec<i64>, VisionError> {
        if !(max_fb_error_px >= 0.0 && max_fb_error_px.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "max_fb_error_px must be finite and >= 0, got {max_fb_error_px}"
            )));
        }
        Ok(self
            .inner
            .pin_mut()
            .drop_backward_failures(ids, max_fb_error_px)?)
    }

    /// The points currently tracked.
    pub fn features(&self) -> Result<Vec<Keypoint>, VisionError> {
        Ok(self.inner.features()?)
    }
}
