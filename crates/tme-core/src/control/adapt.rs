//! Online adaptation to a moved sensor, without labels: the shift of the frame (rows
//! along the forearm, columns around it) under which the inputs look most like the
//! training inputs, by the novelty score the model file keeps, tracked slowly
//! (docs/control.md, "Online adaptation").
//!
//! Each step maps the frame by the current estimate and by the four neighbouring
//! shifts one `spacing` away, scores the five (O(5 q P)), and keeps an exponential
//! moving average of each score. The estimate moves toward the minimum of the
//! averaged scores by a Newton step on their central differences, at most `max_rate`
//! taxels per second, within `max_along` and `max_around`. The time constant and the
//! rate limit bound what a long contraction can do: over T seconds it moves the
//! estimate by at most `max_rate * T`.

use crate::parts::Novelty;

/// Frames of `rows` x `columns` read at (i + along, j + around): linear
/// interpolation along each mode, the edge held along (the sensor ends there) and
/// wrapped around (the bracelet's ring), as `tme.registration.map_frames`.
pub(crate) fn map_frame(
    x: &[f64],
    rows: usize,
    columns: usize,
    along: f64,
    around: f64,
    out: &mut [f64],
) {
    let (r0, rf) = split(along);
    let (c0, cf) = split(around);
    for i in 0..rows {
        let pos = i as i64 + r0;
        let (ia, ib) = (clamp(pos, rows), clamp(pos + 1, rows));
        for j in 0..columns {
            let pos = j as i64 + c0;
            let (ja, jb) = (wrap(pos, columns), wrap(pos + 1, columns));
            let at = |r: usize, c: usize| x[r * columns + c];
            let top = (1.0 - cf) * at(ia, ja) + cf * at(ia, jb);
            let bottom = (1.0 - cf) * at(ib, ja) + cf * at(ib, jb);
            out[i * columns + j] = (1.0 - rf) * top + rf * bottom;
        }
    }
}

/// Integer part (floor) and fraction of a shift.
fn split(shift: f64) -> (i64, f64) {
    let low = shift.floor();
    (low as i64, shift - low)
}

fn clamp(pos: i64, n: usize) -> usize {
    pos.clamp(0, n as i64 - 1) as usize
}

fn wrap(pos: i64, n: usize) -> usize {
    pos.rem_euclid(n as i64) as usize
}

/// The settings of [`ShiftTracker`] (the configuration's `adaptation`, validated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TrackerSettings {
    pub(crate) rows: usize,
    pub(crate) columns: usize,
    /// Seconds of the scores' moving average.
    pub(crate) time_constant_s: f64,
    /// Taxels per second, the most the estimate moves.
    pub(crate) max_rate: f64,
    pub(crate) max_along: f64,
    pub(crate) max_around: f64,
    /// Taxels between the estimate and its neighbours.
    pub(crate) spacing: f64,
    /// Steps per second.
    pub(crate) rate_hz: f64,
}

/// The five shifts scored each step: the estimate, then along -, along +, around -,
/// around +.
const STENCIL: [(f64, f64); 5] = [(0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)];

/// The shift estimate and the buffers it works in, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct ShiftTracker {
    s: TrackerSettings,
    along: f64,
    around: f64,
    /// Moving averages of the five stencil scores (NaN before the first step).
    averages: [f64; 5],
    /// Smoothing weight of a new score, 1 - exp(-dt / time_constant).
    weight: f64,
    /// Largest move per step, max_rate / rate_hz.
    max_step: f64,
    /// The last move's speed, taxels per second.
    speed: f64,
    mapped: Vec<f64>,
}

impl ShiftTracker {
    pub(crate) fn new(s: TrackerSettings) -> ShiftTracker {
        let dt = 1.0 / s.rate_hz;
        ShiftTracker {
            s,
            along: 0.0,
            around: 0.0,
            averages: [f64::NAN; 5],
            weight: 1.0 - (-dt / s.time_constant_s).exp(),
            max_step: s.max_rate * dt,
            speed: 0.0,
            mapped: vec![0.0; s.rows * s.columns],
        }
    }

