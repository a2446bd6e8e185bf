//! One control step, filter -> predictor -> mapper, on buffers allocated at construction,
//! with bad frames and failed predictions turned into safe commands and counted.

use std::sync::Arc;

use crate::error::Error;
use crate::model::Model;
use crate::predict::Predictor;

use super::adapt::{ShiftTracker, TrackerSettings};
use super::config::ControlConfig;
use super::filter::LowPass;
use super::mapper::{Command, CommandMapper, FLAG_NOVEL_INPUT, FLAG_SHIFT_MOVING};
use super::scale_into;

/// What a [`Controller`] has seen since it was built or reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControlStats {
    /// Calls of [`Controller::step`].
    pub steps: u64,
    /// Frames refused: wrong length, or a NaN or infinite value.
    pub invalid_inputs: u64,
    /// Valid frames whose filtering or prediction failed (a result out of the
    /// floating-point range) or whose activations could not be mapped.
    pub failed_predictions: u64,
    /// Valid frames whose input scored above the novelty threshold (flagged
    /// [`FLAG_NOVEL_INPUT`]; the safe command with the guard's fallback on).
    pub novel_inputs: u64,
    /// Valid frames on which the adaptation's shift estimate moved faster than its
    /// `warn_rate` (flagged [`FLAG_SHIFT_MOVING`]).
    pub shift_warnings: u64,
}

/// The whole control loop body: [`LowPass`] filter (optional), input scale,
/// [`Predictor`], [`CommandMapper`], in one allocation-free
/// [`step`](Controller::step).
///
/// ```
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// # // trr, 4 inputs, 4 outputs: y_j = x_j (identity weights)
/// # let identity = [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.];
/// # let mut file = tme_testkit::FileSpec::new("trr", &[4], 1, 4);
/// # file.push_f64("expert.0.bias", &[4], &[0.0; 4])
/// #     .push_f64("expert.0.factor.0", &[4, 1, 4], &identity);
/// # let model = tme_core::Model::from_bytes(&file.to_bytes())?;
/// use tme_core::control::{ControlConfig, Controller};
/// let config = ControlConfig::from_json(r#"{
///     "rate_hz": 1000.0,
///     "filter": {"cutoff_hz": 5.0},
///     "arm": {"forward":  {"output": 0, "threshold": 0.2, "gain": 0.5},
///             "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
///             "max_velocity": 0.25},
///     "hand": {"close": {"output": 2, "threshold": 0.2, "gain": 1.5},
///              "open":  {"output": 3, "threshold": 0.2, "gain": 1.5},
///              "max_rate": 1.0}
/// }"#)?;
/// let mut controller = Controller::new(model, config)?;
/// let cmd = controller.step(&[0.6, 0.0, 0.0, 0.0], false);
/// assert!(cmd.valid && (cmd.arm_velocity - 0.2).abs() < 1e-12);
/// // A bad frame: the safe command, counted; the loop goes on.
/// let cmd = controller.step(&[f64::NAN, 0.0, 0.0, 0.0], false);
/// assert!(!cmd.valid && cmd.arm_velocity == 0.0);
/// assert_eq!(controller.stats().invalid_inputs, 1);
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControlConfig,
    predictor: Predictor,
    filter: Option<LowPass>,
    mapper: CommandMapper,
    /// The model's input: the filtered, scaled frame (mapped by the shift estimate
    /// when the adaptation is on).
    input: Vec<f64>,
    /// The online adaptation's estimate, and the frame before its map.
    tracker: Option<ShiftTracker>,
    unmapped: Vec<f64>,
    /// The activations of the last step whose prediction and mapping succeeded.
    activations: Vec<f64>,
    /// The prediction of the current step, swapped with `activations` once the
    /// mapper has accepted it.
    predicted: Vec<f64>,
    /// The novelty score of the last valid frame (NaN before one, or when the
    /// guard is off).
    novelty_score: f64,
    stats: ControlStats,
}

impl Controller {
    /// A controller for `model` (a [`Model`] or an `Arc<Model>`) and `config`.
    ///
    /// An [`Error::Config`] if the configuration is not valid or does not fit the model
    /// (an output index at or above its n_outputs; a tlr classifier has none).
    pub fn new(model: impl Into<Arc<Model>>, config: ControlConfig) -> Result<Controller, Error> {
        Controller::with_predictor(Predictor::new(model), config)
    }

