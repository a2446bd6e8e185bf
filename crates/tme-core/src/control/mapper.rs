//! From predicted activations to robot commands: thresholds and gains per channel, an arm
//! velocity and a hand posture rate, their limits, and the holding-assistance state machine.

use std::fmt;

use crate::error::Error;

use super::all_finite;
use super::config::{ChannelConfig, ControlConfig};

/// The state of the holding assistance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum HoldState {
    /// No grasp is held: the hand opens and closes as commanded.
    #[default]
    Free,
    /// Contact was reported: opening is suppressed until the opening activation
    /// exceeds the release threshold. Closing still applies.
    Holding,
    /// The grasp is being released: the hand moves as commanded, and no new grasp is
    /// taken until contact has ended.
    Releasing,
}

impl HoldState {
    /// `"free"`, `"holding"` or `"releasing"`.
    pub fn as_str(self) -> &'static str {
        match self {
            HoldState::Free => "free",
            HoldState::Holding => "holding",
            HoldState::Releasing => "releasing",
        }
    }
}

impl fmt::Display for HoldState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// [`Command::flags`] bit: the step's input scored above the model's novelty
/// threshold (docs/control.md, "Input novelty"). With the novelty guard's fallback
/// on, the command is then the safe one.
pub const FLAG_NOVEL_INPUT: u32 = 1;

/// [`Command::flags`] bit: the online adaptation's shift estimate moved faster than
/// its `warn_rate` on this step (docs/control.md, "Online adaptation").
pub const FLAG_SHIFT_MOVING: u32 = 2;

/// One command for the robot, the result of one control step.
///
/// When `valid` is false (a bad frame, a failed prediction, a novel input with the
/// fallback on) the command is the safe one: zero arm velocity, zero hand rate, the
/// posture held, the hold state unchanged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Arm velocity, in [-max_velocity, max_velocity] (positive: forward).
    pub arm_velocity: f64,
    /// Hand posture rate per second, in [-max_rate, max_rate] (positive: closing),
    /// after the holding assistance (opening suppressed while holding).
    pub hand_rate: f64,
    /// Hand posture after this step, in [posture_min, posture_max].
    pub hand_posture: f64,
    /// Holding-assistance state after this step.
    pub hold: HoldState,
    /// Whether the command comes from a valid prediction.
    pub valid: bool,
    /// What the controller reports of the step, as bits ([`FLAG_NOVEL_INPUT`],
    /// [`FLAG_SHIFT_MOVING`]); 0
    /// from the mapper itself.
    pub flags: u32,
}

/// Maps activations to [`Command`]s: per-channel thresholds and gains, the arm
/// velocity and hand rate with their limits, the posture integrated at the loop rate,
/// and the holding assistance.
///
/// Per step, with dt = 1 / rate_hz and a the activations:
///
/// - drive of channel c: `u_c = gain_c * max(a[output_c] - threshold_c, 0)`;
/// - `arm_velocity = clamp(u_forward - u_backward, -max_velocity, max_velocity)`;
/// - `hand_rate = clamp(u_close - u_open, -max_rate, max_rate)`;
/// - holding assistance (when enabled): `Free` + contact -> `Holding`; in `Holding` a
///   negative hand_rate is set to 0 unless `a[open.output] > release_threshold`, which
///   moves to `Releasing` (the opening then applies in the same step); `Releasing` ->
///   `Free` once contact is false. These run in that order within one step, so the
///   step on which contact appears already holds;
/// - `hand_posture = clamp(hand_posture + hand_rate * dt, posture_min, posture_max)`.
///
/// Activations that are too few for the configured outputs, or not all finite, give
/// the safe command with `valid = false`; so do activations so large that a drive
/// overflows to a NaN command. `step` never allocates and never panics.
///
/// ```
/// use tme_core::control::{CommandMapper, ControlConfig, HoldState};
/// # fn main() -> Result<(), tme_core::Error> {
/// let config = ControlConfig::from_json(r#"{
///     "rate_hz": 100.0,
///     "arm": {"forward":  {"output": 0, "threshold": 0.2, "gain": 0.5},
///             "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
///             "max_velocity": 0.25},
///     "hand": {"close": {"output": 2, "threshold": 0.2, "gain": 1.5},
///              "open":  {"output": 3, "threshold": 0.2, "gain": 1.5},
///              "max_rate": 1.0},
///     "holding": {"enabled": true, "release_threshold": 0.3}
/// }"#)?;
/// let mut mapper = CommandMapper::new(&config)?;
/// let cmd = mapper.step(&[0.6, 0.0, 0.5, 0.0], false);
/// assert!((cmd.arm_velocity - 0.2).abs() < 1e-12); // 0.5 * (0.6 - 0.2)
/// assert!((cmd.hand_rate - 0.45).abs() < 1e-12); // 1.5 * (0.5 - 0.2)
/// assert!((cmd.hand_posture - 0.0045).abs() < 1e-12); // 0.45 / 100 Hz
/// // contact: holding; a weak opening command is suppressed
/// let cmd = mapper.step(&[0.0, 0.0, 0.0, 0.25], true);
/// assert_eq!((cmd.hold, cmd.hand_rate), (HoldState::Holding, 0.0));
/// // a clear opening command releases
/// let cmd = mapper.step(&[0.0, 0.0, 0.0, 0.5], true);
/// assert_eq!(cmd.hold, HoldState::Releasing);
/// assert!(cmd.hand_rate < 0.0);
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct CommandMapper {
    forward: ChannelConfig,
    backward: ChannelConfig,
    close: ChannelConfig,
    open: ChannelConfig,
    max_velocity: f64,
    max_rate: f64,
    posture_min: f64,
    posture_max: f64,
    initial_posture: f64,
    holding: bool,
    release_threshold: f64,
    dt: f64,
    /// Activations needed: the largest output index + 1.
    required: usize,
    posture: f64,
    hold: HoldState,
}

