//! The caps on a model's sizes that no single tensor shows: the elements of the whole
//! file and the work of loading it (folding, Cholesky factorizations). The reader and
//! [`check_model_size`] (for writers) apply them with the same code.

use std::collections::HashMap;

use super::header::{read_declared_model, DeclaredModel};
use super::messages::{invalid_meta, too_large};
use crate::error::{Error, FormatErrorKind as Kind};
use crate::limits::{MAX_LOAD_WORK, MAX_RANK, MAX_TENSOR_ELEMENTS};
use crate::parts::ModelKind;

/// Multiply-adds needed to fold `columns` CP tensors of rank `rank`: building each
/// rank-one Kronecker product costs I_0*I_1 + I_0*I_1*I_2 + ... + P, plus P to accumulate.
fn fold_work(input_shape: &[usize], columns: usize, rank: usize) -> u64 {
    let mut per_rank: u64 = 0;
    let mut prefix: u64 = 1;
    for &d in input_shape {
        prefix = prefix.saturating_mul(d as u64);
        per_rank = per_rank.saturating_add(prefix);
    }
    per_rank
        .saturating_add(prefix)
        .saturating_mul(rank as u64)
        .saturating_mul(columns as u64)
}

/// Refuses a model whose loading would cost more than [`MAX_LOAD_WORK`]: folding the
/// gate's and the experts' CP tensors, and factorizing `n_covariances` covariances.
pub(super) fn check_load_work(
    model: &DeclaredModel,
    gate_rank: Option<usize>,
    expert_ranks: &[usize],
    n_covariances: usize,
) -> Result<(), Error> {
    let n = model.n_outputs as u64;
    let mut work = (n_covariances as u64).saturating_mul(n.saturating_mul(n).saturating_mul(n) / 3);
    if let Some(rank) = gate_rank {
        work = work.saturating_add(fold_work(&model.input_shape, model.n_experts, rank));
    }
    for &rank in expert_ranks {
        work = work.saturating_add(fold_work(&model.input_shape, model.n_outputs, rank));
    }
    if work > MAX_LOAD_WORK {
        return Err(too_large(
            None,
            "work to fold the factors and factorize the covariances (multiply-adds)",
            MAX_LOAD_WORK,
            work,
        ));
    }
    Ok(())
}

/// Checks the sizes of a model before it is fitted or written, against the same caps
/// and with the same code as the reader: `gate_rank` for tme and tlr, one rank per
/// expert in `expert_ranks` for tme and trr. Lets a writer refuse what the reader would.
pub fn check_model_size(
    kind: ModelKind,
    input_shape: &[usize],
    n_experts: usize,
    n_outputs: usize,
    gate_rank: Option<usize>,
    expert_ranks: &[usize],
) -> Result<(), Error> {
    let shape = input_shape
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    let metadata: HashMap<String, String> = [
        ("format", "tme".to_string()),
        ("format_version", "1".to_string()),
        ("model", kind.as_str().to_string()),
        ("input_shape", format!("[{shape}]")),
        ("n_experts", n_experts.to_string()),
        ("n_outputs", n_outputs.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let model = read_declared_model(&metadata)?;
    let needs_gate = kind != ModelKind::Trr;
    let n_expert_tensors = if kind == ModelKind::Tlr { 0 } else { n_experts };
    if needs_gate != gate_rank.is_some() || expert_ranks.len() != n_expert_tensors {
        return Err(Error::format(
            Kind::InvalidMetadata,
            None,
            format!(
                "model sizes: a {kind} model with {n_experts} expert(s) has {} gate rank and \
                 {n_expert_tensors} expert rank(s), found {} and {}",
                if needs_gate { "one" } else { "no" },
                if gate_rank.is_some() { "one" } else { "none" },
                expert_ranks.len()
            ),
        ));
    }
    let ranks = gate_rank
        .map(|r| ("gate", r))
        .into_iter()
        .chain(expert_ranks.iter().map(|&r| ("expert", r)));
    for (what, rank) in ranks {
        if rank == 0 {
            return Err(invalid_meta("rank", "a rank >= 1", "0"));
        }
        if rank > MAX_RANK {
            return Err(too_large(
                Some("rank"),
                &format!("{what} rank"),
                MAX_RANK,
                rank,
            ));
        }
    }
    // The elements of the largest file of these sizes (with `input.mean` and
    // covariances), against the cap the reader applies while classifying tensors.
    let modes: usize = input_shape.iter().sum();
    let group =
        |n: usize, rank: usize| n.saturating_add(n.saturating_mul(rank).saturating_mul(modes));
    let mut elements = model.n_inputs;
    if let Some(rank) = gate_rank {
        elements = elements.saturating_add(group(n_experts, rank));
    }
    for &rank in expert_ranks {
        elements = elements
            .saturating_add(group(n_outputs, rank))
            .saturating_add(n_outputs.saturating_mul(n_outputs));
    }
    if elements > MAX_TENSOR_ELEMENTS {
        return Err(too_large(
            None,
            "tensor elements of the file",
            MAX_TENSOR_ELEMENTS,
            elements,
        ));
    }
    let n_covariances = if kind == ModelKind::Tme { n_experts } else { 0 };
    check_load_work(&model, gate_rank, expert_ranks, n_covariances)
}

#[cfg(test)]
mod tests {
    use super::fold_work;

    #[test]
    fn fold_work_counts_kron_building() {
        // [8, 40]: 8 + 320 to build, 320 to accumulate, per rank and column.
        assert_eq!(fold_work(&[8, 40], 1, 1), 8 + 320 + 320);
        assert_eq!(fold_work(&[8, 40], 42, 2), 2 * 42 * 648);
    }
}
