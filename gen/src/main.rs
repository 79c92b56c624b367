//! `nrvlm-gen`: see `nrvlm-gen --help` and the README.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    nrvlm_core::alloc::keep_freed_pages();
    std::process::exit(nrvlm_gen::cli::main_with_args(std::env::args_os()));
}
