//! Where dataset files go and what may be opened as one; used by the CLI's Parquet writer
//! and, through the bindings, by the Python package (which writes with polars).
//!
//! A write is atomic and exclusive: the table goes to a temporary file
//! `.tensegrity-<pid>-<16 hex>.tmp` in the destination's directory ([`create_temp`]: a
//! short name whatever the destination's, so it never exceeds the file system's name
//! limit), then [`publish`] hard-links it to the destination, which fails if the
//! destination exists (so of two writers to one path only one succeeds), or with
//! `overwrite` renames it over the destination. The temporary file is removed on success
//! and on any error; only a killed writer leaves one behind, which is safe to delete.
//! Readers open only regular files ([`check_regular_file`]): a FIFO would block them.

use crate::error::{InputError, Result};
use std::fs::{File, OpenOptions};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The prefix and suffix of temporary files: readers of folders skip such names.
pub const TEMP_PREFIX: &str = ".tensegrity-";
pub const TEMP_SUFFIX: &str = ".tmp";

/// An I/O failure on `path`, named for the argument that gave it.
pub fn io_error(argument: &str, path: &Path, what: &str, e: impl std::fmt::Display) -> InputError {
    InputError::new(argument, format!("{}: {what} ({e})", path.display()))
}

fn exists_error(argument: &str, path: &Path) -> InputError {
    InputError::new(
        argument,
        format!(
            "{} exists; pass --force (overwrite=True) to replace it",
            path.display()
        ),
    )
}

fn directory(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Checks that `path` can be written: its directory exists, it is not a directory and,
/// unless `overwrite`, the file does not. Call it before long work so that a bad destination fails fast;
/// [`publish`] checks again, atomically.
pub fn check_destination(argument: &str, path: &Path, overwrite: bool) -> Result<()> {
    let parent = directory(path);
    if !parent.is_dir() {
        return Err(InputError::new(
            argument,
            format!(
                "{}: the directory {} does not exist",
                path.display(),
                parent.display()
            ),
        ));
    }
    if path.is_dir() {
        return Err(InputError::new(
            argument,
            format!("{} is a directory", path.display()),
        ));
    }
    if !overwrite && path.symlink_metadata().is_ok() {
        return Err(exists_error(argument, path));
    }
    check_replaceable(argument, path)
}

/// `--force` replaces a regular file only: a FIFO, device, socket or symlink in its place
/// is refused (renaming over `/dev/null` would replace the device).
fn check_replaceable(argument: &str, path: &Path) -> Result<()> {
    match path.symlink_metadata() {
        Ok(m) if !m.file_type().is_file() => Err(InputError::new(
            argument,
            format!(
                "{} exists and is not a regular file (a link, FIFO, device or socket): \
                 it is not replaced",
                path.display()
            ),
        )),
        _ => Ok(()),
    }
}

/// Creates a new, empty temporary file beside `path` (never an existing one): its path
/// and the open file.
pub fn create_temp(argument: &str, path: &Path) -> Result<(PathBuf, File)> {
    use std::hash::BuildHasher;
    static CALLS: AtomicU64 = AtomicU64::new(0);
    let random = std::collections::hash_map::RandomState::new().hash_one((
        CALLS.fetch_add(1, Ordering::Relaxed),
        std::time::SystemTime::now(),
    ));
    let tmp = directory(path).join(format!(
        "{TEMP_PREFIX}{}-{random:016x}{TEMP_SUFFIX}",
        std::process::id()
    ));
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| io_error(argument, path, "cannot create a temporary file", e))?;
    Ok((tmp, file))
}

/// Moves the complete temporary file `tmp` to `path`: a hard link that fails if `path`
/// exists, or with `overwrite` a rename over it; `tmp` is removed either way.
pub fn publish(argument: &str, tmp: &Path, path: &Path, overwrite: bool) -> Result<()> {
    let result = if overwrite {
        check_replaceable(argument, path).and_then(|()| {
            std::fs::rename(tmp, path).map_err(|e| io_error(argument, path, "cannot rename", e))
        })
    } else {
        std::fs::hard_link(tmp, path).map_err(|e| match e.kind() {
            ErrorKind::AlreadyExists => exists_error(argument, path),
            _ => io_error(
                argument,
                path,
                "cannot create (--force replaces instead)",
                e,
            ),
        })
    };
    let _ = std::fs::remove_file(tmp);
    result
}

