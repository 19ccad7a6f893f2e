//! `mpcvs`: the command line of the mpcvs toolkit.

use std::process::ExitCode;

fn main() -> ExitCode {
    restore_sigpipe();
    keep_freed_memory();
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

/// Keep freed memory in the process. A servo step allocates and frees
/// dozens of image-sized buffers (0.2-0.8 MB each); glibc would hand each
/// one to the kernel and take fresh pages back, one page fault per 4 KiB:
/// about 1.7 ms of system time a step of the image-only loop (0.30 s
/// against 0.13 s over 100 steps of dfvs on test-kitchen-b). Serving them
/// from the heap instead changes no value, only where the bytes live.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: called first thing in main, before any thread or allocation
    // of ours; mallopt only sets allocator parameters (a refused one keeps
    // its default).
    #[allow(unsafe_code)]
    unsafe {
        // The largest mmap threshold glibc accepts on 64-bit (32 MiB).
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
