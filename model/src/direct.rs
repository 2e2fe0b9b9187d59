//! Direct 3×3 stride-2 pad-1 convolution on AVX-512, without im2col.
//!
//! The conv block's im2col matrices are 2.25 times the size of the padded inputs they are
//! copied from, and their gemms run at about half the machine's matmul rate (the output has only
//! 32 or 64 channels). These kernels read the zero-padded channels-last input directly: for an
//! output position and a kernel row, the three kernel columns' `3·C_in` input values are one
//! contiguous run, so a register tile of 6 positions × `C_out` channels is a gemm microkernel
//! whose left operand comes from six strided rows of the input. The kernel gradient is the
//! transposed tile: 6 kernel rows × `C_out`, summed over the positions. The input gradient
//! sums, for 6 positions × 48 values of a kernel row, the transposed kernel over the output
//! channels and adds the tile into a padded gradient image.
//!
//! [`Conv::direct`] says whether a layer can run here (an x86-64 CPU with AVX-512F, 32 or 64
//! output channels, an even number of input channels; [`Conv::direct_input`] also wants a
//! multiple of 16 input channels); otherwise the conv block keeps its im2col path.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{
    _mm512_add_ps, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_setzero_ps,
    _mm512_storeu_ps,
};

/// Output positions (forward) or kernel rows (kernel gradient) in one register tile.
const TILE: usize = 6;

/// One layer's shape, as the direct kernels see it.
#[derive(Debug, Clone, Copy)]
pub struct Conv {
    /// Side of the (square) input.
    pub side_in: usize,
    /// Side of the output, `(side_in − 1) / 2 + 1`.
    pub side_out: usize,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
}

impl Conv {
    /// Side of the padded input: rows −1 ..= 2·(side_out − 1) + 1 of the input.
    pub fn padded_side(&self) -> usize {
        2 * self.side_out + 1
    }

    /// Values of one sample's padded input.
    pub fn padded_len(&self) -> usize {
        self.padded_side() * self.padded_side() * self.c_in
    }

    /// Whether the direct kernels run this layer on this CPU.
    pub fn direct(&self) -> bool {
        let shape_fits = matches!(self.c_out, 32 | 64) && self.c_in.is_multiple_of(2);
        #[cfg(target_arch = "x86_64")]
        return shape_fits && std::arch::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        return false;
    }

    /// Whether [`input_grad`] runs this layer on this CPU (input channels a multiple of 16).
    pub fn direct_input(&self) -> bool {
        self.direct() && self.c_in.is_multiple_of(16)
    }

    /// Each output position's first value in the padded input (kernel row 0, column 0).
    fn bases(&self) -> Vec<usize> {
        let (so, row) = (self.side_out, self.padded_side() * self.c_in);
        (0..so * so)
            .map(|q| 2 * (q / so) * row + 2 * (q % so) * self.c_in)
            .collect()
    }

    fn check(&self, padded: &[f32], per_position: &[f32], kernel: &[f32]) {
        let positions = self.side_out * self.side_out;
        assert!(self.direct(), "the direct kernels cannot run {self:?} here");
        assert!(padded.len() >= self.padded_len());
        assert!(per_position.len() >= positions * self.c_out);
        assert!(kernel.len() >= 9 * self.c_in * self.c_out);
    }
}

/// One sample's channels-last image `[S, S, C]` into `out`, its zero-padded copy
/// `[2·S_out + 1, 2·S_out + 1, C]`, each value converted by `value`.
#[inline(always)]
pub fn pad<T: Copy>(image: &[T], conv: Conv, out: &mut [f32], value: impl Fn(T) -> f32) {
    // The padded side is S + 1 (S even) or S + 2 (S odd): the image always fits after the
    // first row and column.
    let (s, c, side) = (conv.side_in, conv.c_in, conv.padded_side());
    let width = s * c;
    let out = &mut out[..conv.padded_len()];
    // Only the border is zeroed: the top row, the rows below the image, and each image row's
    // left and right margins; the image is copied over the rest.
    out[..side * c].fill(0.0);
    out[(s + 1) * side * c..].fill(0.0);
    for (r, line) in image.chunks_exact(width).take(s).enumerate() {
        let dst = &mut out[(r + 1) * side * c..(r + 2) * side * c];
        dst[..c].fill(0.0);
        dst[c + width..].fill(0.0);
        for (d, &v) in dst[c..c + width].iter_mut().zip(line) {
            *d = value(v);
        }
    }
}

