//! `nrvlm-gen`: see `nrvlm-gen --help` and the README.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    std::process::exit(nrvlm_gen::cli::main_with_args(std::env::args_os()));
}
