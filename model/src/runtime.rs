//! Process-wide settings the learner makes at start, before any other thread exists, and the
//! device it trains on.
//!
//! - Large buffers stay in the process. An update allocates and frees buffers of tens of
//!   megabytes (im2col matrices, activations of 80 stacks); glibc serves such sizes with `mmap`
//!   and returns them on `free`, so every update would fault its memory in again. Raising the
//!   mmap and trim thresholds keeps them on the heap.
//! - Candle's spin-waiting pool for element-wise ops is off unless `CANDLE_NUM_THREADS` says
//!   otherwise. Its spinning costs more than it gives on two cores: with the other core busy the
//!   combined update took 112 ms with it and 59 ms without, on 2 threads. `RAYON_NUM_THREADS`
//!   still sets the threads of gemm and of the conv block, which splits its batch over them.

/// The device `learner run` trains on: GPU 0 when the crate is built with the `cuda` feature
/// and a GPU is there, the CPU otherwise.
pub fn training_device() -> candle_core::Result<candle_core::Device> {
    candle_core::Device::cuda_if_available(0)
}

/// Applies both settings; call it first thing in `main`.
pub fn configure() {
    keep_large_buffers();
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: called first thing in `main`, while this is the only thread.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
}

/// Tells glibc to serve allocations up to 1 GiB from the heap and not to trim it.
fn keep_large_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator tunables; it is called before any other thread
    // allocates.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
