//! One test per class of malformed model file. Each builds a valid file (or hand-made
//! bytes) with one defect and asserts the exact error kind, the tensor or key named,
//! and that the message gives the expected and the found value.

use tme_core::{limits, Error, FormatError, FormatErrorKind as K, Model, ModelKind};
use tme_testkit::{f32_tensor, f64_tensor, model_file, FileSpec, Spec, Tensor};

/// The reference file: tme, input [2, 3], K = 2, D_out = 2, gate rank 2, expert ranks 1 and 2.
fn base() -> FileSpec {
    model_file(&Spec::small_tme())
}

fn spec(kind: &'static str) -> Spec {
    Spec {
        kind,
        n_experts: if kind == "trr" { 1 } else { 2 },
        expert_ranks: if kind == "trr" { vec![2] } else { vec![1, 2] },
        ..Spec::small_tme()
    }
}

fn format_error(bytes: &[u8]) -> FormatError {
    match Model::from_bytes(bytes) {
        Err(Error::Format(e)) => e,
        Err(other) => panic!("expected a format error, got {other:?}"),
        Ok(m) => panic!("expected a format error, got a model {m:?}"),
    }
}

/// Asserts the kind, the subject, and that the message contains every fragment.
fn expect(bytes: &[u8], kind: K, subject: Option<&str>, fragments: &[&str]) {
    let e = format_error(bytes);
    let msg = e.to_string();
    assert_eq!(e.kind(), kind, "kind of {msg:?}");
    assert_eq!(e.subject(), subject, "subject of {msg:?}");
    for f in fragments {
        assert!(msg.contains(f), "message {msg:?} lacks {f:?}");
    }
    // The top-level error says it is a model file problem and keeps the message.
    let top = Error::Format(e.clone()).to_string();
    assert!(top.contains(&msg));
    assert_eq!(Error::Format(e).format_kind(), Some(kind));
}

/// For each tensor, asserts that `file` with it in place of its namesake fails with
/// `kind`, naming the tensor, and with every fragment in the message.
fn expect_replaced(file: &FileSpec, kind: K, cases: &[(Tensor, &[&str])]) {
    for (tensor, fragments) in cases {
        let mut f = file.clone();
        f.replace(tensor.clone());
        expect(&f.to_bytes(), kind, Some(&tensor.name), fragments);
    }
}

/// As [`expect_replaced`], for tensors added to `file`.
fn expect_pushed(file: &FileSpec, kind: K, cases: &[(Tensor, &[&str])]) {
    for (tensor, fragments) in cases {
        let mut f = file.clone();
        f.push(tensor.clone());
        expect(&f.to_bytes(), kind, Some(&tensor.name), fragments);
    }
}

/// For each (tensor, element, value), asserts that the reference file with that
/// element set fails as non-finite, naming the tensor, with every fragment.
fn expect_non_finite(cases: &[(&str, usize, f64, &[&str])]) {
    for &(name, index, value, fragments) in cases {
        let mut f = base();
        f.set_value(name, index, value);
        expect(&f.to_bytes(), K::NonFinite, Some(name), fragments);
    }
}

/// A metadata edit and the error it gives: key, value, kind, subject, fragments.
type MetaCase<'a> = (&'a str, &'a str, K, Option<&'a str>, &'a [&'a str]);

/// For each (key, value, kind, subject, fragments), asserts that `file` with the
/// metadata `key` set to `value` fails with that kind, subject and fragments.
fn expect_meta(file: &FileSpec, cases: &[MetaCase]) {
    for &(key, value, kind, subject, fragments) in cases {
        let mut f = file.clone();
        f.set_meta(key, value);
        expect(&f.to_bytes(), kind, subject, fragments);
    }
}

