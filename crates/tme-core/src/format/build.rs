//! The values of a whole file, checked against the declared model in the order that
//! keeps a hostile file cheap to refuse.

use super::header::DeclaredModel;
use super::messages::{missing, shape_error};
use super::names::Tensors;
use super::size::check_load_work;
use super::values::{check_covariance_shape, decode, read_covariance, read_factors, read_vector};
use crate::error::{Error, FormatErrorKind as Kind};
use crate::parts::{Expert, Gate, ModelKind, Novelty, Reference};

/// The validated values of a file, in the file's layout.
pub(super) struct Values {
    pub(super) input_mean: Option<Vec<f64>>,
    /// The gate (tme) or classifier (tlr); `None` for trr.
    pub(super) gate: Option<Gate>,
    /// K for tme, 1 for trr, none for tlr.
    pub(super) experts: Vec<Expert>,
    pub(super) reference: Option<Reference>,
    pub(super) novelty: Option<Novelty>,
}

/// Checks every tensor against the declared model and decodes it: all shapes and ranks
/// first (cheap), then the load-work cap, then the covariances (the expensive checks).
pub(super) fn build(model: &DeclaredModel, tensors: Tensors<'_>) -> Result<Values, Error> {
    let kind_name = model.kind.as_str();
    let why = format!("{kind_name} model");
    let input_mean = match &tensors.input_mean {
        None => None,
        Some(view) => {
            if view.shape() != model.input_shape.as_slice() {
                return Err(shape_error(
                    Kind::Shape,
                    "input.mean",
                    format!("{:?} (input_shape)", model.input_shape),
                    view.shape(),
                ));
            }
            Some(decode("input.mean", view)?)
        }
    };

    // Check every shape and rank (cheap) before the load-work cap, and that before
    // the expensive covariance factorizations.
    let mut n_covariances = 0usize;
    let gate = if model.kind == ModelKind::Trr {
        None
    } else {
        let note = format!("n_experts = {}", model.n_experts);
        let bias = read_vector(
            "gate.bias",
            tensors.gate_bias.as_ref(),
            model.n_experts,
            Kind::ExpertCount,
            &note,
            &why,
        )?;
        let factors = read_factors(
            "gate",
            &tensors.gate_factors,
            &model.input_shape,
            model.n_experts,
            Kind::ExpertCount,
            &note,
            &why,
        )?;
        Some(Gate::new(bias, factors))
    };

    let mut checked_experts = Vec::with_capacity(tensors.experts.len());
    for (k, expert) in tensors.experts.iter().enumerate() {
        let note = format!("n_outputs = {}", model.n_outputs);
        let bias = read_vector(
            &format!("expert.{k}.bias"),
            expert.bias.as_ref(),
            model.n_outputs,
            Kind::Shape,
            &note,
            &why,
        )?;
        let factors = read_factors(
            &format!("expert.{k}"),
            &expert.factors,
            &model.input_shape,
            model.n_outputs,
            Kind::Shape,
            &note,
            &why,
        )?;
        let name = format!("expert.{k}.covariance");
        match (&expert.covariance, model.kind) {
            (None, ModelKind::Tme) => return Err(missing(&name, &why)),
            (Some(view), _) => {
                check_covariance_shape(&name, view, model.n_outputs)?;
                n_covariances += 1;
            }
            (None, _) => {}
        }
        checked_experts.push((bias, factors));
    }
    let expert_ranks: Vec<usize> = checked_experts.iter().map(|(_, f)| f.rank()).collect();
    check_load_work(
        model,
        gate.as_ref().map(Gate::rank),
        &expert_ranks,
        n_covariances,
    )?;

    let mut experts = Vec::with_capacity(checked_experts.len());
    for (k, (bias, factors)) in checked_experts.into_iter().enumerate() {
        let name = format!("expert.{k}.covariance");
        let covariance = match &tensors.experts[k].covariance {
            Some(view) => Some(read_covariance(&name, view, model.n_outputs)?),
            None => None,
        };
        experts.push(Expert::new(bias, factors, covariance));
    }

    let reference = read_reference(model, &tensors)?;
    let novelty = read_novelty(model, &tensors)?;
    Ok(Values {
        input_mean,
        gate,
        experts,
        reference,
        novelty,
    })
}

