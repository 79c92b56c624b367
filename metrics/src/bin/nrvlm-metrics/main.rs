//! `nrvlm-metrics`: see `nrvlm-metrics --help` and the README.

fn main() {
    std::process::exit(nrvlm_metrics::cli::main_with_args(std::env::args_os()));
}
