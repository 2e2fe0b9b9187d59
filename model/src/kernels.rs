//! Dense kernels shared by the fused CPU ops, and the normalisation's epsilon the conv block's
//! stock and fused forms share.

/// The conv block's normalisation epsilon (PyTorch's batch-norm default).
pub const NORM_EPS: f64 = 1e-5;

/// The batch `0..n` split into one contiguous group of samples per thread candle and gemm
/// use (each group then runs single-threaded; per-sample normalisation keeps the groups
/// independent).
pub fn sample_groups(n: usize) -> Vec<std::ops::Range<usize>> {
    let t = candle_core::utils::get_num_threads().clamp(1, n.max(1));
    (0..t).map(|i| i * n / t..(i + 1) * n / t).collect()
}

/// A row-major or transposed view of a matrix: element (i, j) at `i·rs + j·cs`.
#[derive(Clone, Copy)]
pub struct View<'a> {
    data: &'a [f32],
    rs: isize,
    cs: isize,
}

impl View<'_> {
    /// A row-major matrix with `cols` columns.
    pub fn row_major(data: &[f32], cols: usize) -> View<'_> {
        View {
            data,
            rs: cols as isize,
            cs: 1,
        }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    pub fn transposed(data: &[f32], cols: usize) -> View<'_> {
        View {
            data,
            rs: 1,
            cs: cols as isize,
        }
    }
}

/// `dst[m, n] = a[m, k] · b[k, n]` (dst row-major, overwritten), on the calling thread.
pub fn matmul(dst: &mut [f32], m: usize, n: usize, k: usize, a: View, b: View) {
    assert!(dst.len() >= m * n);
    let last = |v: &View, rows: usize, cols: usize| {
        (rows as isize - 1) * v.rs + (cols as isize - 1) * v.cs
    };
    assert!(last(&a, m, k) < a.data.len() as isize && last(&b, k, n) < b.data.len() as isize);
    // SAFETY: the asserts above keep every index gemm computes from the shapes and strides
    // inside the three slices; dst does not alias a or b (it is borrowed mutably).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.data.as_ptr(),
            a.cs,
            a.rs,
            b.data.as_ptr(),
            b.cs,
            b.rs,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Most buffers the pool keeps.
const POOL_BUFFERS: usize = 160;
/// Most bytes the pool keeps (an update at batch 80 + 20 holds about 150 MB at once).
const POOL_BYTES: usize = 768 << 20;

/// Large `f32` buffers kept between passes, so a pass neither zeroes nor faults in fresh
/// memory for every intermediate.
static POOL: std::sync::Mutex<Vec<Vec<f32>>> = std::sync::Mutex::new(Vec::new());

/// A buffer of `len` values from the pool. Its contents are whatever the last user left
/// (initialised, but not zero): callers overwrite it completely or fill it first.
pub fn take(len: usize) -> Vec<f32> {
    let mut pool = POOL.lock().expect("buffer pool poisoned");
    let best = pool
        .iter()
        .enumerate()
        .filter(|(_, b)| b.capacity() >= len)
        .min_by_key(|(_, b)| b.capacity())
        .map(|(i, _)| i);
    match best {
        Some(i) => {
            let mut buffer = pool.swap_remove(i);
            drop(pool);
            if buffer.len() >= len {
                buffer.truncate(len);
            } else {
                buffer.resize(len, 0.0);
            }
            buffer
        }
        None => {
            drop(pool);
            vec![0.0; len]
        }
    }
}

/// Returns a buffer to the pool. Past `POOL_BUFFERS` the smallest buffer is dropped, past
/// `POOL_BYTES` the largest.
pub fn give(buffer: Vec<f32>) {
    if buffer.capacity() == 0 {
        return;
    }
    let mut pool = POOL.lock().expect("buffer pool poisoned");
    pool.push(buffer);
    let bytes = |pool: &[Vec<f32>]| pool.iter().map(|b| 4 * b.capacity()).sum::<usize>();
    while pool.len() > POOL_BUFFERS || bytes(&pool) > POOL_BYTES {
        let by_size = pool.iter().enumerate().map(|(i, b)| (b.capacity(), i));
        let (_, drop_at) = if pool.len() > POOL_BUFFERS {
            by_size.min()
        } else {
            by_size.max()
        }
        .expect("pool is not empty");
        pool.swap_remove(drop_at);
    }
}