/// The interior of a padded image `[2·S_out + 1, 2·S_out + 1, C]` back to `[S, S, C]`.
pub fn unpad(padded: &[f32], conv: Conv, image: &mut [f32]) {
    let (s, c, side) = (conv.side_in, conv.c_in, conv.padded_side());
    for (r, line) in image.chunks_exact_mut(s * c).take(s).enumerate() {
        let src = &padded[((r + 1) * side + 1) * c..];
        line.copy_from_slice(&src[..s * c]);
    }
}

/// `out[q, co] = Σ_{kh, kw, ci} padded[2·oh + kh, 2·ow + kw, ci] · kernel[(kh·3 + kw)·C_in + ci, co]`
/// for one sample (`q = oh·S_out + ow`; `kernel` as im2col's gemm operand, `[9·C_in, C_out]`).
pub fn forward(padded: &[f32], kernel: &[f32], conv: Conv, out: &mut [f32]) {
    conv.check(padded, out, kernel);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `check` asserted AVX-512F and the lengths every offset below stays within.
    unsafe {
        match conv.c_out {
            32 => forward_avx512::<2>(padded, kernel, conv, out),
            _ => forward_avx512::<4>(padded, kernel, conv, out),
        }
    }
}

/// `grad[(kh·3 + kw)·C_in + ci, co] += Σ_q padded[2·oh + kh, 2·ow + kw, ci] · dy[q, co]` for one
/// sample: the kernel's gradient, accumulated.
pub fn kernel_grad(padded: &[f32], dy: &[f32], conv: Conv, grad: &mut [f32]) {
    conv.check(padded, dy, grad);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: as in `forward`.
    unsafe {
        match conv.c_out {
            32 => kernel_grad_avx512::<2>(padded, dy, conv, grad),
            _ => kernel_grad_avx512::<4>(padded, dy, conv, grad),
        }
    }
}

/// `grad[2·oh + kh, 2·ow + kw, ci] += Σ_co dy[q, co] · kernel[(kh·3 + kw)·C_in + ci, co]` for
/// one sample: the gradient of the padded input, accumulated. `kernel_t` is the kernel
/// transposed, `[C_out, 9·C_in]`.
pub fn input_grad(dy: &[f32], kernel_t: &[f32], conv: Conv, grad: &mut [f32]) {
    conv.check(grad, dy, kernel_t);
    assert!(conv.direct_input(), "input_grad cannot run {conv:?} here");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `check` asserted AVX-512F and the lengths every offset below stays within.
    unsafe {
        input_grad_avx512(dy, kernel_t, conv, grad)
    }
}

/// [`input_grad`]: per tile of 6 positions and 48 consecutive values of a kernel row, the
/// products summed over the output channels in registers, then added to the padded gradient
/// one position after another (neighbouring positions share a column).
///
/// # Safety
/// As [`forward_avx512`], and `C_in` a multiple of 16.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn input_grad_avx512(dy: &[f32], kernel_t: &[f32], conv: Conv, grad: &mut [f32]) {
    const V: usize = 3;
    let row = conv.padded_side() * conv.c_in;
    let span = 3 * conv.c_in;
    let k_len = 9 * conv.c_in;
    let c_out = conv.c_out;
    let bases = conv.bases();
    let (d, w, g) = (dy.as_ptr(), kernel_t.as_ptr(), grad.as_mut_ptr());
    for q0 in (0..bases.len()).step_by(TILE) {
        let n = (bases.len() - q0).min(TILE);
        let rows: [usize; TILE] = std::array::from_fn(|i| q0 + i.min(n - 1));
        for kh in 0..3 {
            // span = 3·C_in is a multiple of 48 (C_in a multiple of 16).
            for j0 in (0..span).step_by(16 * V) {
                let k0 = kh * span + j0;
                let mut acc = [[_mm512_setzero_ps(); V]; TILE];
                for co in 0..c_out {
                    // SAFETY (all pointer accesses): co < C_out rows of 9·C_in values, k0 + 48
                    // ≤ 9·C_in; rows < positions of dy; every base plus two padded rows plus a
                    // span stays inside the padded image.
                    let mut wv = [_mm512_setzero_ps(); V];
                    for (v, wv) in wv.iter_mut().enumerate() {
                        *wv = unsafe { _mm512_loadu_ps(w.add(co * k_len + k0 + 16 * v)) };
                    }
                    for (acc, &q) in acc.iter_mut().zip(&rows) {
                        let xv = _mm512_set1_ps(unsafe { *d.add(q * c_out + co) });
                        for (a, &wv) in acc.iter_mut().zip(&wv) {
                            *a = _mm512_fmadd_ps(xv, wv, *a);
                        }
                    }
                }
                for (acc, &base) in acc.iter().zip(&bases[q0..]).take(n) {
                    let dst = unsafe { g.add(base + kh * row + j0) };
                    for (v, &a) in acc.iter().enumerate() {
                        unsafe {
                            let sum = _mm512_add_ps(_mm512_loadu_ps(dst.add(16 * v)), a);
                            _mm512_storeu_ps(dst.add(16 * v), sum);
                        }
                    }
                }
            }
        }
    }
}

