//! Tensor names and classification: each tensor of the file named in canonical form
//! and sorted into its slot of the declared model, its dtype and the total size checked.

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use super::header::{parse_count, DeclaredModel};
use super::messages::too_large;
use crate::error::{Error, FormatErrorKind as Kind};
use crate::limits::MAX_TENSOR_ELEMENTS;
use crate::parts::ModelKind;

/// What a canonical tensor name of format v1 names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TensorId {
    InputMean,
    GateBias,
    GateFactor(usize),
    ExpertBias(usize),
    ExpertFactor(usize, usize),
    ExpertCovariance(usize),
    ReferenceRest,
    ReferencePatterns,
    NoveltyBasis,
    NoveltyVariance,
    NoveltyResidual,
    NoveltyThreshold,
}

/// A canonical decimal index (no sign, no leading zeros).
fn parse_index(s: &str) -> Option<usize> {
    parse_count(s).ok().flatten()
}

/// The tensor a name stands for; `None` for a name format v1 does not define.
fn parse_name(name: &str) -> Option<TensorId> {
    let parts: Vec<&str> = name.split('.').collect();
    match parts.as_slice() {
        ["input", "mean"] => Some(TensorId::InputMean),
        ["gate", "bias"] => Some(TensorId::GateBias),
        ["gate", "factor", d] => parse_index(d).map(TensorId::GateFactor),
        ["expert", k, "bias"] => parse_index(k).map(TensorId::ExpertBias),
        ["expert", k, "factor", d] => {
            Some(TensorId::ExpertFactor(parse_index(k)?, parse_index(d)?))
        }
        ["expert", k, "covariance"] => parse_index(k).map(TensorId::ExpertCovariance),
        ["reference", "rest"] => Some(TensorId::ReferenceRest),
        ["reference", "patterns"] => Some(TensorId::ReferencePatterns),
        ["novelty", "basis"] => Some(TensorId::NoveltyBasis),
        ["novelty", "variance"] => Some(TensorId::NoveltyVariance),
        ["novelty", "residual"] => Some(TensorId::NoveltyResidual),
        ["novelty", "threshold"] => Some(TensorId::NoveltyThreshold),
        _ => None,
    }
}

/// The tensors of one expert, each still unread.
#[derive(Default)]
pub(super) struct ExpertTensors<'a> {
    pub(super) bias: Option<TensorView<'a>>,
    /// One per mode.
    pub(super) factors: Vec<Option<TensorView<'a>>>,
    pub(super) covariance: Option<TensorView<'a>>,
}

/// The file's tensors by their role in the model, each still unread: a slot per tensor
/// the declared model may have, `None` where the file has none.
pub(super) struct Tensors<'a> {
    pub(super) input_mean: Option<TensorView<'a>>,
    pub(super) gate_bias: Option<TensorView<'a>>,
    /// One per mode (none for trr).
    pub(super) gate_factors: Vec<Option<TensorView<'a>>>,
    /// One per expert (none for tlr).
    pub(super) experts: Vec<ExpertTensors<'a>>,
    /// The reference recording's rest frame and patterns (trr and tme only).
    pub(super) reference_rest: Option<TensorView<'a>>,
    pub(super) reference_patterns: Option<TensorView<'a>>,
    /// The novelty score's tensors: basis, variance, residual, threshold.
    pub(super) novelty: [Option<TensorView<'a>>; 4],
}

/// A tensor the declared model does not have.
fn unexpected(name: &str, why: String) -> Error {
    Error::format(
        Kind::UnexpectedTensor,
        Some(name.to_string()),
        format!("tensor `{name}`: not part of this model file ({why})"),
    )
}

