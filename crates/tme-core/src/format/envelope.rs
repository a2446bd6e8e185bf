//! The envelope and byte layout of a file: the 8-byte header length, the header's size
//! against the cap, and the safetensors crate's layout errors, reworded to name the
//! tensor whose offsets are wrong.

use safetensors::tensor::{Dtype, SafeTensorError};

use crate::error::{Error, FormatErrorKind as Kind};
use crate::limits::MAX_HEADER_BYTES;

/// The 8-byte length prefix and the declared header length, before the safetensors
/// crate parses anything.
pub(super) fn check_envelope(bytes: &[u8]) -> Result<(), Error> {
    let Some(prefix) = bytes.first_chunk::<8>() else {
        return Err(Error::format(
            Kind::Truncated,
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
            Kind::HeaderTooLarge,
            None,
            format!("header length: expected at most {MAX_HEADER_BYTES} bytes, found {declared}"),
        ));
    }
    let available = (bytes.len() - 8) as u64;
    if declared > available {
        return Err(Error::format(
            Kind::HeaderLength,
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
pub(super) fn layout_error(e: SafeTensorError, bytes: &[u8]) -> Error {
    match e {
        SafeTensorError::InvalidHeader(u) => Error::format(
            Kind::InvalidHeader,
            None,
            format!("header: expected UTF-8 JSON, found invalid UTF-8 ({u})"),
        ),
        SafeTensorError::InvalidHeaderDeserialization(j) | SafeTensorError::JsonError(j) => {
            Error::format(
                Kind::InvalidHeader,
                None,
                format!("header: expected a safetensors JSON header, found {j}"),
            )
        }
        SafeTensorError::HeaderTooLarge => Error::format(
            Kind::HeaderTooLarge,
            None,
            "header length: larger than the safetensors limit".to_string(),
        ),
        SafeTensorError::HeaderTooSmall => Error::format(
            Kind::Truncated,
            None,
            "file is truncated: shorter than the 8-byte header length".to_string(),
        ),
        SafeTensorError::InvalidHeaderLength => Error::format(
            Kind::HeaderLength,
            None,
            "header length: larger than the file".to_string(),
        ),
        other => diagnose_layout(bytes).unwrap_or_else(|| {
            Error::format(
                Kind::Layout,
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
                Kind::Layout,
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
                    Kind::Layout,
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
                    Kind::Layout,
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
            Kind::Truncated,
            None,
            format!(
                "file is truncated: the header declares {declared_total} bytes in all, found {found}"
            ),
        ))
    } else if declared_total < found {
        Some(Error::format(
            Kind::Layout,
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

#[cfg(test)]
mod tests {
    use super::check_envelope;
    use crate::error::FormatErrorKind as Kind;

    #[test]
    fn envelope_rejects_short_and_oversized_headers() {
        assert_eq!(
            check_envelope(&[1, 2, 3]).unwrap_err().format_kind(),
            Some(Kind::Truncated)
        );
        let mut huge = (u64::MAX).to_le_bytes().to_vec();
        huge.extend_from_slice(b"{}");
        assert_eq!(
            check_envelope(&huge).unwrap_err().format_kind(),
            Some(Kind::HeaderTooLarge)
        );
        let mut long = 100u64.to_le_bytes().to_vec();
        long.extend_from_slice(b"{}");
        assert_eq!(
            check_envelope(&long).unwrap_err().format_kind(),
            Some(Kind::HeaderLength)
        );
    }
}
