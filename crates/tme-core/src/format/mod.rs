//! Parsing and validation of the model file (format v1): one safetensors file, F64 tensors.
//! The safetensors crate checks the byte layout; everything about values and model consistency is checked here.

use std::collections::{BTreeMap, HashMap};

use safetensors::tensor::{Dtype, SafeTensorError, TensorView};
use safetensors::SafeTensors;

use crate::error::{Error, FormatErrorKind as K};
use crate::model::{CpFactors, Expert, Gate, ModelKind};

mod informational;

/// Caps on what a model file may declare. A file is untrusted input: these bound every
/// allocation and every loop that a file can cause, so a hostile file gets a clean
/// [`FormatErrorKind::TooLarge`](crate::FormatErrorKind::TooLarge) (or a layout error)
/// instead of gigabytes of memory or minutes of work.
///
/// The real models this crate is made for are far below the caps: the tactile model
/// (8 x 40 inputs, 6 experts, 6 outputs) folds to 320 x 42 = 13,440 weights.
pub mod limits {
    /// Largest JSON header accepted, in bytes (16 MiB). The safetensors crate's own cap
    /// (100 MB) is higher; a v1 header with the largest allowed model is far smaller.
    pub const MAX_HEADER_BYTES: usize = 16 << 20;
    /// Largest number of f64 elements over all tensors of a file (2^25, i.e. 256 MiB of data).
    pub const MAX_TENSOR_ELEMENTS: usize = 1 << 25;
    /// Largest file that [`Model::load`](crate::Model::load) reads: the length prefix, the
    /// largest header and the largest tensor data.
    pub const MAX_FILE_BYTES: u64 = 8 + MAX_HEADER_BYTES as u64 + 8 * MAX_TENSOR_ELEMENTS as u64;
    /// Largest number of input modes D (the length of `input_shape`).
    pub const MAX_MODES: usize = 16;
    /// Largest number of inputs P (the product of `input_shape`, and so each dimension).
    pub const MAX_INPUTS: usize = 1 << 24;
    /// Largest number of experts (tme), or of classes (tlr).
    pub const MAX_EXPERTS: usize = 256;
    /// Largest number of outputs D_out.
    pub const MAX_OUTPUTS: usize = 256;
    /// Largest CP rank of any gate or expert.
    pub const MAX_RANK: usize = 256;
    /// Largest folded weight matrix, P x (number of columns), in entries (2^24: at most
    /// 128 MiB of f64 weights plus 64 MiB for their f32 copy).
    pub const MAX_DENSE_ENTRIES: usize = 1 << 24;
    /// Largest amount of work loading may cost, in multiply-adds (2^31, about a second):
    /// folding the CP factors plus the Cholesky factorizations of the covariances.
    pub const MAX_LOAD_WORK: u64 = 1 << 31;
    /// Relative tolerance of the covariance symmetry check: |S_ij - S_ji| must not exceed
    /// this times the largest absolute entry of S.
    pub const SYMMETRY_RTOL: f64 = 1e-8;
}

use limits::*;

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

    /// Every metadata entry of the file, the required and informational keys validated
    /// (docs/format.md), any other key kept as it was written.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }
}

/// Reads the bytes of a model file (see [`crate::files::read_regular`]), refusing a
/// file over [`MAX_FILE_BYTES`](limits::MAX_FILE_BYTES) by its size.
pub(crate) fn read_file(path: &std::path::Path) -> Result<Vec<u8>, Error> {
    crate::files::read_regular(path, MAX_FILE_BYTES, |found| {
        Error::format(
            K::TooLarge,
            None,
            format!("file size: expected at most {MAX_FILE_BYTES} bytes, found {found}"),
        )
    })
}

/// Metadata values of a file, validated against each other and against the caps.
struct Header {
    kind: ModelKind,
    input_shape: Vec<usize>,
    n_inputs: usize,
    n_experts: usize,
    n_outputs: usize,
}

/// Parses and validates a whole model file.
pub(crate) fn parse(bytes: &[u8]) -> Result<ModelFile, Error> {
    check_envelope(bytes)?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| layout_error(e, bytes))?;
    let metadata = match SafeTensors::read_metadata(bytes) {
        Ok((_, m)) => m.metadata().clone().unwrap_or_default(),
        Err(e) => return Err(layout_error(e, bytes)),
    };
    let header = read_header(&metadata)?;
    let slots = classify_tensors(&st, &header)?;
    let mut file = build(&header, slots)?;
    // After the tensors: a count that disagrees with them is reported as such first.
    informational::check(&metadata, &header)?;
    file.metadata = metadata.into_iter().collect();
    Ok(file)
}

