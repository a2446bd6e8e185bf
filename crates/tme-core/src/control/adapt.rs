//! Online adaptation to a moved sensor, without labels: the shift of the frame (rows
//! along the forearm, columns around it) under which the inputs look most like the
//! training inputs, by the novelty score the model file keeps, tracked slowly
//! (docs/control.md, "Online adaptation").
//!
//! Each step maps the frame by the current estimate and by the four neighbouring
//! shifts one `spacing` away, scores the five (O(5 q P); each corrected for the noise
//! that interpolation averages away), and takes their slope and curvature along each
//! axis (central differences). The estimate moves by a fraction dt / time_constant of
//! the Newton step (the slope over the curvature's moving average), at most
//! `max_rate` taxels per second, within `max_along` and `max_around`. The time constant and the
//! rate limit bound what a long contraction can do: over T seconds it moves the
//! estimate by at most `max_rate * T`.

use super::document::{require_in, require_positive, Object};
use crate::error::Error;
use crate::model::Model;
use crate::parts::Novelty;

/// The online adaptation of the configuration (`adaptation`; docs/control.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptationConfig {
    /// Whether the shift is tracked (key omitted or `null`: not; `enabled` defaults to
    /// true in an object). Needs a model file with a novelty score.
    pub enabled: bool,
    /// Rows of a frame along the forearm, for a model of flattened frames (1 input
    /// mode); 0 (the default): the model's first mode.
    pub rows: usize,
    /// Seconds of the scores' moving average (in (0, 1e6]; default 10).
    pub time_constant_s: f64,
    /// The most the estimate moves, taxels per second (in (0, 1e6]; default 0.2).
    pub max_rate: f64,
    /// Above this speed (taxels per second) the step is flagged
    /// [`FLAG_SHIFT_MOVING`](super::FLAG_SHIFT_MOVING) (in (0, 1e6]; default 0.1).
    pub warn_rate: f64,
    /// Largest shift along the forearm, rows (in [0, 1e6]; default 2).
    pub max_along: f64,
    /// Largest shift around the forearm, columns (in [0, 1e6]; default 4).
    pub max_around: f64,
    /// Taxels between the estimate and the neighbours it is compared with (in
    /// (0, 1e6]; default 0.25).
    pub spacing: f64,
    /// Give the safe command while flagged (default false: flag only).
    pub fallback: bool,
}

/// The keys of `adaptation`.
pub(crate) const ADAPTATION_KEYS: [&str; 9] = [
    "enabled",
    "rows",
    "time_constant_s",
    "max_rate",
    "warn_rate",
    "max_along",
    "max_around",
    "spacing",
    "fallback",
];

impl AdaptationConfig {
    /// Off, with the defaults.
    pub(crate) const OFF: AdaptationConfig = AdaptationConfig {
        enabled: false,
        rows: 0,
        time_constant_s: 10.0,
        max_rate: 0.2,
        warn_rate: 0.1,
        max_along: 2.0,
        max_around: 4.0,
        spacing: 0.25,
        fallback: false,
    };

    pub(super) fn from_object(o: &Object<'_>) -> Result<AdaptationConfig, Error> {
        let d = AdaptationConfig::OFF;
        Ok(AdaptationConfig {
            enabled: o.boolean_or("enabled", true)?,
            rows: match o.get("rows") {
                None => 0,
                Some(_) => o.index("rows")?,
            },
            time_constant_s: o.number_or("time_constant_s", d.time_constant_s)?,
            max_rate: o.number_or("max_rate", d.max_rate)?,
            warn_rate: o.number_or("warn_rate", d.warn_rate)?,
            max_along: o.number_or("max_along", d.max_along)?,
            max_around: o.number_or("max_around", d.max_around)?,
            spacing: o.number_or("spacing", d.spacing)?,
            fallback: o.boolean_or("fallback", d.fallback)?,
        })
    }

    pub(crate) fn validate(&self) -> Result<(), Error> {
        for (key, x) in [
            ("adaptation.time_constant_s", self.time_constant_s),
            ("adaptation.max_rate", self.max_rate),
            ("adaptation.warn_rate", self.warn_rate),
            ("adaptation.spacing", self.spacing),
        ] {
            require_positive(key, x)?;
        }
        for (key, x) in [
            ("adaptation.max_along", self.max_along),
            ("adaptation.max_around", self.max_around),
        ] {
            require_in(key, x, 0.0)?;
        }
        Ok(())
    }

