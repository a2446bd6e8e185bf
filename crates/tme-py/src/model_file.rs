//! The one reader of model files, for Python: `tme._core.read_model_bytes` and
//! `read_model_path` hand the validated content (metadata, and the tensors as NumPy
//! arrays in the file's shapes) to `tme.io`, which builds estimators from it; the
//! format's caps, so that a writer can refuse what this reader would; and the digest
//! the writer records.

use std::path::PathBuf;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use tme_core::{limits as caps, CpFactors, ModelFile, ModelKind};

use crate::errors::TmeError;
use crate::gil::release_gil_if_long;

/// A flat f64 buffer as an array of `shape`.
fn array<'py>(py: Python<'py>, data: &[f64], shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_slice(py, data).reshape(shape)?.into_any())
}

fn put_factors(
    py: Python<'_>,
    tensors: &Bound<'_, PyDict>,
    prefix: &str,
    factors: &CpFactors,
) -> PyResult<()> {
    for (d, &dim) in factors.input_shape().iter().enumerate() {
        let data = factors.factor(d).unwrap_or(&[]);
        let shape = [factors.n_tensors(), factors.rank(), dim];
        tensors.set_item(format!("{prefix}.factor.{d}"), array(py, data, &shape)?)?;
    }
    Ok(())
}

/// The validated file as a dict: `kind`, `input_shape`, `n_experts`, `n_outputs`,
/// `metadata` (str -> str) and `tensors` (name -> float64 array).
fn to_dict<'py>(py: Python<'py>, file: &ModelFile) -> PyResult<Bound<'py, PyDict>> {
    let shape = file.input_shape();
    let tensors = PyDict::new(py);
    if let Some(mean) = file.input_mean() {
        tensors.set_item("input.mean", array(py, mean, shape)?)?;
    }
    if let Some(gate) = file.gate() {
        tensors.set_item("gate.bias", PyArray1::from_slice(py, gate.bias()))?;
        put_factors(py, &tensors, "gate", gate.factors())?;
    }
    let n = file.n_outputs();
    for (k, expert) in file.experts().iter().enumerate() {
        tensors.set_item(
            format!("expert.{k}.bias"),
            PyArray1::from_slice(py, expert.bias()),
        )?;
        put_factors(py, &tensors, &format!("expert.{k}"), expert.factors())?;
        if let Some(cov) = expert.covariance() {
            tensors.set_item(format!("expert.{k}.covariance"), array(py, cov, &[n, n])?)?;
        }
    }
    if let Some(reference) = file.reference() {
        tensors.set_item("reference.rest", array(py, reference.rest(), shape)?)?;
        let mut patterns_shape = vec![n];
        patterns_shape.extend_from_slice(shape);
        let patterns = array(py, reference.patterns(), &patterns_shape)?;
        tensors.set_item("reference.patterns", patterns)?;
    }
    if let Some(novelty) = file.novelty() {
        let q = novelty.n_components();
        let mut basis_shape = vec![q];
        basis_shape.extend_from_slice(shape);
        tensors.set_item("novelty.basis", array(py, novelty.basis(), &basis_shape)?)?;
        tensors.set_item(
            "novelty.variance",
            PyArray1::from_slice(py, novelty.variance()),
        )?;
        tensors.set_item(
            "novelty.residual",
            PyArray1::from_slice(py, &[novelty.residual()]),
        )?;
        tensors.set_item(
            "novelty.threshold",
            PyArray1::from_slice(py, &[novelty.threshold()]),
        )?;
    }
    let metadata = PyDict::new(py);
    for (key, value) in file.metadata() {
        metadata.set_item(key, value)?;
    }
    let out = PyDict::new(py);
    out.set_item("kind", file.kind().as_str())?;
    out.set_item("input_shape", shape.to_vec())?;
    out.set_item("n_experts", file.n_experts())?;
    out.set_item("n_outputs", file.n_outputs())?;
    out.set_item("metadata", metadata)?;
    out.set_item("tensors", tensors)?;
    Ok(out)
}