    /// As [`new`](Controller::new), around an existing predictor (e.g. one running a
    /// chosen [`Kernel`](crate::Kernel)).
    pub fn with_predictor(
        predictor: Predictor,
        config: ControlConfig,
    ) -> Result<Controller, Error> {
        config.validate()?;
        let model = Arc::clone(predictor.model());
        config.check_model(&model)?;
        let mapper = CommandMapper::new(&config)?;
        let p = model.n_inputs();
        let filter = match &config.filter {
            Some(f) => Some(
                LowPass::new(p, f.cutoff_hz, config.rate_hz).map_err(|e| match e {
                    Error::Config {
                        key,
                        expected,
                        found,
                    } if key == "cutoff_hz" => Error::Config {
                        key: "filter.cutoff_hz".to_string(),
                        expected,
                        found,
                    },
                    other => other,
                })?,
            ),
            None => None,
        };
        let tracker = if config.adaptation.enabled {
            let (rows, columns) = config.adaptation.frame(&model)?;
            let a = &config.adaptation;
            Some(ShiftTracker::new(TrackerSettings {
                rows,
                columns,
                time_constant_s: a.time_constant_s,
                max_rate: a.max_rate,
                max_along: a.max_along,
                max_around: a.max_around,
                spacing: a.spacing,
                rate_hz: config.rate_hz,
            }))
        } else {
            None
        };
        Ok(Controller {
            config,
            filter,
            mapper,
            unmapped: vec![0.0; if tracker.is_some() { p } else { 0 }],
            tracker,
            input: vec![0.0; p],
            activations: vec![0.0; model.prediction_len()],
            predicted: vec![0.0; model.prediction_len()],
            novelty_score: f64::NAN,
            stats: ControlStats::default(),
            predictor,
        })
    }

    /// One control step: filters `frame` (the sample flattened in C order, length
    /// n_inputs), scales it, predicts the activations and maps them to a command, given
    /// whether the hand reports `contact`.
    ///
    /// Never allocates, never panics, never fails: a frame of the wrong length or with
    /// a NaN or infinite value gives the safe command ([`CommandMapper::held`]: zero
    /// velocity and rate, posture and hold state kept, `valid = false`), counted in
    /// [`ControlStats::invalid_inputs`], and leaves the filter state untouched; a
    /// valid frame whose filtering, prediction or mapping fails gives the same command,
    /// counted in [`ControlStats::failed_predictions`].
    pub fn step(&mut self, frame: &[f64], contact: bool) -> Command {
        self.stats.steps += 1;
        if frame.len() != self.input.len() {
            self.stats.invalid_inputs += 1;
            return self.mapper.held();
        }
        let scale = self.config.input_scale;
        let filtered = match &mut self.filter {
            Some(f) => match f.step_scaled(frame, &mut self.input, scale) {
                Ok(()) => Ok(()),
                Err(Error::NonFinite { .. }) => Err(true),
                Err(_) => Err(false),
            },
            None => {
                if scale_into(frame, &mut self.input, scale) {
                    Ok(())
                } else {
                    Err(true)
                }
            }
        };
        match filtered {
            Ok(()) => {}
            Err(invalid) => {
                if invalid {
                    self.stats.invalid_inputs += 1;
                } else {
                    self.stats.failed_predictions += 1;
                }
                return self.mapper.held();
            }
        }
        let mut flags = 0;
        if let Some(tracker) = &mut self.tracker {
            // check_model made sure the model has a novelty score
            if let Some(novelty) = self.predictor.model().novelty() {
                let mean = self.predictor.model().input_mean();
                tracker.update(&self.input, novelty, mean);
                std::mem::swap(&mut self.input, &mut self.unmapped);
                tracker.apply(&self.unmapped, &mut self.input);
                if tracker.speed() > self.config.adaptation.warn_rate {
                    flags |= FLAG_SHIFT_MOVING;
                    self.stats.shift_warnings += 1;
                    if self.config.adaptation.fallback {
                        return Command {
                            flags,
                            ..self.mapper.held()
                        };
                    }
                }
            }
        }
        if self.config.novelty.enabled {
            // check_model made sure the model has a score
            if let Some(novelty) = self.predictor.model().novelty() {
                let mean = self.predictor.model().input_mean();
                self.novelty_score = novelty.score(&self.input, mean);
                // NaN (an overflow) is novel too
                let limit = novelty.threshold() * self.config.novelty.threshold_scale;
                if self.novelty_score.is_nan() || self.novelty_score > limit {
                    flags |= FLAG_NOVEL_INPUT;
                    self.stats.novel_inputs += 1;
                    if self.config.novelty.fallback {
                        return Command {
                            flags,
                            ..self.mapper.held()
                        };
                    }
                }
            }
        }
        if self
            .predictor
            .predict(&self.input, &mut self.predicted)
            .is_err()
        {
            self.stats.failed_predictions += 1;
            return Command {
                flags,
                ..self.mapper.held()
            };
        }
        let mut command = self.mapper.step(&self.predicted, contact);
        command.flags = flags;
        if command.valid {
            // Keep this prediction (a swap of the two buffers: no copy, no allocation).
            std::mem::swap(&mut self.activations, &mut self.predicted);
        } else {
            self.stats.failed_predictions += 1;
        }
        command
    }

