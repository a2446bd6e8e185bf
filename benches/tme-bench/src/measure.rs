//! Timing: per-call latency distributions, repeated-work throughput, and the faer GEMM
//! reference rates.

use std::hint::black_box;
use std::time::{Duration, Instant};

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use tme_testkit::Rng;

/// Calls made before timing starts (or `calls`, if fewer).
pub const WARMUP_CALLS: usize = 10_000;

/// The warm-up calls made before `calls` timed ones.
pub fn warmup_calls(calls: usize) -> usize {
    WARMUP_CALLS.min(calls)
}

/// The sorted per-call times of one latency run, in ns.
pub struct Latency {
    sorted: Vec<u64>,
}

impl Latency {
    /// From per-call times in ns (any order); `None` when there are none.
    pub fn from_samples(mut ns: Vec<u64>) -> Option<Latency> {
        if ns.is_empty() {
            return None;
        }
        ns.sort_unstable();
        Some(Latency { sorted: ns })
    }

    /// Nearest-rank percentile: the smallest time that at least `q` of the calls did not exceed.
    pub fn quantile(&self, q: f64) -> u64 {
        let n = self.sorted.len();
        let rank = (q * n as f64).ceil() as usize;
        self.sorted[rank.clamp(1, n) - 1]
    }

    pub fn max(&self) -> u64 {
        self.sorted[self.sorted.len() - 1]
    }

    pub fn min(&self) -> u64 {
        self.sorted[0]
    }

    pub fn mean(&self) -> f64 {
        self.sorted.iter().map(|&v| v as f64).sum::<f64>() / self.sorted.len() as f64
    }

    pub fn calls(&self) -> usize {
        self.sorted.len()
    }
}

/// Times `calls` calls of `f` (after [`warmup_calls`] untimed ones), one `Instant::now()`
/// pair around each. Call `i` gets sample `i mod n` of `samples` (rows of `row_len`),
/// chosen before the clock starts. `calls` must be at least 1.
pub fn latency<T, E>(
    calls: usize,
    samples: &[T],
    row_len: usize,
    mut f: impl FnMut(&[T]) -> Result<(), E>,
) -> Result<Latency, E> {
    let n = (samples.len() / row_len.max(1)).max(1);
    let row = |j: usize| &samples[j * row_len..(j + 1) * row_len];
    let mut j = 0;
    for _ in 0..warmup_calls(calls) {
        f(black_box(row(j)))?;
        j = if j + 1 == n { 0 } else { j + 1 };
    }
    let mut ns = vec![0u64; calls];
    for slot in ns.iter_mut() {
        let x = row(j);
        let t0 = Instant::now();
        let r = f(black_box(x));
        let t1 = Instant::now();
        r?;
        *slot = t1.duration_since(t0).as_nanos() as u64;
        j = if j + 1 == n { 0 } else { j + 1 };
    }
    ns.sort_unstable();
    Ok(Latency { sorted: ns })
}

/// The clock alone: `calls` empty timed regions.
pub fn timer_overhead(calls: usize) -> Latency {
    let empty: [u8; 1] = [0];
    let r: Result<Latency, ()> = latency(calls, &empty, 1, |x| {
        black_box(x);
        Ok(())
    });
    r.unwrap_or_else(|()| unreachable!("the empty region cannot fail"))
}

/// `reps` repetitions of some work that took `seconds` in all.
#[derive(Clone, Copy)]
pub struct Repeated {
    pub reps: usize,
    pub seconds: f64,
}

impl Repeated {
    pub fn per_rep(&self) -> f64 {
        self.seconds / self.reps as f64
    }
}

/// Repeats `f` in rounds of growing size until one round takes at least `min`; returns
/// that round (the earlier rounds served as warm-up).
pub fn repeat<E>(min: Duration, mut f: impl FnMut() -> Result<(), E>) -> Result<Repeated, E> {
    f()?;
    let mut reps: usize = 1;
    loop {
        let t0 = Instant::now();
        for _ in 0..reps {
            f()?;
        }
        let took = t0.elapsed();
        if took >= min {
            return Ok(Repeated {
                reps,
                seconds: took.as_secs_f64(),
            });
        }
        // Aim 20 % past `min`, growing by 2x to 100x a round.
        let per = took.as_secs_f64().max(1e-9) / reps as f64;
        let want = (min.as_secs_f64() * 1.2 / per).ceil() as usize;
        reps = want.clamp(reps.saturating_mul(2), reps.saturating_mul(100));
    }
}

/// faer's GEMM on an n x n x n f64 problem (column-major, `Par::Seq`).
pub fn gemm_square(n: usize, min: Duration, rng: &mut Rng) -> Repeated {
    let a = Mat::<f64>::from_fn(n, n, |_, _| rng.uniform());
    let b = Mat::<f64>::from_fn(n, n, |_, _| rng.uniform());
    let mut c = Mat::<f64>::zeros(n, n);
    let r: Result<Repeated, ()> = repeat(min, || {
        matmul(
            c.as_mut(),
            Accum::Replace,
            a.as_ref(),
            b.as_ref(),
            1.0,
            Par::Seq,
        );
        black_box(c.as_ref());
        Ok(())
    });
    r.unwrap_or_else(|()| unreachable!())
}

/// faer's GEMM with the batch's own layout: `xs` (rows x p, row-major) times a
/// row-major p x c weight matrix whose rows are padded to a multiple of 4, into a
/// row-major rows x c result, in chunks of `chunk` rows (`rows` for one call).
pub fn gemm_batch_shape(
    xs: &[f64],
    rows: usize,
    p: usize,
    c: usize,
    chunk: usize,
    min: Duration,
    rng: &mut Rng,
) -> Repeated {
    let stride = c.div_ceil(4) * 4;
    let mut w = vec![0.0; p * stride];
    for row in w.chunks_exact_mut(stride) {
        for v in &mut row[..c] {
            *v = rng.uniform();
        }
    }
    let w = MatRef::from_row_major_slice_with_stride(&w, p, c, stride);
    let chunk = chunk.min(rows).max(1);
    let mut z = vec![0.0; chunk * c];
    let r: Result<Repeated, ()> = repeat(min, || {
        for x_rows in xs[..rows * p].chunks(chunk * p) {
            let m = x_rows.len() / p;
            let lhs = MatRef::from_row_major_slice(x_rows, m, p);
            let dst = MatMut::from_row_major_slice_mut(&mut z[..m * c], m, c);
            matmul(dst, Accum::Replace, lhs, w, 1.0, Par::Seq);
            black_box(&z);
        }
        Ok(())
    });
    r.unwrap_or_else(|()| unreachable!())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let l = Latency {
            sorted: (1..=1000).collect(),
        };
        assert_eq!(l.quantile(0.5), 500);
        assert_eq!(l.quantile(0.99), 990);
        assert_eq!(l.quantile(0.999), 999);
        assert_eq!(l.quantile(0.0), 1);
        assert_eq!((l.min(), l.max(), l.calls()), (1, 1000, 1000));
    }

    #[test]
    fn latency_cycles_through_the_samples() {
        let samples = [1u32, 1, 2, 2, 3, 3];
        let mut seen = Vec::new();
        let l: Result<_, ()> = latency(7, &samples, 2, |x| {
            seen.push(x[0]);
            Ok(())
        });
        assert_eq!(l.map(|l| l.calls()).ok(), Some(7));
        // 7 warm-up calls (as many as timed ones), then 7 timed, starting on sample 7 mod 3.
        assert_eq!(seen, &[1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2]);
        assert_eq!(warmup_calls(200_000), WARMUP_CALLS);
    }
}