// ---------------------------------------------------------------------------------------
// Envelope and byte layout

fn check_envelope(bytes: &[u8]) -> Result<(), Error> {
    let Some(prefix) = bytes.first_chunk::<8>() else {
        return Err(Error::format(
            K::Truncated,
            None,
            format!(
                "file is truncated: expected at least 8 bytes (the header length), found {}",
                bytes.len()
            ),
        ));
    };
    let declared = u64::from_le_bytes(*prefix);
    if declared > MAX_HEADER_BYTES as u64 {
        return Err(Error::format(
            K::HeaderTooLarge,
            None,
            format!("header length: expected at most {MAX_HEADER_BYTES} bytes, found {declared}"),
        ));
    }
    let available = (bytes.len() - 8) as u64;
    if declared > available {
        return Err(Error::format(
            K::HeaderLength,
            None,
            format!(
                "header length: the file declares a {declared}-byte header, \
                 but only {available} bytes follow the length prefix"
            ),
        ));
    }
    Ok(())
}

/// Turns a safetensors error into a format error, naming the tensor where the header
/// lets us find it (the safetensors crate does not always say which one).
fn layout_error(e: SafeTensorError, bytes: &[u8]) -> Error {
    match e {
        SafeTensorError::InvalidHeader(u) => Error::format(
            K::InvalidHeader,
            None,
            format!("header: expected UTF-8 JSON, found invalid UTF-8 ({u})"),
        ),
        SafeTensorError::InvalidHeaderDeserialization(j) | SafeTensorError::JsonError(j) => {
            Error::format(
                K::InvalidHeader,
                None,
                format!("header: expected a safetensors JSON header, found {j}"),
            )
        }
        SafeTensorError::HeaderTooLarge => Error::format(
            K::HeaderTooLarge,
            None,
            "header length: larger than the safetensors limit".to_string(),
        ),
        SafeTensorError::HeaderTooSmall => Error::format(
            K::Truncated,
            None,
            "file is truncated: shorter than the 8-byte header length".to_string(),
        ),
        SafeTensorError::InvalidHeaderLength => Error::format(
            K::HeaderLength,
            None,
            "header length: larger than the file".to_string(),
        ),
        other => diagnose_layout(bytes).unwrap_or_else(|| {
            Error::format(
                K::Layout,
                None,
                format!("tensor layout: inconsistent offsets or sizes ({other})"),
            )
        }),
    }
}

/// Re-reads the (already size-checked) header to say which tensor's offsets are wrong,
/// or whether the file is truncated or has trailing bytes.
fn diagnose_layout(bytes: &[u8]) -> Option<Error> {
    let n = usize::try_from(u64::from_le_bytes(*bytes.first_chunk::<8>()?)).ok()?;
    let header = bytes.get(8..8usize.checked_add(n)?)?;
    let value: serde_json::Value = serde_json::from_slice(header).ok()?;
    let map = value.as_object()?;
    let mut entries = Vec::new();
    for (name, info) in map {
        if name == "__metadata__" {
            continue;
        }
        let dtype: Dtype = serde_json::from_value(info.get("dtype")?.clone()).ok()?;
        let shape: Vec<u64> = serde_json::from_value(info.get("shape")?.clone()).ok()?;
        let offsets: (u64, u64) = serde_json::from_value(info.get("data_offsets")?.clone()).ok()?;
        entries.push((name.clone(), dtype, shape, offsets));
    }
    entries.sort_by_key(|e| e.3);
    let mut start = 0u64;
    for (name, dtype, shape, (s, e)) in &entries {
        if *s != start || e < s {
            return Some(Error::format(
                K::Layout,
                Some(name.clone()),
                format!(
                    "tensor `{name}`: expected data_offsets starting at {start} (contiguous), \
                     found [{s}, {e}]"
                ),
            ));
        }
        let needed = shape
            .iter()
            .try_fold(1u64, |a, &d| a.checked_mul(d))
            .and_then(|elems| elems.checked_mul(dtype.bitsize() as u64))
            .map(|bits| bits.div_ceil(8));
        match needed {
            None => {
                return Some(Error::format(
                    K::Layout,
                    Some(name.clone()),
                    format!(
                        "tensor `{name}`: shape {shape:?} is absurdly large (its byte size \
                         overflows), found only {} bytes of data",
                        e - s
                    ),
                ))
            }
            Some(needed) if needed != e - s => {
                return Some(Error::format(
                    K::Layout,
                    Some(name.clone()),
                    format!(
                        "tensor `{name}`: expected {needed} bytes for shape {shape:?} of dtype \
                         {dtype}, found {} bytes (data_offsets [{s}, {e}])",
                        e - s
                    ),
                ))
            }
            Some(_) => {}
        }
        start = *e;
    }
    let declared_total = 8u64.checked_add(n as u64)?.checked_add(start)?;
    let found = bytes.len() as u64;
    if declared_total > found {
        Some(Error::format(
            K::Truncated,
            None,
            format!(
                "file is truncated: the header declares {declared_total} bytes in all, found {found}"
            ),
        ))
    } else if declared_total < found {
        Some(Error::format(
            K::Layout,
            None,
            format!(
                "file length: the header declares {declared_total} bytes in all, found {found} \
                 (trailing bytes)"
            ),
        ))
    } else {
        None
    }
}

