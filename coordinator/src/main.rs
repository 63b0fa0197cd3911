//! `auc`: parse, set up, call the library.

fn main() -> std::process::ExitCode {
    auc_coordinator::main()
}
