//! The `--view` overlay: the frame, the FoV ellipses of the current and target sets (with the
//! larger wrapping radius of the two, as in the key frames) and the ids that came from a
//! re-acquisition, shown in a [`Window`] the caller opened.

use crate::camera::Intrinsics;
use crate::runner::Outcome;

/// A window that shows BGR frames (`vs3d live servo --view`: a child process).
pub trait Window {
    /// Show one `width × height` BGR frame; `Ok(true)` when the user asked to quit (q, Esc,
    /// the window closed), an error when the display is gone.
    fn show(&mut self, bgr: &[u8], width: u32, height: u32) -> Result<bool, String>;
}

pub(super) struct LiveView {
    window: Box<dyn Window>,
    k: Intrinsics,
    reacquired: Vec<u64>,
}

impl LiveView {
    pub(super) fn new(window: Box<dyn Window>, k: &Intrinsics) -> Self {
        LiveView {
            window,
            k: *k,
            reacquired: Vec::new(),
        }
    }

    /// Draw and show one frame; `true` when the user asked to quit.
    pub(super) fn show(&mut self, o: &Outcome, caption: &str) -> Result<bool, String> {
        use crate::fov::{ellipse_at, shared_radius};
        use crate::geometry::centroid;
        self.reacquired
            .extend(o.step.added.iter().map(|(id, _)| *id));
        let (tracked, ellipses) = match &o.step.frame {
            Some(f) => {
                let tracked: Vec<(u64, f64, f64)> = f
                    .set
                    .ids
                    .iter()
                    .zip(&f.pixels)
                    .map(|(id, (u, v))| (*id, *u, *v))
                    .collect();
                let radius = shared_radius(&f.set.current, &f.set.target);
                let ell =
                    |pts: &[nalgebra::Vector3<f64>]| ellipse_at(&self.k, centroid(pts), radius);
                (tracked, (ell(&f.set.current), ell(&f.set.target)))
            }
            None => (Vec::new(), (None, None)),
        };
        let kept: std::collections::BTreeSet<u64> = tracked.iter().map(|t| t.0).collect();
        let dropped: Vec<(f64, f64)> = o
            .step
            .before
            .iter()
            .filter(|(id, _)| !kept.contains(id))
            .map(|(_, p)| *p)
            .collect();
        let (w, h) = (o.frame.depth.width, o.frame.depth.height);
        let overlay = crate::report::frames::Overlay {
            grey: &o.frame.grey,
            width: w,
            height: h,
            stride: w,
            tracked: &tracked,
            target: &o.target_px,
            dropped: &dropped,
            reacquired: &self.reacquired,
            current_ellipse: ellipses.0,
            target_ellipse: ellipses.1,
            swept: &[],
            caption,
        };
        let bgr =
            crate::report::frames::render_overlay(&overlay).map_err(|e| super::error::chain(&e))?;
        self.window.show(&bgr, w, h)
    }
}
