//! Reading a JSON document key by key, so that every error names the key path, the
//! expected and the found value: the reader of [`ControlConfig`](super::ControlConfig).

use serde_json::{Map, Value};

use crate::error::Error;

/// Largest magnitude of a threshold, gain, limit or posture bound (1e6). A bound this
/// far above any real setting keeps the mapping's arithmetic finite: with values near
/// `f64::MAX` every step would fail (`inf - inf`, `0 * inf`).
pub const MAX_MAGNITUDE: f64 = 1e6;

/// How a value looks in an error message: numbers and literals as written, strings
/// quoted (cut after 40 characters), containers by kind.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".to_string(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => {
            let mut cut: String = s.chars().take(40).collect();
            if cut.len() < s.len() {
                cut.push_str("...");
            }
            format!("the string {cut:?}")
        }
        Value::Array(_) => "an array".to_string(),
        Value::Object(_) => "an object".to_string(),
    }
}

/// A number as an error message shows it (Rust's shortest round-trip form; in
/// exponent form when very large or very small, e.g. `1e30`, `1e-310`).
pub(super) fn num(x: f64) -> String {
    let a = x.abs();
    if a.is_finite() && a != 0.0 && !(1e-6..1e16).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// `path.key`, or `key` at the top.
pub(super) fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// One JSON object being read: its path, its keys, and which keys it may have.
pub(super) struct Object<'a> {
    path: String,
    map: &'a Map<String, Value>,
}

impl<'a> Object<'a> {
    /// `value` as an object with only `allowed` keys.
    pub(super) fn new(
        value: &'a Value,
        path: String,
        allowed: &[&str],
    ) -> Result<Object<'a>, Error> {
        let Value::Object(map) = value else {
            let what = if path.is_empty() {
                "a JSON object (the configuration document)".to_string()
            } else {
                "an object".to_string()
            };
            return Err(Error::config(path, what, describe(value)));
        };
        // serde_json's map iterates in key order (or insertion order with its
        // `preserve_order` feature): the key reported does not depend on hashing.
        if let Some(unknown) = map.keys().find(|k| !allowed.contains(&k.as_str())) {
            let list = allowed
                .iter()
                .map(|k| format!("`{k}`"))
                .collect::<Vec<_>>()
                .join(", ");
            return Err(Error::config(
                join(&path, unknown),
                format!("one of the keys {list}"),
                "an unknown key",
            ));
        }
        Ok(Object { path, map })
    }

    pub(super) fn key(&self, key: &str) -> String {
        join(&self.path, key)
    }

    /// The value of `key`; `None` when absent or `null`.
    pub(super) fn get(&self, key: &str) -> Option<&'a Value> {
        match self.map.get(key) {
            None | Some(Value::Null) => None,
            Some(v) => Some(v),
        }
    }

    fn required(&self, key: &str, expected: &str) -> Result<&'a Value, Error> {
        match self.map.get(key) {
            None => Err(Error::config(
                self.key(key),
                expected,
                "no value (missing key)",
            )),
            Some(v) => Ok(v),
        }
    }

    fn number_value(&self, key: &str, v: &Value) -> Result<f64, Error> {
        v.as_f64()
            .ok_or_else(|| Error::config(self.key(key), "a number", describe(v)))
    }

    pub(super) fn number(&self, key: &str) -> Result<f64, Error> {
        let v = self.required(key, "a number")?;
        self.number_value(key, v)
    }

    pub(super) fn number_or(&self, key: &str, default: f64) -> Result<f64, Error> {
        match self.map.get(key) {
            None => Ok(default),
            Some(v) => self.number_value(key, v),
        }
    }

    pub(super) fn object(&self, key: &str, allowed: &[&str]) -> Result<Object<'a>, Error> {
        let v = self.required(key, "an object")?;
        Object::new(v, self.key(key), allowed)
    }

    pub(super) fn index(&self, key: &str) -> Result<usize, Error> {
        const EXPECTED: &str = "a non-negative integer (an index into the model's outputs)";
        let v = self.required(key, EXPECTED)?;
        match v.as_u64().and_then(|i| usize::try_from(i).ok()) {
            Some(i) => Ok(i),
            None => Err(Error::config(self.key(key), EXPECTED, describe(v))),
        }
    }

    pub(super) fn boolean_or(&self, key: &str, default: bool) -> Result<bool, Error> {
        match self.map.get(key) {
            None => Ok(default),
            Some(Value::Bool(b)) => Ok(*b),
            Some(v) => Err(Error::config(self.key(key), "true or false", describe(v))),
        }
    }
}

/// `x` in (0, `MAX_MAGNITUDE`]: an [`Error::Config`] naming `key` otherwise.
pub(super) fn require_positive(key: &str, x: f64) -> Result<(), Error> {
    require_in_range(key, x, x > 0.0 && x <= MAX_MAGNITUDE, "(0")
}

/// `x` in [low, `MAX_MAGNITUDE`].
pub(super) fn require_in(key: &str, x: f64, low: f64) -> Result<(), Error> {
    require_in_range(
        key,
        x,
        x >= low && x <= MAX_MAGNITUDE,
        &format!("[{}", num(low)),
    )
}

fn require_in_range(key: &str, x: f64, ok: bool, from: &str) -> Result<(), Error> {
    if ok {
        return Ok(());
    }
    Err(Error::config(
        key,
        format!("a number in {from}, {}]", num(MAX_MAGNITUDE)),
        num(x),
    ))
}