/// Sorts the file's tensors into the slots of the declared model: an unknown name, an
/// expert or mode out of range, a dtype other than F64, or too many elements in all is
/// an error.
pub(super) fn classify_tensors<'a>(
    st: &SafeTensors<'a>,
    model: &DeclaredModel,
) -> Result<Tensors<'a>, Error> {
    let n_modes = model.input_shape.len();
    let has_gate = model.kind != ModelKind::Trr;
    let n_expert_slots = if model.kind == ModelKind::Tlr {
        0
    } else {
        model.n_experts
    };
    let mut found = Tensors {
        input_mean: None,
        gate_bias: None,
        gate_factors: vec![None; if has_gate { n_modes } else { 0 }],
        experts: (0..n_expert_slots)
            .map(|_| ExpertTensors {
                factors: vec![None; n_modes],
                ..ExpertTensors::default()
            })
            .collect(),
        reference_rest: None,
        reference_patterns: None,
        novelty: [None, None, None, None],
    };
    let mut named: Vec<(&str, TensorView<'a>)> = st.iter().collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    let mut total_elements: usize = 0;
    for (name, view) in named {
        let id = parse_name(name).ok_or_else(|| {
            unexpected(
                name,
                "format v1 defines `input.mean`, `gate.bias`, `gate.factor.{d}`, \
                 `expert.{k}.bias`, `expert.{k}.factor.{d}`, `expert.{k}.covariance`, \
                 `reference.rest`, `reference.patterns`, `novelty.basis`, \
                 `novelty.variance`, `novelty.residual`, `novelty.threshold`"
                    .to_string(),
            )
        })?;
        let kind = model.kind;
        let expert_index = |k: usize| -> Result<usize, Error> {
            if kind == ModelKind::Tlr {
                return Err(unexpected(name, "a tlr model has no experts".to_string()));
            }
            if k >= model.n_experts {
                return Err(Error::format(
                    Kind::ExpertCount,
                    Some(name.to_string()),
                    format!(
                        "tensor `{name}`: expected experts numbered 0..={} (metadata \
                         `n_experts` = {}), found expert {k}",
                        model.n_experts - 1,
                        model.n_experts
                    ),
                ));
            }
            Ok(k)
        };
        let mode_index = |d: usize| -> Result<usize, Error> {
            if d >= n_modes {
                return Err(unexpected(
                    name,
                    format!(
                        "input_shape {:?} has {n_modes} mode(s), so factors are numbered 0..={}",
                        model.input_shape,
                        n_modes - 1
                    ),
                ));
            }
            Ok(d)
        };
        let no_gate = || unexpected(name, "a trr model has no gate".to_string());
        let slot: &mut Option<TensorView<'a>> = match id {
            TensorId::InputMean => &mut found.input_mean,
            TensorId::GateBias if has_gate => &mut found.gate_bias,
            TensorId::GateFactor(d) if has_gate => {
                let d = mode_index(d)?;
                &mut found.gate_factors[d]
            }
            TensorId::GateBias | TensorId::GateFactor(_) => return Err(no_gate()),
            TensorId::ExpertBias(k) => &mut found.experts[expert_index(k)?].bias,
            TensorId::ExpertFactor(k, d) => {
                let k = expert_index(k)?;
                let d = mode_index(d)?;
                &mut found.experts[k].factors[d]
            }
            TensorId::ExpertCovariance(k) => &mut found.experts[expert_index(k)?].covariance,
            TensorId::ReferenceRest | TensorId::ReferencePatterns if kind == ModelKind::Tlr => {
                return Err(unexpected(
                    name,
                    "a reference recording is for regressors (trr, tme)".to_string(),
                ))
            }
            TensorId::ReferenceRest => &mut found.reference_rest,
            TensorId::ReferencePatterns => &mut found.reference_patterns,
            TensorId::NoveltyBasis => &mut found.novelty[0],
            TensorId::NoveltyVariance => &mut found.novelty[1],
            TensorId::NoveltyResidual => &mut found.novelty[2],
            TensorId::NoveltyThreshold => &mut found.novelty[3],
        };
        if view.dtype() != Dtype::F64 {
            return Err(Error::format(
                Kind::Dtype,
                Some(name.to_string()),
                format!(
                    "tensor `{name}`: expected dtype F64, found {}",
                    view.dtype()
                ),
            ));
        }
        // The file holds the data, so the sum cannot overflow; saturate anyway.
        total_elements = total_elements.saturating_add(view.data().len() / 8);
        if total_elements > MAX_TENSOR_ELEMENTS {
            return Err(too_large(
                Some(name),
                &format!("tensor elements up to and including `{name}`"),
                MAX_TENSOR_ELEMENTS,
                total_elements,
            ));
        }
        *slot = Some(view);
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::{parse_name, TensorId};

    #[test]
    fn names_parse_only_in_canonical_form() {
        assert_eq!(parse_name("input.mean"), Some(TensorId::InputMean));
        assert_eq!(parse_name("gate.factor.1"), Some(TensorId::GateFactor(1)));
        assert_eq!(
            parse_name("expert.12.factor.0"),
            Some(TensorId::ExpertFactor(12, 0))
        );
        assert_eq!(
            parse_name("expert.3.covariance"),
            Some(TensorId::ExpertCovariance(3))
        );
        assert_eq!(parse_name("reference.rest"), Some(TensorId::ReferenceRest));
        assert_eq!(
            parse_name("reference.patterns"),
            Some(TensorId::ReferencePatterns)
        );
        assert_eq!(parse_name("reference.mean"), None);
        assert_eq!(parse_name("novelty.basis"), Some(TensorId::NoveltyBasis));
        assert_eq!(
            parse_name("novelty.threshold"),
            Some(TensorId::NoveltyThreshold)
        );
        assert_eq!(parse_name("novelty.mean"), None);
        assert_eq!(parse_name("expert.01.bias"), None);
        assert_eq!(parse_name("expert.-1.bias"), None);
        assert_eq!(parse_name("expert.1.bias.x"), None);
        assert_eq!(parse_name("gate.factor."), None);
        assert_eq!(parse_name("expert.99999999999999999999999.bias"), None);
        assert_eq!(parse_name(""), None);
    }
}