/// The novelty score's four tensors (all or none): `novelty.basis` (q, then
/// input_shape) with 1 <= q <= P, `novelty.variance` (q,), `novelty.residual` (1,) and
/// `novelty.threshold` (1,), the last three positive.
fn read_novelty(model: &DeclaredModel, tensors: &Tensors<'_>) -> Result<Option<Novelty>, Error> {
    const NAMES: [&str; 4] = [
        "novelty.basis",
        "novelty.variance",
        "novelty.residual",
        "novelty.threshold",
    ];
    if tensors.novelty.iter().all(Option::is_none) {
        return Ok(None);
    }
    let why = "novelty score (`novelty.basis`, `novelty.variance`, `novelty.residual` \
               and `novelty.threshold` go together)";
    let mut views = Vec::with_capacity(4);
    for (view, name) in tensors.novelty.iter().zip(NAMES) {
        views.push(view.as_ref().ok_or_else(|| missing(name, why))?);
    }
    let basis = views[0];
    let q = basis.shape().first().copied().unwrap_or(0);
    let mut expected = vec![q];
    expected.extend_from_slice(&model.input_shape);
    if q == 0 || q > model.n_inputs || basis.shape() != expected.as_slice() {
        return Err(shape_error(
            Kind::Shape,
            NAMES[0],
            format!(
                "[q, {}] (q directions, 1 <= q <= {}, then input_shape)",
                model
                    .input_shape
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                model.n_inputs
            ),
            basis.shape(),
        ));
    }
    for (view, name, len) in [
        (views[1], NAMES[1], q),
        (views[2], NAMES[2], 1),
        (views[3], NAMES[3], 1),
    ] {
        if view.shape() != [len] {
            return Err(shape_error(
                Kind::Shape,
                name,
                format!("[{len}]"),
                view.shape(),
            ));
        }
    }
    let values: Vec<Vec<f64>> = views
        .iter()
        .zip(NAMES)
        .map(|(v, name)| decode(name, v))
        .collect::<Result<_, _>>()?;
    for (vals, name) in values.iter().zip(NAMES).skip(1) {
        if let Some((i, &v)) = vals.iter().enumerate().find(|(_, &v)| v <= 0.0) {
            return Err(Error::format(
                Kind::NotPositive,
                Some(name.to_string()),
                format!("tensor `{name}`: expected values > 0, found {v} at element {i}"),
            ));
        }
    }
    let mut values = values.into_iter();
    let (basis, variance) = (
        values.next().unwrap_or_default(),
        values.next().unwrap_or_default(),
    );
    let residual = values.next().unwrap_or_default()[0];
    let threshold = values.next().unwrap_or_default()[0];
    Ok(Some(Novelty::new(basis, variance, residual, threshold)))
}

/// The reference recording's rest frame (input_shape) and patterns (n_outputs, then
/// input_shape): both or neither.
fn read_reference(
    model: &DeclaredModel,
    tensors: &Tensors<'_>,
) -> Result<Option<Reference>, Error> {
    let why = "reference recording (`reference.rest` and `reference.patterns` go together)";
    let (rest, patterns) = match (&tensors.reference_rest, &tensors.reference_patterns) {
        (None, None) => return Ok(None),
        (Some(_), None) => return Err(missing("reference.patterns", why)),
        (None, Some(_)) => return Err(missing("reference.rest", why)),
        (Some(r), Some(p)) => (r, p),
    };
    if rest.shape() != model.input_shape.as_slice() {
        return Err(shape_error(
            Kind::Shape,
            "reference.rest",
            format!("{:?} (input_shape)", model.input_shape),
            rest.shape(),
        ));
    }
    let mut expected = vec![model.n_outputs];
    expected.extend_from_slice(&model.input_shape);
    if patterns.shape() != expected.as_slice() {
        return Err(shape_error(
            Kind::Shape,
            "reference.patterns",
            format!("{expected:?} (n_outputs, then input_shape)"),
            patterns.shape(),
        ));
    }
    Ok(Some(Reference::new(
        decode("reference.rest", rest)?,
        decode("reference.patterns", patterns)?,
    )))
}
