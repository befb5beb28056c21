//! Ctrl-C and SIGTERM: a clean stop at the next step.

use anyhow::{Context, Result};

/// A flag that Ctrl-C or SIGTERM sets, for a clean stop at the next step; a second Ctrl-C or
/// SIGTERM ends the process at once.
pub fn stop_on_signals() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use std::sync::atomic::Ordering;
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 130, flag.clone()).context("installing a signal handler")?;
        signal_hook::flag::register(signal, flag.clone()).context("installing a signal handler")?;
    }
    // The handler cannot print: a watcher says at once that the stop was heard.
    let watched = flag.clone();
    std::thread::Builder::new()
        .name("stop watcher".into())
        .spawn(move || {
            while !watched.load(Ordering::Relaxed) {
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            eprintln!("stopping cleanly (Ctrl-C again quits at once)");
        })
        .context("starting the stop watcher")?;
    Ok(flag)
}
