//! SIGINT and SIGTERM as a flag, for the commands that run until told to stop and have no
//! iceoryx2 node to ask (the evaluator); the handlers are signal-hook's.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag that becomes true on SIGINT or SIGTERM from now on.
pub fn stop_requested() -> std::io::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))?;
    }
    Ok(flag)
}
