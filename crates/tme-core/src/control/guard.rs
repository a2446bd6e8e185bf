//! The input-novelty guard's configuration (`novelty`; docs/control.md, "Input
//! novelty"). The score itself is [`Novelty::score`](crate::Novelty::score).

use super::document::Object;
use crate::error::Error;

/// The input-novelty guard: every step's input is scored under the novelty score
/// the model file keeps (`novelty.*`, docs/format.md) and flagged
/// ([`FLAG_NOVEL_INPUT`](super::FLAG_NOVEL_INPUT)) above the file's threshold times
/// `threshold_scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoveltyConfig {
    /// Whether inputs are scored (key omitted or `null`: not; `enabled` defaults to
    /// true in an object). Needs a model file with a novelty score.
    pub enabled: bool,
    /// Give the safe command while the input is novel (default false: flag only).
    pub fallback: bool,
    /// Multiplies the file's threshold (in (0, 1e6]; default 1).
    pub threshold_scale: f64,
}

/// The keys of `novelty`.
pub(super) const NOVELTY_KEYS: [&str; 3] = ["enabled", "fallback", "threshold_scale"];

impl NoveltyConfig {
    /// Off, with the defaults.
    pub(super) const OFF: NoveltyConfig = NoveltyConfig {
        enabled: false,
        fallback: false,
        threshold_scale: 1.0,
    };

    pub(super) fn from_object(o: &Object<'_>) -> Result<NoveltyConfig, Error> {
        Ok(NoveltyConfig {
            enabled: o.boolean_or("enabled", true)?,
            fallback: o.boolean_or("fallback", false)?,
            threshold_scale: o.number_or("threshold_scale", 1.0)?,
        })
    }
}