/// [`forward`] with `NV` 16-lane vectors per position (`C_out = 16·NV`).
///
/// # Safety
/// AVX-512F must be available and the slices as long as [`Conv::check`] asks.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn forward_avx512<const NV: usize>(
    padded: &[f32],
    kernel: &[f32],
    conv: Conv,
    out: &mut [f32],
) {
    let row = conv.padded_side() * conv.c_in;
    let span = 3 * conv.c_in;
    let c_out = 16 * NV;
    let bases = conv.bases();
    let (x, w, o) = (padded.as_ptr(), kernel.as_ptr(), out.as_mut_ptr());
    for q0 in (0..bases.len()).step_by(TILE) {
        let n = (bases.len() - q0).min(TILE);
        // A short last tile repeats its last position and stores only the first n.
        let base: [usize; TILE] = std::array::from_fn(|i| bases[q0 + i.min(n - 1)]);
        let mut acc = [[_mm512_setzero_ps(); NV]; TILE];
        for kh in 0..3 {
            for j in 0..span {
                let k = kh * span + j;
                // SAFETY (all pointer reads): k < 9·C_in rows of C_out values; every base plus
                // two padded rows plus a span stays inside the padded image.
                let mut wv = [_mm512_setzero_ps(); NV];
                for (v, wv) in wv.iter_mut().enumerate() {
                    *wv = unsafe { _mm512_loadu_ps(w.add(k * c_out + 16 * v)) };
                }
                for (acc, &b) in acc.iter_mut().zip(&base) {
                    let xv = _mm512_set1_ps(unsafe { *x.add(b + kh * row + j) });
                    for (a, &wv) in acc.iter_mut().zip(&wv) {
                        *a = _mm512_fmadd_ps(xv, wv, *a);
                    }
                }
            }
        }
        for (i, acc) in acc.iter().enumerate().take(n) {
            for (v, &a) in acc.iter().enumerate() {
                // SAFETY: q0 + i < positions, and out holds positions × C_out values.
                unsafe { _mm512_storeu_ps(o.add((q0 + i) * c_out + 16 * v), a) };
            }
        }
    }
}

