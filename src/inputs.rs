//! Input files and folders, checked before they are opened, with the problem in the user's
//! words: "no such file", "a directory, not a file", "a symbolic link loop", "a FIFO (named
//! pipe), not a regular file", "not readable (permission denied)", … instead of one "missing
//! file" for all of them.
//!
//! The type is looked at (`lstat`, then `stat`) before anything is opened, so a FIFO nobody
//! writes to never blocks the process.

use std::io;
use std::path::Path;

/// `ELOOP` ("too many levels of symbolic links"): its `io::ErrorKind` is not stable to name.
#[cfg(any(target_os = "linux", target_os = "android"))]
const ELOOP: i32 = 40;
#[cfg(not(any(target_os = "linux", target_os = "android")))]
const ELOOP: i32 = 62;

/// The problem of an input that does not exist (callers such as the Python package's
/// `FileNotFoundError` recognise it by this text).
pub const MISSING: &str = "missing (no such file or directory)";

/// What an input must be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// A regular file (read by name, possibly more than once).
    File,
    /// A regular file or a pipe (read once, start to end: `<(cmd)`, `/dev/stdin`).
    FileOrPipe,
    /// A directory.
    Dir,
}

/// Why `path` cannot be used as an input of kind `expect`, or `Ok` when it can (a regular file
/// is also opened once for reading, to catch a missing permission). The message has no path:
/// the caller names the file.
pub fn check(path: &Path, expect: Expect) -> Result<(), String> {
    let lmeta = std::fs::symlink_metadata(path).map_err(|e| lookup_problem(&e))?;
    let meta = if lmeta.file_type().is_symlink() {
        let target = std::fs::read_link(path)
            .map(|t| t.display().to_string())
            .unwrap_or_else(|_| "?".into());
        match std::fs::metadata(path) {
            Ok(m) => m,
            Err(e) if e.raw_os_error() == Some(ELOOP) => {
                return Err(format!(
                    "a symbolic link loop (it points to {target}, which leads back to itself; too many levels of symbolic links)"
                ))
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                return Err(format!(
                    "a broken symbolic link (it points to {target}, which does not exist)"
                ))
            }
            Err(e) => return Err(format!("a symbolic link to {target}: {}", lookup_problem(&e))),
        }
    } else {
        lmeta
    };
    let ft = meta.file_type();
    let kind = file_kind(&ft);
    match expect {
        Expect::Dir if ft.is_dir() => return Ok(()),
        Expect::Dir => return Err(format!("{kind}, not a directory")),
        _ if ft.is_dir() => return Err("a directory, not a file".into()),
        Expect::FileOrPipe if kind == FIFO => return Ok(()),
        _ if !ft.is_file() => return Err(format!("{kind}, not a regular file")),
        _ => {}
    }
    // A regular file: opening it cannot block.
    std::fs::File::open(path)
        .map(drop)
        .map_err(|e| match e.kind() {
            io::ErrorKind::PermissionDenied => "not readable (permission denied)".to_string(),
            _ => format!("cannot be opened: {e}"),
        })
}

/// [`check`] as `PATH: problem`.
pub fn check_named(path: &Path, expect: Expect) -> Result<(), String> {
    check(path, expect).map_err(|e| format!("{}: {e}", path.display()))
}

const FIFO: &str = "a FIFO (named pipe)";

#[cfg(unix)]
fn file_kind(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "a directory"
    } else if ft.is_file() {
        "a regular file"
    } else if ft.is_fifo() {
        FIFO
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_block_device() || ft.is_char_device() {
        "a device"
    } else {
        "a special file"
    }
}

#[cfg(not(unix))]
fn file_kind(ft: &std::fs::FileType) -> &'static str {
    if ft.is_dir() {
        "a directory"
    } else if ft.is_file() {
        "a regular file"
    } else {
        "a special file"
    }
}

/// The problem of a failed `lstat`/`stat`.
fn lookup_problem(e: &io::Error) -> String {
    match e.kind() {
        io::ErrorKind::NotFound => MISSING.into(),
        io::ErrorKind::PermissionDenied => {
            "cannot be reached (permission denied on a folder of its path)".into()
        }
        io::ErrorKind::NotADirectory => "a part of its path is a file, not a folder".into(),
        _ if e.raw_os_error() == Some(ELOOP) => {
            "its path goes through a symbolic link loop (too many levels of symbolic links)".into()
        }
        _ => format!("cannot be examined: {e}"),
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn each_kind_has_its_own_message() {
        let d = tempfile::tempdir().unwrap();
        let p = |n: &str| d.path().join(n);
        std::fs::write(p("ok"), "x").unwrap();
        std::fs::create_dir(p("dir")).unwrap();
        std::os::unix::fs::symlink("loop_b", p("loop_a")).unwrap();
        std::os::unix::fs::symlink("loop_a", p("loop_b")).unwrap();
        std::os::unix::fs::symlink("gone", p("dangling")).unwrap();
        std::os::unix::fs::symlink("ok", p("link_ok")).unwrap();
        let fifo = p("fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        assert_eq!(check(&p("ok"), Expect::File), Ok(()));
        assert_eq!(check(&p("link_ok"), Expect::File), Ok(()));
        assert_eq!(check(&p("dir"), Expect::Dir), Ok(()));
        assert_eq!(
            check(&p("none"), Expect::File).unwrap_err(),
            "missing (no such file or directory)"
        );
        assert_eq!(
            check(&p("dir"), Expect::File).unwrap_err(),
            "a directory, not a file"
        );
        assert_eq!(
            check(&p("loop_a"), Expect::File).unwrap_err(),
            "a symbolic link loop (it points to loop_b, which leads back to itself; too many levels of symbolic links)"
        );
        assert_eq!(
            check(&p("dangling"), Expect::File).unwrap_err(),
            "a broken symbolic link (it points to gone, which does not exist)"
        );
        // Not opened: this returns at once (a FIFO without a writer would block an open).
        assert_eq!(
            check(&fifo, Expect::File).unwrap_err(),
            "a FIFO (named pipe), not a regular file"
        );
        assert_eq!(check(&fifo, Expect::FileOrPipe), Ok(()));
        assert_eq!(
            check(&p("ok"), Expect::Dir).unwrap_err(),
            "a regular file, not a directory"
        );
        assert_eq!(
            check(&p("ok/x"), Expect::File).unwrap_err(),
            "a part of its path is a file, not a folder"
        );
        assert_eq!(
            check(Path::new("/dev/null"), Expect::File).unwrap_err(),
            "a device, not a regular file"
        );
        assert!(check_named(&p("dir"), Expect::File)
            .unwrap_err()
            .ends_with("dir: a directory, not a file"));
    }

    /// Permission bits do not stop root (the tests may run as root): then this only checks
    /// that a readable file passes.
    #[test]
    fn unreadable_file() {
        use std::os::unix::fs::PermissionsExt;
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("secret");
        std::fs::write(&f, "x").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o000)).unwrap();
        let readable = std::fs::File::open(&f).is_ok();
        let r = check(&f, Expect::File);
        if readable {
            assert_eq!(r, Ok(()), "root reads a mode-000 file");
        } else {
            assert_eq!(r.unwrap_err(), "not readable (permission denied)");
        }
    }
}