    /// The frame (rows, columns) of `model`'s inputs; an [`Error::Config`] when the
    /// model has no novelty score or its inputs are not frames.
    pub(crate) fn frame(&self, model: &Model) -> Result<(usize, usize), Error> {
        if model.novelty().is_none() {
            return Err(Error::config(
                "adaptation.enabled",
                "a model file with a novelty score (tme.novelty.with_novelty), which \
                 the adaptation minimises, or `\"adaptation\": null`",
                "true, for a model file without one",
            ));
        }
        let shape = model.input_shape();
        let p = model.n_inputs();
        match (shape.len(), self.rows) {
            (2, 0) => Ok((shape[0], shape[1])),
            (2, r) if r == shape[0] => Ok((shape[0], shape[1])),
            (1, r) if r > 0 && p.is_multiple_of(r) => Ok((r, p / r)),
            _ => Err(Error::config(
                "adaptation.rows",
                format!(
                    "0 (the rows of a model of 2-mode frames) or the rows of its input \
                     shape, or, for a model of flattened frames, a divisor of its {p} \
                     inputs (the model's input shape is {shape:?})"
                ),
                self.rows.to_string(),
            )),
        }
    }
}

/// Frames of `rows` x `columns` read at (i + along, j + around): linear
/// interpolation along each mode, the edge held along (the sensor ends there) and
/// wrapped around (the bracelet's ring), as `tme.registration.map_frames`.
/// `columns_at` (length 2 * columns) is scratch for the columns' indices.
pub(crate) fn map_frame(
    x: &[f64],
    rows: usize,
    columns: usize,
    (along, around): (f64, f64),
    columns_at: &mut [usize],
    out: &mut [f64],
) {
    let (r0, rf) = split(along);
    let (c0, cf) = split(around);
    let (left, right) = columns_at.split_at_mut(columns);
    for j in 0..columns {
        let pos = j as i64 + c0;
        left[j] = wrap(pos, columns);
        right[j] = wrap(pos + 1, columns);
    }
    for (i, out_row) in out.chunks_exact_mut(columns).take(rows).enumerate() {
        let pos = i as i64 + r0;
        let top = &x[clamp(pos, rows) * columns..][..columns];
        let bottom = &x[clamp(pos + 1, rows) * columns..][..columns];
        for (j, o) in out_row.iter_mut().enumerate() {
            let (ja, jb) = (left[j], right[j]);
            let upper = (1.0 - cf) * top[ja] + cf * top[jb];
            let lower = (1.0 - cf) * bottom[ja] + cf * bottom[jb];
            *o = (1.0 - rf) * upper + rf * lower;
        }
    }
}

/// The variance of linearly interpolated white noise at a shift, over the noise's
/// own: (1 - f)^2 + f^2 for the fraction f.
fn noise_gain(shift: f64) -> f64 {
    let f = shift - shift.floor();
    (1.0 - f) * (1.0 - f) + f * f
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
    /// Moving averages of the curvature along and around (NaN before the first
    /// step).
    averages: [f64; 2],
    /// Smoothing weight of a new score, 1 - exp(-dt / time_constant).
    weight: f64,
    /// Largest move per step, max_rate / rate_hz.
    max_step: f64,
    /// The last move's speed, taxels per second.
    speed: f64,
    mapped: Vec<f64>,
    columns_at: Vec<usize>,
}

impl ShiftTracker {
    pub(crate) fn new(s: TrackerSettings) -> ShiftTracker {
        let dt = 1.0 / s.rate_hz;
        ShiftTracker {
            s,
            along: 0.0,
            around: 0.0,
            averages: [f64::NAN; 2],
            weight: 1.0 - (-dt / s.time_constant_s).exp(),
            max_step: s.max_rate * dt,
            speed: 0.0,
            mapped: vec![0.0; s.rows * s.columns],
            columns_at: vec![0; 2 * s.columns],
        }
    }

    /// Back to no shift, the averages forgotten.
    pub(crate) fn reset(&mut self) {
        self.along = 0.0;
        self.around = 0.0;
        self.averages = [f64::NAN; 2];
        self.speed = 0.0;
    }

    /// (along, around), taxels.
    pub(crate) fn shift(&self) -> (f64, f64) {
        (self.along, self.around)
    }

