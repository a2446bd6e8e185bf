//! The integrity digest (docs/format.md, "Digest"): a sealed file loads, any changed
//! byte of its tensors or metadata is a `DigestMismatch`, a file without a digest is
//! read as before, and the validators behind the digest still run on sealed files.

use tme_core::{content_digest, seal, Error, FormatErrorKind as K, Model, ModelFile};
use tme_testkit::{model_file, Spec};

fn specs() -> Vec<Spec> {
    let tme = Spec::small_tme();
    let trr = Spec {
        kind: "trr",
        n_experts: 1,
        expert_ranks: vec![2],
        trr_covariance: true,
        ..Spec::small_tme()
    };
    let tlr = Spec {
        kind: "tlr",
        n_experts: 3,
        ..Spec::small_tme()
    };
    vec![tme, trr, tlr]
}

fn kind_of(bytes: &[u8]) -> Option<K> {
    match Model::from_bytes(bytes) {
        Err(Error::Format(e)) => Some(e.kind()),
        Err(other) => panic!("expected a format error, got {other:?}"),
        Ok(_) => None,
    }
}

/// Where the tensor data starts: after the 8-byte prefix and the header.
fn data_start(bytes: &[u8]) -> usize {
    8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize
}

#[test]
fn a_sealed_file_records_its_digest_and_loads() {
    for spec in specs() {
        let plain = model_file(&spec).to_bytes();
        let sealed = seal(&plain).unwrap();
        let file = ModelFile::from_bytes(&sealed).unwrap();
        let digest = file.metadata().get("digest").expect("a digest");
        assert_eq!(*digest, content_digest(&plain).unwrap());
        assert_eq!(*digest, content_digest(&sealed).unwrap(), "digest left out");
        // The data section is not touched, and sealing twice changes nothing.
        assert_eq!(sealed[data_start(&sealed)..], plain[data_start(&plain)..]);
        assert_eq!(seal(&sealed).unwrap(), sealed);
        // The same predictions as the unsealed file.
        let (a, b) = (
            Model::from_bytes(&plain).unwrap(),
            Model::from_bytes(&sealed).unwrap(),
        );
        let x: Vec<f64> = (0..a.n_inputs()).map(|i| i as f64 * 0.1).collect();
        let (mut ya, mut yb) = (vec![0.0; a.prediction_len()], vec![0.0; b.prediction_len()]);
        tme_core::Predictor::new(a).predict(&x, &mut ya).unwrap();
        tme_core::Predictor::new(b).predict(&x, &mut yb).unwrap();
        assert_eq!(ya, yb);
    }
}

#[test]
fn every_changed_byte_of_the_tensors_is_a_digest_mismatch() {
    for spec in specs() {
        let sealed = seal(&model_file(&spec).to_bytes()).unwrap();
        for i in data_start(&sealed)..sealed.len() {
            let mut bad = sealed.clone();
            bad[i] ^= 0x01;
            assert_eq!(
                kind_of(&bad),
                Some(K::DigestMismatch),
                "byte {i} of {}",
                spec.kind
            );
        }
    }
}

#[test]
fn zeroed_last_64_bytes_are_refused_naming_the_digest() {
    let sealed = seal(&model_file(&Spec::small_tme()).to_bytes()).unwrap();
    let mut bad = sealed.clone();
    let n = bad.len();
    bad[n - 64..].fill(0);
    let Err(Error::Format(e)) = Model::from_bytes(&bad) else {
        panic!("zeroed bytes loaded");
    };
    assert_eq!(e.kind(), K::DigestMismatch);
    assert_eq!(e.subject(), Some("digest"));
    let msg = e.to_string();
    assert!(msg.contains("do not match the digest"), "{msg}");
    assert!(msg.contains(&content_digest(&sealed).unwrap()), "{msg}");
    // Without the digest, the same zeroed bytes load: what the digest is for.
    let mut plain = model_file(&Spec::small_tme()).to_bytes();
    let n = plain.len();
    plain[n - 64..].fill(0);
    assert!(Model::from_bytes(&plain).is_ok());
}

