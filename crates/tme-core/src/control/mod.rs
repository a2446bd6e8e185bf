//! Real-time control: the predictor inside a control loop. One
//! [`Controller::step`] filters a frame ([`LowPass`]), predicts the activations
//! ([`Predictor`](crate::Predictor)) and maps them to a robot [`Command`]
//! ([`CommandMapper`]: thresholds, gains, limits, holding assistance), without
//! allocating, and turns every bad frame or failed prediction into a safe, counted command.
//!
//! # Example
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let identity = [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.];
//! # let mut file = tme_testkit::FileSpec::new("trr", &[4], 1, 4);
//! # file.push_f64("expert.0.bias", &[4], &[0.0; 4])
//! #     .push_f64("expert.0.factor.0", &[4, 1, 4], &identity);
//! # let model_bytes = file.to_bytes();
//! use tme_core::control::{ControlConfig, Controller, HoldState};
//! use tme_core::Model;
//!
//! // A model whose 4 outputs are its 4 inputs, so that the commands are easy to follow.
//! let model = Model::from_bytes(&model_bytes)?;
//! let config = ControlConfig::from_json(r#"{
//!     "rate_hz": 100.0,
//!     "filter": {"cutoff_hz": 1.0},
//!     "arm": {
//!         "forward":  {"output": 0, "threshold": 0.2, "gain": 0.5},
//!         "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
//!         "max_velocity": 0.25
//!     },
//!     "hand": {
//!         "close": {"output": 2, "threshold": 0.2, "gain": 1.5},
//!         "open":  {"output": 3, "threshold": 0.2, "gain": 1.5},
//!         "max_rate": 1.0
//!     },
//!     "holding": {"enabled": true, "release_threshold": 0.3}
//! }"#)?;
//! let mut controller = Controller::new(model, config)?;
//! // Close the hand (output 2 at 1.0) until the fingers report contact.
//! let mut contact = false;
//! for _ in 0..200 {
//!     let cmd = controller.step(&[0.0, 0.0, 1.0, 0.0], contact);
//!     contact = cmd.hand_posture > 0.5;
//! }
//! assert_eq!(controller.mapper().state(), HoldState::Holding);
//! // Relaxing, or a weak opening command, keeps the grasp.
//! for _ in 0..200 {
//!     controller.step(&[0.0, 0.0, 0.0, 0.25], true);
//! }
//! assert!(controller.mapper().hand_posture() > 0.5);
//! assert_eq!(controller.stats().steps, 400);
//! # Ok(())
//! # }
//! ```
//!
//! # The configuration
//!
//! A JSON document ([`ControlConfig::from_json`], [`ControlConfig::load`]):
//!
//! | key | default | valid values |
//! | --- | --- | --- |
//! | `rate_hz` | required | in [0.001, 1e6] ([`MIN_RATE_HZ`], [`MAX_RATE_HZ`]) |
//! | `filter` | `null` (no filter) | `null` or `{"cutoff_hz": c}`, c in (0, rate_hz / 2) |
//! | `input_scale` | 1 | finite, > 0 |
//! | `arm.forward`, `arm.backward`, `hand.close`, `hand.open` | required | `{"output": i, "threshold": t, "gain": g}`: i a non-negative integer below the model's n_outputs, the four distinct; t in [-1e6, 1e6]; g in [0, 1e6] |
//! | `arm.max_velocity`, `hand.max_rate` | required | in (0, 1e6] |
//! | `hand.posture_min`, `hand.posture_max` | 0, 1 | in [-1e6, 1e6], min < max |
//! | `hand.initial_posture` | `hand.posture_min` | in [min, max] |
//! | `holding` | `null` (disabled) | `null` or `{"enabled": b, "release_threshold": r}` |
//! | `holding.enabled` | true | true or false |
//! | `holding.release_threshold` | `hand.open.threshold` | in [`hand.open.threshold`, 1e6] |
//! | `novelty` | `null` (disabled) | `null` or `{"enabled": b, "fallback": f, "threshold_scale": s}`; enabled needs a model file with a novelty score |
//! | `novelty.enabled` | true | true or false |
//! | `novelty.fallback` | false | true or false: the safe command while the input is novel |
//! | `novelty.threshold_scale` | 1 | in (0, 1e6]: multiplies the file's threshold |
//! | `adaptation` | `null` (disabled) | `null` or an object (docs/control.md, "Online adaptation"); enabled needs a model file with a novelty score |
//! | `adaptation.enabled` | true | true or false |
//! | `adaptation.rows` | 0 | 0 (the model's first mode) or, for a model of flattened frames, the rows of a frame |
//! | `adaptation.time_constant_s`, `max_rate`, `warn_rate`, `spacing` | 10, 0.2, 0.1, 0.25 | in (0, 1e6] |
//! | `adaptation.max_along`, `max_around` | 2, 4 | in [0, 1e6] |
//! | `adaptation.fallback` | false | true or false: the safe command while the estimate moves faster than `warn_rate` |
//!
//! The bound 1e6 is [`MAX_MAGNITUDE`]: far above any real setting, it keeps the
//! mapping's arithmetic finite.
//!
//! Unknown keys are errors. Every error is an [`Error::Config`](crate::Error::Config)
//! whose message names the key path, the expected and the found value.

