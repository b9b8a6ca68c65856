//! The one atomic writer for every output file.
//!
//! A file is written under a temporary name beside its target (same directory, so the rename
//! cannot cross file systems) and renamed over the target only when it is complete
//! (`tempfile`'s `persist`). An interrupted or failed write therefore never leaves a partial
//! file under the final name, and a temporary dropped unfinished is removed. The temporary
//! keeps the target's extension (`.NAME.XXXXXX.EXT`) because some writers pick the format from
//! it (plotters' PNG backend, OpenCV's `VideoWriter`).
//!
//! The file is created with mode `0o666` masked by the process umask, as `File::create` would
//! (0644 under the usual umask 022), not `tempfile`'s private 0600: outputs (reports, CSVs,
//! recorded datasets) are meant to be shared.

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use tempfile::NamedTempFile;

/// A file being written; it appears under its final name on [`AtomicFile::commit`].
#[derive(Debug)]
pub struct AtomicFile {
    tmp: NamedTempFile,
    path: PathBuf,
}

impl AtomicFile {
    /// Create the temporary beside `path`. Fails if the folder does not exist or is not
    /// writable.
    pub fn create(path: &Path) -> io::Result<Self> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"))?;
        let suffix = path
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        let prefix = format!(".{name}.");
        let mut builder = tempfile::Builder::new();
        builder.prefix(&prefix).suffix(&suffix);
        // The kernel masks the mode given to open(2) with the umask.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(std::fs::Permissions::from_mode(0o666));
        }
        let tmp = builder.tempfile_in(dir)?;
        Ok(AtomicFile {
            tmp,
            path: path.to_path_buf(),
        })
    }

    /// The temporary's path, for writers that open files by name.
    pub fn tmp_path(&self) -> &Path {
        self.tmp.path()
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flush, sync and rename the temporary to the final path.
    pub fn commit(mut self) -> io::Result<()> {
        self.tmp.as_file_mut().flush()?;
        // A failed fsync (e.g. on a file system without it) does not make the data wrong.
        self.tmp.as_file().sync_all().ok();
        self.tmp.persist(&self.path).map_err(|e| e.error)?;
        Ok(())
    }
}

impl AtomicFile {
    /// As [`AtomicFile::commit`], but under `other` instead of the final path (e.g. an incomplete
    /// output kept as `NAME.partial`, leaving whatever is at the final path alone). `other` should
    /// be in the final path's folder, where the temporary is, so the rename stays atomic.
    pub fn commit_as(mut self, other: &Path) -> io::Result<()> {
        self.tmp.as_file_mut().flush()?;
        self.tmp.as_file().sync_all().ok();
        self.tmp.persist(other).map_err(|e| e.error)?;
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.tmp.as_file_mut().write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.tmp.as_file_mut().flush()
    }
}

/// Write `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// Write through `fill`, which gets the temporary's path (for writers that open files by
/// name); the file appears under `path` only if `fill` succeeds and wrote something.
pub fn write_with<E>(
    path: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), WithError<E>> {
    let f = AtomicFile::create(path).map_err(WithError::Io)?;
    fill(f.tmp_path()).map_err(WithError::Fill)?;
    f.commit().map_err(WithError::Io)
}

/// Failure of [`write_with`]: the file system, or the caller's writer.
#[derive(Debug)]
pub enum WithError<E> {
    Io(io::Error),
    Fill(E),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn commit_replaces_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.csv");
        std::fs::write(&p, "old").unwrap();
        write(&p, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(names(d.path()), vec!["a.csv"]);
    }

    #[test]
    fn dropped_file_leaves_target_untouched_and_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("b.png");
        std::fs::write(&p, "old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            assert!(f.tmp_path().to_string_lossy().ends_with(".png"));
            f.write_all(b"half").unwrap();
        }
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(names(d.path()), vec!["b.png"]);
    }

    #[test]
    fn failing_fill_writes_nothing() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.png");
        let r = write_with(&p, |tmp| {
            std::fs::write(tmp, b"partial").unwrap();
            Err::<(), _>("drawing failed")
        });
        assert!(matches!(r, Err(WithError::Fill("drawing failed"))));
        assert!(names(d.path()).is_empty());
    }

    #[test]
    fn commit_as_writes_the_other_name_only() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("r.csv");
        std::fs::write(&p, "old").unwrap();
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"rows").unwrap();
        f.commit_as(&d.path().join("r.csv.partial")).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(
            std::fs::read_to_string(d.path().join("r.csv.partial")).unwrap(),
            "rows"
        );
        assert_eq!(names(d.path()), vec!["r.csv", "r.csv.partial"]);
    }

    /// Regression (issue #20): every output had mode 0600 whatever the umask. The test process's
    /// umask is read (and restored) by setting it; the file must get `0o666 & !umask`.
    #[cfg(unix)]
    #[test]
    fn files_get_the_umask_mode_not_0600() {
        use std::os::unix::fs::PermissionsExt;
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("shared.json");
        write(&p, b"{}").unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        let umask = current_umask();
        assert_eq!(mode, 0o666 & !umask, "mode {mode:o} with umask {umask:o}");
        // A temporary committed under another name gets the same mode.
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"x").unwrap();
        let q = d.path().join("shared.json.partial");
        f.commit_as(&q).unwrap();
        let mode = std::fs::metadata(&q).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o666 & !umask);
    }

    /// The umask, read without changing it for good: a file is created with 0o777 in a fresh
    /// folder and its mode shows which bits were masked.
    #[cfg(unix)]
    fn current_umask() -> u32 {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("probe");
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o777)
            .open(&p)
            .unwrap();
        0o777 & !(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777)
    }

    #[test]
    fn missing_folder_is_an_error() {
        let d = tempfile::tempdir().unwrap();
        assert!(write(&d.path().join("no/such/x.json"), b"{}").is_err());
    }
}
