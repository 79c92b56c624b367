use mimalloc::MiMalloc;

#[global_allocator]
static GLOBAL: MiMalloc = MiMalloc;

/// mimalloc's `mi_option_purge_delay` (the crate names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

fn main() {
    // Training allocates and frees the same large activations every step; returning
    // them to the OS made a third of the time page faults and zeroing (perf, this
    // machine). -1: keep freed memory for reuse.
    // Safety: sets a global option before any thread starts.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    nrvlm_nn::device::ops_on_calling_thread();
    std::process::exit(nrvlm_policy::cli::main_with_args(std::env::args_os()));
}
