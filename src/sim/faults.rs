//! Faults injected into the rendered RGB-D frames the vision loop sees (`simulate` and
//! `record`), to test the front end against what a real camera on a moving robot delivers: an
//! occluder passing through the view, a global brightness change, motion blur and depth holes.
//! Pure image operations on the 8-bit grey image and the depth image (metres, 0 = no depth);
//! the target view and the first frame (where matching happens) are never faulted.

use serde::Serialize;

/// Grey level of the occluder: flat, so it carries no texture for the tracker to follow.
pub const OCCLUDER_GREY: u8 = 128;
/// Half-size (px) of a depth hole, centred in the image (as `record --fault-holes`).
pub const HOLE_HALF: (u32, u32) = (60, 45);
/// Longest motion-blur kernel accepted (px): beyond it the image is a smear, not a test.
pub const MAX_BLUR_PX: u32 = 64;

/// A time span `[t0, t1]` (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Span {
    pub t0: f64,
    pub t1: f64,
}

impl Span {
    pub fn contains(&self, t: f64) -> bool {
        t >= self.t0 && t <= self.t1
    }
    /// Where `t` is within the span, 0 at `t0` to 1 at `t1`.
    fn progress(&self, t: f64) -> f64 {
        if self.t1 > self.t0 {
            ((t - self.t0) / (self.t1 - self.t0)).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// The faults of a run; the default has none.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Faults {
    /// A vertical band covering `width` (fraction of the image width) that sweeps from left to
    /// right across the view during the span: flat grey, no depth (an untextured object too
    /// close for the depth sensor, or a hand over the lens).
    pub occluder: Option<(Span, f64)>,
    /// During the span, the left `fraction` of the image (full height) is covered: flat grey,
    /// no depth (a hand or a tool in front of the lens). `1` covers everything.
    pub cover: Option<(Span, f64)>,
    /// From `t0` on, every grey level is multiplied by `gain` (clamped to 0..=255): an
    /// auto-exposure jump or a light switched on.
    pub brightness: Option<(f64, f64)>,
    /// During the span, a horizontal box blur of `length` px (fast camera motion).
    pub blur: Option<(Span, u32)>,
    /// Frame steps whose depth gets a hole (zeros) of [`HOLE_HALF`] at the image centre.
    pub depth_holes: Vec<u64>,
    /// Frame steps the camera does not deliver (dropped frames): the loop gets no image there
    /// and the last command stays in force for that period. Not applied here (there is no
    /// frame to damage): the loop skips them.
    pub dropped: Vec<u64>,
}

impl Faults {
    /// Check the parameters (clear messages for the CLI).
    pub fn validate(&self) -> Result<(), String> {
        let span_ok =
            |s: &Span| s.t0.is_finite() && s.t1.is_finite() && s.t0 >= 0.0 && s.t1 >= s.t0;
        if let Some((s, w)) = &self.occluder {
            if !span_ok(s) {
                return Err(format!(
                    "occluder span {}..{} s: need 0 ≤ T0 ≤ T1",
                    s.t0, s.t1
                ));
            }
            if !(w.is_finite() && *w > 0.0 && *w <= 1.0) {
                return Err(format!(
                    "occluder width {w}: need a fraction of the image width in ]0, 1]"
                ));
            }
        }
        if let Some((s, f)) = &self.cover {
            if !span_ok(s) {
                return Err(format!("cover span {}..{} s: need 0 ≤ T0 ≤ T1", s.t0, s.t1));
            }
            if !(f.is_finite() && *f > 0.0 && *f <= 1.0) {
                return Err(format!(
                    "cover fraction {f}: need a fraction of the image width in ]0, 1]"
                ));
            }
        }
        if let Some((t0, gain)) = self.brightness {
            if !(t0.is_finite() && t0 >= 0.0) {
                return Err(format!("brightness start {t0} s: need T0 ≥ 0"));
            }
            if !(gain.is_finite() && gain > 0.0 && gain <= 16.0) {
                return Err(format!("brightness gain {gain}: need 0 < gain ≤ 16"));
            }
        }
        if let Some((s, len)) = &self.blur {
            if !span_ok(s) {
                return Err(format!("blur span {}..{} s: need 0 ≤ T0 ≤ T1", s.t0, s.t1));
            }
            if *len < 2 || *len > MAX_BLUR_PX {
                return Err(format!("blur length {len} px: need 2..={MAX_BLUR_PX}"));
            }
        }
        Ok(())
    }

    /// Apply the faults of frame `step` at time `t` to a `w × h` grey image and its depth.
    pub fn apply(&self, step: u64, t: f64, grey: &mut [u8], depth: &mut [f32], w: u32, h: u32) {
        let (wu, hu) = (w as usize, h as usize);
        if grey.len() != wu * hu || depth.len() != wu * hu || w == 0 {
            return;
        }
        if let Some((s, len)) = &self.blur {
            if s.contains(t) {
                box_blur_rows(grey, wu, *len as usize);
            }
        }
        if let Some((t0, gain)) = self.brightness {
            if t >= t0 {
                for g in grey.iter_mut() {
                    *g = (f64::from(*g) * gain).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        if let Some((s, width)) = &self.occluder {
            if s.contains(t) {
                let band = ((width * f64::from(w)).round() as usize).clamp(1, wu);
                // The band's left edge travels from fully left of the image to fully right.
                let x0 = (s.progress(t) * (wu + band) as f64).round() as i64 - band as i64;
                let lo = x0.max(0) as usize;
                let hi = ((x0 + band as i64).max(0) as usize).min(wu);
                for row in 0..hu {
                    let r = row * wu;
                    grey[r + lo..r + hi].fill(OCCLUDER_GREY);
                    depth[r + lo..r + hi].fill(0.0);
                }
            }
        }
        if let Some((s, f)) = &self.cover {
            if s.contains(t) {
                let hi = ((f * f64::from(w)).round() as usize).clamp(1, wu);
                for row in 0..hu {
                    let r = row * wu;
                    grey[r..r + hi].fill(OCCLUDER_GREY);
                    depth[r..r + hi].fill(0.0);
                }
            }
        }
        if self.depth_holes.contains(&step) {
            let (cx, cy) = (w / 2, h / 2);
            for y in cy.saturating_sub(HOLE_HALF.1)..(cy + HOLE_HALF.1).min(h) {
                for x in cx.saturating_sub(HOLE_HALF.0)..(cx + HOLE_HALF.0).min(w) {
                    depth[(y * w + x) as usize] = 0.0;
                }
            }
        }
    }
}

/// Horizontal box blur of `len` px (centred, clamped at the borders), row by row with a running
/// sum: O(w·h) whatever the length.
fn box_blur_rows(grey: &mut [u8], w: usize, len: usize) {
    let half = len / 2;
    let mut row = vec![0u8; w];
    for r in grey.chunks_mut(w) {
        row.copy_from_slice(r);
        let mut sum: u32 = 0;
        let mut lo = 0usize;
        let mut hi = 0usize; // window [lo, hi)
        for (x, out) in r.iter_mut().enumerate() {
            let want_lo = x.saturating_sub(half);
            let want_hi = (x + len - half).min(w);
            while hi < want_hi {
                sum += u32::from(row[hi]);
                hi += 1;
            }
            while lo < want_lo {
                sum -= u32::from(row[lo]);
                lo += 1;
            }
            *out = ((sum + (hi - lo) as u32 / 2) / (hi - lo) as u32) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 40;
    const H: u32 = 10;

    fn frame() -> (Vec<u8>, Vec<f32>) {
        let grey = (0..W * H).map(|i| ((i % W) * 6) as u8).collect();
        (grey, vec![0.8; (W * H) as usize])
    }

    #[test]
    fn no_faults_change_nothing() {
        let (mut g, mut d) = frame();
        let (g0, d0) = (g.clone(), d.clone());
        Faults::default().apply(5, 1.0, &mut g, &mut d, W, H);
        assert_eq!((g, d), (g0, d0));
    }

    #[test]
    fn cover_hides_the_left_part_during_its_span() {
        let f = Faults {
            cover: Some((Span { t0: 1.0, t1: 2.0 }, 0.75)),
            ..Faults::default()
        };
        f.validate().unwrap();
        let (w, h) = (8u32, 2u32);
        let mut g = vec![7u8; 16];
        let mut d = vec![0.5f32; 16];
        f.apply(3, 0.5, &mut g, &mut d, w, h);
        assert!(g.iter().all(|&x| x == 7));
        f.apply(4, 1.5, &mut g, &mut d, w, h);
        for row in 0..2 {
            for x in 0..8 {
                let i = row * 8 + x;
                assert_eq!(g[i] == OCCLUDER_GREY && d[i] == 0.0, x < 6, "x = {x}");
            }
        }
        assert!(Faults {
            cover: Some((Span { t0: 1.0, t1: 2.0 }, 1.5)),
            ..Faults::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn occluder_sweeps_left_to_right_and_removes_depth() {
        let f = Faults {
            occluder: Some((Span { t0: 1.0, t1: 3.0 }, 0.25)),
            ..Faults::default()
        };
        let covered = |t: f64| {
            let (mut g, mut d) = frame();
            f.apply(1, t, &mut g, &mut d, W, H);
            let cols: Vec<usize> = (0..W as usize).filter(|&x| d[x] == 0.0).collect();
            for &x in &cols {
                assert_eq!(g[x], OCCLUDER_GREY);
                assert_eq!(d[(H as usize - 1) * W as usize + x], 0.0, "whole column");
            }
            cols
        };
        assert!(covered(0.5).is_empty(), "before the span");
        assert!(covered(3.5).is_empty(), "after the span");
        // The band's left edge goes from −width to the right border over the span.
        assert_eq!(covered(1.4), (0..10).collect::<Vec<_>>());
        assert_eq!(covered(2.0), (15..25).collect::<Vec<_>>());
        assert_eq!(covered(2.6), (30..40).collect::<Vec<_>>());
    }

    #[test]
    fn brightness_scales_and_saturates_from_t0() {
        let f = Faults {
            brightness: Some((2.0, 1.5)),
            ..Faults::default()
        };
        let (mut g, mut d) = frame();
        f.apply(0, 1.9, &mut g, &mut d, W, H);
        assert_eq!(g, frame().0);
        f.apply(0, 2.0, &mut g, &mut d, W, H);
        assert_eq!(g[10], 90); // 60 · 1.5
        assert_eq!(g[39], 255); // 234 · 1.5 saturates
        assert_eq!(d, frame().1, "depth untouched");
    }

    #[test]
    fn blur_averages_along_rows_and_keeps_flat_regions() {
        let mut g = vec![0u8; 20];
        g[10] = 200;
        let mut d = vec![1.0f32; 20];
        let f = Faults {
            blur: Some((Span { t0: 0.0, t1: 1.0 }, 5)),
            ..Faults::default()
        };
        f.apply(0, 0.5, &mut g, &mut d, 20, 1);
        assert_eq!(&g[8..13], &[40, 40, 40, 40, 40]);
        assert_eq!(g[7], 0);
        assert_eq!(g[13], 0);
        let mut flat = vec![77u8; 20];
        f.apply(0, 0.5, &mut flat, &mut d, 20, 1);
        assert!(
            flat.iter().all(|&x| x == 77),
            "border clamping keeps flat rows flat"
        );
    }

    #[test]
    fn depth_hole_only_on_its_steps() {
        let f = Faults {
            depth_holes: vec![3],
            ..Faults::default()
        };
        let (w, h) = (200u32, 120u32);
        let mut g = vec![9u8; (w * h) as usize];
        let mut d = vec![0.5f32; (w * h) as usize];
        f.apply(2, 0.0, &mut g, &mut d, w, h);
        assert!(d.iter().all(|&z| z == 0.5));
        f.apply(3, 0.0, &mut g, &mut d, w, h);
        assert_eq!(d[(60 * w + 100) as usize], 0.0);
        assert_eq!(d[0], 0.5);
        assert_eq!(d.iter().filter(|&&z| z == 0.0).count(), (120 * 90) as usize);
    }

    #[test]
    fn bad_parameters_are_errors() {
        let bad = [
            Faults {
                occluder: Some((Span { t0: 2.0, t1: 1.0 }, 0.3)),
                ..Faults::default()
            },
            Faults {
                occluder: Some((Span { t0: 0.0, t1: 1.0 }, 0.0)),
                ..Faults::default()
            },
            Faults {
                brightness: Some((0.0, f64::NAN)),
                ..Faults::default()
            },
            Faults {
                blur: Some((Span { t0: 0.0, t1: 1.0 }, 1000)),
                ..Faults::default()
            },
        ];
        for f in bad {
            assert!(f.validate().is_err(), "{f:?}");
        }
        assert!(Faults::default().validate().is_ok());
    }
}
