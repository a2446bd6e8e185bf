//! Parsing and validation of the model file (format v1): one safetensors file, F64
//! tensors. The safetensors crate checks the byte layout; everything about values and
//! model consistency is checked here, one step per module, in the order [`parse`] runs
//! them:
//!
//! 1. `envelope`: the length prefix and header size, then the safetensors crate's
//!    layout errors, reworded;
//! 2. `header` and `digest`: the format and its version, then the integrity digest
//!    (when the file records one), then the rest of the required metadata (the
//!    declared model);
//! 3. `names`: every tensor named and sorted into its slot, dtypes and total size;
//! 4. `build` (with `values` and `size`): shapes, ranks, load work, values, covariances;
//! 5. `informational`: the metadata a writer records about the fit.
//!
//! `messages` words the errors the steps share.

use std::collections::{BTreeMap, HashMap};

use safetensors::SafeTensors;

use crate::error::{Error, FormatErrorKind as Kind};
use crate::limits::MAX_FILE_BYTES;
use crate::parts::{Expert, Gate, ModelKind, Novelty, Reference};

mod build;
mod digest;
mod envelope;
mod header;
mod informational;
mod messages;
mod names;
mod size;
mod values;

pub use size::check_model_size;

/// The validated content of a model file, before folding: what the file holds, in the
/// file's own layout. [`Model`](crate::Model) folds it for prediction; the Python side
/// rebuilds its estimators from it.
#[derive(Debug, Clone)]
pub struct ModelFile {
    pub(crate) kind: ModelKind,
    pub(crate) input_shape: Vec<usize>,
    pub(crate) n_inputs: usize,
    pub(crate) n_experts: usize,
    pub(crate) n_outputs: usize,
    pub(crate) input_mean: Option<Vec<f64>>,
    pub(crate) gate: Option<Gate>,
    pub(crate) experts: Vec<Expert>,
    pub(crate) reference: Option<Reference>,
    pub(crate) novelty: Option<Novelty>,
    pub(crate) metadata: BTreeMap<String, String>,
}

impl ModelFile {
    /// Parses and validates a model file held in memory, without folding it.
    ///
    /// Every defect is an [`Error::Format`] naming the tensor or metadata key.
    pub fn from_bytes(bytes: &[u8]) -> Result<ModelFile, Error> {
        parse(bytes)
    }

    /// Reads a model file from disk (see [`read_file`]) and validates it.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<ModelFile, Error> {
        parse(&read_file(path.as_ref())?)
    }

    /// The kind of model (tme, trr or tlr).
    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// The shape of one input sample (I_0, ..., I_{D-1}).
    pub fn input_shape(&self) -> &[usize] {
        &self.input_shape
    }

    /// K: the number of experts (tme; 1 for trr) or of classes (tlr).
    pub fn n_experts(&self) -> usize {
        self.n_experts
    }

    /// D_out, the number of regression outputs (0 for tlr).
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }

    /// The input centering (flattened, length P), if the file has `input.mean`.
    pub fn input_mean(&self) -> Option<&[f64]> {
        self.input_mean.as_deref()
    }

    /// The gate (tme) or classifier (tlr); `None` for trr.
    pub fn gate(&self) -> Option<&Gate> {
        self.gate.as_ref()
    }

    /// The experts (K for tme, 1 for trr, none for tlr). Covariances are stored exactly
    /// symmetric (the mean of the file's two triangles).
    pub fn experts(&self) -> &[Expert] {
        &self.experts
    }

    /// The reference recording the file keeps for recalibration (docs/adaptation.md),
    /// if any: prediction does not use it.
    pub fn reference(&self) -> Option<&Reference> {
        self.reference.as_ref()
    }

    /// The novelty score of the inputs the file keeps (docs/format.md), if any:
    /// prediction does not use it, the controller may.
    pub fn novelty(&self) -> Option<&Novelty> {
        self.novelty.as_ref()
    }

    /// Every metadata entry of the file, the required and informational keys validated
    /// (docs/format.md), any other key kept as it was written.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }
}

