//! `mpcvs`: the command line of the mpcvs toolkit.

use std::process::ExitCode;

fn main() -> ExitCode {
    restore_sigpipe();
    ExitCode::from(mpcvs_experiments::commands::main(std::env::args_os()))
}

/// End quietly when the reader of our output goes away (`mpcvs run ... |
/// head`), as Unix tools do. Rust ignores SIGPIPE, so `println!` would panic
/// on the closed pipe instead.
#[cfg(unix)]
fn restore_sigpipe() {
    // SAFETY: called first thing in main, before any thread exists; setting
    // a signal's disposition to its default has no other effect.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_sigpipe() {}
