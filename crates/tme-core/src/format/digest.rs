//! The integrity digest (docs/format.md, "Digest"): a SHA-256 of every tensor and
//! every metadata entry but `digest` itself, recorded by the writer as metadata
//! `digest` = `"sha256:"` and 64 lowercase hexadecimal digits, and checked here before
//! any value is looked at. A file without the key (written before the digest existed)
//! is read as before; a file with it must match.

use std::collections::HashMap;

use safetensors::SafeTensors;
use sha2::{Digest, Sha256};

use super::messages::invalid_meta;
use crate::error::{Error, FormatErrorKind as Kind};

/// The metadata key that holds the digest.
pub(crate) const DIGEST_KEY: &str = "digest";
/// What the hashed message starts with: names this definition of the digest, so a
/// later one cannot be mistaken for it.
const DOMAIN: &[u8] = b"tme-digest-1";
const PREFIX: &str = "sha256:";

/// Feeds a length-prefixed byte string: every field is framed, so no two different
/// contents give the same message.
fn field(h: &mut Sha256, bytes: &[u8]) {
    h.update((bytes.len() as u64).to_le_bytes());
    h.update(bytes);
}

/// The digest of a parsed file's content, as `"sha256:<hex>"`.
pub(super) fn compute(st: &SafeTensors<'_>, metadata: &HashMap<String, String>) -> String {
    let mut h = Sha256::new();
    h.update(DOMAIN);
    let mut tensors = st.tensors();
    // Sorted by the bytes of the name (str's order), not by the order of the data.
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    h.update((tensors.len() as u64).to_le_bytes());
    for (name, view) in &tensors {
        field(&mut h, name.as_bytes());
        field(&mut h, view.dtype().to_string().as_bytes());
        h.update((view.shape().len() as u64).to_le_bytes());
        for &d in view.shape() {
            h.update((d as u64).to_le_bytes());
        }
        field(&mut h, view.data());
    }
    let mut entries: Vec<(&String, &String)> =
        metadata.iter().filter(|(k, _)| *k != DIGEST_KEY).collect();
    entries.sort();
    h.update((entries.len() as u64).to_le_bytes());
    for (key, value) in entries {
        field(&mut h, key.as_bytes());
        field(&mut h, value.as_bytes());
    }
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    format!("{PREFIX}{hex}")
}

/// Whether `s` is a digest as the writer records it.
fn well_formed(s: &str) -> bool {
    s.strip_prefix(PREFIX).is_some_and(|hex| {
        hex.len() == 64 && hex.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
    })
}

/// Checks the recorded digest, when there is one, against the content.
pub(super) fn check(st: &SafeTensors<'_>, metadata: &HashMap<String, String>) -> Result<(), Error> {
    let Some(recorded) = metadata.get(DIGEST_KEY) else {
        return Ok(());
    };
    if !well_formed(recorded) {
        return Err(invalid_meta(
            DIGEST_KEY,
            "\"sha256:\" and 64 lowercase hexadecimal digits",
            recorded,
        ));
    }
    let computed = compute(st, metadata);
    if computed != *recorded {
        return Err(Error::format(
            Kind::DigestMismatch,
            Some(DIGEST_KEY.to_string()),
            format!(
                "metadata `digest`: the file's tensors and metadata do not match the digest \
                 it records (recorded {recorded}, computed {computed}): the file was changed \
                 or corrupted after it was written"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::well_formed;

    #[test]
    fn only_sha256_with_64_lowercase_hex_digits_is_well_formed() {
        let hex = "0123456789abcdef".repeat(4);
        assert!(well_formed(&format!("sha256:{hex}")));
        assert!(!well_formed(&format!("sha256:{}", hex.to_uppercase())));
        assert!(!well_formed(&format!("sha512:{hex}")));
        assert!(!well_formed(&format!("sha256:{}", &hex[1..])));
        assert!(!well_formed(&format!("sha256:{hex}0")));
        assert!(!well_formed(&hex));
    }
}