/// Writes `path` atomically and exclusively unless `overwrite`: `fill` writes the whole
/// content into a new temporary file and hands it back, which is synced and published
/// ([`create_temp`], [`publish`]); the temporary file never outlives the call.
pub fn write_atomic(
    argument: &str,
    path: &Path,
    overwrite: bool,
    fill: impl FnOnce(File) -> Result<File>,
) -> Result<()> {
    let (tmp, file) = create_temp(argument, path)?;
    let result = fill(file)
        .and_then(|file| {
            file.sync_all()
                .map_err(|e| io_error(argument, path, "cannot write", e))
        })
        .and_then(|()| publish(argument, &tmp, path, overwrite));
    let _ = std::fs::remove_file(&tmp);
    result
}

/// Checks that `path` is a regular file (or a link to one) before it is opened: opening a
/// FIFO would block, and a directory is no dataset.
pub fn check_regular_file(argument: &str, path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == ErrorKind::NotFound => Err(InputError::new(
            argument,
            format!("{} does not exist", path.display()),
        )),
        Err(e) => Err(io_error(argument, path, "cannot open", e)),
        Ok(m) if m.is_dir() && path.join("manifest.json").is_file() => Err(InputError::new(
            argument,
            format!(
                "{} is a dataset folder (shards and manifest.json): pass one of its shard \
                 files here, or read the folder with tensegrity (Python)",
                path.display()
            ),
        )),
        Ok(m) if !m.is_file() => Err(InputError::new(
            argument,
            format!(
                "{} is not a regular file (a directory, FIFO or device)",
                path.display()
            ),
        )),
        Ok(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("tensegrity-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(TEMP_SUFFIX))
            .collect()
    }

    fn write(path: &Path, text: &[u8], overwrite: bool) -> Result<()> {
        let (tmp, mut file) = create_temp("out", path)?;
        file.write_all(text).unwrap();
        publish("out", &tmp, path, overwrite)
    }

    #[test]
    fn the_second_writer_without_overwrite_fails_and_nothing_is_left() {
        let dir = scratch("exclusive");
        let path = dir.join("x".repeat(250));
        // Two writers both past the early check: only the first publishes.
        check_destination("out", &path, false).unwrap();
        write(&path, b"first", false).unwrap();
        let e = write(&path, b"second", false).unwrap_err();
        assert!(
            e.problem.contains("exists") && e.problem.contains("--force"),
            "{e}"
        );
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        write(&path, b"third", true).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"third");
        assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
        let e = check_destination("out", &path, false).unwrap_err();
        assert!(e.problem.contains("exists"), "{e}");
        let (tmp, _) = create_temp("out", &path).unwrap();
        let name = tmp.file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with(TEMP_PREFIX) && name.len() < 64, "{name}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn only_regular_files_are_opened() {
        let dir = scratch("regular");
        let e = check_regular_file("pool", &dir).unwrap_err();
        assert!(e.problem.contains("not a regular file"), "{e}");
        let e = check_regular_file("pool", &dir.join("none")).unwrap_err();
        assert!(e.problem.contains("does not exist"), "{e}");
        std::fs::write(dir.join("f"), b"").unwrap();
        check_regular_file("pool", &dir.join("f")).unwrap();
        std::fs::write(dir.join("manifest.json"), b"{}").unwrap();
        let e = check_regular_file("pool", &dir).unwrap_err();
        assert!(e.problem.contains("is a dataset folder"), "{e}");
        let e = check_destination("out", &dir, true).unwrap_err();
        assert!(e.problem.ends_with("is a directory"), "{e}");
        let e = check_destination("out", &dir.join("no").join("f"), true).unwrap_err();
        assert!(e.problem.contains("does not exist"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn force_replaces_regular_files_only() {
        let dir = scratch("replace");
        let target = dir.join("target");
        std::fs::write(&target, b"kept").unwrap();
        let link = dir.join("link");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        // A FIFO stands for every non-regular destination (devices, sockets).
        let fifo = dir.join("fifo");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        let mut refused = vec![link];
        if made.is_ok_and(|s| s.success()) {
            refused.push(fifo);
        }
        for path in refused {
            let e = check_destination("out", &path, true).unwrap_err();
            assert!(e.problem.contains("not a regular file"), "{e}");
            let e = write(&path, b"new", true).unwrap_err();
            assert!(e.problem.contains("not replaced"), "{e}");
            assert!(!path.symlink_metadata().unwrap().file_type().is_file());
        }
        assert_eq!(std::fs::read(&target).unwrap(), b"kept");
        assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
