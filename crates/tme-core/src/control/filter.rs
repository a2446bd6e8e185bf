//! The online per-channel first-order Butterworth low-pass filter, the same discrete
//! filter as `scipy.signal.butter(1, cutoff_hz, fs=rate_hz)` run like `lfilter`.

use crate::error::Error;
use crate::limits;

use super::config::{check_cutoff, check_rate};
use super::first_non_finite;

/// A first-order Butterworth low-pass filter on `n_channels` independent channels.
///
/// The coefficients come from the bilinear transform with pre-warping, exactly as
/// `scipy.signal.butter(1, cutoff_hz, fs=rate_hz)`: with `K = tan(pi cutoff_hz / rate_hz)`,
/// `b0 = b1 = K / (1 + K)` and `a1 = (K - 1) / (K + 1)`, and each channel runs
/// `y[n] = b0 x[n] + b1 x[n-1] - a1 y[n-1]`. Since b1 = b0 and a1 = 2 b0 - 1 it is
/// computed as `y[n] = y[n-1] + b0 ((x[n] - y[n-1]) + (x[n-1] - y[n-1]))`: the same filter (it
/// agrees with `lfilter` to about 1e-15 relative), in a form that leaves a constant
/// input exactly unchanged in floating point.
///
/// The state is set to the steady state of the first valid frame (as
/// `lfilter_zi(b, a) * x[0]`), so a constant input passes unchanged and there is no
/// start-up transient. A frame of the wrong length or with NaN/Inf is refused and leaves
/// the state as it was.
///
/// `step` never allocates.
///
/// ```
/// use tme_core::control::LowPass;
/// # fn main() -> Result<(), tme_core::Error> {
/// let mut filter = LowPass::new(2, 1.0, 100.0)?;
/// let mut y = [0.0; 2];
/// filter.step(&[0.0, 5.0], &mut y)?; // first frame: the steady state
/// assert_eq!(y, [0.0, 5.0]);
/// filter.step(&[1.0, 5.0], &mut y)?; // a unit step on channel 0
/// let [b0, _] = filter.b();
/// assert!((y[0] - b0).abs() < 1e-15 && (y[1] - 5.0).abs() < 1e-14);
/// assert!(filter.step(&[f64::NAN, 5.0], &mut y).is_err());
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct LowPass {
    cutoff_hz: f64,
    rate_hz: f64,
    b0: f64,
    a1: f64,
    /// x[n-1] per channel.
    last_x: Vec<f64>,
    /// y[n-1] per channel.
    last_y: Vec<f64>,
    /// The next y[n-1], written before it is known valid, then swapped in.
    next_y: Vec<f64>,
    /// The output of the public `step` before it is known valid.
    out: Vec<f64>,
    /// Whether a valid frame has set the state since construction or `reset`.
    initialized: bool,
}