    /// The online adaptation's shift estimate (along, around), taxels; `None` when
    /// the adaptation is off.
    pub fn shift(&self) -> Option<(f64, f64)> {
        self.tracker.as_ref().map(ShiftTracker::shift)
    }

    /// Sets the online adaptation's shift estimate (along, around), clamped to
    /// `adaptation.max_along` and `max_around`: to start from where an earlier
    /// session ended, or from a recalibration. An [`Error::Config`] when the
    /// adaptation is off, or a value is not finite.
    pub fn set_shift(&mut self, along: f64, around: f64) -> Result<(), Error> {
        if !(along.is_finite() && around.is_finite()) {
            return Err(Error::config(
                "adaptation shift",
                "finite numbers (along, around)",
                format!("({along}, {around})"),
            ));
        }
        match &mut self.tracker {
            Some(t) => {
                t.set_shift(along, around);
                Ok(())
            }
            None => Err(Error::config(
                "adaptation.enabled",
                "true, to set the adaptation's shift",
                "an adaptation that is off",
            )),
        }
    }

    /// The novelty score of the last valid frame's input (docs/control.md, "Input
    /// novelty"); NaN before the first one, or when the guard is off.
    pub fn novelty_score(&self) -> f64 {
        self.novelty_score
    }

    /// The activations of the last successful step (length
    /// [`Model::prediction_len`]; zeros before the first one). A step that fails
    /// (a bad frame, a failed filtering or prediction, or activations the mapper
    /// refuses) leaves them as they were.
    pub fn activations(&self) -> &[f64] {
        &self.activations
    }

    /// Steps, invalid inputs, failed predictions and novel inputs since construction
    /// or the last
    /// [`reset`](Controller::reset).
    pub fn stats(&self) -> ControlStats {
        self.stats
    }

    /// Back to the state after construction: filter state forgotten, mapper at its
    /// initial posture and [`HoldState::Free`](super::HoldState::Free), activations
    /// zero, statistics zero.
    pub fn reset(&mut self) {
        if let Some(f) = &mut self.filter {
            f.reset();
        }
        self.mapper.reset();
        self.input.fill(0.0);
        self.activations.fill(0.0);
        self.novelty_score = f64::NAN;
        if let Some(t) = &mut self.tracker {
            t.reset();
        }
        self.stats = ControlStats::default();
    }

    /// The configuration.
    pub fn config(&self) -> &ControlConfig {
        &self.config
    }

    /// The model behind the predictor.
    pub fn model(&self) -> &Arc<Model> {
        self.predictor.model()
    }

    /// The command mapper (its hold state and posture).
    pub fn mapper(&self) -> &CommandMapper {
        &self.mapper
    }

    /// The input filter, if the configuration has one.
    pub fn filter(&self) -> Option<&LowPass> {
        self.filter.as_ref()
    }
}
