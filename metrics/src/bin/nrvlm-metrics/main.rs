//! `nrvlm-metrics`: see `nrvlm-metrics --help` and the README.

// Scoring allocates many small per-segment buffers; mimalloc serves them faster.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    nrvlm_core::alloc::keep_freed_pages();
    std::process::exit(nrvlm_metrics::cli::main_with_args(std::env::args_os()));
}
