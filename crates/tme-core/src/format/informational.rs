//! The informational metadata of a model file: what the writer records about the fit
//! (`producer`, `params`, `n_iter`, `fit_info`, `classes`, `target_ndim`). Prediction
//! does not need them, but the Python side rebuilds estimators from them, so they are
//! validated here, in the one reader, and a file that one side accepts the other does too.

use std::collections::HashMap;

use serde_json::Value;

use super::header::{parse_count, DeclaredModel};
use super::messages::{invalid_meta, quote};
use crate::error::{Error, FormatErrorKind as Kind};
use crate::parts::ModelKind;

fn json(m: &HashMap<String, String>, key: &str, expected: &str) -> Result<Option<Value>, Error> {
    match m.get(key) {
        None => Ok(None),
        Some(raw) => serde_json::from_str::<Value>(raw)
            .map(Some)
            .map_err(|_| invalid_meta(key, expected, raw)),
    }
}

fn only_for(key: &str, kinds: &str, kind: ModelKind) -> Error {
    Error::format(
        Kind::InvalidMetadata,
        Some(key.to_string()),
        format!("metadata `{key}`: expected only in {kinds} models, found in a {kind} model"),
    )
}

/// Checks every informational key that is present.
pub(super) fn check(m: &HashMap<String, String>, model: &DeclaredModel) -> Result<(), Error> {
    if let Some(raw) = m.get("n_iter") {
        if !matches!(parse_count(raw), Ok(Some(_))) {
            return Err(invalid_meta(
                "n_iter",
                "a non-negative decimal integer",
                raw,
            ));
        }
    }
    let object = "a JSON object";
    if let Some(v) = json(m, "params", object)? {
        if !v.is_object() {
            return Err(invalid_meta("params", object, &m["params"]));
        }
    }
    if let Some(v) = json(m, "fit_info", object)? {
        check_fit_info(&v, &m["fit_info"])?;
    }
    if let Some(raw) = m.get("target_ndim") {
        if model.kind == ModelKind::Tlr {
            return Err(only_for("target_ndim", "trr and tme", model.kind));
        }
        let ok = raw == "2" || (raw == "1" && model.n_outputs == 1);
        if !ok {
            let expected = format!(
                "\"2\", or \"1\" for a model with one output (this one has {})",
                model.n_outputs
            );
            return Err(invalid_meta("target_ndim", &expected, raw));
        }
    }
    if m.contains_key("classes") {
        if model.kind != ModelKind::Tlr {
            return Err(only_for("classes", "tlr", model.kind));
        }
        check_classes(&m["classes"], model.n_experts)?;
    }
    Ok(())
}

fn check_fit_info(v: &Value, raw: &str) -> Result<(), Error> {
    let Some(info) = v.as_object() else {
        return Err(invalid_meta("fit_info", "a JSON object", raw));
    };
    let expected = "a JSON object whose `log_likelihood` is a list of numbers (or null), \
                    `converged` a boolean and `init` a string";
    let ok = info.iter().all(|(key, value)| match key.as_str() {
        "log_likelihood" => value
            .as_array()
            .is_some_and(|xs| xs.iter().all(|x| x.is_number() || x.is_null())),
        "converged" => value.is_boolean(),
        "init" => value.is_string(),
        _ => true,
    });
    if ok {
        Ok(())
    } else {
        Err(invalid_meta("fit_info", expected, raw))
    }
}

/// `classes`: a JSON list of `n_experts` distinct labels, all numbers, all strings or
/// all booleans (so that NumPy gives them one dtype).
fn check_classes(raw: &str, n_classes: usize) -> Result<(), Error> {
    let expected = format!(
        "a JSON list of {n_classes} distinct labels, all numbers, all strings or all booleans"
    );
    let bad = || invalid_meta("classes", &expected, raw);
    let value: Value = serde_json::from_str(raw).map_err(|_| bad())?;
    let list = value.as_array().ok_or_else(bad)?;
    if list.len() != n_classes {
        return Err(Error::format(
            Kind::InvalidMetadata,
            Some("classes".to_string()),
            format!(
                "metadata `classes`: expected {n_classes} labels (metadata `n_experts`), \
                 found {} in {}",
                list.len(),
                quote(raw)
            ),
        ));
    }
    let same_type = list.iter().all(Value::is_number)
        || list.iter().all(Value::is_string)
        || list.iter().all(Value::is_boolean);
    if !same_type {
        return Err(bad());
    }
    // Distinct as JSON values (n <= MAX_EXPERTS, so the quadratic check is cheap). Two
    // numbers that differ only in form (1 and 1.0) are the same label.
    for (i, a) in list.iter().enumerate() {
        for b in &list[..i] {
            let same = match (a.as_f64(), b.as_f64()) {
                (Some(x), Some(y)) if a.is_f64() || b.is_f64() => x == y,
                _ => a == b,
            };
            if same {
                return Err(Error::format(
                    Kind::InvalidMetadata,
                    Some("classes".to_string()),
                    format!(
                        "metadata `classes`: expected distinct labels, found {a} twice in {}",
                        quote(raw)
                    ),
                ));
            }
        }
    }
    Ok(())
}