/// [`kernel_grad`] with `NV` 16-lane vectors per kernel row.
///
/// # Safety
/// As [`forward_avx512`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel_grad_avx512<const NV: usize>(
    padded: &[f32],
    dy: &[f32],
    conv: Conv,
    grad: &mut [f32],
) {
    let row = conv.padded_side() * conv.c_in;
    let span = 3 * conv.c_in;
    let c_out = 16 * NV;
    let bases = conv.bases();
    let (x, d, g) = (padded.as_ptr(), dy.as_ptr(), grad.as_mut_ptr());
    for kh in 0..3 {
        // span = 3·C_in is a multiple of TILE (C_in is even), so tiles never straddle rows.
        for j0 in (0..span).step_by(TILE) {
            let k0 = kh * span + j0;
            // SAFETY (all pointer accesses): rows k0 .. k0 + TILE < 9·C_in of C_out values; q
            // below the positions of dy; offsets inside the padded image as in forward.
            let mut acc = [[_mm512_setzero_ps(); NV]; TILE];
            for (i, acc) in acc.iter_mut().enumerate() {
                for (v, a) in acc.iter_mut().enumerate() {
                    *a = unsafe { _mm512_loadu_ps(g.add((k0 + i) * c_out + 16 * v)) };
                }
            }
            for (q, &b) in bases.iter().enumerate() {
                let mut dv = [_mm512_setzero_ps(); NV];
                for (v, dv) in dv.iter_mut().enumerate() {
                    *dv = unsafe { _mm512_loadu_ps(d.add(q * c_out + 16 * v)) };
                }
                let start = b + kh * row + j0;
                for (i, acc) in acc.iter_mut().enumerate() {
                    let xv = _mm512_set1_ps(unsafe { *x.add(start + i) });
                    for (a, &dv) in acc.iter_mut().zip(&dv) {
                        *a = _mm512_fmadd_ps(xv, dv, *a);
                    }
                }
            }
            for (i, acc) in acc.iter().enumerate() {
                for (v, &a) in acc.iter().enumerate() {
                    unsafe { _mm512_storeu_ps(g.add((k0 + i) * c_out + 16 * v), a) };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::random_values;

    /// The direct sums written out in f64, position by position, border zeros by index checks
    /// (not through the padded copy).
    fn reference(
        image: &[f32],
        kernel: &[f32],
        dy: &[f32],
        conv: Conv,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (s, so, ci_n, co_n) = (conv.side_in, conv.side_out, conv.c_in, conv.c_out);
        let mut out = vec![0.0; so * so * co_n];
        let mut grad = vec![0.0; 9 * ci_n * co_n];
        let mut input = vec![0.0; s * s * ci_n];
        for q in 0..so * so {
            let (oh, ow) = (q / so, q % so);
            for kh in 0..3 {
                for kw in 0..3 {
                    let (ih, iw) = ((2 * oh + kh) as isize - 1, (2 * ow + kw) as isize - 1);
                    if ih < 0 || iw < 0 || ih >= s as isize || iw >= s as isize {
                        continue;
                    }
                    for ci in 0..ci_n {
                        let x = f64::from(image[(ih as usize * s + iw as usize) * ci_n + ci]);
                        let k = (kh * 3 + kw) * ci_n + ci;
                        let at = (ih as usize * s + iw as usize) * ci_n + ci;
                        for co in 0..co_n {
                            out[q * co_n + co] += x * f64::from(kernel[k * co_n + co]);
                            grad[k * co_n + co] += x * f64::from(dy[q * co_n + co]);
                            input[at] +=
                                f64::from(dy[q * co_n + co]) * f64::from(kernel[k * co_n + co]);
                        }
                    }
                }
            }
        }
        (out, grad, input)
    }

    /// Every layer shape of the paper's block, with the kernel gradient accumulated onto a
    /// non-zero start, and the input gradient of the layers that have one, against the f64
    /// sums.
    #[test]
    fn the_direct_kernels_match_the_sums_in_f64() {
        for (i, conv) in [
            (42, 21, 16, 32),
            (21, 11, 32, 32),
            (11, 6, 32, 64),
            (6, 3, 64, 64),
        ]
        .into_iter()
        .map(|(side_in, side_out, c_in, c_out)| Conv {
            side_in,
            side_out,
            c_in,
            c_out,
        })
        .enumerate()
        {
            if !conv.direct() {
                eprintln!("the_direct_kernels_match_the_sums_in_f64: skipped, no AVX-512F here");
                return;
            }
            let seed = 100 + 10 * i as u64;
            let positions = conv.side_out * conv.side_out;
            let image = random_values(conv.side_in * conv.side_in * conv.c_in, seed);
            let kernel = random_values(9 * conv.c_in * conv.c_out, seed + 1);
            let dy = random_values(positions * conv.c_out, seed + 2);
            let start = random_values(kernel.len(), seed + 3);
            let mut padded = vec![f32::NAN; conv.padded_len()];
            pad(&image, conv, &mut padded, |v| v);
            let mut out = vec![f32::NAN; positions * conv.c_out];
            forward(&padded, &kernel, conv, &mut out);
            let mut grad = start.clone();
            kernel_grad(&padded, &dy, conv, &mut grad);
            let (want_out, want_grad, want_input) = reference(&image, &kernel, &dy, conv);
            if conv.direct_input() {
                let mut kernel_t = vec![0.0; kernel.len()];
                for (k, row) in kernel.chunks_exact(conv.c_out).enumerate() {
                    for (co, &v) in row.iter().enumerate() {
                        kernel_t[co * 9 * conv.c_in + k] = v;
                    }
                }
                let mut d_padded = vec![0.0; conv.padded_len()];
                input_grad(&dy, &kernel_t, conv, &mut d_padded);
                let mut d_input = vec![f32::NAN; image.len()];
                unpad(&d_padded, conv, &mut d_input);
                for (got, want) in d_input.iter().zip(&want_input) {
                    assert!(
                        (f64::from(*got) - want).abs() < 1e-4,
                        "{conv:?}: {got} vs {want}"
                    );
                }
            }
            for (got, want) in out.iter().zip(&want_out) {
                assert!(
                    (f64::from(*got) - want).abs() < 1e-4,
                    "{conv:?}: {got} vs {want}"
                );
            }
            for ((got, want), s) in grad.iter().zip(&want_grad).zip(&start) {
                let want = want + f64::from(*s);
                assert!(
                    (f64::from(*got) - want).abs() < 1e-3,
                    "{conv:?}: {got} vs {want}"
                );
            }
        }
    }
}
