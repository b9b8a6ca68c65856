//! [`KeypointMatcher`]: `vpKeyPoint` detection, description and kNN matching with Lowe's ratio
//! test, current image (query) against a reference image (train).

use super::ffi::bridge as ffi;
use super::{non_null, GreyImage, Keypoint, Match, VisionError};

/// ViSP's default ratio threshold (`vpKeyPoint`, `m_matchingRatioThreshold = 0.85`).
pub const DEFAULT_RATIO: f64 = 0.85;
/// Default cap on keypoints per image: ORB's own default (`cv::ORB::create()`, 500).
pub const DEFAULT_MAX_FEATURES: u32 = 500;
/// The largest keypoint cap accepted (`--max-keypoints`): a 1280×720 image gives a few
/// thousand keypoints, so no user needs more, and the corner detectors' oversampling
/// (4 × the cap, in C++ `int`) stays far from overflowing.
pub const MAX_FEATURES_LIMIT: u32 = 100_000;

/// Which detector / extractor / matcher `vpKeyPoint` should create (OpenCV names), and the
/// filtering. Binary descriptors (ORB, BRISK, AKAZE) go with `"BruteForce-Hamming"`, float ones
/// (SIFT, KAZE) with `"BruteForce"` (L2) or `"FlannBased"`.
#[derive(Debug, Clone, PartialEq)]
pub struct MatcherConfig {
    pub detector: String,
    pub extractor: String,
    pub matcher: String,
    /// Lowe ratio threshold in ]0, 1]: keep a match when `d₁ / d₂ < ratio`.
    pub ratio: f64,
    /// Keep at most this many keypoints per image (strongest responses), in
    /// 1..=[`MAX_FEATURES_LIMIT`].
    pub max_features: u32,
    /// Further detectors whose keypoints the front end matches separately (each against its
    /// own reference of the target) and merges before one RANSAC, e.g. ORB beside SIFT
    /// (`--detector sift+orb`): SIFT's blobs on textured surfaces, ORB's corners on
    /// textureless ones. Their `ratio` and `max_features` are this configuration's. A
    /// [`KeypointMatcher`] itself is one detector and ignores this list.
    pub also: Vec<MatcherConfig>,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self::orb()
    }
}

impl MatcherConfig {
    fn named(detector: &str, extractor: &str, matcher: &str) -> Self {
        MatcherConfig {
            detector: detector.into(),
            extractor: extractor.into(),
            matcher: matcher.into(),
            ratio: DEFAULT_RATIO,
            max_features: DEFAULT_MAX_FEATURES,
            also: Vec::new(),
        }
    }
    /// ORB + ORB + Hamming brute force (ViSP's default).
    pub fn orb() -> Self {
        Self::named("ORB", "ORB", "BruteForce-Hamming")
    }
    /// FAST corners described by ORB.
    pub fn fast_orb() -> Self {
        Self::named("FAST", "ORB", "BruteForce-Hamming")
    }
    /// SIFT + SIFT + L2 brute force (SIFT is in OpenCV's main features2d module since 4.4).
    pub fn sift() -> Self {
        Self::named("SIFT", "SIFT", "BruteForce")
    }
    /// AKAZE + AKAZE (binary MLDB descriptors) + Hamming brute force.
    pub fn akaze() -> Self {
        Self::named("AKAZE", "AKAZE", "BruteForce-Hamming")
    }
    /// SIFT and ORB, matched separately and merged before one RANSAC (see [`Self::also`]).
    pub fn sift_orb() -> Self {
        MatcherConfig {
            also: vec![Self::orb()],
            ..Self::sift()
        }
    }

    /// Every detector of this configuration (itself first, then [`Self::also`]), each with this
    /// configuration's ratio and keypoint cap and no further list.
    pub fn each(&self) -> Vec<MatcherConfig> {
        std::iter::once(self)
            .chain(&self.also)
            .map(|c| MatcherConfig {
                detector: c.detector.clone(),
                extractor: c.extractor.clone(),
                matcher: c.matcher.clone(),
                ratio: self.ratio,
                max_features: self.max_features,
                also: Vec::new(),
            })
            .collect()
    }

    fn validate(&self) -> Result<(), VisionError> {
        for (what, name) in [
            ("detector", &self.detector),
            ("extractor", &self.extractor),
            ("matcher", &self.matcher),
        ] {
            if name.trim().is_empty() || name.contains('\0') {
                return Err(VisionError::InvalidArgument(format!(
                    "{what} name '{name}' is empty or invalid"
                )));
            }
        }
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return Err(VisionError::InvalidArgument(format!(
                "ratio must be in ]0, 1], got {}",
                self.ratio
            )));
        }
        if !(1..=MAX_FEATURES_LIMIT).contains(&self.max_features) {
            return Err(VisionError::InvalidArgument(format!(
                "the keypoint cap (max_features) must be in 1..={MAX_FEATURES_LIMIT}, got {}",
                self.max_features
            )));
        }
        Ok(())
    }
}

fn check_mask(image: &GreyImage<'_>, mask: Option<&[u8]>) -> Result<(), VisionError> {
    match mask {
        Some(m) if m.len() != image.width() as usize * image.height() as usize => {
            Err(VisionError::InvalidArgument(format!(
                "detection mask is {} bytes, expected {}×{}",
                m.len(),
                image.width(),
                image.height()
            )))
        }
        _ => Ok(()),
    }
}

/// `vpKeyPoint` with a reference image. Typical use: [`build_reference`](Self::build_reference)
/// on the target view, then [`match_image`](Self::match_image) on each current view.
pub struct KeypointMatcher {
    inner: cxx::UniquePtr<ffi::KeypointMatcher>,
    config: MatcherConfig,
}

