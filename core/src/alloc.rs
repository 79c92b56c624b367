//! The allocator setting every binary shares (each binary picks mimalloc as its global
//! allocator).

/// mimalloc's `mi_option_purge_delay` (the crate names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Tells mimalloc to keep freed memory for reuse instead of returning it to the OS.
/// Training frees and reallocates the same large activations every step, and the
/// renderer its per-frame buffers; returning them made a third of a training step page
/// faults and zeroing (perf, this project's 2-core machine). Call first thing in
/// `main`, before any thread starts.
pub fn keep_freed_pages() {
    // Safety: sets a global option; called before other threads exist.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
}
