//! The one public error type of the crate, and the sub-kinds of a malformed model file.
//! Every message names the quantity (tensor, metadata key or argument), the expected and the found value.

use std::fmt;
use std::io;
use std::path::PathBuf;

use crate::parts::ModelKind;

/// Everything that can go wrong in this crate.
///
/// Match on the variant to tell a missing file ([`Error::Io`], with the
/// [`std::io::ErrorKind`] kept in [`Error::io_kind`]) from a malformed file
/// ([`Error::Format`], with a [`FormatErrorKind`]) from a caller's mistake
/// ([`Error::Shape`], [`Error::NonFinite`], [`Error::Unsupported`]) from a bad control
/// configuration ([`Error::Config`]).
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read (missing, no permission, ...): a model file given to
    /// [`Model::load`](crate::Model::load) or a control configuration given to
    /// [`ControlConfig::load`](crate::control::ControlConfig::load).
    Io {
        /// The path that was given.
        path: PathBuf,
        /// The underlying I/O error; its [`kind`](std::io::Error::kind) is kept.
        source: io::Error,
    },
    /// A path given as a model file (or a configuration) names something that is not a
    /// regular file: a directory, a FIFO, a device. Nothing was read from it.
    NotAFile {
        /// The path that was given.
        path: PathBuf,
        /// What it is, e.g. `a FIFO`.
        found: &'static str,
    },
    /// The model file is malformed or not a tme model file (format v1).
    Format(FormatError),
    /// A caller passed a sample or an output buffer of the wrong length.
    Shape {
        /// Name of the argument (`x`, `y`, `g`, `cov`, `xs`, `ys`, ...).
        argument: &'static str,
        /// The length that was expected.
        expected: Length,
        /// The length that was found.
        found: usize,
    },
    /// A caller's sample contains NaN or an infinity. Nothing was written to the outputs.
    NonFinite {
        /// Name of the argument (`x` or `xs`).
        argument: &'static str,
        /// Index of the first non-finite element in the argument's slice.
        index: usize,
        /// The offending value (NaN, `inf` or `-inf`).
        value: f64,
    },
    /// Every input was finite but an intermediate result left the floating-point range
    /// (the sample's values are far too large for the model). Nothing was written to
    /// the outputs of a per-sample call.
    Overflow {
        /// The operation that overflowed (`predict`, `predict_f32`, ...).
        operation: &'static str,
    },
    /// The operation does not exist for this kind of model (e.g. a predictive
    /// covariance for a `tlr` classifier).
    Unsupported {
        /// The operation that was asked for.
        operation: &'static str,
        /// The kind of the model it was asked of.
        kind: ModelKind,
        /// Why it is not available.
        reason: &'static str,
    },
    /// A control configuration (see [`control`](crate::control)) is not valid JSON, lacks
    /// a key, has an unknown key, a value of the wrong type or out of its range, or does
    /// not fit the model it is used with. Also returned by the constructors of
    /// [`LowPass`](crate::control::LowPass) for out-of-range arguments.
    Config {
        /// The key as a dotted path into the document (`arm.forward.gain`), or the
        /// argument name for a constructor (`cutoff_hz`); empty for the document as a
        /// whole (a JSON syntax error, a document that is not an object).
        key: String,
        /// What the key must hold, e.g. `a finite number >= 0`.
        expected: String,
        /// What was found, e.g. `-0.5` or `the string "fast"`.
        found: String,
    },
}

/// An expected length, in a [`Error::Shape`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Length {
    /// Exactly this many elements.
    Exactly(usize),
    /// A multiple of this many elements (a batch of rows of this length).
    MultipleOf(usize),
}

impl fmt::Display for Length {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Length::Exactly(n) => write!(f, "length {n}"),
            Length::MultipleOf(n) => write!(f, "a length that is a multiple of {n}"),
        }
    }
}

impl Error {
    /// The [`std::io::ErrorKind`] of an [`Error::Io`] (e.g. `NotFound`), `None` otherwise.
    pub fn io_kind(&self) -> Option<io::ErrorKind> {
        match self {
            Error::Io { source, .. } => Some(source.kind()),
            _ => None,
        }
    }

