//! The control configuration: a small JSON document, read key by key from serde_json's
//! `Value` (not derived) so that every error names the key path, the expected and the found value.

use std::path::Path;

use serde_json::Value;

use super::adapt::{AdaptationConfig, ADAPTATION_KEYS};
use super::document::{join, num, Object};
use super::guard::{NoveltyConfig, NOVELTY_KEYS};
use crate::error::Error;
use crate::model::Model;
use crate::parts::ModelKind;

/// Largest configuration file [`ControlConfig::load`] reads (1 MiB); a real one is
/// well under 1 KiB.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Lowest loop rate accepted (1 mHz: a step every 1000 s).
pub const MIN_RATE_HZ: f64 = 1e-3;

/// Highest loop rate accepted (1 MHz). Together with [`MIN_RATE_HZ`] it keeps
/// dt = 1 / rate_hz and the filter coefficients finite and normal.
pub const MAX_RATE_HZ: f64 = 1e6;

pub use super::document::MAX_MAGNITUDE;

/// One command channel: which model output drives it, above which activation, how strongly.
///
/// Its drive is `gain * max(a[output] - threshold, 0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelConfig {
    /// Index of the model output (the activation) that drives the channel.
    pub output: usize,
    /// Activation below which the channel is silent (in [-1e6, 1e6]).
    pub threshold: f64,
    /// Command per unit of activation above the threshold (in [0, 1e6]).
    pub gain: f64,
}

/// The online low-pass filter applied to each input channel before prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterConfig {
    /// Cut-off frequency in Hz, in (0, rate_hz / 2).
    pub cutoff_hz: f64,
}

/// The arm: a velocity command, forward minus backward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmConfig {
    /// Drives a positive velocity (wrist flexion in the paper's teleoperation).
    pub forward: ChannelConfig,
    /// Drives a negative velocity (wrist extension).
    pub backward: ChannelConfig,
    /// Limit of |arm_velocity| (in (0, 1e6]).
    pub max_velocity: f64,
}

/// The hand: a posture (0 open, 1 closed by default) moved by a rate, close minus open.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandConfig {
    /// Drives closing (power grasp).
    pub close: ChannelConfig,
    /// Drives opening (fingers extension).
    pub open: ChannelConfig,
    /// Limit of |hand_rate|, posture units per second (in (0, 1e6]).
    pub max_rate: f64,
    /// Lowest posture (in [-1e6, 1e6]; default 0).
    pub posture_min: f64,
    /// Highest posture (in [-1e6, 1e6], > posture_min; default 1).
    pub posture_max: f64,
    /// Posture at construction and after a reset, in [posture_min, posture_max]
    /// (default posture_min).
    pub initial_posture: f64,
}

/// Holding assistance: keep the grasp once contact is reported until a clear opening command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldingConfig {
    /// Whether the assistance is on (when off, contact is ignored).
    pub enabled: bool,
    /// While holding, opening is suppressed unless `a[hand.open.output]` exceeds this
    /// (in [`hand.open.threshold`, 1e6]: a lower one would let an activation that
    /// does not even drive the opening release the grasp; default
    /// `hand.open.threshold`).
    pub release_threshold: f64,
}

