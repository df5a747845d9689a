//! Per-op time and memory profile of the ops recorded through `Var`.
//!
//! While a profile is on (`start` on this thread, or `set_enabled(true)`
//! for the first thread of the process that records an op), each forward
//! op and each backward closure waits for its device, so the time between
//! two marks is the op's own; the pool's bytes in use are read at each
//! mark, so the report also names the op during which memory peaked. The
//! waits make everything slower: profile a run apart from the one you time.
//!
//! A forward op is charged the time since the previous mark, which covers
//! the kernels its caller queued to compute the value it records (and any
//! host work in between).

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tensor::{device, Device};

#[derive(Default, Clone, Copy)]
struct Cost {
    calls: u64,
    time: Duration,
}

#[derive(Default)]
struct Profile {
    last_mark: Option<Instant>,
    costs: HashMap<(Phase, &'static str), Cost>,
    /// Most bytes seen in use at a mark, and the op that had just run.
    peak: Option<(u64, Phase, &'static str)>,
}

/// Which pass an op's time belongs to.
#[derive(Copy, Clone, PartialEq, Eq, Hash, Debug)]
pub enum Phase {
    /// The op's forward call.
    Forward,
    /// Its backward closure, with the accumulation of what it gave.
    Backward,
}

thread_local! {
    static PROFILE: RefCell<Option<Profile>> = const { RefCell::new(None) };
}

/// Start (or restart, clearing it) this thread's profile.
pub fn start() {
    PROFILE.with(|p| {
        *p.borrow_mut() = Some(Profile {
            last_mark: Some(Instant::now()),
            ..Profile::default()
        })
    });
}

/// Stop this thread's profile and return its report (None if none ran).
pub fn finish() -> Option<Report> {
    PROFILE.with(|p| p.borrow_mut().take()).map(Report::from)
}

/// A profile asked for the whole process, not yet started on a thread.
static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Profile the process's ops (the application's switch, e.g. from its
/// environment; off by default): after `set_enabled(true)`, the first
/// thread that records an op starts its profile, as `start` would there.
/// `set_enabled(false)` withdraws a request no thread has taken up yet; a
/// profile already running goes on until `finish`.
pub fn set_enabled(on: bool) {
    REQUESTED.store(on, Ordering::Relaxed);
}

/// Whether ops on this thread are being profiled.
pub(crate) fn active() -> bool {
    // One thread takes the request (the load keeps the common case, no
    // request, free of a read-modify-write).
    if REQUESTED.load(Ordering::Relaxed) && REQUESTED.swap(false, Ordering::Relaxed) {
        start();
    }
    PROFILE.with(|p| p.borrow().is_some())
}

/// Wait for `dev`, then charge the time since the last mark to `name`.
pub(crate) fn mark(phase: Phase, name: &'static str, dev: Device) {
    // A device error here is the op's own and surfaces at its next use.
    let _ = device::synchronize(dev);
    let used = device::memory_stats(dev)
        .ok()
        .flatten()
        .map(|s| s.used_bytes);
    let now = Instant::now();
    PROFILE.with(|p| {
        let mut p = p.borrow_mut();
        let Some(p) = p.as_mut() else { return };
        let since = p.last_mark.map_or(Duration::ZERO, |t| now - t);
        p.last_mark = Some(now);
        let c = p.costs.entry((phase, name)).or_default();
        c.calls += 1;
        c.time += since;
        if let Some(used) = used {
            if p.peak.is_none_or(|(b, _, _)| used > b) {
                p.peak = Some((used, phase, name));
            }
        }
    });
}

/// Restart the clock without charging anyone (the time before a backward
/// closure belongs to whatever ran before it, already charged).
pub(crate) fn reset_clock(dev: Device) {
    let _ = device::synchronize(dev);
    PROFILE.with(|p| {
        if let Some(p) = p.borrow_mut().as_mut() {
            p.last_mark = Some(Instant::now());
        }
    });
}

/// What a profile measured, most expensive op first.
pub struct Report {
    /// One row per op and phase.
    pub rows: Vec<Row>,
    /// Most device bytes in use at any mark, with the op that had just run.
    pub peak: Option<(u64, Phase, &'static str)>,
}

/// The cost of one op in one phase, over the profile.
pub struct Row {
    /// Forward or backward.
    pub phase: Phase,
    /// The op's name (as given to `Var::from_op`).
    pub name: &'static str,
    /// How many times it ran.
    pub calls: u64,
    /// Its total time.
    pub time: Duration,
}

impl From<Profile> for Report {
    fn from(p: Profile) -> Report {
        let mut rows: Vec<Row> = p
            .costs
            .into_iter()
            .map(|((phase, name), c)| Row {
                phase,
                name,
                calls: c.calls,
                time: c.time,
            })
            .collect();
        rows.sort_by(|a, b| b.time.cmp(&a.time).then(a.name.cmp(b.name)));
        Report { rows, peak: p.peak }
    }
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let total: Duration = self.rows.iter().map(|r| r.time).sum();
        writeln!(
            f,
            "{:<9} {:<24} {:>6} {:>10} {:>6}",
            "pass", "op", "calls", "ms", "share"
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "{:<9} {:<24} {:>6} {:>10.3} {:>5.1}%",
                format!("{:?}", r.phase).to_lowercase(),
                r.name,
                r.calls,
                r.time.as_secs_f64() * 1e3,
                100.0 * r.time.as_secs_f64() / total.as_secs_f64().max(1e-12)
            )?;
        }
        write!(f, "total {:.3} ms", total.as_secs_f64() * 1e3)?;
        if let Some((bytes, phase, name)) = self.peak {
            write!(
                f,
                "; peak device memory {:.1} MiB, after {} {name}",
                bytes as f64 / (1u64 << 20) as f64,
                format!("{phase:?}").to_lowercase()
            )?;
        }
        Ok(())
    }
}
