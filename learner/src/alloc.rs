//! Keeping the learner's large buffers in the process.
//!
//! An update allocates and frees buffers of tens of megabytes (im2col matrices, activations of
//! 80 stacks). glibc serves such sizes with `mmap` and returns them on `free`, so every update
//! would fault its memory in again; raising the mmap and trim thresholds keeps them on the heap.

/// Tells glibc to serve allocations up to 1 GiB from the heap and not to trim it.
pub fn keep_large_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator tunables; it is called before any other thread
    // allocates.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
