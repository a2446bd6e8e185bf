//! The required metadata: format, version, model kind, input shape and the counts,
//! checked against each other and against the caps before any tensor is looked at.

use std::collections::HashMap;

use super::messages::{invalid_meta, meta_error, quote, too_large};
use crate::error::{Error, FormatErrorKind as Kind};
use crate::limits::{MAX_DENSE_ENTRIES, MAX_EXPERTS, MAX_INPUTS, MAX_MODES, MAX_OUTPUTS};
use crate::parts::ModelKind;

/// The model the required metadata declares, validated against itself and the caps.
pub(super) struct DeclaredModel {
    pub(super) kind: ModelKind,
    pub(super) input_shape: Vec<usize>,
    /// P, the product of `input_shape`.
    pub(super) n_inputs: usize,
    pub(super) n_experts: usize,
    pub(super) n_outputs: usize,
}

/// The value of a required key.
fn required<'a>(m: &'a HashMap<String, String>, key: &str) -> Result<&'a str, Error> {
    m.get(key).map(String::as_str).ok_or_else(|| {
        Error::format(
            Kind::MissingMetadata,
            Some(key.to_string()),
            format!("metadata `{key}`: expected a string value, found none"),
        )
    })
}

/// The value paired with a required key's string among `choices`; any other string is
/// an error of `kind` (one helper for `format`, `format_version` and `model`).
fn required_choice<T: Copy>(
    m: &HashMap<String, String>,
    key: &str,
    choices: &[(&str, T)],
    kind: Kind,
    expected: &str,
) -> Result<T, Error> {
    let found = required(m, key)?;
    choices
        .iter()
        .find(|(name, _)| *name == found)
        .map(|&(_, value)| value)
        .ok_or_else(|| meta_error(kind, key, expected, found))
}

/// A decimal count as written by `str(int)`: digits only, no sign, no leading zeros.
/// `Ok(None)` means all digits but too large for `usize`.
pub(super) fn parse_count(s: &str) -> Result<Option<usize>, ()> {
    let canonical =
        !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) && (s == "0" || !s.starts_with('0'));
    if !canonical {
        return Err(());
    }
    Ok(s.parse::<usize>().ok())
}

fn read_count(m: &HashMap<String, String>, key: &str, cap: usize) -> Result<usize, Error> {
    let raw = required(m, key)?;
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

/// Checks `format` and `format_version`: what the rest of the file is read as.
pub(super) fn check_format(m: &HashMap<String, String>) -> Result<(), Error> {
    required_choice(m, "format", &[("tme", ())], Kind::UnknownFormat, "\"tme\"")?;
    required_choice(
        m,
        "format_version",
        &[("1", ())],
        Kind::UnsupportedVersion,
        "\"1\" (the only version this reader knows)",
    )
}

/// Reads the six required keys (`format`, `format_version`, `model`, `input_shape`,
/// `n_experts`, `n_outputs`) and checks them against each other and the caps.
pub(super) fn read_declared_model(m: &HashMap<String, String>) -> Result<DeclaredModel, Error> {
    check_format(m)?;
    let kind = required_choice(
        m,
        "model",
        &[
            ("tme", ModelKind::Tme),
            ("trr", ModelKind::Trr),
            ("tlr", ModelKind::Tlr),
        ],
        Kind::UnknownModelKind,
        "one of \"tme\", \"trr\", \"tlr\"",
    )?;

    let raw_shape = required(m, "input_shape")?;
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
                    required(m, "n_experts")?,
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
                    required(m, "n_experts")?,
                ));
            }
            if n_outputs != 0 {
                return Err(invalid_meta(
                    "n_outputs",
                    "\"0\" for a tlr model",
                    required(m, "n_outputs")?,
                ));
            }
        }
    }
    let columns = kind.folded_columns(n_experts, n_outputs);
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
    Ok(DeclaredModel {
        kind,
        input_shape,
        n_inputs,
        n_experts,
        n_outputs,
    })
}

#[cfg(test)]
mod tests {
    use super::parse_count;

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
}
