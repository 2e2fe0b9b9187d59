//! Process-wide settings the learner makes at start, before any other thread exists, and the
//! device it trains on ([`DeviceKind`]).
//!
//! - Large buffers stay in the process. An update allocates and frees buffers of tens of
//!   megabytes (im2col matrices, activations of 80 stacks); glibc serves such sizes with `mmap`
//!   and returns them on `free`, so every update would fault its memory in again. Raising the
//!   mmap and trim thresholds keeps them on the heap.
//! - Candle's spin-waiting pool for element-wise ops is off unless `CANDLE_NUM_THREADS` says
//!   otherwise. Its spinning costs more than it gives on two cores: with the other core busy the
//!   combined update took 112 ms with it and 59 ms without, on 2 threads. `RAYON_NUM_THREADS`
//!   still sets the threads of gemm and of the conv block, which splits its batch over them.

/// Where the learner's maths runs: `--device cpu` (the default) or `--device cuda`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// The CPU, with the fused conv block and LSTM.
    #[default]
    Cpu,
    /// GPU 0 through candle's CUDA backend (a build with the `cuda` feature).
    Cuda,
}

impl std::str::FromStr for DeviceKind {
    type Err = String;

    fn from_str(text: &str) -> Result<DeviceKind, String> {
        match text {
            "cpu" => Ok(DeviceKind::Cpu),
            "cuda" => Ok(DeviceKind::Cuda),
            _ => Err(format!("unknown device `{text}` (known: cpu, cuda)")),
        }
    }
}

impl std::fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DeviceKind::Cpu => "cpu",
            DeviceKind::Cuda => "cuda",
        })
    }
}

impl DeviceKind {
    /// The candle device: the CPU, or GPU 0. Asking for CUDA from a build without it, or on a
    /// machine without a GPU, is an error that says which.
    pub fn open(self) -> candle_core::Result<candle_core::Device> {
        match self {
            DeviceKind::Cpu => Ok(candle_core::Device::Cpu),
            // A plain message (candle's `bail!` would attach a backtrace to the one line).
            DeviceKind::Cuda if !cfg!(feature = "cuda") => Err(candle_core::Error::Msg(
                "--device cuda: this binary was built without CUDA (build it with \
                 `deploy/cuda.sh build`)"
                    .to_string(),
            )),
            DeviceKind::Cuda => candle_core::Device::new_cuda(0).map_err(|e| {
                // The first line: the driver's error without candle's backtrace.
                let why = e.to_string();
                let why = why.lines().next().unwrap_or("unknown error");
                candle_core::Error::Msg(format!("--device cuda: cannot open GPU 0: {why}"))
            }),
        }
    }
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