    /// The [`FormatErrorKind`] of an [`Error::Format`], `None` otherwise.
    pub fn format_kind(&self) -> Option<FormatErrorKind> {
        match self {
            Error::Format(e) => Some(e.kind()),
            _ => None,
        }
    }

    pub(crate) fn format(
        kind: FormatErrorKind,
        subject: impl Into<Option<String>>,
        message: String,
    ) -> Error {
        Error::Format(FormatError {
            kind,
            subject: subject.into(),
            message,
        })
    }

    pub(crate) fn config(
        key: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Error {
        Error::Config {
            key: key.into(),
            expected: expected.into(),
            found: found.into(),
        }
    }

    pub(crate) fn shape(argument: &'static str, expected: usize, found: usize) -> Error {
        Error::Shape {
            argument,
            expected: Length::Exactly(expected),
            found,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Io { path, source } => {
                write!(f, "cannot read `{}`: {source}", path.display())
            }
            Error::NotAFile { path, found } => write!(
                f,
                "`{}`: expected a regular file, found {found}",
                path.display()
            ),
            Error::Format(e) => write!(f, "invalid model file: {e}"),
            Error::Shape {
                argument,
                expected,
                found,
            } => write!(f, "`{argument}`: expected {expected}, found length {found}"),
            Error::NonFinite {
                argument,
                index,
                value,
            } => write!(
                f,
                "`{argument}`: expected finite values, found {value} at index {index}"
            ),
            Error::Overflow { operation } => write!(
                f,
                "{operation}: an intermediate result overflowed although every input was finite \
                 (the sample's values are too large for this model)"
            ),
            Error::Unsupported {
                operation,
                kind,
                reason,
            } => write!(
                f,
                "{operation} is not available for a {kind} model: {reason}"
            ),
            Error::Config {
                key,
                expected,
                found,
            } => {
                if key.is_empty() {
                    write!(
                        f,
                        "control configuration: expected {expected}, found {found}"
                    )
                } else {
                    write!(
                        f,
                        "control configuration `{key}`: expected {expected}, found {found}"
                    )
                }
            }
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            Error::Format(e) => Some(e),
            _ => None,
        }
    }
}

/// What is wrong with a malformed model file; see [`FormatError::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FormatErrorKind {
    /// The file ends before the header or the tensor data it declares.
    Truncated,
    /// The declared header length is larger than the rest of the file.
    HeaderLength,
    /// The declared header length is over [`MAX_HEADER_BYTES`](crate::limits::MAX_HEADER_BYTES).
    HeaderTooLarge,
    /// The header is not UTF-8 JSON describing safetensors tensors.
    InvalidHeader,
    /// Tensor offsets or byte sizes are inconsistent, or bytes trail the last tensor.
    Layout,
    /// A required metadata key is missing (or there is no `__metadata__` at all).
    MissingMetadata,
    /// A metadata value cannot be parsed or is out of its allowed set (e.g. zero dims).
    InvalidMetadata,
    /// `format` is not `"tme"`.
    UnknownFormat,
    /// `format_version` is not `"1"`.
    UnsupportedVersion,
    /// `model` is not one of `"tme"`, `"trr"`, `"tlr"`.
    UnknownModelKind,
    /// A tensor's dtype is not F64.
    Dtype,
    /// A required tensor is missing.
    MissingTensor,
    /// A tensor that format v1 does not define for this model.
    UnexpectedTensor,
    /// A tensor has the wrong shape.
    Shape,
    /// The CP rank of a factor differs from the rank of mode 0 of the same tensor group.
    RankMismatch,
    /// The number of experts or classes in the tensors disagrees with `n_experts`.
    ExpertCount,
    /// A tensor contains NaN or an infinity.
    NonFinite,
    /// A declared size is over one of the caps in [`limits`](crate::limits).
    TooLarge,
    /// A covariance is not symmetric or not positive definite.
    Covariance,
    /// The tensors and metadata do not match the digest the file records.
    DigestMismatch,
    /// A value that must be positive is not (a variance or the threshold of the
    /// novelty score).
    NotPositive,
}