/// Read and validate a model file (format v1) from its bytes, without folding.
///
/// The one reader of model files, used by `tme.read_model`: returns a dict of `kind`,
/// `input_shape`, `n_experts`, `n_outputs`, `metadata` (str to str) and `tensors`
/// (name to float64 array, in the file's shapes). Raises `tme.ModelFormatError` (with
/// `kind` and `subject`) for a malformed file.
#[pyfunction]
pub(crate) fn read_model_bytes<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyBytes>,
) -> PyResult<Bound<'py, PyDict>> {
    let bytes = data.as_bytes();
    let file = release_gil_if_long(py, bytes.len(), || ModelFile::from_bytes(bytes));
    to_dict(py, &file.map_err(TmeError::from)?)
}

/// Read and validate a model file (format v1) from disk, without folding.
///
/// Returns what `read_model_bytes` returns. Raises `tme.PathError` for a path that is
/// not a regular file (refused before reading), `tme.ModelFileNotFoundError` for a
/// missing one, `tme.ModelFormatError` for a malformed or oversized one.
#[pyfunction]
pub(crate) fn read_model_path(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let file = release_gil_if_long(py, usize::MAX, || ModelFile::load(&path));
    to_dict(py, &file.map_err(TmeError::from)?)
}

/// The integrity digest of a file's content, as the writer records it.
///
/// `"sha256:"` and 64 hexadecimal digits (`tme_core::content_digest`), what the
/// writer records as metadata `digest` (docs/format.md, "Digest").
///
/// Only the byte layout is checked; raises `tme.ModelFormatError` when the bytes are
/// not a safetensors file.
#[pyfunction]
pub(crate) fn content_digest(py: Python<'_>, data: &Bound<'_, PyBytes>) -> PyResult<String> {
    let bytes = data.as_bytes();
    let digest = release_gil_if_long(py, bytes.len(), || tme_core::content_digest(bytes));
    Ok(digest.map_err(TmeError::from)?)
}

/// The caps of format v1 (`tme_core::limits`), by lower-case name.
#[pyfunction]
pub(crate) fn limits(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("max_header_bytes", caps::MAX_HEADER_BYTES)?;
    out.set_item("max_tensor_elements", caps::MAX_TENSOR_ELEMENTS)?;
    out.set_item("max_file_bytes", caps::MAX_FILE_BYTES)?;
    out.set_item("max_modes", caps::MAX_MODES)?;
    out.set_item("max_inputs", caps::MAX_INPUTS)?;
    out.set_item("max_experts", caps::MAX_EXPERTS)?;
    out.set_item("max_outputs", caps::MAX_OUTPUTS)?;
    out.set_item("max_rank", caps::MAX_RANK)?;
    out.set_item("max_dense_entries", caps::MAX_DENSE_ENTRIES)?;
    out.set_item("max_load_work", caps::MAX_LOAD_WORK)?;
    out.set_item("symmetry_rtol", caps::SYMMETRY_RTOL)?;
    Ok(out)
}

/// Check a model's sizes against the caps with the reader's own code.
///
/// Raises `tme.ModelFormatError` (a `ValueError`) naming the cap a file of this model
/// would break. `gate_rank` is None for trr; `expert_ranks` is empty for tlr.
#[pyfunction]
#[pyo3(signature = (kind, input_shape, n_experts, n_outputs, gate_rank, expert_ranks))]
pub(crate) fn check_model_size(
    kind: &str,
    input_shape: Vec<usize>,
    n_experts: usize,
    n_outputs: usize,
    gate_rank: Option<usize>,
    expert_ranks: Vec<usize>,
) -> PyResult<()> {
    let kind = match kind {
        "tme" => ModelKind::Tme,
        "trr" => ModelKind::Trr,
        "tlr" => ModelKind::Tlr,
        other => {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "kind: expected \"tme\", \"trr\" or \"tlr\", found {other:?}"
            )))
        }
    };
    tme_core::check_model_size(
        kind,
        &input_shape,
        n_experts,
        n_outputs,
        gate_rank,
        &expert_ranks,
    )
    .map_err(|e| TmeError::from(e).into())
}