impl LowPass {
    /// A filter of `n_channels` channels (1 to [`limits::MAX_INPUTS`]) with cut-off
    /// `cutoff_hz` in (0, rate_hz / 2) at a sampling rate `rate_hz` > 0.
    ///
    /// Out-of-range arguments are an [`Error::Config`] naming the argument.
    pub fn new(n_channels: usize, cutoff_hz: f64, rate_hz: f64) -> Result<LowPass, Error> {
        if n_channels == 0 || n_channels > limits::MAX_INPUTS {
            return Err(Error::config(
                "n_channels",
                format!("an integer in [1, {}]", limits::MAX_INPUTS),
                n_channels.to_string(),
            ));
        }
        check_rate("rate_hz", rate_hz)?;
        check_cutoff("cutoff_hz", cutoff_hz, rate_hz)?;
        let k = (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
        let b0 = k / (1.0 + k);
        Ok(LowPass {
            cutoff_hz,
            rate_hz,
            b0,
            a1: (k - 1.0) / (k + 1.0),
            last_x: vec![0.0; n_channels],
            last_y: vec![0.0; n_channels],
            next_y: vec![0.0; n_channels],
            out: vec![0.0; n_channels],
            initialized: false,
        })
    }

    /// Number of channels.
    pub fn n_channels(&self) -> usize {
        self.last_y.len()
    }

    /// The cut-off frequency in Hz.
    pub fn cutoff_hz(&self) -> f64 {
        self.cutoff_hz
    }

    /// The sampling rate in Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The numerator `[b0, b1]`, as `scipy.signal.butter` returns it.
    pub fn b(&self) -> [f64; 2] {
        [self.b0, self.b0]
    }

    /// The denominator `[1, a1]`, as `scipy.signal.butter` returns it.
    pub fn a(&self) -> [f64; 2] {
        [1.0, self.a1]
    }

    /// Whether a valid frame has set the state since construction or the last
    /// [`reset`](LowPass::reset).
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Forgets the state: the next valid frame sets it to its own steady state.
    pub fn reset(&mut self) {
        self.initialized = false;
    }

    /// Filters one frame: `x` and `y` have length [`n_channels`](LowPass::n_channels).
    ///
    /// Errors: [`Error::Shape`] for a wrong length, [`Error::NonFinite`] for a NaN or
    /// infinite value of `x`, [`Error::Overflow`] if a result leaves the
    /// floating-point range (finite values near `f64::MAX`). On an error `y` and the
    /// state are left untouched.
    pub fn step(&mut self, x: &[f64], y: &mut [f64]) -> Result<(), Error> {
        let n = self.n_channels();
        if x.len() != n {
            return Err(Error::shape("x", n, x.len()));
        }
        if y.len() != n {
            return Err(Error::shape("y", n, y.len()));
        }
        // Into the scratch first: `y` is written only once the step is known valid.
        self.step_scaled_unchecked(x, None, 1.0)?;
        y.copy_from_slice(&self.out);
        Ok(())
    }

    /// The filtered frame times `scale`, written into `out`, in one pass: the
    /// controller's path. `x` and `out` must have the filter's length (the caller
    /// checks). On an error the state is untouched and `out` holds garbage (the
    /// controller does not use it then).
    pub(crate) fn step_scaled(
        &mut self,
        x: &[f64],
        out: &mut [f64],
        scale: f64,
    ) -> Result<(), Error> {
        self.step_scaled_unchecked(x, Some(out), scale)
    }

    /// One step into `out` (or the internal scratch), committing the new state only if
    /// it is finite.
    fn step_scaled_unchecked(
        &mut self,
        x: &[f64],
        out: Option<&mut [f64]>,
        scale: f64,
    ) -> Result<(), Error> {
        let out = match out {
            Some(o) => o,
            None => &mut self.out[..],
        };
        if !self.initialized {
            // The steady state of this frame: x[n-1] = y[n-1] = x. Harmless if the frame
            // turns out invalid: the filter stays uninitialized, and the next frame
            // sets the state again.
            self.last_x.copy_from_slice(x);
            self.last_y.copy_from_slice(x);
        }
        let ok = pass_fastest(
            x,
            (&self.last_x, &self.last_y),
            out,
            &mut self.next_y,
            self.b0,
            scale,
        );
        if !ok {
            return Err(match first_non_finite(x) {
                Some((index, value)) => Error::NonFinite {
                    argument: "x",
                    index,
                    value,
                },
                None => Error::Overflow {
                    operation: "LowPass::step",
                },
            });
        }
        std::mem::swap(&mut self.last_y, &mut self.next_y);
        self.last_x.copy_from_slice(x);
        self.initialized = true;
        Ok(())
    }
}

/// Defines `$name`, which runs `$body` compiled for AVX2 when the CPU has it (through
/// `$avx2`, a copy of `$body` built with that target feature), else the portable build;
/// the argument list is written once for the dispatcher and its AVX2 twin.
macro_rules! avx2_or_portable {
    ($(#[$doc:meta])* fn $name:ident / $avx2:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty
        = $body:ident) => {
        $(#[$doc])*
        #[inline(always)]
        fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    return unsafe { $avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $avx2($($arg: $ty),*) -> $ret {
            $body($($arg),*)
        }
    };
}

avx2_or_portable! {
    /// [`pass`] compiled for AVX2 when the CPU has it (twice the lanes of the x86-64
    /// baseline's SSE2), else the portable build. Both give the same bits: Rust never
    /// fuses a multiply and an add on its own.
    fn pass_fastest / pass_avx2(
        x: &[f64],
        last: (&[f64], &[f64]),
        out: &mut [f64],
        next_y: &mut [f64],
        b0: f64,
        scale: f64,
    ) -> bool = pass
}

/// One filter step over all channels: `out = scale * y` and `next_y` = y, from the
/// state (x[n-1], y[n-1]). Returns whether every y is finite.
///
/// That one test covers every failure: a NaN or infinite x[i] makes y[i] non-finite,
/// and so does an overflow of x[i] - y[i-1] or of y[i] (finite values near f64::MAX
/// changing sign). `out` may still overflow through `scale`; the predictor sees that.
#[allow(clippy::eq_op)] // y - y is the point: it is NaN exactly when y is not finite
#[inline(always)]
fn pass(
    x: &[f64],
    (last_x, last_y): (&[f64], &[f64]),
    out: &mut [f64],
    next_y: &mut [f64],
    b0: f64,
    scale: f64,
) -> bool {
    // b0 (x[n] + x[n-1]) + (1 - 2 b0) y[n-1], written with differences: for
    // x[n] = x[n-1] = y[n-1] the bracket is exactly 0 (a constant passes unchanged),
    // and nothing overflows unless two consecutive values differ by more than f64::MAX.
    let one = |xi: f64, xp: f64, yp: f64| yp + b0 * ((xi - yp) + (xp - yp));
    // Blocks of LANES with each operation written lane by lane, so that the compiler
    // emits packed instructions; separate sums for the check.
    const LANES: usize = 8;
    let mut acc = [0.0f64; LANES];
    let n = x
        .len()
        .min(last_x.len())
        .min(last_y.len())
        .min(out.len())
        .min(next_y.len());
    let (x, last_x, last_y) = (&x[..n], &last_x[..n], &last_y[..n]);
    let (out, next_y) = (&mut out[..n], &mut next_y[..n]);
    let blocks = n / LANES;
    for b in 0..blocks {
        let r = b * LANES..(b + 1) * LANES;
        let (xs, ps, ys) = (&x[r.clone()], &last_x[r.clone()], &last_y[r.clone()]);
        let mut y = [0.0f64; LANES];
        for j in 0..LANES {
            y[j] = one(xs[j], ps[j], ys[j]);
        }
        let (os, ns) = (&mut out[r.clone()], &mut next_y[r]);
        for j in 0..LANES {
            os[j] = scale * y[j];
            ns[j] = y[j];
            acc[j] += y[j] - y[j];
        }
    }
    for i in blocks * LANES..n {
        let y = one(x[i], last_x[i], last_y[i]);
        out[i] = scale * y;
        next_y[i] = y;
        acc[0] += y - y;
    }
    acc.iter().sum::<f64>() == 0.0
}
