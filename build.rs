//! Builds the C++ side (cpp/, ViSP + OpenCV) when the `vision` feature is on.
fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_VISION").is_none() {
        return;
    }
    // The vision bridge build lives here (cmake crate + cxx-build); see cpp/.
}
