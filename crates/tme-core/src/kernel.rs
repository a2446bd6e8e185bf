//! The per-sample kernel: out = x^T W for a row-major, 64-byte aligned weight matrix.
//! An AVX2+FMA build chosen at run time (x86-64) and a portable build; both are tested against the naive evaluator.

use std::ops::{Add, Mul};

/// Which build of the per-sample matrix-vector kernel a [`Predictor`](crate::Predictor) runs.
///
/// [`Kernel::detect`] picks the fastest one this CPU supports; the portable kernel is
/// always available (and is what non-x86-64 targets run).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Kernel {
    /// Plain Rust, vectorised by the compiler for the baseline target (SSE2 on x86-64).
    Portable,
    /// Compiled with `avx2` and `fma` enabled, used only when the CPU reports both at run time.
    Avx2Fma,
}

impl Kernel {
    /// The fastest kernel this CPU supports.
    pub fn detect() -> Kernel {
        if Kernel::Avx2Fma.is_available() {
            Kernel::Avx2Fma
        } else {
            Kernel::Portable
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn is_available(self) -> bool {
        match self {
            Kernel::Portable => true,
            Kernel::Avx2Fma => avx2_fma_detected(),
        }
    }

    /// A short name (`"portable"` or `"avx2+fma"`).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2Fma => "avx2+fma",
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn avx2_fma_detected() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_fma_detected() -> bool {
    false
}

/// Columns are padded to a multiple of this many f64 (one 256-bit vector).
pub(crate) const LANES_F64: usize = 4;
/// Columns are padded to a multiple of this many f32 (one 256-bit vector).
pub(crate) const LANES_F32: usize = 8;

/// Widest column block kept in registers: 12 (AVX2) of the 16 vector registers hold
/// accumulators; the portable build has only 128-bit registers, so it takes fewer columns.
const MAX_BLOCK_AVX_F64: usize = 48;
const MAX_BLOCK_AVX_F32: usize = 96;
const MAX_BLOCK_PORTABLE_F64: usize = 24;
const MAX_BLOCK_PORTABLE_F32: usize = 32;

/// A zero-initialised buffer whose first element sits on a 64-byte boundary. The kernel's
/// 256-bit loads then never straddle a cache line; unaligned rows cost about 1.5x
/// (measured: 1.43 us vs 0.90 us for 320 x 44 f64).
#[derive(Debug)]
pub(crate) struct AlignedBuf<T> {
    buf: Vec<T>,
    start: usize,
    len: usize,
}

impl<T: Copy + Default> AlignedBuf<T> {
    pub(crate) fn zeroed(len: usize) -> AlignedBuf<T> {
        let slack = 64 / std::mem::size_of::<T>().max(1);
        let buf = vec![T::default(); len + slack];
        let offset = buf.as_ptr().align_offset(64);
        // align_offset may refuse (returns usize::MAX); an unaligned buffer is only slower.
        let start = if offset <= slack { offset } else { 0 };
        AlignedBuf { buf, start, len }
    }

    pub(crate) fn as_slice(&self) -> &[T] {
        &self.buf[self.start..self.start + self.len]
    }

    pub(crate) fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.buf[self.start..self.start + self.len]
    }
}

impl<T: Copy + Default> Clone for AlignedBuf<T> {
    fn clone(&self) -> Self {
        let mut other = AlignedBuf::zeroed(self.len);
        other.as_mut_slice().copy_from_slice(self.as_slice());
        other
    }
}

pub(crate) trait Float: Copy + Default + Add<Output = Self> + Mul<Output = Self> {
    fn fused(self, a: Self, b: Self) -> Self;
}

impl Float for f64 {
    #[inline(always)]
    fn fused(self, a: f64, b: f64) -> f64 {
        self.mul_add(a, b)
    }
}

impl Float for f32 {
    #[inline(always)]
    fn fused(self, a: f32, b: f32) -> f32 {
        self.mul_add(a, b)
    }
}

/// One block of `W` columns starting at `c0`: out[c0..c0+W] = sum_p x[p] * w[p, c0..c0+W].
/// The accumulators are a fixed-size array, so the compiler keeps them in registers and
/// streams each weight row once. `FMA` selects fused multiply-adds (only where the
/// target feature makes them an instruction, not a libm call). `R` independent sets of
/// accumulators take rows in turn: a narrow block has too few accumulators to hide the
/// latency of an add, so it runs R chains per column instead of one.
#[inline(always)]
fn block<T: Float, const W: usize, const R: usize, const FMA: bool>(
    w: &[T],
    stride: usize,
    c0: usize,
    x: &[T],
    out: &mut [T],
) {
    #[inline(always)]
    fn step<T: Float, const W: usize, const FMA: bool>(
        acc: &mut [T; W],
        row: &[T],
        c0: usize,
        xp: T,
    ) {
        let Some(r) = row.get(c0..).and_then(|r| r.first_chunk::<W>()) else {
            return;
        };
        for j in 0..W {
            acc[j] = if FMA {
                xp.fused(r[j], acc[j])
            } else {
                acc[j] + xp * r[j]
            };
        }
    }
    let mut acc = [[T::default(); W]; R];
    let group = stride * R;
    let x_groups = x.chunks_exact(R);
    let x_rest = x_groups.remainder();
    let w_groups = w.chunks_exact(group);
    let w_rest = &w[(x.len() / R) * group..];
    for (rows, xs) in w_groups.zip(x_groups) {
        for r in 0..R {
            step::<T, W, FMA>(&mut acc[r], &rows[r * stride..], c0, xs[r]);
        }
    }
    for (row, &xp) in w_rest.chunks_exact(stride).zip(x_rest) {
        step::<T, W, FMA>(&mut acc[0], row, c0, xp);
    }
    let Some(o) = out.get_mut(c0..c0 + W) else {
        return;
    };
    o.copy_from_slice(&acc[0]);
    for a in &acc[1..] {
        for (oj, &aj) in o.iter_mut().zip(a) {
            *oj = *oj + aj;
        }
    }
}

/// Any width: only reached if a block width is not one of the instantiated ones.
#[inline(always)]
fn block_any<T: Float>(w: &[T], stride: usize, c0: usize, width: usize, x: &[T], out: &mut [T]) {
    let Some(o) = out.get_mut(c0..c0 + width) else {
        return;
    };
    o.fill(T::default());
    for (row, &xp) in w.chunks_exact(stride).zip(x) {
        let Some(r) = row.get(c0..c0 + width) else {
            return;
        };
        for (a, &b) in o.iter_mut().zip(r) {
            *a = *a + xp * b;
        }
    }
}

/// Splits `cols` (a multiple of `lane`) into blocks of nearly equal width, each a multiple
/// of `lane` and at most `max`: a narrow last block would be latency-bound and cost as
/// much as a full one.
#[inline(always)]
fn block_width(cols: usize, lane: usize, max: usize) -> usize {
    let n_blocks = cols.div_ceil(max).max(1);
    cols.div_ceil(n_blocks).div_ceil(lane) * lane
}

macro_rules! gemv_body {
    ($t:ty, $fma:expr, $max:expr, $lane:expr, $w:ident, $stride:ident, $cols:ident, $x:ident, $out:ident,
     [$($n:literal => $r:literal),*]) => {{
        let bw = block_width($cols, $lane, $max);
        let mut c0 = 0;
        while c0 < $cols {
            let width = bw.min($cols - c0);
            match width {
                $( $n => block::<$t, $n, $r, $fma>($w, $stride, c0, $x, $out), )*
                _ => block_any::<$t>($w, $stride, c0, width, $x, $out),
            }
            c0 += width;
        }
    }};
}

/// A kernel entry point `$name` for `$t` and its two builds of `gemv_body!`, each with
/// its own block widths (`W => R` as in [`block`]): the portable one, and the AVX2+FMA
/// one taken where `kernel` asks for it and the CPU has it.
macro_rules! gemv_kernel {
    ($(#[$doc:meta])* $name:ident, $t:ty, $lane:expr,
     $portable:ident: $portable_max:expr, [$($pn:literal => $pr:literal),*],
     $avx2:ident: $avx2_max:expr, [$($an:literal => $ar:literal),*]) => {
        fn $portable(w: &[$t], stride: usize, cols: usize, x: &[$t], out: &mut [$t]) {
            gemv_body!($t, false, $portable_max, $lane, w, stride, cols, x, out,
                [$($pn => $pr),*]);
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn $avx2(w: &[$t], stride: usize, cols: usize, x: &[$t], out: &mut [$t]) {
            gemv_body!($t, true, $avx2_max, $lane, w, stride, cols, x, out,
                [$($an => $ar),*]);
        }

        $(#[$doc])*
        pub(crate) fn $name(
            kernel: Kernel,
            w: &[$t],
            stride: usize,
            cols: usize,
            x: &[$t],
            out: &mut [$t],
        ) {
            debug_assert!(cols <= stride && cols <= out.len() && w.len() >= x.len() * stride);
            match kernel {
                #[cfg(target_arch = "x86_64")]
                Kernel::Avx2Fma if avx2_fma_detected() => {
                    // SAFETY: the CPU supports avx2 and fma (checked just above; the check
                    // is a cached load, negligible next to the kernel), which is all the
                    // target features of this function require.
                    unsafe { $avx2(w, stride, cols, x, out) }
                }
                _ => $portable(w, stride, cols, x, out),
            }
        }
    };
}

gemv_kernel!(
    /// out[c] = sum_p x[p] * w[p * stride + c] for c < cols, where `cols` is a multiple
    /// of [`LANES_F64`] and at most `stride`; `w` holds `x.len()` rows of `stride`
    /// entries. `kernel` must be available on this CPU (the predictor checks it at
    /// construction).
    gemv_f64, f64, LANES_F64,
    gemv_f64_portable: MAX_BLOCK_PORTABLE_F64,
        [4 => 4, 8 => 2, 12 => 2, 16 => 1, 20 => 1, 24 => 1],
    gemv_f64_avx2: MAX_BLOCK_AVX_F64,
        [4 => 4, 8 => 4, 12 => 2, 16 => 2, 20 => 1, 24 => 1, 28 => 1, 32 => 1, 36 => 1,
         40 => 1, 44 => 1, 48 => 1]
);

gemv_kernel!(
    /// The f32 twin of [`gemv_f64`], with `cols` a multiple of [`LANES_F32`].
    gemv_f32, f32, LANES_F32,
    gemv_f32_portable: MAX_BLOCK_PORTABLE_F32, [8 => 4, 16 => 2, 24 => 1, 32 => 1],
    gemv_f32_avx2: MAX_BLOCK_AVX_F32,
        [8 => 4, 16 => 4, 24 => 2, 32 => 2, 40 => 1, 48 => 1, 56 => 1, 64 => 1, 72 => 1,
         80 => 1, 88 => 1, 96 => 1]
);

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn zero_upper() {
    std::arch::x86_64::_mm256_zeroupper();
}

/// Clears the upper halves of the vector registers after faer's GEMM. Its AVX-512
/// kernels return with them dirty, and every legacy-SSE instruction after that (our
/// baseline-compiled code, glibc's exp) then runs several times slower: without this,
/// the softmax and mixing after a batch GEMM took 2.0 us a row instead of 0.3 us.
pub(crate) fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above), the only target feature
        // `zero_upper` needs; vzeroupper touches no memory.
        unsafe { zero_upper() }
    }
}

/// Rounds `n` up to a multiple of `lane`.
pub(crate) fn round_up(n: usize, lane: usize) -> usize {
    n.div_ceil(lane) * lane
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(w: &[f64], stride: usize, cols: usize, x: &[f64]) -> Vec<f64> {
        (0..cols)
            .map(|c| {
                x.iter()
                    .enumerate()
                    .map(|(p, &xp)| xp * w[p * stride + c])
                    .sum()
            })
            .collect()
    }

    fn kernels() -> Vec<Kernel> {
        [Kernel::Portable, Kernel::Avx2Fma]
            .into_iter()
            .filter(|k| k.is_available())
            .collect()
    }

    /// The weights (`p` rows of `stride`) and the input of the gemv tests: fixed values
    /// `n / d - 1` in [-1, 1], with `ratio(n, d)` computing that in the tested type.
    fn problem<T: Float>(
        p: usize,
        stride: usize,
        ratio: impl Fn(usize, usize) -> T,
    ) -> (AlignedBuf<T>, Vec<T>) {
        let mut w = AlignedBuf::<T>::zeroed(p * stride);
        for (i, v) in w.as_mut_slice().iter_mut().enumerate() {
            *v = ratio((i * 7919) % 201, 100);
        }
        let x = (0..p).map(|i| ratio((i * 31) % 17, 8)).collect();
        (w, x)
    }

    /// Higham's gamma_m = m u / (1 - m u): the relative error bound of m roundings.
    fn gamma(m: usize, u: f64) -> f64 {
        let mu = m as f64 * u;
        mu / (1.0 - mu)
    }

    #[test]
    fn block_widths_are_even_lane_multiples() {
        assert_eq!(block_width(44, 4, 48), 44);
        assert_eq!(block_width(52, 4, 48), 28);
        assert_eq!(block_width(96, 4, 48), 48);
        assert_eq!(block_width(100, 4, 48), 36);
        assert_eq!(block_width(4, 4, 24), 4);
        for cols in (4..400).step_by(4) {
            let bw = block_width(cols, 4, 48);
            assert!(
                bw <= 48 && bw.is_multiple_of(4) && bw > 0,
                "cols {cols} -> {bw}"
            );
        }
    }

    #[test]
    fn gemv_matches_reference_for_many_widths() {
        for kernel in kernels() {
            for cols in (4..=120).step_by(4) {
                let stride = cols + 4;
                let p = 37;
                let (w, x) = problem(p, stride, |n, d| n as f64 / d as f64 - 1.0);
                let mut out = vec![f64::NAN; stride];
                gemv_f64(kernel, w.as_slice(), stride, cols, &x, &mut out);
                let expected = reference(w.as_slice(), stride, cols, &x);
                for c in 0..cols {
                    // two orders (blocked FMA, sequential) of one p-term dot product:
                    // each within gamma(p) of sum |x_p w_pc| (Higham eq. 3.5)
                    let terms: f64 = (0..p)
                        .map(|i| (x[i] * w.as_slice()[i * stride + c]).abs())
                        .sum();
                    let tol = 2.0 * gamma(p, f64::EPSILON / 2.0) * terms;
                    assert!(
                        (out[c] - expected[c]).abs() <= tol,
                        "{kernel:?} cols {cols} c {c}"
                    );
                }
            }
        }
    }

    #[test]
    fn gemv_f32_matches_reference() {
        for kernel in kernels() {
            for cols in (8..=200).step_by(8) {
                let stride = cols;
                let p = 19;
                let (w, x) = problem(p, stride, |n, d| n as f32 / d as f32 - 1.0);
                let mut out = vec![f32::NAN; stride];
                gemv_f32(kernel, w.as_slice(), stride, cols, &x, &mut out);
                let w64: Vec<f64> = w.as_slice().iter().map(|&v| v as f64).collect();
                let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
                let expected = reference(&w64, stride, cols, &x64);
                for c in 0..cols {
                    // the same products summed in f32 (gamma(p) at f32's unit
                    // roundoff, and the f32 result) and in f64
                    let terms: f64 = (0..p).map(|i| (x64[i] * w64[i * stride + c]).abs()).sum();
                    let u32 = f64::from(f32::EPSILON) / 2.0;
                    let tol = (gamma(p + 1, u32) + gamma(p, f64::EPSILON / 2.0)) * terms;
                    assert!(
                        (out[c] as f64 - expected[c]).abs() <= tol,
                        "{kernel:?} cols {cols} c {c}"
                    );
                }
            }
        }
    }

    #[test]
    fn aligned_buffers_are_aligned_and_clone_keeps_values() {
        let mut b = AlignedBuf::<f64>::zeroed(13);
        assert_eq!(b.as_slice().as_ptr() as usize % 64, 0);
        b.as_mut_slice()[12] = 3.5;
        let c = b.clone();
        assert_eq!(c.as_slice().as_ptr() as usize % 64, 0);
        assert_eq!(c.as_slice()[12], 3.5);
        assert_eq!(c.as_slice().len(), 13);
    }

    #[test]
    fn detect_returns_an_available_kernel() {
        assert!(Kernel::detect().is_available());
        assert!(Kernel::Portable.is_available());
    }
}
