//! Builds the C++ side (cpp/, ViSP + OpenCV) when the `vision` feature is on.
//!
//! Steps (feature `vision` only):
//! 1. `cxx_build::bridge("src/vision/ffi.rs")` generates the bridge code and headers
//!    (`$OUT_DIR/cxxbridge/include/{rust/cxx.h, vs3d/src/vision/ffi.rs.h}`);
//! 2. the `cmake` crate builds `cpp/` (`find_package(VISP)`) into the static library `vs3d_cpp`,
//!    given those headers, and installs `share/vs3d_link_libs.txt`: the absolute paths of all the
//!    libraries the ViSP modules need, resolved by CMake from ViSP's imported targets;
//! 3. the generated glue is compiled (`vs3d_bridge`, include dir `cpp/include` only: the bridge
//!    header is a pimpl and includes no ViSP/OpenCV header);
//! 4. link order: `vs3d_bridge`, `vs3d_cpp`, then the ViSP/OpenCV shared libraries read from
//!    the file of step 2 (falling back to `pkg-config --libs visp` if it is missing).
//!
//! With feature `realsense`: an rpath to librealsense2's directory (see `realsense::rpath`).
fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_REALSENSE").is_some() {
        realsense::rpath();
    }
    if std::env::var_os("CARGO_FEATURE_VISION").is_none() {
        return;
    }
    // The vision bridge build lives here (cmake crate + cxx-build); see cpp/.
    vision::build();
}

mod realsense {
    use std::process::Command;

    /// realsense-sys links librealsense2 through `pkg-config realsense2`, but the link arguments
    /// of a dependency's build script never reach our binaries, so a library outside the
    /// loader's default path (the test harness in `.venv-realsense`, Intel's package in a
    /// custom prefix) would need LD_LIBRARY_PATH. Emit `-Wl,-rpath,<libdir>` for our binaries,
    /// tests, benches and examples instead; system directories (`/usr/lib…`, `/lib…`) need none.
    pub fn rpath() {
        println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
        let Some(libdir) = variable("libdir") else {
            println!(
                "cargo:warning=pkg-config finds no realsense2: install Intel's librealsense2-dev, \
                 or run `scripts/setup --realsense` for the test harness"
            );
            return;
        };
        if let Some(dir) = variable("pcfiledir") {
            println!("cargo:rerun-if-changed={dir}/realsense2.pc");
        }
        if !(libdir.starts_with("/usr/lib") || libdir.starts_with("/lib")) {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{libdir}");
        }
    }

    fn variable(name: &str) -> Option<String> {
        let out = Command::new("pkg-config")
            .args([&format!("--variable={name}"), "realsense2"])
            .output()
            .ok()?;
        let value = String::from_utf8_lossy(&out.stdout).trim().to_string();
        (out.status.success() && !value.is_empty()).then_some(value)
    }
}

mod vision {
    use std::collections::BTreeSet;
    use std::env;
    use std::fs;
    use std::path::{Path, PathBuf};
    use std::process::Command;

    const BRIDGE: &str = "src/vision/ffi.rs";