    /// Back to no shift, the averages forgotten.
    pub(crate) fn reset(&mut self) {
        self.along = 0.0;
        self.around = 0.0;
        self.averages = [f64::NAN; 5];
        self.speed = 0.0;
    }

    /// (along, around), taxels.
    pub(crate) fn shift(&self) -> (f64, f64) {
        (self.along, self.around)
    }

    /// The speed of the last move, taxels per second.
    pub(crate) fn speed(&self) -> f64 {
        self.speed
    }

    /// One update from the frame `x` (the model's input, length rows * columns): the
    /// five scores averaged, the estimate moved. A non-finite score (an overflow)
    /// leaves everything as it was.
    pub(crate) fn update(&mut self, x: &[f64], novelty: &Novelty, mean: Option<&[f64]>) {
        let (rows, columns, h) = (self.s.rows, self.s.columns, self.s.spacing);
        let mut scores = [0.0; 5];
        for (score, (da, dc)) in scores.iter_mut().zip(STENCIL) {
            let (a, c) = (self.along + da * h, self.around + dc * h);
            map_frame(x, rows, columns, a, c, &mut self.mapped);
            *score = novelty.score(&self.mapped, mean);
        }
        if !scores.iter().all(|v| v.is_finite()) {
            self.speed = 0.0;
            return;
        }
        for (avg, &v) in self.averages.iter_mut().zip(&scores) {
            *avg = if avg.is_nan() {
                v
            } else {
                *avg + self.weight * (v - *avg)
            };
        }
        let [s0, a_minus, a_plus, c_minus, c_plus] = self.averages;
        let step = |minus: f64, plus: f64| -> f64 {
            let slope = (plus - minus) / (2.0 * h);
            let curvature = (plus - 2.0 * s0 + minus) / (h * h);
            let newton = if curvature > 0.0 {
                -slope / curvature
            } else {
                // not convex here: toward the lower side
                -slope.signum() * h
            };
            newton.clamp(-self.max_step, self.max_step)
        };
        let (da, dc) = (step(a_minus, a_plus), step(c_minus, c_plus));
        let along = (self.along + da).clamp(-self.s.max_along, self.s.max_along);
        let around = (self.around + dc).clamp(-self.s.max_around, self.s.max_around);
        self.speed = (along - self.along).hypot(around - self.around) * self.s.rate_hz;
        self.along = along;
        self.around = around;
    }

    /// `x` mapped by the current estimate into `out`.
    pub(crate) fn apply(&self, x: &[f64], out: &mut [f64]) {
        map_frame(
            x,
            self.s.rows,
            self.s.columns,
            self.along,
            self.around,
            out,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_integer_shift_is_a_roll_around_and_an_edge_hold_along() {
        let (rows, columns) = (3, 4);
        let x: Vec<f64> = (0..12).map(f64::from).collect();
        let mut out = vec![0.0; 12];
        map_frame(&x, rows, columns, 0.0, 1.0, &mut out);
        assert_eq!(&out[..4], &[1.0, 2.0, 3.0, 0.0]);
        map_frame(&x, rows, columns, 1.0, 0.0, &mut out);
        assert_eq!(&out[..], &[4., 5., 6., 7., 8., 9., 10., 11., 8., 9., 10., 11.]);
        map_frame(&x, rows, columns, -0.5, -0.25, &mut out);
        // row 0 held at the edge; column -0.25 mixes column 3 (wrapped) and 0
        assert!((out[0] - (0.25 * 3.0 + 0.75 * 0.0)).abs() < 1e-12);
        assert!((out[4] - (0.5 * out[0] + 0.5 * (0.25 * 7.0 + 0.75 * 4.0))).abs() < 1e-12);
    }
}