/// Raw safetensors bytes: length prefix, header text, data.
fn raw(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// A hand-made trr file: the metadata [`META`], then `tensors` (header entries) over
/// `data_len` zero bytes.
fn trr_raw(tensors: &str, data_len: usize) -> Vec<u8> {
    raw(&format!("{{{META},{tensors}}}"), &vec![0u8; data_len])
}

const META: &str = r#""__metadata__":{"format":"tme","format_version":"1","model":"trr","input_shape":"[3]","n_experts":"1","n_outputs":"1"}"#;

#[test]
fn the_reference_file_is_valid() {
    let model = Model::from_bytes(&base().to_bytes()).unwrap();
    assert_eq!(model.kind(), ModelKind::Tme);
    assert_eq!(model.input_shape(), &[2, 3]);
    assert_eq!(
        (model.n_inputs(), model.n_experts(), model.n_outputs()),
        (6, 2, 2)
    );
    assert_eq!(model.gate_rank(), Some(2));
    assert_eq!(model.expert_ranks(), vec![1, 2]);
    assert_eq!(model.n_columns(), 2 + 2 * 2);
    assert!(model.has_predictive_covariance());
    let cov = model.covariance(1).unwrap();
    assert_eq!(cov.len(), 4);
    assert_eq!(cov[1], cov[2]);
    assert!(model.covariance(2).is_none());
    // The CP factors are kept exactly as written.
    let file = base();
    assert_eq!(
        model.gate().unwrap().factors().factor(1).unwrap(),
        file.values("gate.factor.1")
    );
    assert_eq!(
        model.experts()[1].factors().factor(0).unwrap(),
        file.values("expert.1.factor.0")
    );
    assert_eq!(model.experts()[0].bias(), file.values("expert.0.bias"));
    assert_eq!(model.input_mean().unwrap(), file.values("input.mean"));
    // The hand-made trr header used below is valid too.
    let m = Model::from_bytes(&trr_raw(
        r#""expert.0.bias":{"dtype":"F64","shape":[1],"data_offsets":[0,8]},"expert.0.factor.0":{"dtype":"F64","shape":[1,1,3],"data_offsets":[8,32]}"#,
        32,
    ))
    .unwrap();
    assert_eq!(m.kind(), ModelKind::Trr);
    assert!(!m.has_predictive_covariance());
}

#[test]
fn truncated_file() {
    let bytes = base().to_bytes();
    let cut = &bytes[..bytes.len() - 5];
    expect(
        cut,
        K::Truncated,
        None,
        &[
            "truncated",
            &bytes.len().to_string(),
            &cut.len().to_string(),
        ],
    );
    expect(&[], K::Truncated, None, &["at least 8 bytes", "found 0"]);
    expect(&bytes[..7], K::Truncated, None, &["found 7"]);
}

#[test]
fn trailing_bytes_are_a_layout_error() {
    let mut bytes = base().to_bytes();
    let n = bytes.len();
    bytes.extend_from_slice(&[0u8; 8]);
    expect(
        &bytes,
        K::Layout,
        None,
        &["trailing", &n.to_string(), &(n + 8).to_string()],
    );
}

#[test]
fn garbage_header() {
    expect(
        &raw("this is not JSON", &[]),
        K::InvalidHeader,
        None,
        &["expected a safetensors JSON header"],
    );
    expect(
        &raw(r#"{"a": 1}"#, &[]),
        K::InvalidHeader,
        None,
        &["header"],
    );
    expect(&raw("[1, 2, 3]", &[]), K::InvalidHeader, None, &["header"]);
    let mut bytes = 4u64.to_le_bytes().to_vec();
    bytes.extend_from_slice(&[0xff, 0xfe, 0xfd, 0xfc]);
    expect(&bytes, K::InvalidHeader, None, &["UTF-8"]);
    // Random bytes after a plausible prefix.
    let mut bytes = 16u64.to_le_bytes().to_vec();
    bytes.extend((0u8..16).map(|i| i.wrapping_mul(37)));
    assert_eq!(format_error(&bytes).kind(), K::InvalidHeader);
}

#[test]
fn header_length_larger_than_the_file() {
    let mut bytes = base().to_bytes();
    let rest = bytes.len() - 8;
    let declared = rest as u64 + 100;
    bytes[..8].copy_from_slice(&declared.to_le_bytes());
    expect(
        &bytes,
        K::HeaderLength,
        None,
        &[&declared.to_string(), &rest.to_string()],
    );
}

#[test]
fn header_over_the_cap() {
    let mut bytes = (limits::MAX_HEADER_BYTES as u64 + 1).to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{}");
    expect(
        &bytes,
        K::HeaderTooLarge,
        None,
        &[
            &limits::MAX_HEADER_BYTES.to_string(),
            &(limits::MAX_HEADER_BYTES + 1).to_string(),
        ],
    );
    let mut bytes = u64::MAX.to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{}");
    expect(&bytes, K::HeaderTooLarge, None, &[&u64::MAX.to_string()]);
}

#[test]
fn wrong_dtype() {
    expect_replaced(
        &base(),
        K::Dtype,
        &[
            (
                f32_tensor("expert.0.bias", &[2], &[1.0, 2.0]),
                &["`expert.0.bias`", "expected dtype F64", "found F32"],
            ),
            (f32_tensor("input.mean", &[2, 3], &[0.0; 6]), &["found F32"]),
        ],
    );
}

#[test]
fn missing_tensor() {
    for name in [
        "gate.bias",
        "gate.factor.1",
        "expert.1.factor.1",
        "expert.0.bias",
        "expert.1.covariance",
    ] {
        let mut f = base();
        f.remove_tensor(name);
        expect(
            &f.to_bytes(),
            K::MissingTensor,
            Some(name),
            &[
                &format!("`{name}`"),
                "expected in a tme model",
                "found none",
            ],
        );
    }
    let mut f = model_file(&spec("trr"));
    f.remove_tensor("expert.0.factor.0");
    expect(
        &f.to_bytes(),
        K::MissingTensor,
        Some("expert.0.factor.0"),
        &["trr model"],
    );
    let mut f = model_file(&spec("tlr"));
    f.remove_tensor("gate.factor.0");
    expect(
        &f.to_bytes(),
        K::MissingTensor,
        Some("gate.factor.0"),
        &["tlr model"],
    );
}

#[test]
fn unexpected_tensor() {
    expect_pushed(
        &base(),
        K::UnexpectedTensor,
        &[
            (
                f64_tensor("gate.factor.2", &[2, 2, 4], &[0.0; 16]),
                &[
                    "`gate.factor.2`",
                    "input_shape [2, 3] has 2 mode(s)",
                    "0..=1",
                ],
            ),
            (
                f64_tensor("expert.0.factor.2", &[2, 1, 1], &[0.0; 2]),
                &["2 mode(s)"],
            ),
            (
                f64_tensor("decoder.weight", &[1], &[0.0]),
                &["`decoder.weight`", "format v1 defines"],
            ),
            (
                f64_tensor("expert.01.bias", &[2], &[0.0; 2]),
                &["format v1 defines"],
            ),
        ],
    );
    // A gate in a trr file, experts in a tlr file.
    expect_pushed(
        &model_file(&spec("trr")),
        K::UnexpectedTensor,
        &[(
            f64_tensor("gate.bias", &[1], &[0.0]),
            &["a trr model has no gate"],
        )],
    );
    expect_pushed(
        &model_file(&spec("tlr")),
        K::UnexpectedTensor,
        &[
            (
                f64_tensor("expert.0.bias", &[1], &[0.0]),
                &["a tlr model has no experts"],
            ),
            (
                f64_tensor("expert.0.covariance", &[1, 1], &[1.0]),
                &["no experts"],
            ),
        ],
    );
}

#[test]
fn shape_mismatch() {
    expect_replaced(
        &base(),
        K::Shape,
        &[
            (
                f64_tensor("expert.1.factor.0", &[2, 2, 3], &[0.0; 12]),
                &[
                    "tensor `expert.1.factor.0`: expected shape [2, R, 2]",
                    "found [2, 2, 3]",
                ],
            ),
            (
                f64_tensor("expert.0.factor.1", &[3, 1, 3], &[0.0; 9]),
                &[
                    "expected shape [2, 1, 3]",
                    "n_outputs = 2",
                    "found [3, 1, 3]",
                ],
            ),
            (
                f64_tensor("input.mean", &[3, 2], &[0.0; 6]),
                &["expected shape [2, 3]", "found [3, 2]"],
            ),
            (
                f64_tensor("expert.0.bias", &[3], &[0.0; 3]),
                &["expected shape [2]", "found [3]"],
            ),
            (
                f64_tensor("expert.0.covariance", &[4], &[1.0, 0.0, 0.0, 1.0]),
                &["expected shape [2, 2]", "found [4]"],
            ),
            (
                f64_tensor("gate.factor.0", &[2, 2], &[0.0; 4]),
                &["found [2, 2]"],
            ),
            // Rank 0 is a zero dim.
            (
                f64_tensor("gate.factor.0", &[2, 0, 2], &[]),
                &["rank R >= 1", "found [2, 0, 2]"],
            ),
        ],
    );
}

#[test]
fn rank_mismatch_across_modes() {
    expect_replaced(
        &base(),
        K::RankMismatch,
        &[
            (
                f64_tensor("expert.1.factor.1", &[2, 3, 3], &[0.0; 18]),
                &["tensor `expert.1.factor.1`: expected shape [2, 2, 3] (rank 2, as in `expert.1.factor.0`)", "found [2, 3, 3]"],
            ),
            (
                f64_tensor("gate.factor.1", &[2, 1, 3], &[0.0; 6]),
                &["expected shape [2, 2, 3]", "found [2, 1, 3]"],
            ),
        ],
    );
}

#[test]
fn expert_count_mismatch() {
    // A third expert in a file that declares two.
    expect_pushed(
        &base(),
        K::ExpertCount,
        &[(
            f64_tensor("expert.2.bias", &[2], &[0.0; 2]),
            &[
                "expected experts numbered 0..=1",
                "`n_experts` = 2",
                "found expert 2",
            ],
        )],
    );
    // Metadata says three, the gate has two classes.
    expect_meta(
        &base(),
        &[(
            "n_experts",
            "3",
            K::ExpertCount,
            Some("gate.bias"),
            &["expected shape [3]", "n_experts = 3", "found [2]"],
        )],
    );
    expect_replaced(
        &base(),
        K::ExpertCount,
        &[(
            f64_tensor("gate.factor.1", &[3, 2, 3], &[0.0; 18]),
            &["n_experts = 2", "found [3, 2, 3]"],
        )],
    );
    // A tlr classifier with fewer classes in its tensors than declared.
    expect_meta(
        &model_file(&spec("tlr")),
        &[(
            "n_experts",
            "4",
            K::ExpertCount,
            Some("gate.bias"),
            &["expected shape [4]", "found [2]"],
        )],
    );
}

#[test]
fn nan_value() {
    expect_non_finite(&[
        (
            "expert.0.factor.1",
            2,
            f64::NAN,
            &[
                "`expert.0.factor.1`",
                "expected finite values",
                "found NaN",
                "element 2",
                "index [0, 0, 2]",
            ],
        ),
        ("expert.1.covariance", 3, f64::NAN, &["NaN", "index [1, 1]"]),
    ]);
}

#[test]
fn inf_value() {
    expect_non_finite(&[
        (
            "gate.bias",
            1,
            f64::NEG_INFINITY,
            &["found -inf", "element 1"],
        ),
        (
            "input.mean",
            4,
            f64::INFINITY,
            &["found inf", "index [1, 1]"],
        ),
    ]);
}

#[test]
fn unknown_format_or_version() {
    expect_meta(
        &base(),
        &[
            (
                "format_version",
                "2",
                K::UnsupportedVersion,
                Some("format_version"),
                &["expected \"1\"", "found \"2\""],
            ),
            (
                "format",
                "onnx",
                K::UnknownFormat,
                Some("format"),
                &["expected \"tme\"", "found \"onnx\""],
            ),
        ],
    );
}

#[test]
fn unknown_model_kind() {
    expect_meta(
        &base(),
        &[(
            "model",
            "gmm",
            K::UnknownModelKind,
            Some("model"),
            &["\"tme\", \"trr\", \"tlr\"", "found \"gmm\""],
        )],
    );
}

#[test]
fn missing_metadata() {
    for key in [
        "format",
        "format_version",
        "model",
        "input_shape",
        "n_experts",
        "n_outputs",
    ] {
        let mut f = base();
        f.remove_meta(key);
        expect(
            &f.to_bytes(),
            K::MissingMetadata,
            Some(key),
            &[&format!("metadata `{key}`"), "found none"],
        );
    }
    // No __metadata__ at all.
    let bytes = raw(
        r#"{"expert.0.bias":{"dtype":"F64","shape":[1],"data_offsets":[0,8]}}"#,
        &[0u8; 8],
    );
    expect(
        &bytes,
        K::MissingMetadata,
        Some("format"),
        &["metadata `format`"],
    );
}

#[test]
fn invalid_metadata() {
    let cases: &[(&str, &str, &str, &str)] = &[
        (
            "tme",
            "input_shape",
            "8x40",
            "JSON list of positive integers",
        ),
        (
            "tme",
            "input_shape",
            "[2, -3]",
            "JSON list of positive integers",
        ),
        (
            "tme",
            "input_shape",
            "[2.0, 3]",
            "JSON list of positive integers",
        ),
        ("tme", "input_shape", "[]", "at least one mode"),
        ("tme", "input_shape", "[2, 0]", "no zero dims"),
        ("tme", "n_experts", "two", "decimal integer"),
        ("tme", "n_experts", "-2", "decimal integer"),
        ("tme", "n_experts", "0", "at least 1 expert"),
        ("tme", "n_outputs", "0", "at least 1 output"),
        ("trr", "n_experts", "2", "\"1\" for a trr model"),
        ("tlr", "n_experts", "1", "at least 2 classes"),
        ("tlr", "n_outputs", "2", "\"0\" for a tlr model"),
    ];
    for &(kind, key, value, fragment) in cases {
        let mut f = model_file(&spec(kind));
        f.set_meta(key, value);
        expect(
            &f.to_bytes(),
            K::InvalidMetadata,
            Some(key),
            &[
                &format!("metadata `{key}`"),
                fragment,
                &format!("found {value:?}"),
            ],
        );
    }
}

#[test]
fn absurd_declared_dimensions() {
    // A dimension beyond u64.
    let mut f = base();
    f.set_meta("input_shape", "[2, 184467440737095516160]");
    assert!(matches!(
        format_error(&f.to_bytes()).kind(),
        K::InvalidMetadata | K::TooLarge
    ));
    let too_many_modes = format!("[{}]", vec!["1"; limits::MAX_MODES + 1].join(", "));
    expect_meta(
        &base(),
        &[
            // Metadata declaring 10^10 inputs, with small tensors that look plausible.
            (
                "input_shape",
                "[100000, 100000]",
                K::TooLarge,
                Some("input_shape"),
                &[&limits::MAX_INPUTS.to_string(), "[100000, 100000]"],
            ),
            // Too many modes, experts, outputs.
            (
                "input_shape",
                &too_many_modes,
                K::TooLarge,
                Some("input_shape"),
                &["number of modes", &limits::MAX_MODES.to_string()],
            ),
            (
                "n_experts",
                "1000000",
                K::TooLarge,
                Some("n_experts"),
                &["1000000", &limits::MAX_EXPERTS.to_string()],
            ),
            (
                "n_outputs",
                "99999999999999999999999",
                K::TooLarge,
                Some("n_outputs"),
                &["99999999999999999999999"],
            ),
            // P within its cap, but the folded matrix (P x 6 columns) over the cap.
            (
                "input_shape",
                "[4096, 4096]",
                K::TooLarge,
                None,
                &["folded weights", &limits::MAX_DENSE_ENTRIES.to_string()],
            ),
        ],
    );
    // A header declaring a huge tensor shape over a few bytes of data.
    expect(
        &trr_raw(
            r#""expert.0.bias":{"dtype":"F64","shape":[1],"data_offsets":[0,8]},"expert.0.factor.0":{"dtype":"F64","shape":[1,1000000000,3],"data_offsets":[8,32]}"#,
            32,
        ),
        K::Layout,
        Some("expert.0.factor.0"),
        &["expected 24000000000 bytes", "found 24 bytes"],
    );
    // A shape whose byte size overflows.
    expect(
        &trr_raw(
            r#""expert.0.bias":{"dtype":"F64","shape":[4611686018427387904,4611686018427387904],"data_offsets":[0,8]}"#,
            8,
        ),
        K::Layout,
        Some("expert.0.bias"),
        &["absurdly large"],
    );
    // A rank over the cap, with the data really present.
    let r = limits::MAX_RANK + 1;
    let mut f = model_file(&spec("trr"));
    f.replace(f64_tensor(
        "expert.0.factor.0",
        &[2, r, 2],
        &vec![0.0; 2 * r * 2],
    ));
    f.replace(f64_tensor(
        "expert.0.factor.1",
        &[2, r, 3],
        &vec![0.0; 2 * r * 3],
    ));
    expect(
        &f.to_bytes(),
        K::TooLarge,
        Some("expert.0.factor.0"),
        &["rank", &r.to_string()],
    );
    // Within every size cap, but folding would cost over MAX_LOAD_WORK: P = 2^24 inputs,
    // one output, rank 64 (4 MB of factors fold to 2^31 multiply-adds and more).
    let mut f = FileSpec::new("trr", &[4096, 4096], 1, 1);
    f.push(f64_tensor("expert.0.bias", &[1], &[0.0]))
        .push(f64_tensor(
            "expert.0.factor.0",
            &[1, 64, 4096],
            &vec![0.0; 64 * 4096],
        ))
        .push(f64_tensor(
            "expert.0.factor.1",
            &[1, 64, 4096],
            &vec![0.0; 64 * 4096],
        ));
    expect(
        &f.to_bytes(),
        K::TooLarge,
        None,
        &["work to fold", &limits::MAX_LOAD_WORK.to_string()],
    );
}

#[test]
fn offsets_not_contiguous() {
    expect(
        &trr_raw(
            r#""expert.0.bias":{"dtype":"F64","shape":[1],"data_offsets":[0,8]},"expert.0.factor.0":{"dtype":"F64","shape":[1,1,3],"data_offsets":[16,40]}"#,
            40,
        ),
        K::Layout,
        Some("expert.0.factor.0"),
        &["expected data_offsets starting at 8", "found [16, 40]"],
    );
}

#[test]
fn covariance_not_positive_definite() {
    expect_replaced(
        &base(),
        K::Covariance,
        &[
            (
                f64_tensor("expert.1.covariance", &[2, 2], &[1.0, 2.0, 2.0, 1.0]),
                &[
                    "`expert.1.covariance`",
                    "expected a positive definite matrix",
                    "Cholesky",
                ],
            ),
            (
                f64_tensor("expert.0.covariance", &[2, 2], &[0.0, 0.0, 0.0, 0.0]),
                &["positive definite"],
            ),
        ],
    );
    // trr's optional covariance is checked as well.
    expect_replaced(
        &model_file(&Spec {
            trr_covariance: true,
            ..spec("trr")
        }),
        K::Covariance,
        &[(
            f64_tensor("expert.0.covariance", &[2, 2], &[-1.0, 0.0, 0.0, 1.0]),
            &["positive definite"],
        )],
    );
}

#[test]
fn covariance_not_symmetric() {
    expect_replaced(
        &base(),
        K::Covariance,
        &[(
            f64_tensor("expert.0.covariance", &[2, 2], &[1.0, 0.5, 0.7, 1.0]),
            &[
                "expected a symmetric matrix",
                "[0, 1] = 0.5",
                "[1, 0] = 0.7",
            ],
        )],
    );
    // Rounding-level asymmetry is accepted (and symmetrised).
    let mut f = base();
    f.replace(f64_tensor(
        "expert.0.covariance",
        &[2, 2],
        &[1.0, 0.5, 0.5 + 1e-15, 1.0],
    ));
    let m = Model::from_bytes(&f.to_bytes()).unwrap();
    let c = m.covariance(0).unwrap();
    assert_eq!(c[1], c[2]);
}

#[test]
fn every_truncation_and_every_byte_flip_is_a_clean_error() {
    // No panic for any prefix of a valid file, nor for any single corrupted byte of
    // the header: each is an error (or, for a flip inside a value, possibly a model).
    let bytes = base().to_bytes();
    for n in 0..bytes.len() {
        assert!(
            Model::from_bytes(&bytes[..n]).is_err(),
            "prefix of {n} bytes loaded"
        );
    }
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    for i in 0..8 + header_len {
        for flip in [0x01u8, 0x20, 0x80, 0xff] {
            let mut b = bytes.clone();
            b[i] ^= flip;
            let _ = Model::from_bytes(&b);
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

    /// Random corruption anywhere in a valid file never panics: it is an error, or
    /// (for a byte inside a value) a model whose values are all finite.
    #[test]
    fn random_corruption_never_panics(
        edits in proptest::collection::vec((0usize..4096, proptest::prelude::any::<u8>()), 1..6),
        cut in 0usize..64,
    ) {
        let mut bytes = base().to_bytes();
        for (at, value) in edits {
            let i = at % bytes.len();
            bytes[i] = value;
        }
        bytes.truncate(bytes.len() - cut.min(bytes.len()));
        if let Ok(model) = Model::from_bytes(&bytes) {
            let p = model.n_inputs();
            let mut y = vec![0.0; model.prediction_len()];
            let mut pr = tme_core::Predictor::new(model);
            if pr.predict(&vec![0.1; p], &mut y).is_ok() {
                proptest::prop_assert!(y.iter().all(|v| v.is_finite()));
            }
        }
    }
}

#[test]
fn a_reference_recording_is_optional_paired_and_shaped() {
    // Rest frame (input_shape [2, 3]) and patterns (n_outputs 2, then [2, 3]).
    let rest = f64_tensor("reference.rest", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let patterns = f64_tensor("reference.patterns", &[2, 2, 3], &[0.5; 12]);
    let mut with = base();
    with.push(rest.clone());
    with.push(patterns.clone());
    let file = tme_core::ModelFile::from_bytes(&with.to_bytes()).unwrap();
    let reference = file.reference().unwrap();
    assert_eq!(reference.rest(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert_eq!(reference.patterns(), &[0.5; 12]);
    assert!(tme_core::ModelFile::from_bytes(&base().to_bytes())
        .unwrap()
        .reference()
        .is_none());
    // Prediction ignores it: the same outputs with and without.
    let x = [0.3, -0.2, 0.1, 0.7, -0.4, 0.2];
    let predict = |bytes: &[u8]| {
        let mut p = tme_core::Predictor::new(Model::from_bytes(bytes).unwrap());
        let mut y = [0.0; 2];
        p.predict(&x, &mut y).unwrap();
        y
    };
    assert_eq!(predict(&base().to_bytes()), predict(&with.to_bytes()));

    // One without the other.
    let mut only_rest = base();
    only_rest.push(rest.clone());
    expect(
        &only_rest.to_bytes(),
        K::MissingTensor,
        Some("reference.patterns"),
        &["go together"],
    );
    let mut only_patterns = base();
    only_patterns.push(patterns.clone());
    expect(
        &only_patterns.to_bytes(),
        K::MissingTensor,
        Some("reference.rest"),
        &["go together"],
    );
    // Shapes.
    expect_replaced(
        &with,
        K::Shape,
        &[
            (
                f64_tensor("reference.rest", &[3, 2], &[0.0; 6]),
                &["[2, 3] (input_shape)", "found [3, 2]"],
            ),
            (
                f64_tensor("reference.patterns", &[1, 2, 3], &[0.0; 6]),
                &["[2, 2, 3] (n_outputs, then input_shape)", "found [1, 2, 3]"],
            ),
        ],
    );
    let mut bad = with.clone();
    bad.set_value("reference.patterns", 4, f64::NAN);
    expect(
        &bad.to_bytes(),
        K::NonFinite,
        Some("reference.patterns"),
        &["element 4"],
    );
    // Not in a classifier.
    expect_pushed(
        &model_file(&spec("tlr")),
        K::UnexpectedTensor,
        &[(
            f64_tensor("reference.rest", &[2, 3], &[0.0; 6]),
            &["for regressors (trr, tme)"],
        )],
    );
}