// ---------------------------------------------------------------------------------------
// Metadata

fn meta<'a>(m: &'a HashMap<String, String>, key: &str) -> Result<&'a str, Error> {
    m.get(key).map(String::as_str).ok_or_else(|| {
        Error::format(
            K::MissingMetadata,
            Some(key.to_string()),
            format!("metadata `{key}`: expected a string value, found none"),
        )
    })
}

/// Shortens a value quoted in a message, so a hostile header cannot make huge messages.
fn quote(s: &str) -> String {
    const MAX: usize = 64;
    if s.chars().count() <= MAX {
        format!("{s:?}")
    } else {
        let head: String = s.chars().take(MAX).collect();
        format!("{head:?}...")
    }
}

fn invalid_meta(key: &str, expected: &str, found: &str) -> Error {
    Error::format(
        K::InvalidMetadata,
        Some(key.to_string()),
        format!(
            "metadata `{key}`: expected {expected}, found {}",
            quote(found)
        ),
    )
}

fn too_large(
    subject: Option<&str>,
    what: &str,
    cap: impl std::fmt::Display,
    found: impl std::fmt::Display,
) -> Error {
    Error::format(
        K::TooLarge,
        subject.map(str::to_string),
        format!("{what}: expected at most {cap}, found {found}"),
    )
}

/// A decimal count as written by `str(int)`: digits only, no sign, no leading zeros.
/// `Ok(None)` means all digits but too large for `usize`.
fn parse_count(s: &str) -> Result<Option<usize>, ()> {
    let canonical =
        !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) && (s == "0" || !s.starts_with('0'));
    if !canonical {
        return Err(());
    }
    Ok(s.parse::<usize>().ok())
}

fn read_count(m: &HashMap<String, String>, key: &str, cap: usize) -> Result<usize, Error> {
    let raw = meta(m, key)?;
    match parse_count(raw) {
        Err(()) => Err(invalid_meta(key, "a non-negative decimal integer", raw)),
        Ok(None) => Err(too_large(
            Some(key),
            &format!("metadata `{key}`"),
            cap,
            quote(raw),
        )),
        Ok(Some(v)) if v > cap => Err(too_large(Some(key), &format!("metadata `{key}`"), cap, v)),
        Ok(Some(v)) => Ok(v),
    }
}

