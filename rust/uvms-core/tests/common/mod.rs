//! A counting global allocator for the allocation tests: include with `mod common;` in a
//! test binary that holds a single test (the counter is process-wide).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

pub struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static ON_THIS_THREAD: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are also counted in [`allocations_here`].
    static WATCHED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        if WATCHED.with(|w| w.get()) {
            ON_THIS_THREAD.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations so far in this process.
pub fn allocations() -> usize {
    ALLOCS.load(Ordering::SeqCst)
}

/// Count the calling thread's allocations in [`allocations_here`] from now on.
#[allow(dead_code)] // not every test binary that includes this module uses it
pub fn watch_this_thread() {
    WATCHED.with(|w| w.set(true));
}

/// Allocations so far on watched threads (not those of, e.g., a thread pool starting up or
/// winding down in the background).
#[allow(dead_code)]
pub fn allocations_here() -> usize {
    ON_THIS_THREAD.load(Ordering::SeqCst)
}

/// Panic unless this allocator is the one in use (so a zero count means something).
pub fn assert_counting() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(
        allocations() > before,
        "the counting allocator is not installed"
    );
    drop(v);
}
