//! A counting heap allocator, for measuring the host memory of tensors: a
//! program (a benchmark, a test binary) installs it with
//!
//! ```ignore
//! #[global_allocator]
//! static HEAP: tensor::heap::CountingAlloc = tensor::heap::CountingAlloc;
//! ```
//!
//! and reads the bytes live on the heap and their high-water mark. Every
//! call goes to the system allocator; only two counters move. Without it
//! installed, the counters stay at zero.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

pub struct CountingAlloc;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(bytes: usize) {
    let now = LIVE.fetch_add(bytes, Ordering::SeqCst) + bytes;
    PEAK.fetch_max(now, Ordering::SeqCst);
}

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
            grew(new_size);
        }
        p
    }
}

/// Bytes live on the heap now.
pub fn live_bytes() -> usize {
    LIVE.load(Ordering::SeqCst)
}

/// Most bytes live at once since the last `reset_peak`.
pub fn peak_bytes() -> usize {
    PEAK.load(Ordering::SeqCst)
}

/// Start a new high-water mark from what is live now.
pub fn reset_peak() {
    PEAK.store(live_bytes(), Ordering::SeqCst);
}