    /// Sets the estimate, clamped to the bounds (e.g. to carry it from one session
    /// to the next); the averages are kept.
    pub(crate) fn set_shift(&mut self, along: f64, around: f64) {
        self.along = along.clamp(-self.s.max_along, self.s.max_along);
        self.around = around.clamp(-self.s.max_around, self.s.max_around);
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
        // Interpolating between taxels averages their noise, which lowers the score
        // at a fractional shift by itself: under the model, the residual term of a
        // training-like input, about P - q, shrinks to (P - q) w with w the
        // interpolation's noise gain. Adding back (P - q)(1 - w) removes that pull
        // toward half-taxel shifts.
        let free = (rows * columns).saturating_sub(novelty.n_components()) as f64;
        for (score, (da, dc)) in scores.iter_mut().zip(STENCIL) {
            let (a, c) = (self.along + da * h, self.around + dc * h);
            map_frame(
                x,
                rows,
                columns,
                (a, c),
                &mut self.columns_at,
                &mut self.mapped,
            );
            if let Some(m) = mean {
                // centred once here, not once per direction inside the score
                self.mapped.iter_mut().zip(m).for_each(|(v, m)| *v -= m);
            }
            let w = noise_gain(a) * noise_gain(c);
            *score = novelty.score(&self.mapped, None) + free * (1.0 - w);
        }
        if !scores.iter().all(|v| v.is_finite()) {
            self.speed = 0.0;
            return;
        }
        // The slope and curvature along each axis at the current estimate, from this
        // frame's five scores. The curvatures are averaged over frames; each slope
        // moves the estimate by a fraction `weight` of its Newton step at once (a
        // stochastic Newton step: the estimate averages the frames over about the
        // time constant, and a slope measured where the estimate was long ago never
        // drives it, which would make it overshoot).
        let [s0, a_minus, a_plus, c_minus, c_plus] = scores;
        let slopes = [
            (a_plus - a_minus) / (2.0 * h),
            (c_plus - c_minus) / (2.0 * h),
        ];
        let curvatures = [
            (a_plus - 2.0 * s0 + a_minus) / (h * h),
            (c_plus - 2.0 * s0 + c_minus) / (h * h),
        ];
        for (avg, &v) in self.averages.iter_mut().zip(&curvatures) {
            *avg = if avg.is_nan() {
                v
            } else {
                *avg + self.weight * (v - *avg)
            };
        }
        let step = |slope: f64, curvature: f64| -> f64 {
            let newton = if curvature > 0.0 {
                -slope / curvature
            } else {
                // not convex here: toward the lower side, a spacing at most
                -slope.signum() * h
            };
            (self.weight * newton).clamp(-self.max_step, self.max_step)
        };
        let (da, dc) = (
            step(slopes[0], self.averages[0]),
            step(slopes[1], self.averages[1]),
        );
        let along = (self.along + da).clamp(-self.s.max_along, self.s.max_along);
        let around = (self.around + dc).clamp(-self.s.max_around, self.s.max_around);
        self.speed = (along - self.along).hypot(around - self.around) * self.s.rate_hz;
        self.along = along;
        self.around = around;
    }

    /// `x` mapped by the current estimate into `out`.
    pub(crate) fn apply(&mut self, x: &[f64], out: &mut [f64]) {
        let shift = (self.along, self.around);
        map_frame(
            x,
            self.s.rows,
            self.s.columns,
            shift,
            &mut self.columns_at,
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
        let mut at = vec![0; 8];
        map_frame(&x, rows, columns, (0.0, 1.0), &mut at, &mut out);
        assert_eq!(&out[..4], &[1.0, 2.0, 3.0, 0.0]);
        map_frame(&x, rows, columns, (1.0, 0.0), &mut at, &mut out);
        assert_eq!(
            &out[..],
            &[4., 5., 6., 7., 8., 9., 10., 11., 8., 9., 10., 11.]
        );
        map_frame(&x, rows, columns, (-0.5, -0.25), &mut at, &mut out);
        // row 0 held at the edge; column -0.25 mixes column 3 (wrapped) and 0
        assert!((out[0] - (0.25 * 3.0 + 0.75 * 0.0)).abs() < 1e-12);
        assert!((out[4] - (0.5 * out[0] + 0.5 * (0.25 * 7.0 + 0.75 * 4.0))).abs() < 1e-12);
    }
}