impl CommandMapper {
    /// A mapper for `config` (validated first: an [`Error::Config`] if it is not valid),
    /// at the initial posture and in [`HoldState::Free`].
    pub fn new(config: &ControlConfig) -> Result<CommandMapper, Error> {
        config.validate()?;
        let (arm, hand) = (&config.arm, &config.hand);
        Ok(CommandMapper {
            forward: arm.forward,
            backward: arm.backward,
            close: hand.close,
            open: hand.open,
            max_velocity: arm.max_velocity,
            max_rate: hand.max_rate,
            posture_min: hand.posture_min,
            posture_max: hand.posture_max,
            initial_posture: hand.initial_posture,
            holding: config.holding.enabled,
            release_threshold: config.holding.release_threshold,
            dt: 1.0 / config.rate_hz,
            required: config.required_outputs(),
            posture: hand.initial_posture,
            hold: HoldState::Free,
        })
    }

    /// One step: the command for `activations` (at least
    /// [`required_activations`](CommandMapper::required_activations) values; extra
    /// ones are ignored) and whether the hand reports contact.
    pub fn step(&mut self, activations: &[f64], contact: bool) -> Command {
        if activations.len() < self.required || !all_finite(activations) {
            return self.held();
        }
        // In range: `required` is the largest configured output + 1.
        let drive = |c: &ChannelConfig| c.gain * (activations[c.output] - c.threshold).max(0.0);
        let arm_velocity = (drive(&self.forward) - drive(&self.backward))
            .clamp(-self.max_velocity, self.max_velocity);
        let mut hand_rate =
            (drive(&self.close) - drive(&self.open)).clamp(-self.max_rate, self.max_rate);
        // Both drives of a pair infinite (huge activations times a gain): inf - inf.
        if arm_velocity.is_nan() || hand_rate.is_nan() {
            return self.held();
        }
        if self.holding {
            if self.hold == HoldState::Free && contact {
                self.hold = HoldState::Holding;
            }
            match self.hold {
                HoldState::Holding => {
                    if activations[self.open.output] > self.release_threshold {
                        self.hold = HoldState::Releasing;
                    } else if hand_rate < 0.0 {
                        hand_rate = 0.0;
                    }
                }
                HoldState::Releasing if !contact => self.hold = HoldState::Free,
                _ => {}
            }
        }
        self.posture =
            (self.posture + hand_rate * self.dt).clamp(self.posture_min, self.posture_max);
        Command {
            arm_velocity,
            hand_rate,
            hand_posture: self.posture,
            hold: self.hold,
            valid: true,
            flags: 0,
        }
    }

    /// The safe command: no motion, the posture and hold state kept, `valid = false`.
    pub fn held(&self) -> Command {
        Command {
            arm_velocity: 0.0,
            hand_rate: 0.0,
            hand_posture: self.posture,
            hold: self.hold,
            valid: false,
            flags: 0,
        }
    }

    /// Back to the initial posture and [`HoldState::Free`].
    pub fn reset(&mut self) {
        self.posture = self.initial_posture;
        self.hold = HoldState::Free;
    }

    /// The holding-assistance state.
    pub fn state(&self) -> HoldState {
        self.hold
    }

    /// The current hand posture.
    pub fn hand_posture(&self) -> f64 {
        self.posture
    }

    /// How many activations [`step`](CommandMapper::step) needs: the largest
    /// configured output index + 1.
    pub fn required_activations(&self) -> usize {
        self.required
    }
}