/// Reads the bytes of a model file (see [`crate::files::read_regular`]), refusing a
/// file over [`MAX_FILE_BYTES`](limits::MAX_FILE_BYTES) by its size: what
/// [`Model::load`](crate::Model::load) parses, for a caller that keeps the bytes too.
pub fn read_file(path: &std::path::Path) -> Result<Vec<u8>, Error> {
    crate::files::read_regular(path, MAX_FILE_BYTES, |found| {
        Error::format(
            Kind::TooLarge,
            None,
            format!("file size: expected at most {MAX_FILE_BYTES} bytes, found {found}"),
        )
    })
}

/// The safetensors view of a file and its metadata, the envelope and layout checked.
fn open(bytes: &[u8]) -> Result<(SafeTensors<'_>, HashMap<String, String>), Error> {
    envelope::check_envelope(bytes)?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| envelope::layout_error(e, bytes))?;
    let metadata = match SafeTensors::read_metadata(bytes) {
        Ok((_, m)) => m.metadata().clone().unwrap_or_default(),
        Err(e) => return Err(envelope::layout_error(e, bytes)),
    };
    Ok((st, metadata))
}

/// The integrity digest of a file's content, `"sha256:"` and 64 hexadecimal digits:
/// what a writer records as metadata `digest` (docs/format.md, "Digest"). Whatever
/// the file records under `digest` is left out of what is hashed.
///
/// Only the byte layout is checked (the envelope and the safetensors layout), so a
/// writer can compute the digest of a file before recording it.
pub fn content_digest(bytes: &[u8]) -> Result<String, Error> {
    let (st, metadata) = open(bytes)?;
    Ok(digest::compute(&st, &metadata))
}

/// The same file with its digest recorded (metadata `digest`), the header rewritten
/// with sorted keys and the tensor data unchanged: for writers of model files, and
/// for tests and fuzzing that change a file on purpose and want the reader to go on
/// past the digest.
pub fn seal(bytes: &[u8]) -> Result<Vec<u8>, Error> {
    let digest = content_digest(bytes)?;
    let n = header_len(bytes);
    let mut header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| {
            Error::format(
                Kind::InvalidHeader,
                None,
                format!("header: expected a JSON object, found {e}"),
            )
        })?;
    let meta = header
        .entry("__metadata__")
        .or_insert_with(|| serde_json::Value::Object(Default::default()));
    // `null` is read as no metadata (safetensors accepted it above): the same as {}.
    if !meta.is_object() {
        *meta = serde_json::Value::Object(Default::default());
    }
    if let serde_json::Value::Object(m) = meta {
        m.insert(digest::DIGEST_KEY.to_string(), digest.into());
    }
    let mut text = serde_json::to_vec(&header)
        .map_err(|e| Error::format(Kind::InvalidHeader, None, format!("header: {e}")))?;
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// The declared header length of a file that [`open`] accepted.
fn header_len(bytes: &[u8]) -> usize {
    let mut prefix = [0u8; 8];
    prefix.copy_from_slice(&bytes[..8]);
    // check_envelope bounded it by the file's length
    u64::from_le_bytes(prefix) as usize
}

/// Parses and validates a whole model file.
pub(crate) fn parse(bytes: &[u8]) -> Result<ModelFile, Error> {
    let (st, metadata) = open(bytes)?;
    // The version first: another version may define its digest otherwise.
    header::check_format(&metadata)?;
    digest::check(&st, &metadata)?;
    let model = header::read_declared_model(&metadata)?;
    let tensors = names::classify_tensors(&st, &model)?;
    let values = build::build(&model, tensors)?;
    // After the tensors: a count that disagrees with them is reported as such first.
    informational::check(&metadata, &model)?;
    Ok(ModelFile {
        kind: model.kind,
        input_shape: model.input_shape,
        n_inputs: model.n_inputs,
        n_experts: model.n_experts,
        n_outputs: model.n_outputs,
        input_mean: values.input_mean,
        gate: values.gate,
        experts: values.experts,
        reference: values.reference,
        novelty: values.novelty,
        metadata: metadata.into_iter().collect(),
    })
}
