//! What the training process holds: resident memory and open file
//! descriptors, read from `/proc/self` (Linux; elsewhere both are `None`).
//! `train --log-resources N` logs them every N steps, so that a long run
//! shows whether memory stays steady after warm-up and no handle leaks.

use serde::{Deserialize, Serialize};

/// One reading, as a line of `log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResourceRecord {
    pub resources_step: u64,
    /// Resident set size (VmRSS), MiB.
    pub rss_mb: Option<f64>,
    /// Peak resident set size (VmHWM), MiB.
    pub peak_rss_mb: Option<f64>,
    /// Entries of `/proc/self/fd` (the listing's own descriptor not counted).
    pub open_fds: Option<usize>,
}

impl ResourceRecord {
    /// The process's resources now, after `step` steps.
    pub fn now(step: u64) -> ResourceRecord {
        let status = std::fs::read_to_string("/proc/self/status").ok();
        let field = |key: &str| status.as_deref().and_then(|s| status_mib(s, key));
        ResourceRecord {
            resources_step: step,
            rss_mb: field("VmRSS:"),
            peak_rss_mb: field("VmHWM:"),
            open_fds: open_fds(),
        }
    }
}

/// The process's peak resident set size (VmHWM), MiB.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status_mib(&status, "VmHWM:")
}

/// Restart the peak resident set size from the current one (Linux: `5`
/// written to `/proc/self/clear_refs`), so that `peak_rss_mib` gives the
/// peak of what follows; false where that cannot be done.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// A `Key:   1234 kB` line of `/proc/self/status` in MiB.
fn status_mib(status: &str, key: &str) -> Option<f64> {
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line[key.len()..]
        .trim()
        .strip_suffix("kB")?
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

fn open_fds() -> Option<usize> {
    let entries = std::fs::read_dir("/proc/self/fd").ok()?;
    // The listing holds a descriptor of its own while it runs.
    Some(entries.count().saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_lines_parse() {
        let s = "Name:\ttrain\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\n";
        assert_eq!(status_mib(s, "VmRSS:"), Some(100.0));
        assert_eq!(status_mib(s, "VmHWM:"), Some(200.0));
        assert_eq!(status_mib(s, "VmSwap:"), None);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn readings_exist_on_linux() {
        // Exact descriptor counts are checked on a `train` process in
        // tests/reliability_resources.rs; here other tests open files too.
        let r = ResourceRecord::now(3);
        assert_eq!(r.resources_step, 3);
        assert!(r.rss_mb.is_some_and(|m| m > 0.0), "{r:?}");
        assert!(r.peak_rss_mb >= r.rss_mb, "{r:?}");
        assert!(r.open_fds.is_some_and(|n| n >= 3), "{r:?}");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn the_peak_resident_size_restarts_from_the_current_one() {
        // 512 MiB touched and freed raise the peak above the resident size
        // (the allocator gives so large a block back to the system), by
        // far more than other tests of this process may hold meanwhile.
        drop(std::hint::black_box(vec![1u8; 512 << 20]));
        let before = peak_rss_mib().unwrap();
        if !reset_peak_rss() {
            eprintln!("skipped: this kernel does not let /proc/self/clear_refs be written");
            return;
        }
        let after = peak_rss_mib().unwrap();
        assert!(
            after < before - 32.0,
            "peak {before:.1} MiB, after reset {after:.1} MiB"
        );
    }
}
