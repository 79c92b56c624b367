use mimalloc::MiMalloc;

#[global_allocator]
static GLOBAL: MiMalloc = MiMalloc;

fn main() {
    nrvlm_core::alloc::keep_freed_pages();
    nrvlm_nn::device::ops_on_calling_thread();
    std::process::exit(nrvlm_policy::cli::main_with_args(std::env::args_os()));
}
