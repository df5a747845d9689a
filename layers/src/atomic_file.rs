//! Writing a whole file atomically: a reader (or a later run, after a
//! crash or a kill) sees the old file or the new one, never part of one.

use std::io::{self, Write};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// Numbers the temporary files of this process, so that two threads
/// writing one path never share one.
static NEXT_TEMPORARY: AtomicU64 = AtomicU64::new(0);

/// Write `bytes` to `path.tmp-<pid>-<n>` beside `path` (`n` unique within
/// the process), sync it, rename it over `path`, and sync the folder. On
/// failure the temporary file is removed and `path` is as it was; the error
/// keeps the I/O error's kind and its message names `path` and the stage
/// that failed (`<path>: cannot write: renaming the temporary file: …`).
///
/// Once the rename is done the new file is in place, so what follows
/// cannot fail the write: the folder's sync (which makes the rename
/// survive a power cut, and which some file systems refuse) is best
/// effort, and so is the removal of the temporary files that killed
/// writers of any file in the folder left (on Linux, those of processes
/// that are no longer running).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, bytes, sync_folder)
}

/// `write_atomic`, syncing the folder with `sync`.
fn write_atomic_with(
    path: &Path,
    bytes: &[u8],
    sync: impl FnOnce(&Path) -> io::Result<()>,
) -> io::Result<()> {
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
    let n = NEXT_TEMPORARY.fetch_add(1, Ordering::Relaxed);
    let tmp = path.with_file_name(format!("{file_name}.tmp-{}-{n}", std::process::id()));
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
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let _ = sync(dir);
    remove_stale_temporaries(dir);
    Ok(())
}

/// Make a rename in `dir` durable (a folder opens read-only on Unix).
fn sync_folder(dir: &Path) -> io::Result<()> {
    #[cfg(unix)]
    std::fs::File::open(dir)?.sync_all()?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// The process that wrote a temporary file `<name>.tmp-<pid>[-<n>]`.
fn temporary_owner(name: &str) -> Option<u32> {
    let (_, tail) = name.rsplit_once(".tmp-")?;
    let pid = tail.split_once('-').map_or(tail, |(pid, _)| pid);
    pid.parse().ok()
}

/// Delete the temporary files in `dir` of processes that are no longer
/// running (a write killed before its rename). Linux only: elsewhere there
/// is no cheap way to ask whether a process runs, and nothing is deleted.
fn remove_stale_temporaries(dir: &Path) {
    let proc_fs = Path::new("/proc");
    if !cfg!(target_os = "linux") || !proc_fs.join("self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(temporary_owner) else {
            continue;
        };
        if pid != me && !proc_fs.join(pid.to_string()).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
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

    #[test]
    fn threads_of_one_process_writing_one_path_do_not_collide() {
        let dir = scratch("threads");
        let path = dir.join("shared.bin");
        let contents: Vec<Vec<u8>> = (0..8u8).map(|t| vec![t; 1 << 20]).collect();
        std::thread::scope(|s| {
            for c in &contents {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..20 {
                        write_atomic(path, c).unwrap();
                    }
                });
            }
        });
        let last = std::fs::read(&path).unwrap();
        assert!(
            contents.contains(&last),
            "a torn file of {} bytes",
            last.len()
        );
        assert_eq!(entries(&dir), ["shared.bin"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn temporary_files_of_killed_writes_are_removed() {
        let dir = scratch("killed");
        // A process that has ended: its temporary files are garbage.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        for name in [
            format!("summary.json.tmp-{dead}"),
            format!("log.jsonl.tmp-{dead}-3"),
        ] {
            std::fs::write(dir.join(name), b"half").unwrap();
        }
        // A live process's (this one's) is another writer's, in progress.
        let live = format!("curves.png.tmp-{}-999999", std::process::id());
        std::fs::write(dir.join(&live), b"busy").unwrap();
        write_atomic(&dir.join("summary.json"), b"{}").unwrap();
        assert_eq!(entries(&dir), [live.as_str(), "summary.json"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_folder_sync_after_the_rename_is_no_failed_write() {
        let dir = scratch("sync");
        let path = dir.join("a.json");
        let refuse = |_: &Path| Err(io::Error::other("this file system cannot sync folders"));
        write_atomic_with(&path, b"new", refuse).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_names_give_their_writer() {
        assert_eq!(temporary_owner("a.json.tmp-123-4"), Some(123));
        assert_eq!(temporary_owner("step-0000002.safetensors.tmp-77"), Some(77));
        assert_eq!(temporary_owner("a.json"), None);
        assert_eq!(temporary_owner("a.tmp-x"), None);
    }
}