#[test]
fn a_changed_metadata_value_is_a_digest_mismatch() {
    let mut spec = model_file(&Spec::small_tme());
    let sealed = seal(&spec.to_bytes()).unwrap();
    let digest = ModelFile::from_bytes(&sealed).unwrap().metadata()["digest"].clone();
    for (key, value) in [
        ("params", "{\"lambda\": 0.2}"),
        ("producer", "someone else"),
    ] {
        let mut edited = spec.clone();
        edited.set_meta(key, value).set_meta("digest", &digest);
        assert_eq!(
            kind_of(&edited.to_bytes()),
            Some(K::DigestMismatch),
            "{key}"
        );
    }
    // The header's layout (key order, spacing) is not part of the content.
    spec.set_meta("digest", &digest);
    assert_eq!(kind_of(&spec.to_bytes()), None);
}

#[test]
fn a_malformed_digest_is_invalid_metadata() {
    let good = "0123456789abcdef".repeat(4);
    for value in [
        String::new(),
        good.clone(),
        format!("sha256:{}", good.to_uppercase()),
        format!("md5:{good}"),
        format!("sha256:{}", &good[..63]),
    ] {
        let mut f = model_file(&Spec::small_tme());
        f.set_meta("digest", &value);
        let Err(Error::Format(e)) = Model::from_bytes(&f.to_bytes()) else {
            panic!("{value:?} accepted");
        };
        assert_eq!(e.kind(), K::InvalidMetadata, "{value:?}");
        assert_eq!(e.subject(), Some("digest"));
    }
}

#[test]
fn the_version_is_checked_before_the_digest() {
    let mut f = model_file(&Spec::small_tme());
    f.set_meta("digest", &format!("sha256:{}", "0".repeat(64)));
    f.set_meta("format_version", "2");
    assert_eq!(kind_of(&f.to_bytes()), Some(K::UnsupportedVersion));
}

#[test]
fn validators_behind_the_digest_still_run_on_sealed_files() {
    let mut nan = model_file(&Spec::small_tme());
    nan.set_value("gate.bias", 0, f64::NAN);
    assert_eq!(kind_of(&seal(&nan.to_bytes()).unwrap()), Some(K::NonFinite));
    let mut shape = model_file(&Spec::small_tme());
    shape.set_meta("n_experts", "3");
    assert_eq!(
        kind_of(&seal(&shape.to_bytes()).unwrap()),
        Some(K::ExpertCount)
    );
}

#[test]
fn seal_refuses_what_is_not_a_safetensors_file() {
    for bytes in [&b""[..], &b"\x04\0\0\0\0\0\0\0{}"[..], &[0xff; 16][..]] {
        assert!(matches!(seal(bytes), Err(Error::Format(_))), "{bytes:?}");
        assert!(matches!(content_digest(bytes), Err(Error::Format(_))));
    }
    // A header without `__metadata__`, or with a null one, gains one.
    for header in [
        &br#"{"x":{"dtype":"F64","shape":[1],"data_offsets":[0,8]}}"#[..],
        &br#"{"__metadata__":null,"x":{"dtype":"F64","shape":[1],"data_offsets":[0,8]}}"#[..],
    ] {
        let sealed = seal(&raw_file(header)).unwrap();
        let text = String::from_utf8_lossy(&sealed);
        assert!(
            text.contains("\"__metadata__\":{\"digest\":\"sha256:"),
            "{text}"
        );
        assert_eq!(
            content_digest(&sealed).unwrap(),
            content_digest(&raw_file(header)).unwrap()
        );
    }
}

/// A file of one F64 tensor (1.0) under `header`.
fn raw_file(header: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header);
    out.extend_from_slice(&1.0f64.to_le_bytes());
    out
}