impl FormatErrorKind {
    /// The kind as a snake_case name (`"invalid_metadata"`, `"covariance"`, ...): what
    /// the Python binding puts in `ModelFormatError.kind`, and what the malformed-file
    /// corpus lists for each file.
    pub fn name(self) -> &'static str {
        match self {
            FormatErrorKind::Truncated => "truncated",
            FormatErrorKind::HeaderLength => "header_length",
            FormatErrorKind::HeaderTooLarge => "header_too_large",
            FormatErrorKind::InvalidHeader => "invalid_header",
            FormatErrorKind::Layout => "layout",
            FormatErrorKind::MissingMetadata => "missing_metadata",
            FormatErrorKind::InvalidMetadata => "invalid_metadata",
            FormatErrorKind::UnknownFormat => "unknown_format",
            FormatErrorKind::UnsupportedVersion => "unsupported_version",
            FormatErrorKind::UnknownModelKind => "unknown_model_kind",
            FormatErrorKind::Dtype => "dtype",
            FormatErrorKind::MissingTensor => "missing_tensor",
            FormatErrorKind::UnexpectedTensor => "unexpected_tensor",
            FormatErrorKind::Shape => "shape",
            FormatErrorKind::RankMismatch => "rank_mismatch",
            FormatErrorKind::ExpertCount => "expert_count",
            FormatErrorKind::NonFinite => "non_finite",
            FormatErrorKind::TooLarge => "too_large",
            FormatErrorKind::Covariance => "covariance",
            FormatErrorKind::DigestMismatch => "digest_mismatch",
            FormatErrorKind::NotPositive => "not_positive",
        }
    }
}

/// Details of a malformed model file: a [`FormatErrorKind`], the tensor or metadata
/// key concerned, and a message naming the expected and the found value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatError {
    kind: FormatErrorKind,
    subject: Option<String>,
    message: String,
}

impl FormatError {
    /// Which check failed.
    pub fn kind(&self) -> FormatErrorKind {
        self.kind
    }

    /// The tensor name or metadata key concerned, if the error concerns one.
    pub fn subject(&self) -> Option<&str> {
        self.subject.as_deref()
    }

    /// The full message (the same text as [`Display`](fmt::Display)).
    pub fn message(&self) -> &str {
        &self.message
    }
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for FormatError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_kind_is_kept() {
        let e = Error::Io {
            path: PathBuf::from("nowhere.safetensors"),
            source: io::Error::from(io::ErrorKind::NotFound),
        };
        assert_eq!(e.io_kind(), Some(io::ErrorKind::NotFound));
        assert!(e.to_string().contains("nowhere.safetensors"));
        assert!(std::error::Error::source(&e).is_some());
        assert_eq!(e.format_kind(), None);
    }

    #[test]
    fn shape_message_names_argument_and_lengths() {
        let e = Error::shape("x", 320, 319);
        assert_eq!(e.to_string(), "`x`: expected length 320, found length 319");
        let e = Error::Shape {
            argument: "xs",
            expected: Length::MultipleOf(320),
            found: 321,
        };
        assert!(e.to_string().contains("multiple of 320"));
    }

    #[test]
    fn config_message_names_key_expected_and_found() {
        let e = Error::config("arm.forward.gain", "a finite number >= 0", "-1");
        assert_eq!(
            e.to_string(),
            "control configuration `arm.forward.gain`: expected a finite number >= 0, found -1"
        );
        let e = Error::config("", "a JSON object", "an array");
        assert_eq!(
            e.to_string(),
            "control configuration: expected a JSON object, found an array"
        );
    }

    #[test]
    fn format_error_exposes_kind_and_subject() {
        let e = Error::format(
            FormatErrorKind::Shape,
            Some("gate.bias".to_string()),
            "tensor `gate.bias`: expected shape [2], found [3]".to_string(),
        );
        assert_eq!(e.format_kind(), Some(FormatErrorKind::Shape));
        match &e {
            Error::Format(f) => {
                assert_eq!(f.subject(), Some("gate.bias"));
                assert!(f.message().contains("expected shape [2]"));
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}
