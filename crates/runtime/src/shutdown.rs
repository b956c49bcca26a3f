//! SIGINT/SIGTERM handling: the signal only sets a flag; loops check it once per tick, so
//! the current tick finishes and the process exits through its normal drop path (which
//! removes its iceoryx2 resources).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

static REQUESTED: AtomicBool = AtomicBool::new(false);
static INSTALL: Once = Once::new();

/// Installs the handler for SIGINT and SIGTERM (idempotent).
pub fn install() -> Result<(), ctrlc::Error> {
    let mut result = Ok(());
    INSTALL.call_once(|| {
        result = ctrlc::set_handler(|| REQUESTED.store(true, Ordering::SeqCst));
    });
    result
}

/// True once SIGINT or SIGTERM was received (or [`request`] was called).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// Asks every loop of this process to stop after its current tick.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}