mod adapt;
mod config;
mod controller;
mod document;
mod filter;
mod guard;
mod mapper;

use crate::finite::{all_finite, first_non_finite};

pub use adapt::AdaptationConfig;
pub use config::{
    ArmConfig, ChannelConfig, ControlConfig, FilterConfig, HandConfig, HoldingConfig,
    MAX_CONFIG_BYTES, MAX_MAGNITUDE, MAX_RATE_HZ, MIN_RATE_HZ,
};
pub use controller::{ControlStats, Controller};
pub use filter::LowPass;
pub use guard::NoveltyConfig;
pub use mapper::{Command, CommandMapper, HoldState, FLAG_NOVEL_INPUT, FLAG_SHIFT_MOVING};

/// out = scale * x in one pass with the finiteness check of x; false if x is not all
/// finite (out then holds garbage). The lengths are equal (checked by the caller).
#[allow(clippy::eq_op)]
pub(crate) fn scale_into(x: &[f64], out: &mut [f64], scale: f64) -> bool {
    let mut acc = [0.0f64; 4];
    let mut xc = x.chunks_exact(4);
    let mut oc = out.chunks_exact_mut(4);
    for (xs, os) in (&mut xc).zip(&mut oc) {
        for j in 0..4 {
            acc[j] += xs[j] - xs[j];
            os[j] = scale * xs[j];
        }
    }
    for (&xi, o) in xc.remainder().iter().zip(oc.into_remainder()) {
        acc[0] += xi - xi;
        *o = scale * xi;
    }
    acc.iter().sum::<f64>() == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finiteness_checks() {
        for n in [0usize, 1, 3, 4, 7, 8, 9, 17, 320] {
            let mut v: Vec<f64> = (0..n).map(|i| i as f64 - 3.5).collect();
            assert!(all_finite(&v));
            assert_eq!(first_non_finite(&v), None);
            let mut out = vec![0.0; n];
            assert!(scale_into(&v, &mut out, 2.0));
            assert!(out.iter().zip(&v).all(|(o, x)| *o == 2.0 * x));
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for at in [0, n / 2, n.saturating_sub(1)] {
                    if n == 0 {
                        continue;
                    }
                    let keep = v[at];
                    v[at] = bad;
                    assert!(!all_finite(&v), "{n} {at} {bad}");
                    assert!(!scale_into(&v, &mut out, 2.0), "{n} {at} {bad}");
                    let (i, x) = first_non_finite(&v).unwrap();
                    assert!(i <= at && !x.is_finite());
                    v[at] = keep;
                }
            }
        }
        assert!(all_finite(&[f64::MAX, -f64::MAX]));
    }
}
