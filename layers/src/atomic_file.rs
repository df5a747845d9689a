//! Writing a whole file atomically: a reader (or a later run, after a
//! crash or a kill) sees the old file or the new one, never part of one.

use std::io::{self, Write};
use std::path::Path;

/// Write `bytes` to `path.tmp-<pid>` beside `path`, sync it, rename it over
/// `path`, and sync the folder. On failure the temporary file is removed
/// and `path` is as it was; the error keeps the I/O error's kind and its
/// message names `path` and the stage that failed
/// (`<path>: cannot write: renaming the temporary file: …`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let err = |what: &str, e: io::Error| {
        io::Error::new(
            e.kind(),
            format!("{}: cannot write: {what}: {e}", path.display()),
        )
    };
    let file_name = path
        .file_name()
        .ok_or_else(|| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{}: cannot write: the path names no file", path.display()),
            )
        })?
        .to_string_lossy();
    let tmp = path.with_file_name(format!("{file_name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f =
            std::fs::File::create(&tmp).map_err(|e| err("creating the temporary file", e))?;
        f.write_all(bytes)
            .map_err(|e| err("writing the temporary file", e))?;
        f.sync_all()
            .map_err(|e| err("syncing the temporary file", e))?;
        std::fs::rename(&tmp, path).map_err(|e| err("renaming the temporary file", e))
    })();
    if result.is_err() {
        // Best effort: the temporary file may not even exist.
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    // Make the rename itself durable (a folder opens read-only on Unix).
    #[cfg(unix)]
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        std::fs::File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| err("syncing the folder", e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("layers-atomic-file-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn replaces_the_file_whole_and_leaves_no_temporary_file() {
        let dir = scratch("replace");
        let path = dir.join("a.json");
        write_atomic(&path, b"first, longer contents").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        assert_eq!(entries(&dir), ["a.json"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_names_the_path_and_keeps_the_old_file() {
        let dir = scratch("fail");
        let missing = dir.join("absent").join("x.png");
        let e = write_atomic(&missing, b"x").unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound);
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("{}: cannot write: ", missing.display())),
            "{msg}"
        );
        assert!(msg.contains("creating the temporary file"), "{msg}");

        // A folder in the way of the rename: the earlier folder stays, and
        // no temporary file is left beside it.
        let blocked = dir.join("blocked");
        std::fs::create_dir(&blocked).unwrap();
        std::fs::write(blocked.join("inside"), b"keep").unwrap();
        let e = write_atomic(&blocked, b"new").unwrap_err();
        assert!(e.to_string().contains("renaming the temporary file"), "{e}");
        assert_eq!(std::fs::read(blocked.join("inside")).unwrap(), b"keep");
        assert_eq!(entries(&dir), ["blocked"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_path_without_a_file_name_is_refused() {
        let e = write_atomic(Path::new("/"), b"x").unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("names no file"), "{e}");
    }
}
