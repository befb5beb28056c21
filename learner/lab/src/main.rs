//! `quaid`: the command line of the quaid system (its commands: `cli/`, what they are made of:
//! the `quaid_lab` library beside it).

mod cli;

use anyhow::Result;
use clap::Parser;

/// mimalloc, not glibc's malloc: the fused TD3 update allocates and frees a few MB per update,
/// which glibc hands back to the OS and faults in again each time (the bf16 update ran 1.7×
/// faster with mimalloc: BENCHMARKS.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> Result<std::process::ExitCode> {
    #[cfg(feature = "render")]
    quiet_vulkan_device_select();
    match cli::dispatch(cli::args::Cli::parse().command) {
        // A stop on request is not a failure: say where it stopped and how to go on (no
        // "Error:", no backtrace), and exit as a process stopped by Ctrl-C does.
        Err(e) if matches!(e.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Stopped)) => {
            eprintln!("{e}");
            Ok(std::process::ExitCode::from(130))
        }
        done => done.map(|()| std::process::ExitCode::SUCCESS),
    }
}

/// Mesa's Vulkan device-select layer asks Wayland for the display's GPU when the renderer starts,
/// and on a machine without a session (no `XDG_RUNTIME_DIR`: a server, CI) libwayland prints
/// "error: XDG_RUNTIME_DIR is invalid" for each probe, though rendering works. With no display
/// there is nothing to select for: the layer is skipped (`NODEVICE_SELECT`), unless set already.
#[cfg(feature = "render")]
fn quiet_vulkan_device_select() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() && std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: the first thing main does, before any other thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}