fn read_header(m: &HashMap<String, String>) -> Result<Header, Error> {
    let format = meta(m, "format")?;
    if format != "tme" {
        return Err(Error::format(
            K::UnknownFormat,
            Some("format".into()),
            format!(
                "metadata `format`: expected \"tme\", found {}",
                quote(format)
            ),
        ));
    }
    let version = meta(m, "format_version")?;
    if version != "1" {
        return Err(Error::format(
            K::UnsupportedVersion,
            Some("format_version".into()),
            format!(
                "metadata `format_version`: expected \"1\" (the only version this reader \
                 knows), found {}",
                quote(version)
            ),
        ));
    }
    let model = meta(m, "model")?;
    let kind = match model {
        "tme" => ModelKind::Tme,
        "trr" => ModelKind::Trr,
        "tlr" => ModelKind::Tlr,
        other => {
            return Err(Error::format(
                K::UnknownModelKind,
                Some("model".into()),
                format!(
                    "metadata `model`: expected one of \"tme\", \"trr\", \"tlr\", found {}",
                    quote(other)
                ),
            ))
        }
    };

    let raw_shape = meta(m, "input_shape")?;
    let expected_shape = "a JSON list of positive integers such as \"[8, 40]\"";
    let value: serde_json::Value = serde_json::from_str(raw_shape)
        .map_err(|_| invalid_meta("input_shape", expected_shape, raw_shape))?;
    let list = value
        .as_array()
        .ok_or_else(|| invalid_meta("input_shape", expected_shape, raw_shape))?;
    if list.is_empty() {
        return Err(invalid_meta("input_shape", "at least one mode", raw_shape));
    }
    if list.len() > MAX_MODES {
        return Err(too_large(
            Some("input_shape"),
            "metadata `input_shape`: number of modes",
            MAX_MODES,
            list.len(),
        ));
    }
    let mut input_shape = Vec::with_capacity(list.len());
    let mut n_inputs: usize = 1;
    for v in list {
        let d = v
            .as_u64()
            .ok_or_else(|| invalid_meta("input_shape", expected_shape, raw_shape))?;
        if d == 0 {
            return Err(invalid_meta(
                "input_shape",
                "positive dimensions (no zero dims)",
                raw_shape,
            ));
        }
        let d = usize::try_from(d)
            .ok()
            .filter(|&d| d <= MAX_INPUTS)
            .ok_or_else(|| {
                too_large(
                    Some("input_shape"),
                    "metadata `input_shape`: a dimension",
                    MAX_INPUTS,
                    d,
                )
            })?;
        n_inputs = n_inputs
            .checked_mul(d)
            .filter(|&p| p <= MAX_INPUTS)
            .ok_or_else(|| {
                too_large(
                    Some("input_shape"),
                    "metadata `input_shape`: number of inputs (product of the dimensions)",
                    MAX_INPUTS,
                    quote(raw_shape),
                )
            })?;
        input_shape.push(d);
    }

    let n_experts = read_count(m, "n_experts", MAX_EXPERTS)?;
    let n_outputs = read_count(m, "n_outputs", MAX_OUTPUTS)?;
    match kind {
        ModelKind::Tme => {
            if n_experts < 1 {
                return Err(invalid_meta(
                    "n_experts",
                    "at least 1 expert for a tme model",
                    "0",
                ));
            }
            if n_outputs < 1 {
                return Err(invalid_meta(
                    "n_outputs",
                    "at least 1 output for a tme model",
                    "0",
                ));
            }
        }
        ModelKind::Trr => {
            if n_experts != 1 {
                return Err(invalid_meta(
                    "n_experts",
                    "\"1\" for a trr model",
                    meta(m, "n_experts")?,
                ));
            }
            if n_outputs < 1 {
                return Err(invalid_meta(
                    "n_outputs",
                    "at least 1 output for a trr model",
                    "0",
                ));
            }
        }
        ModelKind::Tlr => {
            if n_experts < 2 {
                return Err(invalid_meta(
                    "n_experts",
                    "at least 2 classes for a tlr model",
                    meta(m, "n_experts")?,
                ));
            }
            if n_outputs != 0 {
                return Err(invalid_meta(
                    "n_outputs",
                    "\"0\" for a tlr model",
                    meta(m, "n_outputs")?,
                ));
            }
        }
    }
    let columns = dense_columns(kind, n_experts, n_outputs);
    let dense = n_inputs.checked_mul(columns);
    if dense.is_none_or(|e| e > MAX_DENSE_ENTRIES) {
        return Err(too_large(
            None,
            &format!(
                "folded weights (n_inputs {n_inputs} x {columns} columns for n_experts \
                 {n_experts}, n_outputs {n_outputs})"
            ),
            MAX_DENSE_ENTRIES,
            dense.map_or_else(|| "an overflow".to_string(), |e| e.to_string()),
        ));
    }
    Ok(Header {
        kind,
        input_shape,
        n_inputs,
        n_experts,
        n_outputs,
    })
}

/// Number of columns of the folded weight matrix (gate columns first, then experts).
/// The caps keep this far from overflowing (K, D_out <= 256).
pub(crate) fn dense_columns(kind: ModelKind, n_experts: usize, n_outputs: usize) -> usize {
    match kind {
        ModelKind::Tme => n_experts + n_experts * n_outputs,
        ModelKind::Trr => n_outputs,
        ModelKind::Tlr => n_experts,
    }
}

