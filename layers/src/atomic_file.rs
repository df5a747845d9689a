//! Writing a whole file atomically: a reader (or a later run, after a
//! crash or a kill) sees the old file or the new one, never part of one.

use std::io::{self, Write};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// Numbers the temporary files of this process, so that two threads
/// writing one path never share one.
static NEXT_TEMPORARY: AtomicU64 = AtomicU64::new(0);

/// Write `bytes` to `path.tmp-<host>-<pid>-<n>` beside `path` (`n` unique
/// within the process), sync it, rename it over `path`, and sync the folder. On
/// failure the temporary file is removed and `path` is as it was; the error
/// keeps the I/O error's kind and its message names `path` and the stage
/// that failed (`<path>: cannot write: renaming the temporary file: …`).
///
/// Once the rename is done the new file is in place, so what follows
/// cannot fail the write: the folder's sync (which makes the rename
/// survive a power cut, and which some file systems refuse) is best
/// effort. Nothing else in the folder is touched: the temporary file of a
/// killed write stays until its owner deletes it
/// ([`remove_dead_temporaries`], in a folder the owner keeps).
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
    let tmp = path.with_file_name(format!(
        "{file_name}.tmp-{}-{}-{n}",
        this_host(),
        std::process::id()
    ));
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

/// This machine's name as the temporary files' names give it (its
/// letters, digits, `.` and `-`; another character is `_`), or `host`
/// where it cannot be read.
fn this_host() -> String {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let name: String = name
        .trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() {
        "host".into()
    } else {
        name
    }
}

/// A temporary file's name as [`write_atomic`] makes it: the file it
/// was for, and the host and process that wrote it.
#[derive(Debug, PartialEq)]
struct Temporary<'a> {
    target: &'a str,
    host: &'a str,
    pid: u32,
}

/// `name` read as `<target>.tmp-<host>-<pid>-<n>`, if it is of that form
/// exactly.
fn temporary(name: &str) -> Option<Temporary<'_>> {
    let (target, tail) = name.rsplit_once(".tmp-")?;
    let mut parts = tail.rsplitn(3, '-');
    let (n, pid, host) = (parts.next()?, parts.next()?, parts.next()?);
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if target.is_empty() || host.is_empty() || !digits(n) || !digits(pid) {
        return None;
    }
    Some(Temporary {
        target,
        host,
        pid: pid.parse().ok()?,
    })
}

/// Delete the temporary files in `dir` that killed writes of this host
/// left: names of [`write_atomic`]'s form exactly, for a file that
/// `is_ours` accepts, written by a process of this host that is no
/// longer running. Meant for a folder the caller keeps (a writer on
/// another host, or a file of the user's, is never touched). Linux only:
/// elsewhere there is no cheap way to ask whether a process runs, and
/// nothing is deleted. Best effort: a file that cannot be deleted stays.
pub fn remove_dead_temporaries(dir: &Path, is_ours: impl Fn(&str) -> bool) {
    let proc_fs = Path::new("/proc");
    if !cfg!(target_os = "linux") || !proc_fs.join("self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let (host, me) = (this_host(), std::process::id());
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(t) = name.to_str().and_then(temporary) else {
            continue;
        };
        let dead = t.pid != me && !proc_fs.join(t.pid.to_string()).exists();
        if t.host == host && dead && is_ours(t.target) {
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
    fn dead_writers_temporaries_of_the_callers_files_are_removed() {
        let dir = scratch("killed");
        // A process that has ended: its temporary files are garbage.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let host = this_host();
        let garbage = format!("step-1.bin.tmp-{host}-{dead}-3");
        // Not the caller's file; another host's writer; this process's
        // own write in progress; an old form without the host.
        let kept = [
            format!("notes.txt.tmp-{host}-{dead}-0"),
            format!("step-2.bin.tmp-other-host-{dead}-0"),
            format!("step-3.bin.tmp-{host}-{}-9", std::process::id()),
            format!("step-4.bin.tmp-{dead}"),
        ];
        for name in kept.iter().chain([&garbage]) {
            std::fs::write(dir.join(name), b"half").unwrap();
        }
        remove_dead_temporaries(&dir, |target| target.starts_with("step-"));
        let mut want: Vec<&str> = kept.iter().map(String::as_str).collect();
        want.sort();
        assert_eq!(entries(&dir), want);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn files_it_did_not_write_are_left_alone() {
        let dir = scratch("others");
        // A process that has ended, so that its number names no writer.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        // A user's file that looks like a temporary one, and a temporary
        // of another writer (another host, or another PID namespace, on a
        // shared folder: its number means nothing here).
        let theirs = [format!("notes.tmp-{dead}"), format!("a.json.tmp-{dead}-0")];
        for name in &theirs {
            std::fs::write(dir.join(name), b"theirs").unwrap();
        }
        write_atomic(&dir.join("summary.json"), b"{}").unwrap();
        let mut want: Vec<&str> = theirs.iter().map(String::as_str).collect();
        want.push("summary.json");
        want.sort();
        assert_eq!(entries(&dir), want);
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
    fn temporary_names_give_their_file_host_and_writer() {
        let t = |target, host, pid| Some(Temporary { target, host, pid });
        assert_eq!(
            temporary("a.json.tmp-box-1-123-4"),
            t("a.json", "box-1", 123)
        );
        assert_eq!(
            temporary("step-0000002.safetensors.tmp-h.lan-77-0"),
            t("step-0000002.safetensors", "h.lan", 77)
        );
        for other in [
            "a.json",
            "a.tmp-x",
            "notes.tmp-2024",
            "a.tmp-1-2",
            "a.tmp-h-x-2",
            ".tmp-h-1-2",
        ] {
            assert_eq!(temporary(other), None, "{other}");
        }
        // What write_atomic names its files is of that form.
        let made = format!("x.tmp-{}-{}-0", this_host(), std::process::id());
        assert_eq!(temporary(&made).map(|t| t.pid), Some(std::process::id()));
    }
}
