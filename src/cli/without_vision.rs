//! `record`, `replay` and `regress` in a build without the vision bridge: they parse any
//! arguments and fail with a message saying what to install and how to rebuild.

use clap::Args;

macro_rules! needs_vision {
    ($name:ident, $cmd:literal, $doc:literal) => {
        #[doc = $doc]
        #[doc = ""]
        #[doc = "Not available in this build (no ViSP/OpenCV): rebuild with the default features."]
        #[derive(Debug, Args)]
        pub struct $name {
            #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
            rest: Vec<String>,
        }
        impl $name {
            pub fn run(self) -> anyhow::Result<i32> {
                anyhow::bail!("{}", super::common::NO_VISION.replace("CMD", $cmd))
            }
        }
    };
}

needs_vision!(
    Record,
    "record",
    "Record the closed-loop vision simulation as a dataset."
);
needs_vision!(
    Replay,
    "replay",
    "Replay a recorded sequence offline (open loop)."
);
needs_vision!(
    Regress,
    "regress",
    "Replay recorded sequences and compare with their expected outputs."
);
needs_vision!(
    Live,
    "live",
    "Live mode: servo a camera back to a target view, streaming velocities to a robot."
);
needs_vision!(
    Paper,
    "paper",
    "Regenerate the paper's figures and claims (needs the vision loop for Figs. 3, 6, 8)."
);