/// A validated control configuration: loop rate, filter, input scale, arm and hand
/// channels, holding assistance, input-novelty guard.
///
/// Read it with [`from_json`](ControlConfig::from_json) or [`load`](ControlConfig::load);
/// the fields are public, and a configuration changed in code is checked again
/// ([`validate`](ControlConfig::validate)) by every constructor that takes one.
///
/// ```
/// use tme_core::control::ControlConfig;
/// # fn main() -> Result<(), tme_core::Error> {
/// let config = ControlConfig::from_json(r#"{
///     "rate_hz": 100.0,
///     "filter": {"cutoff_hz": 1.0},
///     "arm": {
///         "forward":  {"output": 0, "threshold": 0.2, "gain": 0.5},
///         "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
///         "max_velocity": 0.25
///     },
///     "hand": {
///         "close": {"output": 2, "threshold": 0.2, "gain": 1.5},
///         "open":  {"output": 3, "threshold": 0.2, "gain": 1.5},
///         "max_rate": 1.0
///     },
///     "holding": {"enabled": true, "release_threshold": 0.3}
/// }"#)?;
/// assert_eq!(config.input_scale, 1.0); // the default
/// assert_eq!(ControlConfig::from_json(&config.to_json())?, config);
///
/// let text = config.to_json().replace(r#""rate_hz": 100.0"#, r#""rate_hz": -5"#);
/// let err = ControlConfig::from_json(&text).unwrap_err();
/// assert_eq!(
///     err.to_string(),
///     "control configuration `rate_hz`: expected a number in [0.001, 1000000] (Hz), found -5"
/// );
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlConfig {
    /// Loop rate in Hz, in [[`MIN_RATE_HZ`], [`MAX_RATE_HZ`]] = [0.001, 1e6]: one
    /// [`Controller::step`](super::Controller::step) per 1 / rate_hz seconds.
    pub rate_hz: f64,
    /// The input filter; `None` (key omitted or `null`): no filtering.
    pub filter: Option<FilterConfig>,
    /// Factor applied to the filtered input before prediction (finite, > 0; default 1).
    pub input_scale: f64,
    /// The arm channels.
    pub arm: ArmConfig,
    /// The hand channels and posture range.
    pub hand: HandConfig,
    /// Holding assistance (key omitted or `null`: disabled).
    pub holding: HoldingConfig,
    /// The input-novelty guard (key omitted or `null`: disabled).
    pub novelty: NoveltyConfig,
    /// Online adaptation to a moved sensor (key omitted or `null`: disabled).
    pub adaptation: AdaptationConfig,
}

const TOP_KEYS: [&str; 8] = [
    "rate_hz",
    "filter",
    "input_scale",
    "arm",
    "hand",
    "holding",
    "novelty",
    "adaptation",
];
const CHANNEL_KEYS: [&str; 3] = ["output", "threshold", "gain"];

fn channel(parent: &Object<'_>, key: &str) -> Result<ChannelConfig, Error> {
    let o = parent.object(key, &CHANNEL_KEYS)?;
    Ok(ChannelConfig {
        output: o.index("output")?,
        threshold: o.number("threshold")?,
        gain: o.number("gain")?,
    })
}

/// `Ok` when `ok`, else the error naming `key`, the `expected` range and `x`.
fn require(ok: bool, key: &str, expected: impl FnOnce() -> String, x: f64) -> Result<(), Error> {
    if ok {
        Ok(())
    } else {
        Err(Error::config(key, expected(), num(x)))
    }
}

fn positive(key: &str, x: f64) -> Result<(), Error> {
    require(
        x.is_finite() && x > 0.0,
        key,
        || "a finite number > 0".to_string(),
        x,
    )
}

/// `x` in [-MAX_MAGNITUDE, MAX_MAGNITUDE] (NaN is not).
fn bounded(key: &str, x: f64) -> Result<(), Error> {
    require(
        (-MAX_MAGNITUDE..=MAX_MAGNITUDE).contains(&x),
        key,
        || format!("a number in [-{0}, {0}]", num(MAX_MAGNITUDE)),
        x,
    )
}

/// `x` in (0, MAX_MAGNITUDE].
fn positive_bounded(key: &str, x: f64) -> Result<(), Error> {
    require(
        x > 0.0 && x <= MAX_MAGNITUDE,
        key,
        || format!("a number in (0, {}]", num(MAX_MAGNITUDE)),
        x,
    )
}

/// `cutoff_hz` in (0, rate_hz / 2), for a `rate_hz` already known to be positive.
pub(crate) fn check_cutoff(key: &str, cutoff_hz: f64, rate_hz: f64) -> Result<(), Error> {
    let nyquist = rate_hz / 2.0;
    require(
        cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < nyquist,
        key,
        || {
            format!(
                "a number in (0, rate_hz / 2) = (0, {}) (below the Nyquist frequency)",
                num(nyquist)
            )
        },
        cutoff_hz,
    )
}

/// `rate_hz` in [MIN_RATE_HZ, MAX_RATE_HZ]: a subnormal rate would make dt = 1 /
/// rate_hz infinite and every posture NaN.
pub(crate) fn check_rate(key: &str, rate_hz: f64) -> Result<(), Error> {
    require(
        (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz),
        key,
        || {
            format!(
                "a number in [{}, {}] (Hz)",
                num(MIN_RATE_HZ),
                num(MAX_RATE_HZ)
            )
        },
        rate_hz,
    )
}

