//! The report's starts as `vs3d simulate` (or `basin`) argument lists, written once.
//!
//! A [`Scenario`] is only an ordered list of command-line words: the report parses it with the
//! subcommand's own clap parser and prints it, so the printed command is the run. The named
//! starts are the paper's (Fig. 3's 178° about z, the 122° start of Figs. 4 and 6, the same
//! angles about an eigen-axis). This file uses `std` only, so the integration tests that run
//! the same starts include it (`#[path = "../src/cli/paper/scenario.rs"]`) instead of writing
//! the argument lists again.

// Each including test binary uses a part of it.
#![allow(dead_code)]

/// The gain of the paper-like runs (s⁻¹): the paper gives none; see the report's rows 1–2.
pub const LAMBDA: &str = "0.2";

/// The translation of the paper's starts, p(0) = [0, 0, −0.12] m.
pub const TRANSLATION: &str = "--translation=0,0,-0.12";

/// The axis of the 122° start of Figs. 4 and 6.
pub const AXIS_122: &str = "--axis=0.2,-0.05,-0.98";

/// An ordered list of command-line words (without the program and subcommand names).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Scenario {
    words: Vec<String>,
}

impl Scenario {
    pub fn new() -> Self {
        Self::default()
    }

    /// Fig. 3's pose: θ0 = 178° about r = z, p(0) = [0, 0, −0.12] m (no gain, no duration).
    pub fn fig3_pose() -> Self {
        Self::new().args(["--axis", "0,0,1", "--angle", "178", TRANSLATION])
    }

    /// Fig. 3: [`Self::fig3_pose`] with λ = 0.2.
    pub fn fig3() -> Self {
        Self::fig3_pose().lambda(LAMBDA)
    }

    /// The pose of Figs. 4 and 6: θ0 = 122° about [0.2, −0.05, −0.98] through the target
    /// centroid, p(0) = [0, 0, −0.12] m.
    pub fn pose_122() -> Self {
        Self::new().args([
            AXIS_122,
            "--angle",
            "122",
            TRANSLATION,
            "--pivot",
            "centroid",
        ])
    }

    /// Figs. 4 and 6: [`Self::pose_122`] with λ = 0.2.
    pub fn start_122() -> Self {
        Self::pose_122().lambda(LAMBDA)
    }

    /// θ0 = `angle` about the axis word `axis` (`--axis=x,y,z`) through the target centroid,
    /// p(0) = [0, 0, −0.12] m (no gain): the starts on (or near) an eigen-axis of M̂.
    pub fn pose_about_centroid(axis: &str, angle: &str) -> Self {
        Self::new().args([axis, "--angle", angle, TRANSLATION, "--pivot", "centroid"])
    }

    /// [`Self::pose_about_centroid`] with λ = 0.2.
    pub fn about_centroid(axis: &str, angle: &str) -> Self {
        Self::pose_about_centroid(axis, angle).lambda(LAMBDA)
    }

    /// The vision starts of Figs. 7–8 and Section III-A: the rendered `scene` turned `angle`
    /// degrees about the optical axis through the target centroid and moved by the
    /// `--translation=x,y,z` word `translation` (no gain, no duration).
    pub fn fig8_pose(scene: &str, angle: &str, translation: &str) -> Self {
        Self::new().flag("--scene", scene).args([
            "--axis",
            "0,0,1",
            "--angle",
            angle,
            translation,
            "--pivot",
            "centroid",
        ])
    }

    /// Fig. 8's vision start: the central object turned 40° and moved by (0.3, 0.18, −0.1) m,
    /// its initial ellipse across the border of V, with λ = 0.5.
    pub fn fig8_central(scene: &str) -> Self {
        Self::fig8_pose(scene, "40", "--translation=0.3,0.18,-0.1").lambda("0.5")
    }

    /// `--axis=x,y,z` for an axis.
    pub fn axis_word(a: &[f64; 3]) -> String {
        format!("--axis={},{},{}", a[0], a[1], a[2])
    }

    /// Append words.
    pub fn args<I, S>(mut self, words: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        self.words.extend(words.into_iter().map(Into::into));
        self
    }

    /// Append one word.
    pub fn arg(self, word: impl Into<String>) -> Self {
        self.args([word.into()])
    }

    /// Append `--name value`.
    pub fn flag(self, name: &str, value: impl std::fmt::Display) -> Self {
        self.args([name.to_string(), value.to_string()])
    }

    pub fn lambda(self, l: impl std::fmt::Display) -> Self {
        self.flag("--lambda", l)
    }

    /// `--duration D` (seconds, printed as Rust prints the number: 60, 12.5).
    pub fn duration(self, d: f64) -> Self {
        self.flag("--duration", d)
    }

    /// The words, in order.
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// The words as `&str`, for `Command::args`.
    pub fn strs(&self) -> Vec<&str> {
        self.words.iter().map(String::as_str).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_named_starts_are_the_papers() {
        assert_eq!(
            Scenario::fig3().duration(60.0).strs(),
            [
                "--axis",
                "0,0,1",
                "--angle",
                "178",
                "--translation=0,0,-0.12",
                "--lambda",
                "0.2",
                "--duration",
                "60"
            ]
        );
        assert_eq!(
            Scenario::start_122().duration(12.5).strs().join(" "),
            "--axis=0.2,-0.05,-0.98 --angle 122 --translation=0,0,-0.12 --pivot centroid --lambda 0.2 --duration 12.5"
        );
        assert_eq!(
            Scenario::fig8_central("s.json").duration(15.0).strs().join(" "),
            "--scene s.json --axis 0,0,1 --angle 40 --translation=0.3,0.18,-0.1 --pivot centroid --lambda 0.5 --duration 15"
        );
        assert_eq!(
            Scenario::about_centroid(&Scenario::axis_word(&[0.5, -1.0, 0.25]), "180").strs()[0],
            "--axis=0.5,-1,0.25"
        );
    }
}
