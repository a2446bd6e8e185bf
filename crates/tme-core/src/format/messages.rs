//! The wording of format errors shared by the steps of the reader: each names the
//! tensor or metadata key, the expected and the found value.

use crate::error::{Error, FormatErrorKind as Kind};

/// Shortens a value quoted in a message, so a hostile header cannot make huge messages.
pub(super) fn quote(s: &str) -> String {
    const MAX: usize = 64;
    if s.chars().count() <= MAX {
        format!("{s:?}")
    } else {
        let head: String = s.chars().take(MAX).collect();
        format!("{head:?}...")
    }
}

/// An invalid metadata value.
pub(super) fn invalid_meta(key: &str, expected: &str, found: &str) -> Error {
    meta_error(Kind::InvalidMetadata, key, expected, found)
}

/// A metadata value refused with `kind`: the key, the expected and the found value.
pub(super) fn meta_error(kind: Kind, key: &str, expected: &str, found: &str) -> Error {
    Error::format(
        kind,
        Some(key.to_string()),
        format!(
            "metadata `{key}`: expected {expected}, found {}",
            quote(found)
        ),
    )
}

/// A declared size over a cap.
pub(super) fn too_large(
    subject: Option<&str>,
    what: &str,
    cap: impl std::fmt::Display,
    found: impl std::fmt::Display,
) -> Error {
    Error::format(
        Kind::TooLarge,
        subject.map(str::to_string),
        format!("{what}: expected at most {cap}, found {found}"),
    )
}

/// A required tensor that is not in the file.
pub(super) fn missing(name: &str, why: &str) -> Error {
    Error::format(
        Kind::MissingTensor,
        Some(name.to_string()),
        format!("tensor `{name}`: expected in a {why}, found none"),
    )
}

/// A tensor of the wrong shape, reported as `kind` (a shape, a count, a rank).
pub(super) fn shape_error(kind: Kind, name: &str, expected: String, found: &[usize]) -> Error {
    Error::format(
        kind,
        Some(name.to_string()),
        format!("tensor `{name}`: expected shape {expected}, found {found:?}"),
    )
}

#[cfg(test)]
mod tests {
    use super::quote;

    #[test]
    fn quote_shortens_long_values() {
        let q = quote(&"x".repeat(1000));
        assert!(q.len() < 80, "{q}");
        assert!(q.ends_with("..."));
    }
}