impl KeypointMatcher {
    pub fn new(config: &MatcherConfig) -> Result<Self, VisionError> {
        config.validate()?;
        let params = ffi::KeypointMatcherParams {
            detector: config.detector.clone(),
            extractor: config.extractor.clone(),
            matcher: config.matcher.clone(),
            ratio: config.ratio,
            max_features: config.max_features,
        };
        let inner = non_null(ffi::new_keypoint_matcher(&params)?, "KeypointMatcher")?;
        Ok(KeypointMatcher {
            inner,
            config: config.clone(),
        })
    }

    pub fn config(&self) -> &MatcherConfig {
        &self.config
    }

    /// Detect and describe the reference (train) keypoints; returns how many were kept.
    pub fn build_reference(&mut self, image: &GreyImage<'_>) -> Result<u32, VisionError> {
        self.build_reference_masked(image, None)
    }

    /// As [`build_reference`](Self::build_reference), detecting only where `mask` (width ×
    /// height bytes, row-major) is non-zero, e.g. where the depth is usable: the keypoint cap
    /// then goes to pixels that can become 3D features.
    pub fn build_reference_masked(
        &mut self,
        image: &GreyImage<'_>,
        mask: Option<&[u8]>,
    ) -> Result<u32, VisionError> {
        check_mask(image, mask)?;
        Ok(self.inner.pin_mut().build_reference(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            mask.unwrap_or(&[]),
        )?)
    }

    /// Match the current (query) image against the reference: one [`Match`] per query keypoint
    /// that passed the ratio test (and ViSP's single-match filter: each reference keypoint is
    /// used at most once). An image without keypoints gives an empty list.
    pub fn match_image(&mut self, image: &GreyImage<'_>) -> Result<Vec<Match>, VisionError> {
        self.match_image_masked(image, None)
    }

    /// As [`match_image`](Self::match_image), detecting query keypoints only where `mask` is
    /// non-zero.
    pub fn match_image_masked(
        &mut self,
        image: &GreyImage<'_>,
        mask: Option<&[u8]>,
    ) -> Result<Vec<Match>, VisionError> {
        check_mask(image, mask)?;
        Ok(self.inner.pin_mut().match_image(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            mask.unwrap_or(&[]),
        )?)
    }

    /// How many keypoints the last [`match_image`](Self::match_image) image gave (detected
    /// within its mask and described), matched or not; 0 before the first. Few of them means
    /// the image itself shows nothing to match (no texture, a covered lens, too dark).
    pub fn last_query_keypoints(&self) -> u32 {
        self.inner.last_query_keypoints()
    }

    /// The reference keypoints, `id` = index (= [`Match::train_index`]).
    pub fn reference_keypoints(&self) -> Result<Vec<Keypoint>, VisionError> {
        Ok(self.inner.reference_keypoints()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cap of 0 or above [`MAX_FEATURES_LIMIT`] is refused before the C++ side is called.
    #[test]
    fn keypoint_cap_out_of_range_is_refused() {
        for cap in [0, MAX_FEATURES_LIMIT + 1, 600_000_000, u32::MAX] {
            let c = MatcherConfig {
                max_features: cap,
                ..MatcherConfig::orb()
            };
            let Err(e) = KeypointMatcher::new(&c) else {
                panic!("max_features {cap} accepted");
            };
            assert_eq!(
                e.to_string(),
                format!("invalid argument: the keypoint cap (max_features) must be in 1..=100000, got {cap}")
            );
        }
        let c = MatcherConfig {
            max_features: MAX_FEATURES_LIMIT,
            ..MatcherConfig::orb()
        };
        assert!(KeypointMatcher::new(&c).is_ok());
    }

    /// The C++ side on its own (the Rust checks bypassed): 0 and a cap whose oversampling
    /// (×4 for ORB and FAST) would overflow an int are `std::invalid_argument`, not a negative
    /// or wrapped detector request.
    #[test]
    fn cpp_refuses_a_zero_or_overflowing_cap() {
        let params =
            |detector: &str, extractor: &str, matcher: &str, cap: u32| ffi::KeypointMatcherParams {
                detector: detector.into(),
                extractor: extractor.into(),
                matcher: matcher.into(),
                ratio: DEFAULT_RATIO,
                max_features: cap,
            };
        let int_max = i32::MAX as u32;
        for (detector, extractor, matcher, cap, limit) in [
            ("ORB", "ORB", "BruteForce-Hamming", 0, int_max / 4),
            ("ORB", "ORB", "BruteForce-Hamming", 600_000_000, int_max / 4),
            (
                "FAST",
                "ORB",
                "BruteForce-Hamming",
                int_max / 4 + 1,
                int_max / 4,
            ),
            ("SIFT", "SIFT", "BruteForce", 0, int_max),
            ("SIFT", "SIFT", "BruteForce", u32::MAX, int_max),
        ] {
            let Err(e) = ffi::new_keypoint_matcher(&params(detector, extractor, matcher, cap))
            else {
                panic!("{detector}: max_features {cap} accepted");
            };
            assert_eq!(
                e.what(),
                format!("KeypointMatcher::new: max_features must be in [1, {limit}], got {cap}"),
                "{detector}"
            );
        }
        for (detector, extractor, matcher, cap) in [
            ("ORB", "ORB", "BruteForce-Hamming", int_max / 4),
            ("SIFT", "SIFT", "BruteForce", int_max),
        ] {
            assert!(
                ffi::new_keypoint_matcher(&params(detector, extractor, matcher, cap)).is_ok(),
                "{detector}: max_features {cap} refused"
            );
        }
    }
}
