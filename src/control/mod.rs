//! The 3D-feature control law (eq. 9) in two implementations, and velocity saturation.

mod law;
mod saturation;
mod twist;
pub mod variants;

pub use law::*;
pub use saturation::*;
pub use twist::{twist_in_frame, Twist};
pub use variants::{AdaptiveGain, Gain, Interaction, Law};