// ---------------------------------------------------------------------------------------
// Tensor names

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TensorId {
    InputMean,
    GateBias,
    GateFactor(usize),
    ExpertBias(usize),
    ExpertFactor(usize, usize),
    ExpertCovariance(usize),
}

/// A canonical decimal index (no sign, no leading zeros).
fn parse_index(s: &str) -> Option<usize> {
    parse_count(s).ok().flatten()
}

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
        _ => None,
    }
}

#[derive(Default)]
struct ExpertSlots<'a> {
    bias: Option<TensorView<'a>>,
    factors: Vec<Option<TensorView<'a>>>,
    covariance: Option<TensorView<'a>>,
}

struct Slots<'a> {
    mean: Option<TensorView<'a>>,
    gate_bias: Option<TensorView<'a>>,
    gate_factors: Vec<Option<TensorView<'a>>>,
    experts: Vec<ExpertSlots<'a>>,
}

fn unexpected(name: &str, why: String) -> Error {
    Error::format(
        K::UnexpectedTensor,
        Some(name.to_string()),
        format!("tensor `{name}`: not part of this model file ({why})"),
    )
}

fn classify_tensors<'a>(st: &SafeTensors<'a>, h: &Header) -> Result<Slots<'a>, Error> {
    let n_modes = h.input_shape.len();
    let has_gate = h.kind != ModelKind::Trr;
    let n_expert_slots = if h.kind == ModelKind::Tlr {
        0
    } else {
        h.n_experts
    };
    let mut slots = Slots {
        mean: None,
        gate_bias: None,
        gate_factors: vec![None; if has_gate { n_modes } else { 0 }],
        experts: (0..n_expert_slots)
            .map(|_| ExpertSlots {
                factors: vec![None; n_modes],
                ..ExpertSlots::default()
            })
            .collect(),
    };
    let mut tensors: Vec<(&str, TensorView<'a>)> = st.iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(b.0));
    let mut total_elements: usize = 0;
    for (name, view) in tensors {
        let id = parse_name(name).ok_or_else(|| {
            unexpected(
                name,
                "format v1 defines `input.mean`, `gate.bias`, `gate.factor.{d}`, \
                 `expert.{k}.bias`, `expert.{k}.factor.{d}`, `expert.{k}.covariance`"
                    .to_string(),
            )
        })?;
        let kind = h.kind;
        let expert_index = |k: usize| -> Result<usize, Error> {
            if kind == ModelKind::Tlr {
                return Err(unexpected(name, "a tlr model has no experts".to_string()));
            }
            if k >= h.n_experts {
                return Err(Error::format(
                    K::ExpertCount,
                    Some(name.to_string()),
                    format!(
                        "tensor `{name}`: expected experts numbered 0..={} (metadata \
                         `n_experts` = {}), found expert {k}",
                        h.n_experts - 1,
                        h.n_experts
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
                        h.input_shape,
                        n_modes - 1
                    ),
                ));
            }
            Ok(d)
        };
        let no_gate = || unexpected(name, "a trr model has no gate".to_string());
        let slot: &mut Option<TensorView<'a>> = match id {
            TensorId::InputMean => &mut slots.mean,
            TensorId::GateBias if has_gate => &mut slots.gate_bias,
            TensorId::GateFactor(d) if has_gate => {
                let d = mode_index(d)?;
                &mut slots.gate_factors[d]
            }
            TensorId::GateBias | TensorId::GateFactor(_) => return Err(no_gate()),
            TensorId::ExpertBias(k) => &mut slots.experts[expert_index(k)?].bias,
            TensorId::ExpertFactor(k, d) => {
                let k = expert_index(k)?;
                let d = mode_index(d)?;
                &mut slots.experts[k].factors[d]
            }
            TensorId::ExpertCovariance(k) => &mut slots.experts[expert_index(k)?].covariance,
        };
        if view.dtype() != Dtype::F64 {
            return Err(Error::format(
                K::Dtype,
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
    Ok(slots)
}

// ---------------------------------------------------------------------------------------
// Tensor values

fn missing(name: &str, why: &str) -> Error {
    Error::format(
        K::MissingTensor,
        Some(name.to_string()),
        format!("tensor `{name}`: expected in a {why}, found none"),
    )
}

fn shape_error(kind: K, name: &str, expected: String, found: &[usize]) -> Error {
    Error::format(
        kind,
        Some(name.to_string()),
        format!("tensor `{name}`: expected shape {expected}, found {found:?}"),
    )
}

/// Decodes little-endian f64 values, rejecting NaN and infinities.
fn decode(name: &str, view: &TensorView<'_>) -> Result<Vec<f64>, Error> {
    let bytes = view.data();
    let mut out = Vec::with_capacity(bytes.len() / 8);
    for (i, chunk) in bytes.chunks_exact(8).enumerate() {
        let mut b = [0u8; 8];
        b.copy_from_slice(chunk);
        let v = f64::from_le_bytes(b);
        if !v.is_finite() {
            let mut index = vec![0usize; view.shape().len()];
            let mut rest = i;
            for (slot, &dim) in index.iter_mut().zip(view.shape()).rev() {
                if dim > 0 {
                    *slot = rest % dim;
                    rest /= dim;
                }
            }
            return Err(Error::format(
                K::NonFinite,
                Some(name.to_string()),
                format!(
                    "tensor `{name}`: expected finite values, found {v} at element {i} \
                     (index {index:?})"
                ),
            ));
        }
        out.push(v);
    }
    Ok(out)
}

/// Checks and decodes the factors `{prefix}.factor.{d}` of one CP tensor group of
/// shape (leading, R, I_d); a wrong leading dimension is reported as `lead_kind`.
fn read_factors(
    prefix: &str,
    views: &[Option<TensorView<'_>>],
    input_shape: &[usize],
    leading: usize,
    lead_kind: K,
    lead_note: &str,
    why: &str,
) -> Result<CpFactors, Error> {
    let mut rank = 0usize;
    let mut factors = Vec::with_capacity(input_shape.len());
    for (d, (view, &dim)) in views.iter().zip(input_shape).enumerate() {
        let name = format!("{prefix}.factor.{d}");
        let view = view.as_ref().ok_or_else(|| missing(&name, why))?;
        let shape = view.shape();
        let expected_text = if d == 0 {
            format!("[{leading}, R, {dim}] with rank R >= 1")
        } else {
            format!("[{leading}, {rank}, {dim}] (rank {rank}, as in `{prefix}.factor.0`)")
        };
        if shape.len() != 3 || shape[2] != dim {
            return Err(shape_error(K::Shape, &name, expected_text, shape));
        }
        if shape[0] != leading {
            return Err(shape_error(
                lead_kind,
                &name,
                format!("{expected_text} ({lead_note})"),
                shape,
            ));
        }
        if d == 0 {
            rank = shape[1];
            if rank == 0 {
                return Err(shape_error(K::Shape, &name, expected_text, shape));
            }
            if rank > MAX_RANK {
                return Err(too_large(
                    Some(&name),
                    &format!("tensor `{name}`: rank"),
                    MAX_RANK,
                    rank,
                ));
            }
        } else if shape[1] != rank {
            return Err(shape_error(K::RankMismatch, &name, expected_text, shape));
        }
        factors.push(decode(&name, view)?);
    }
    Ok(CpFactors::new(leading, rank, input_shape.to_vec(), factors))
}

fn read_vector(
    name: &str,
    view: Option<&TensorView<'_>>,
    len: usize,
    lead_kind: K,
    note: &str,
    why: &str,
) -> Result<Vec<f64>, Error> {
    let view = view.ok_or_else(|| missing(name, why))?;
    let shape = view.shape();
    if shape.len() != 1 {
        return Err(shape_error(K::Shape, name, format!("[{len}]"), shape));
    }
    if shape[0] != len {
        return Err(shape_error(
            lead_kind,
            name,
            format!("[{len}] ({note})"),
            shape,
        ));
    }
    decode(name, view)
}

fn read_covariance(name: &str, view: &TensorView<'_>, n: usize) -> Result<Vec<f64>, Error> {
    let shape = view.shape();
    if shape != [n, n] {
        return Err(shape_error(
            K::Shape,
            name,
            format!("[{n}, {n}] (n_outputs x n_outputs)"),
            shape,
        ));
    }
    let mut s = decode(name, view)?;
    let scale = s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..n {
        for j in (i + 1)..n {
            let (a, b) = (s[i * n + j], s[j * n + i]);
            if (a - b).abs() > SYMMETRY_RTOL * scale {
                return Err(Error::format(
                    K::Covariance,
                    Some(name.to_string()),
                    format!(
                        "tensor `{name}`: expected a symmetric matrix (relative tolerance \
                         {SYMMETRY_RTOL:e}), found entry [{i}, {j}] = {a} but [{j}, {i}] = {b}"
                    ),
                ));
            }
            // Store the exact symmetric part, so later sums stay symmetric. Halving
            // first: a + b overflows for entries near f64::MAX.
            let mid = 0.5 * a + 0.5 * b;
            s[i * n + j] = mid;
            s[j * n + i] = mid;
        }
    }
    if !is_positive_definite(&s, n, scale) {
        return Err(Error::format(
            K::Covariance,
            Some(name.to_string()),
            format!(
                "tensor `{name}`: expected a positive definite matrix, found one whose \
                 Cholesky factorization fails or has a pivot below n * eps of its largest \
                 entry (singular to working precision)"
            ),
        ));
    }
    Ok(s)
}

/// Whether the symmetric `n x n` matrix `s` (row-major, largest absolute entry `scale`)
/// is numerically positive definite: the Cholesky factorization of `s / scale` succeeds
/// and every pivot (the square of a diagonal entry of its factor) exceeds `n * eps`.
///
/// - Dividing by the scale first makes the verdict the same for `2^k * s` at every
///   power of two that keeps the entries normal: the factorization of `s` itself
///   overflows above about 1e154 and underflows below 1e-154.
/// - The margin `n * eps` is the numerical-rank tolerance of LAPACK and
///   `numpy.linalg.matrix_rank` (largest singular value x size x eps): a matrix whose
///   smallest pivot is below it is singular to working precision, and whether its
///   factorization succeeds depends on the rounding of its last bits.
pub(crate) fn is_positive_definite(s: &[f64], n: usize, scale: f64) -> bool {
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    let scaled: Vec<f64> = s.iter().map(|v| v / scale).collect();
    let matrix = nalgebra::DMatrix::from_row_slice(n, n, &scaled);
    let margin = n as f64 * f64::EPSILON;
    match matrix.cholesky() {
        None => false,
        Some(c) => {
            let l = c.l_dirty();
            (0..n).all(|i| {
                let d = l[(i, i)];
                d.is_finite() && d * d > margin
            })
        }
    }
}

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
fn check_load_work(
    h: &Header,
    gate_rank: Option<usize>,
    expert_ranks: &[usize],
    n_covariances: usize,
) -> Result<(), Error> {
    let n = h.n_outputs as u64;
    let mut work = (n_covariances as u64).saturating_mul(n.saturating_mul(n).saturating_mul(n) / 3);
    if let Some(rank) = gate_rank {
        work = work.saturating_add(fold_work(&h.input_shape, h.n_experts, rank));
    }
    for &rank in expert_ranks {
        work = work.saturating_add(fold_work(&h.input_shape, h.n_outputs, rank));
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
    let h = read_header(&metadata)?;
    let needs_gate = kind != ModelKind::Trr;
    let n_expert_tensors = if kind == ModelKind::Tlr { 0 } else { n_experts };
    if needs_gate != gate_rank.is_some() || expert_ranks.len() != n_expert_tensors {
        return Err(Error::format(
            K::InvalidMetadata,
            None,
            format!(
                "model sizes: a {kind} model with {n_experts} expert(s) has {} gate rank and                  {n_expert_tensors} expert rank(s), found {} and {}",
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
    let mut elements = h.n_inputs;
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
    check_load_work(&h, gate_rank, expert_ranks, n_covariances)
}

fn build(h: &Header, slots: Slots<'_>) -> Result<ModelFile, Error> {
    let kind_name = h.kind.as_str();
    let why = format!("{kind_name} model");
    let input_mean = match &slots.mean {
        None => None,
        Some(view) => {
            if view.shape() != h.input_shape.as_slice() {
                return Err(shape_error(
                    K::Shape,
                    "input.mean",
                    format!("{:?} (input_shape)", h.input_shape),
                    view.shape(),
                ));
            }
            Some(decode("input.mean", view)?)
        }
    };

    // Check every shape and rank (cheap) before the load-work cap, and that before
    // the expensive covariance factorizations.
    let mut n_covariances = 0usize;
    let gate = if h.kind == ModelKind::Trr {
        None
    } else {
        let note = format!("n_experts = {}", h.n_experts);
        let bias = read_vector(
            "gate.bias",
            slots.gate_bias.as_ref(),
            h.n_experts,
            K::ExpertCount,
            &note,
            &why,
        )?;
        let factors = read_factors(
            "gate",
            &slots.gate_factors,
            &h.input_shape,
            h.n_experts,
            K::ExpertCount,
            &note,
            &why,
        )?;
        Some(Gate::new(bias, factors))
    };

    let mut pending = Vec::with_capacity(slots.experts.len());
    for (k, ex) in slots.experts.iter().enumerate() {
        let note = format!("n_outputs = {}", h.n_outputs);
        let bias = read_vector(
            &format!("expert.{k}.bias"),
            ex.bias.as_ref(),
            h.n_outputs,
            K::Shape,
            &note,
            &why,
        )?;
        let factors = read_factors(
            &format!("expert.{k}"),
            &ex.factors,
            &h.input_shape,
            h.n_outputs,
            K::Shape,
            &note,
            &why,
        )?;
        let name = format!("expert.{k}.covariance");
        match (&ex.covariance, h.kind) {
            (None, ModelKind::Tme) => return Err(missing(&name, &why)),
            (Some(view), _) => {
                if view.shape() != [h.n_outputs, h.n_outputs] {
                    return Err(shape_error(
                        K::Shape,
                        &name,
                        format!("[{0}, {0}] (n_outputs x n_outputs)", h.n_outputs),
                        view.shape(),
                    ));
                }
                n_covariances += 1;
            }
            (None, _) => {}
        }
        pending.push((bias, factors));
    }
    let expert_ranks: Vec<usize> = pending.iter().map(|(_, f)| f.rank()).collect();
    check_load_work(
        h,
        gate.as_ref().map(Gate::rank),
        &expert_ranks,
        n_covariances,
    )?;

    let mut experts = Vec::with_capacity(pending.len());
    for (k, (bias, factors)) in pending.into_iter().enumerate() {
        let name = format!("expert.{k}.covariance");
        let covariance = match &slots.experts[k].covariance {
            Some(view) => Some(read_covariance(&name, view, h.n_outputs)?),
            None => None,
        };
        experts.push(Expert::new(bias, factors, covariance));
    }

    Ok(ModelFile {
        kind: h.kind,
        input_shape: h.input_shape.clone(),
        n_inputs: h.n_inputs,
        n_experts: h.n_experts,
        n_outputs: h.n_outputs,
        input_mean,
        gate,
        experts,
        metadata: BTreeMap::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!(parse_name("expert.01.bias"), None);
        assert_eq!(parse_name("expert.-1.bias"), None);
        assert_eq!(parse_name("expert.1.bias.x"), None);
        assert_eq!(parse_name("gate.factor."), None);
        assert_eq!(parse_name("expert.99999999999999999999999.bias"), None);
        assert_eq!(parse_name(""), None);
    }

    #[test]
    fn counts_are_canonical_decimals() {
        assert_eq!(parse_count("0"), Ok(Some(0)));
        assert_eq!(parse_count("42"), Ok(Some(42)));
        assert_eq!(parse_count("042"), Err(()));
        assert_eq!(parse_count("+4"), Err(()));
        assert_eq!(parse_count(" 4"), Err(()));
        assert_eq!(parse_count(""), Err(()));
        assert_eq!(parse_count("99999999999999999999999999"), Ok(None));
    }

    #[test]
    fn envelope_rejects_short_and_oversized_headers() {
        assert_eq!(
            check_envelope(&[1, 2, 3]).unwrap_err().format_kind(),
            Some(K::Truncated)
        );
        let mut huge = (u64::MAX).to_le_bytes().to_vec();
        huge.extend_from_slice(b"{}");
        assert_eq!(
            check_envelope(&huge).unwrap_err().format_kind(),
            Some(K::HeaderTooLarge)
        );
        let mut long = 100u64.to_le_bytes().to_vec();
        long.extend_from_slice(b"{}");
        assert_eq!(
            check_envelope(&long).unwrap_err().format_kind(),
            Some(K::HeaderLength)
        );
    }

    #[test]
    fn quote_shortens_long_values() {
        let q = quote(&"x".repeat(1000));
        assert!(q.len() < 80, "{q}");
        assert!(q.ends_with("..."));
    }

    #[test]
    fn fold_work_counts_kron_building() {
        // [8, 40]: 8 + 320 to build, 320 to accumulate, per rank and column.
        assert_eq!(fold_work(&[8, 40], 1, 1), 8 + 320 + 320);
        assert_eq!(fold_work(&[8, 40], 42, 2), 2 * 42 * 648);
    }
}