    pub fn build() {
        let manifest = PathBuf::from(
            env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"),
        );
        let out_dir = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
        let cpp = manifest.join("cpp");

        println!("cargo:rerun-if-changed={BRIDGE}");
        // The directory itself too, so that adding a file to cpp/src reruns the build.
        println!("cargo:rerun-if-changed={}", cpp.join("src").display());
        for file in cpp_files(&cpp) {
            println!("cargo:rerun-if-changed={}", file.display());
        }
        println!("cargo:rerun-if-env-changed=VS3D_CPP_JOBS");

        // 1. Generate the bridge (headers are written by this call); with `ros2`, the DDS
        //    bridge beside it.
        let ros2 = env::var_os("CARGO_FEATURE_ROS2").is_some();
        let mut bridges = vec![BRIDGE];
        if ros2 {
            bridges.push(super::ros2::BRIDGE);
        }
        let mut glue = cxx_build::bridges(bridges);
        let cxx_include = out_dir.join("cxxbridge").join("include");

        // 2. The C++ wrappers, through CMake.
        let mut cfg = cmake::Config::new(&cpp);
        cfg.define("CXXBRIDGE_INCLUDE_DIR", &cxx_include);
        if ros2 {
            // The ROS 2 message types, from the .msg definitions under ros2/msg, as one IDL
            // file for idlc (Cyclone DDS), which CMake runs.
            let idl = super::ros2::write_idl(&manifest.join("ros2").join("msg"), &out_dir);
            cfg.define("VS3D_ROS2", "ON");
            cfg.define("VS3D_ROS2_IDL", &idl);
        } else {
            cfg.define("VS3D_ROS2", "OFF");
        }
        if let Ok(jobs) = env::var("VS3D_CPP_JOBS") {
            cfg.env("CMAKE_BUILD_PARALLEL_LEVEL", jobs);
        }
        let dst = cfg.build();

        // 3. The cxx glue.
        glue.include(cpp.join("include"))
            .std("c++17")
            .compile("vs3d_bridge");

        // 4. Link: our static library, then ViSP and its dependencies.
        println!(
            "cargo:rustc-link-search=native={}",
            dst.join("lib").display()
        );
        println!("cargo:rustc-link-lib=static=vs3d_cpp");
        let list = dst.join("share").join("vs3d_link_libs.txt");
        match fs::read_to_string(&list) {
            Ok(text) => link_from_cmake(&text),
            Err(err) => {
                println!(
                    "cargo:warning=cannot read {} ({err}); falling back to pkg-config --libs visp",
                    list.display()
                );
                link_from_pkg_config();
            }
        }
        println!("cargo:rustc-link-lib=dylib=stdc++");
    }

    fn cpp_files(dir: &Path) -> Vec<PathBuf> {
        let mut files = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            let Ok(entries) = fs::read_dir(&d) else {
                continue;
            };
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    stack.push(path);
                } else if matches!(
                    path.extension().and_then(|e| e.to_str()),
                    Some("cpp" | "h" | "hpp" | "txt")
                ) {
                    files.push(path);
                }
            }
        }
        files.sort();
        files
    }

    /// One line per library: an absolute path (`/usr/lib/.../libvisp_core.so.3.5.0`) or `-lname`.
    fn link_from_cmake(text: &str) {
        let mut dirs = BTreeSet::new();
        let mut libs = Vec::new();
        for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
            if let Some(name) = line.strip_prefix("-l") {
                libs.push(format!("dylib={name}"));
                continue;
            }
            let path = Path::new(line);
            let (Some(dir), Some(file)) =
                (path.parent(), path.file_name().and_then(|f| f.to_str()))
            else {
                println!("cargo:warning=ignoring link entry '{line}'");
                continue;
            };
            dirs.insert(dir.to_path_buf());
            libs.push(link_spec(dir, file));
        }
        for d in dirs {
            println!("cargo:rustc-link-search=native={}", d.display());
        }
        let mut seen = BTreeSet::new();
        for l in libs {
            if seen.insert(l.clone()) {
                println!("cargo:rustc-link-lib={l}");
            }
        }
    }

    /// `libfoo.so.1.2` → `dylib=foo` when the development symlink `libfoo.so` exists beside it,
    /// else the exact file (`dylib:+verbatim=libfoo.so.1.2`). Static system archives (Debian's
    /// empty `libpthread.a` stub) are linked as the shared library of the same name.
    fn link_spec(dir: &Path, file: &str) -> String {
        let stem = file.strip_prefix("lib").unwrap_or(file);
        if let Some(pos) = stem.find(".so") {
            let name = &stem[..pos];
            if dir.join(format!("lib{name}.so")).exists() {
                return format!("dylib={name}");
            }
            return format!("dylib:+verbatim={file}");
        }
        if let Some(name) = stem.strip_suffix(".a") {
            if matches!(name, "pthread" | "m" | "dl" | "rt") {
                return format!("dylib={name}");
            }
            return format!("static:-bundle={name}");
        }
        format!("dylib:+verbatim={file}")
    }

    fn link_from_pkg_config() {
        let output = Command::new("pkg-config").args(["--libs", "visp"]).output();
        let text = match output {
            Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).into_owned(),
            _ => panic!(
                "cannot find ViSP: neither the CMake link list nor `pkg-config --libs visp` worked \
                 (install libvisp-dev, or build without --features vision)"
            ),
        };
        for tok in text.split_whitespace() {
            if let Some(dir) = tok.strip_prefix("-L") {
                println!("cargo:rustc-link-search=native={dir}");
            } else if let Some(name) = tok.strip_prefix("-l") {
                println!("cargo:rustc-link-lib=dylib={name}");
            }
        }
    }
}

