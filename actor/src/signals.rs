//! SIGINT and SIGTERM as a flag, for the commands that run until told to stop and have no
//! iceoryx2 node to ask (the evaluator).

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();

extern "C" fn on_signal(_: libc::c_int) {
    if let Some(flag) = FLAG.get() {
        flag.store(true, Ordering::Relaxed);
    }
}

/// A flag that becomes true on SIGINT or SIGTERM (the handlers are installed on first call).
pub fn stop_requested() -> Arc<AtomicBool> {
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        // SAFETY: the handler only does an atomic store, which is async-signal-safe; the flag
        // is initialised before the handler can run.
        unsafe {
            libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
            libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        }
        flag
    })
    .clone()
}