fn check_channel(path: &str, c: &ChannelConfig) -> Result<(), Error> {
    bounded(&join(path, "threshold"), c.threshold)?;
    if !(c.gain >= 0.0 && c.gain <= MAX_MAGNITUDE) {
        return Err(Error::config(
            join(path, "gain"),
            format!("a number in [0, {}]", num(MAX_MAGNITUDE)),
            num(c.gain),
        ));
    }
    Ok(())
}

impl ControlConfig {
    /// Parses and validates a configuration document (JSON, keys as in the
    /// [module documentation](super)).
    ///
    /// Errors ([`Error::Config`]) name the key path, the expected and the found value:
    /// a JSON syntax error (with line and column), an unknown or missing key, a value
    /// of the wrong type, a value out of its range, two channels on the same output.
    pub fn from_json(text: &str) -> Result<ControlConfig, Error> {
        let value: Value = serde_json::from_str(text)
            .map_err(|e| Error::config("", "a JSON document", format!("invalid JSON ({e})")))?;
        let config = Self::from_value(&value)?;
        config.validate()?;
        Ok(config)
    }

    /// Reads a configuration file and parses it as [`from_json`](ControlConfig::from_json)
    /// does. A file that cannot be read is an [`Error::Io`] (keeping the
    /// [`std::io::ErrorKind`]); a path that is not a regular file is an
    /// [`Error::NotAFile`], refused before reading; one over [`MAX_CONFIG_BYTES`] or not
    /// UTF-8 is an [`Error::Config`].
    pub fn load(path: impl AsRef<Path>) -> Result<ControlConfig, Error> {
        let path = path.as_ref();
        let bytes = crate::files::read_regular(path, MAX_CONFIG_BYTES, |found| {
            Error::config(
                "",
                format!("a file of at most {MAX_CONFIG_BYTES} bytes"),
                format!("a file of {found} bytes, `{}`", path.display()),
            )
        })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            Error::config(
                "",
                "a UTF-8 text file",
                format!("invalid UTF-8 at byte {}", e.utf8_error().valid_up_to()),
            )
        })?;
        Self::from_json(&text)
    }

    /// The configuration as a JSON document with every key written (defaults
    /// included, `"filter": null` when there is no filter); reading it back with
    /// [`from_json`](ControlConfig::from_json) gives the same configuration.
    pub fn to_json(&self) -> String {
        // Written by hand to keep the keys in document order (serde_json's map sorts
        // them); the numbers go through serde_json, which writes the shortest text
        // that reads back to the same f64.
        let n = |x: f64| serde_json::to_string(&x).unwrap_or_else(|_| "null".to_string());
        let channel = |c: &ChannelConfig| {
            format!(
                "{{\"output\": {}, \"threshold\": {}, \"gain\": {}}}",
                c.output,
                n(c.threshold),
                n(c.gain)
            )
        };
        let filter = match &self.filter {
            Some(f) => format!("{{\"cutoff_hz\": {}}}", n(f.cutoff_hz)),
            None => "null".to_string(),
        };
        let (arm, hand, holding) = (&self.arm, &self.hand, &self.holding);
        [
            "{".to_string(),
            format!("  \"rate_hz\": {},", n(self.rate_hz)),
            format!("  \"filter\": {filter},"),
            format!("  \"input_scale\": {},", n(self.input_scale)),
            "  \"arm\": {".to_string(),
            format!("    \"forward\": {},", channel(&arm.forward)),
            format!("    \"backward\": {},", channel(&arm.backward)),
            format!("    \"max_velocity\": {}", n(arm.max_velocity)),
            "  },".to_string(),
            "  \"hand\": {".to_string(),
            format!("    \"close\": {},", channel(&hand.close)),
            format!("    \"open\": {},", channel(&hand.open)),
            format!("    \"max_rate\": {},", n(hand.max_rate)),
            format!("    \"posture_min\": {},", n(hand.posture_min)),
            format!("    \"posture_max\": {},", n(hand.posture_max)),
            format!("    \"initial_posture\": {}", n(hand.initial_posture)),
            "  },".to_string(),
            format!(
                "  \"holding\": {{\"enabled\": {}, \"release_threshold\": {}}},",
                holding.enabled,
                n(holding.release_threshold)
            ),
            format!(
                "  \"novelty\": {{\"enabled\": {}, \"fallback\": {}, \"threshold_scale\": {}}},",
                self.novelty.enabled,
                self.novelty.fallback,
                n(self.novelty.threshold_scale)
            ),
            {
                let a = &self.adaptation;
                format!(
                    "  \"adaptation\": {{\"enabled\": {}, \"rows\": {}, \"time_constant_s\": {}, \
                     \"max_rate\": {}, \"warn_rate\": {}, \"max_along\": {}, \"max_around\": {}, \
                     \"spacing\": {}, \"fallback\": {}}}",
                    a.enabled,
                    a.rows,
                    n(a.time_constant_s),
                    n(a.max_rate),
                    n(a.warn_rate),
                    n(a.max_along),
                    n(a.max_around),
                    n(a.spacing),
                    a.fallback
                )
            },
            "}".to_string(),
        ]
        .join("\n")
    }

    /// Types and keys only; the ranges are [`validate`](ControlConfig::validate)'s.
    fn from_value(value: &Value) -> Result<ControlConfig, Error> {
        let top = Object::new(value, String::new(), &TOP_KEYS)?;
        let rate_hz = top.number("rate_hz")?;
        let filter = match top.get("filter") {
            None => None,
            Some(v) => {
                let f = Object::new(v, top.key("filter"), &["cutoff_hz"])?;
                Some(FilterConfig {
                    cutoff_hz: f.number("cutoff_hz")?,
                })
            }
        };
        let input_scale = top.number_or("input_scale", 1.0)?;

        let arm = top.object("arm", &["forward", "backward", "max_velocity"])?;
        let arm = ArmConfig {
            forward: channel(&arm, "forward")?,
            backward: channel(&arm, "backward")?,
            max_velocity: arm.number("max_velocity")?,
        };

        let hand = top.object(
            "hand",
            &[
                "close",
                "open",
                "max_rate",
                "posture_min",
                "posture_max",
                "initial_posture",
            ],
        )?;
        let posture_min = hand.number_or("posture_min", 0.0)?;
        let hand = HandConfig {
            close: channel(&hand, "close")?,
            open: channel(&hand, "open")?,
            max_rate: hand.number("max_rate")?,
            posture_min,
            posture_max: hand.number_or("posture_max", 1.0)?,
            initial_posture: hand.number_or("initial_posture", posture_min)?,
        };

        let holding = match top.get("holding") {
            None => HoldingConfig {
                enabled: false,
                release_threshold: hand.open.threshold,
            },
            Some(v) => {
                let o = Object::new(v, top.key("holding"), &["enabled", "release_threshold"])?;
                HoldingConfig {
                    enabled: o.boolean_or("enabled", true)?,
                    release_threshold: o.number_or("release_threshold", hand.open.threshold)?,
                }
            }
        };
        let novelty = match top.get("novelty") {
            None => NoveltyConfig::OFF,
            Some(v) => {
                NoveltyConfig::from_object(&Object::new(v, top.key("novelty"), &NOVELTY_KEYS)?)?
            }
        };
        let adaptation = match top.get("adaptation") {
            None => AdaptationConfig::OFF,
            Some(v) => AdaptationConfig::from_object(&Object::new(
                v,
                top.key("adaptation"),
                &ADAPTATION_KEYS,
            )?)?,
        };
        Ok(ControlConfig {
            rate_hz,
            filter,
            input_scale,
            arm,
            hand,
            holding,
            novelty,
            adaptation,
        })
    }

    /// Checks every range: rate_hz in [[`MIN_RATE_HZ`], [`MAX_RATE_HZ`]],
    /// input_scale finite and > 0, cutoff_hz in (0, rate_hz / 2), thresholds in
    /// [-1e6, 1e6], gains in [0, 1e6], max_velocity and max_rate in (0, 1e6],
    /// posture_min < posture_max (both in [-1e6, 1e6]), initial_posture within them,
    /// release_threshold in [hand.open.threshold, 1e6], novelty.threshold_scale in
    /// (0, 1e6], and the four channels on four distinct outputs (1e6 is [`MAX_MAGNITUDE`]). [`from_json`](ControlConfig::from_json) and every
    /// constructor taking a configuration call it.
    pub fn validate(&self) -> Result<(), Error> {
        check_rate("rate_hz", self.rate_hz)?;
        if let Some(f) = &self.filter {
            check_cutoff("filter.cutoff_hz", f.cutoff_hz, self.rate_hz)?;
        }
        positive("input_scale", self.input_scale)?;
        let channels = self.channels();
        for (path, c) in &channels {
            check_channel(path, c)?;
        }
        positive_bounded("arm.max_velocity", self.arm.max_velocity)?;
        let h = &self.hand;
        positive_bounded("hand.max_rate", h.max_rate)?;
        bounded("hand.posture_min", h.posture_min)?;
        if !(h.posture_max > h.posture_min && h.posture_max <= MAX_MAGNITUDE) {
            return Err(Error::config(
                "hand.posture_max",
                format!(
                    "a number > hand.posture_min ({}) and <= {}",
                    num(h.posture_min),
                    num(MAX_MAGNITUDE)
                ),
                num(h.posture_max),
            ));
        }
        if !(h.initial_posture >= h.posture_min && h.initial_posture <= h.posture_max) {
            return Err(Error::config(
                "hand.initial_posture",
                format!(
                    "a number in [hand.posture_min, hand.posture_max] = [{}, {}]",
                    num(h.posture_min),
                    num(h.posture_max)
                ),
                num(h.initial_posture),
            ));
        }
        let release = self.holding.release_threshold;
        let open = h.open.threshold;
        if !(release >= open && release <= MAX_MAGNITUDE) {
            return Err(Error::config(
                "holding.release_threshold",
                format!(
                    "a number in [hand.open.threshold, {}] = [{}, {}] (below the open \
                     threshold, an activation that does not drive the opening would \
                     release a held grasp)",
                    num(MAX_MAGNITUDE),
                    num(open),
                    num(MAX_MAGNITUDE)
                ),
                num(release),
            ));
        }
        positive_bounded("novelty.threshold_scale", self.novelty.threshold_scale)?;
        self.adaptation.validate()?;
        for (i, (path, c)) in channels.iter().enumerate() {
            if let Some((other, _)) = channels[..i].iter().find(|(_, o)| o.output == c.output) {
                return Err(Error::config(
                    format!("{path}.output"),
                    format!("an output not already driving `{other}` (each channel needs its own output)"),
                    c.output.to_string(),
                ));
            }
        }
        Ok(())
    }

    /// Checks the configuration against a model: every channel's output must be below
    /// the model's n_outputs (a tlr classifier has none), and the novelty guard needs
    /// a model file with a novelty score.
    pub fn check_model(&self, model: &Model) -> Result<(), Error> {
        if self.adaptation.enabled {
            self.adaptation.frame(model)?;
        }
        if self.novelty.enabled && model.novelty().is_none() {
            return Err(Error::config(
                "novelty.enabled",
                "a model file with a novelty score (tme.novelty.with_novelty) or \
                 `\"novelty\": null`",
                "true, for a model file without one",
            ));
        }
        let n = model.n_outputs();
        for (path, c) in self.channels() {
            if c.output >= n {
                let expected = match model.kind() {
                    ModelKind::Tlr => "an output of a regression model (a tlr classifier \
                                       predicts class probabilities and has no outputs)"
                        .to_string(),
                    kind => format!("an output index below the {kind} model's n_outputs = {n}"),
                };
                return Err(Error::config(
                    format!("{path}.output"),
                    expected,
                    c.output.to_string(),
                ));
            }
        }
        Ok(())
    }

    /// The four channels with their key paths, in document order.
    fn channels(&self) -> [(&'static str, ChannelConfig); 4] {
        [
            ("arm.forward", self.arm.forward),
            ("arm.backward", self.arm.backward),
            ("hand.close", self.hand.close),
            ("hand.open", self.hand.open),
        ]
    }

    /// How many activations the channels need: the largest output index + 1.
    pub(crate) fn required_outputs(&self) -> usize {
        self.channels()
            .iter()
            .map(|(_, c)| c.output.saturating_add(1))
            .max()
            .unwrap_or(0)
    }
}