/// ROS 2 message definitions (`.msg`) → one OMG IDL file with ROS 2's DDS mapping
/// (`pkg/msg/Name` is `pkg::msg::dds_::Name_`), for Cyclone DDS's idlc.
mod ros2 {
    use std::collections::BTreeSet;
    use std::fs;
    use std::path::{Path, PathBuf};

    pub const BRIDGE: &str = "src/ros/dds.rs";

    /// The messages vs3d publishes and subscribes to (their dependencies come along).
    const ROOTS: &[&str] = &[
        "geometry_msgs/TwistStamped",
        "sensor_msgs/Image",
        "sensor_msgs/CameraInfo",
    ];

    pub fn write_idl(msg_dir: &Path, out_dir: &Path) -> PathBuf {
        println!("cargo:rerun-if-changed={}", msg_dir.display());
        println!("cargo:rerun-if-changed={BRIDGE}");
        let mut done = BTreeSet::new();
        let mut text = String::from(
            "// Generated by vs3d's build.rs from ros2/msg/*.msg (ROS 2's DDS mapping). Do not edit.\n",
        );
        for r in ROOTS {
            emit(msg_dir, r, &mut done, &mut text);
        }
        let dir = out_dir.join("ros2");
        fs::create_dir_all(&dir).expect("create OUT_DIR/ros2");
        let path = dir.join("vs3d_ros2.idl");
        if fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            fs::write(&path, &text).expect("write the ROS 2 IDL");
        }
        path
    }

    fn idl_name(full: &str) -> String {
        let (pkg, name) = full.split_once('/').expect("pkg/Name");
        format!("{pkg}::msg::dds_::{name}_")
    }

    /// Emit `full` (`pkg/Name`) after everything it uses.
    fn emit(msg_dir: &Path, full: &str, done: &mut BTreeSet<String>, out: &mut String) {
        if done.contains(full) {
            return;
        }
        let (pkg, name) = full.split_once('/').expect("pkg/Name");
        let file = msg_dir.join(pkg).join(format!("{name}.msg"));
        let src = fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("ROS 2 message {full}: {}: {e}", file.display()));
        let mut fields = Vec::new();
        for line in src.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let mut parts = line.split_whitespace();
            let (Some(ty), Some(field)) = (parts.next(), parts.next()) else {
                panic!("{}: cannot read the field '{line}'", file.display());
            };
            if line.contains('=') {
                continue; // a constant: not part of the wire type
            }
            // Arrays: T[] (a sequence) or T[N] (fixed).
            let (base, array) = match ty.find('[') {
                Some(i) => (
                    &ty[..i],
                    Some(ty[i + 1..].trim_end_matches(']').to_string()),
                ),
                None => (ty, None),
            };
            let idl_ty = match primitive(base) {
                Some(p) => p.to_string(),
                None => {
                    let dep = if base.contains('/') {
                        base.to_string()
                    } else {
                        format!("{pkg}/{base}")
                    };
                    emit(msg_dir, &dep, done, out);
                    idl_name(&dep)
                }
            };
            fields.push(match array.as_deref() {
                None => format!("{idl_ty} {field};"),
                Some("") => format!("sequence<{idl_ty}> {field};"),
                Some(n) => format!("{idl_ty} {field}[{n}];"),
            });
        }
        out.push_str(&format!(
            "module {pkg} {{ module msg {{ module dds_ {{\n  struct {name}_ {{\n"
        ));
        for f in fields {
            out.push_str(&format!("    {f}\n"));
        }
        out.push_str("  };\n}; }; };\n");
        done.insert(full.to_string());
    }

    /// ROS 2 primitive types → IDL.
    fn primitive(t: &str) -> Option<&'static str> {
        Some(match t {
            "bool" => "boolean",
            "byte" | "uint8" | "char" => "octet",
            "int8" => "int8",
            "int16" => "short",
            "uint16" => "unsigned short",
            "int32" => "long",
            "uint32" => "unsigned long",
            "int64" => "long long",
            "uint64" => "unsigned long long",
            "float32" => "float",
            "float64" => "double",
            "string" => "string",
            _ => return None,
        })
    }
}
