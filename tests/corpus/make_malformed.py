"""Writes the malformed-file corpus: one model file per defect, each with the error
kind and subject that the one reader (tme-core) must report, in manifest.json.

Both test suites read it: crates/tme-core/tests/corpus.rs (cargo test) and
tests/test_one_reader.py (pytest, through tme.load and tme.Predictor). The bytes are
built here by hand, not by tme's writer, so a writer bug cannot hide a reader bug.
Run ``python tests/corpus/make_malformed.py`` after changing a case;
tests/test_one_reader.py checks that the committed files are what this writes.
"""

from __future__ import annotations

import hashlib
import json
import struct
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent / "malformed"


def pack(tensors: dict, metadata: dict | None, dtypes: dict | None = None) -> bytes:
    """safetensors bytes: header (sorted, padded to 8) then the data, C order."""
    header: dict = {}
    if metadata is not None:
        header["__metadata__"] = metadata
    data = b""
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        dtype = (dtypes or {}).get(name, "F64")
        raw = arr.astype("<f4" if dtype == "F32" else "<f8").tobytes()
        header[name] = {
            "dtype": dtype,
            "shape": list(arr.shape),
            "data_offsets": [len(data), len(data) + len(raw)],
        }
        data += raw
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + data


def spec_digest(tensors: dict, metadata: dict, dtypes: dict | None = None) -> str:
    """The digest of docs/format.md ("Digest"), computed from its words: SHA-256 of
    "tme-digest-1", the tensors sorted by name, then the metadata but ``digest``
    sorted by key, every string and byte run framed by its u64 length."""

    def u64(n: int) -> bytes:
        return struct.pack("<Q", n)

    def framed(b: bytes) -> bytes:
        return u64(len(b)) + b

    msg = b"tme-digest-1" + u64(len(tensors))
    for name in sorted(tensors, key=lambda k: k.encode()):
        arr = np.ascontiguousarray(tensors[name])
        dtype = (dtypes or {}).get(name, "F64")
        raw = arr.astype("<f4" if dtype == "F32" else "<f8").tobytes()
        msg += framed(name.encode()) + framed(dtype.encode()) + u64(arr.ndim)
        msg += b"".join(u64(d) for d in arr.shape) + framed(raw)
    entries = sorted(
        (k.encode(), v.encode()) for k, v in metadata.items() if k != "digest"
    )
    msg += u64(len(entries))
    msg += b"".join(framed(k) + framed(v) for k, v in entries)
    return "sha256:" + hashlib.sha256(msg).hexdigest()


def meta(kind: str, shape: list[int], k: int, d_out: int, **extra: str) -> dict:
    m = {
        "format": "tme",
        "format_version": "1",
        "model": kind,
        "input_shape": json.dumps(shape),
        "n_experts": str(k),
        "n_outputs": str(d_out),
    }
    m.update(extra)
    return m


def tme_model(rng: np.random.Generator) -> tuple[dict, dict]:
    """A valid tme model: input 2 x 3, 2 experts, 2 outputs, ranks 1 (gate), 2, 1."""
    t = {
        "input.mean": rng.normal(size=(2, 3)),
        "gate.bias": rng.normal(size=2),
        "gate.factor.0": rng.normal(size=(2, 1, 2)),
        "gate.factor.1": rng.normal(size=(2, 1, 3)),
    }
    for e, rank in enumerate((2, 1)):
        t[f"expert.{e}.bias"] = rng.normal(size=2)
        t[f"expert.{e}.factor.0"] = rng.normal(size=(2, rank, 2))
        t[f"expert.{e}.factor.1"] = rng.normal(size=(2, rank, 3))
        t[f"expert.{e}.covariance"] = np.array([[1.0, 0.3], [0.3, 0.5]])
    return t, meta("tme", [2, 3], 2, 2, n_iter="4", params='{"n_experts": 2}')


def tlr_model(rng: np.random.Generator) -> tuple[dict, dict]:
    t = {
        "gate.bias": rng.normal(size=3),
        "gate.factor.0": rng.normal(size=(3, 1, 4)),
    }
    return t, meta("tlr", [4], 3, 0, classes='["a", "b", "c"]')


def trr_model(rng: np.random.Generator) -> tuple[dict, dict]:
    t = {
        "expert.0.bias": rng.normal(size=1),
        "expert.0.factor.0": rng.normal(size=(1, 2, 3)),
        "expert.0.factor.1": rng.normal(size=(1, 2, 2)),
    }
    return t, meta("trr", [3, 2], 1, 1, target_ndim="1")


def cases() -> list[tuple[str, bytes, str, str | None]]:
    """(file name, bytes, expected kind, expected subject)."""
    rng = np.random.default_rng(20261217)
    out: list[tuple[str, bytes, str, str | None]] = []

    def add(name: str, data: bytes, kind: str, subject: str | None = None) -> None:
        out.append((name, data, kind, subject))

    def edited(d: dict, key, value) -> dict:
        """A copy of `d` with `key` set to `value`, or removed for None."""
        d = dict(d)
        if value is None:
            d.pop(key)
        else:
            d[key] = value
        return d

    def edit_meta(base, key, value, kind, subject, name):
        t, m = base(rng)
        add(name, pack(t, edited(m, key, value)), kind, subject)

    def edit_tensor(base, key, value, kind, subject, name, dtypes=None):
        t, m = base(rng)
        add(name, pack(edited(t, key, value), m, dtypes), kind, subject)

    # Envelope and layout
    add("truncated-3-bytes", b"\x01\x02\x03", "truncated")
    good = pack(*tme_model(rng))
    add("truncated-data", good[:-8], "truncated")
    add("trailing-bytes", good + b"\0" * 8, "layout")
    add(
        "header-longer-than-file",
        struct.pack("<Q", 4096) + b"{}      ",
        "header_length",
    )
    add("header-over-cap", struct.pack("<Q", 1 << 40) + b"{}      ", "header_too_large")
    add("header-not-json", struct.pack("<Q", 8) + b"not json", "invalid_header")
    add("header-not-utf8", struct.pack("<Q", 8) + b"\xff\xfe{}    ", "invalid_header")
    numpy_like = b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False}"
    add("a-numpy-file", numpy_like, "header_too_large")
    t, m = tlr_model(rng)
    raw = bytearray(pack(t, m))
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    header["gate.bias"]["data_offsets"] = [8, 32]
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    add(
        "offsets-not-contiguous",
        struct.pack("<Q", len(text)) + text + bytes(raw[8 + n :]),
        "layout",
        "gate.bias",
    )

    # Required metadata
    t, m = tlr_model(rng)
    add("no-metadata", pack(t, None), "missing_metadata", "format")
    edit_meta(tlr_model, "format", "onnx", "unknown_format", "format", "format-onnx")
    edit_meta(
        tlr_model,
        "format_version",
        "2",
        "unsupported_version",
        "format_version",
        "version-2",
    )
    edit_meta(tlr_model, "model", "gmm", "unknown_model_kind", "model", "model-gmm")
    edit_meta(
        tlr_model, "input_shape", "[0]", "invalid_metadata", "input_shape", "shape-zero"
    )
    edit_meta(
        tlr_model,
        "input_shape",
        "4",
        "invalid_metadata",
        "input_shape",
        "shape-not-list",
    )
    edit_meta(
        tlr_model,
        "n_experts",
        "-3",
        "invalid_metadata",
        "n_experts",
        "n-experts-negative",
    )
    edit_meta(
        tlr_model,
        "n_experts",
        "03",
        "invalid_metadata",
        "n_experts",
        "n-experts-leading-zero",
    )
    edit_meta(
        tlr_model, "n_experts", "100000", "too_large", "n_experts", "n-experts-over-cap"
    )
    edit_meta(
        tlr_model,
        "n_experts",
        None,
        "missing_metadata",
        "n_experts",
        "n-experts-missing",
    )
    edit_meta(
        tme_model,
        "input_shape",
        "[4096, 4096]",
        "too_large",
        None,
        "folded-weights-over-cap",
    )

    # Tensors
    t, m = tlr_model(rng)
    add("dtype-f32", pack(t, m, {"gate.bias": "F32"}), "dtype", "gate.bias")
    edit_tensor(
        tlr_model, "gate.bias", None, "missing_tensor", "gate.bias", "no-gate-bias"
    )
    edit_tensor(
        tlr_model,
        "gate.factor.7",
        np.zeros((3, 1, 4)),
        "unexpected_tensor",
        "gate.factor.7",
        "factor-of-missing-mode",
    )
    edit_tensor(
        tlr_model,
        "weights",
        np.zeros(2),
        "unexpected_tensor",
        "weights",
        "unknown-tensor",
    )
    edit_tensor(
        tme_model,
        "expert.0.bias",
        np.zeros(3),
        "shape",
        "expert.0.bias",
        "bias-wrong-length",
    )
    edit_tensor(
        tme_model,
        "expert.0.factor.1",
        np.zeros((2, 1, 3)),
        "rank_mismatch",
        "expert.0.factor.1",
        "rank-mismatch",
    )
    edit_tensor(
        tme_model,
        "expert.2.bias",
        np.zeros(2),
        "expert_count",
        "expert.2.bias",
        "extra-expert",
    )
    edit_tensor(
        tlr_model,
        "gate.factor.0",
        np.zeros((3, 300, 4)),
        "too_large",
        "gate.factor.0",
        "rank-over-cap",
    )
    nan = tlr_model(rng)[0]["gate.factor.0"].copy()
    nan[1, 0, 2] = np.nan
    edit_tensor(
        tlr_model, "gate.factor.0", nan, "non_finite", "gate.factor.0", "nan-factor"
    )
    edit_tensor(
        trr_model,
        "expert.0.bias",
        np.array([np.inf]),
        "non_finite",
        "expert.0.bias",
        "inf-bias",
    )
    edit_tensor(
        tme_model,
        "expert.1.covariance",
        None,
        "missing_tensor",
        "expert.1.covariance",
        "no-covariance",
    )
    edit_tensor(
        tme_model,
        "expert.1.covariance",
        np.array([[1.0, 0.5], [0.4, 1.0]]),
        "covariance",
        "expert.1.covariance",
        "covariance-asymmetric",
    )
    edit_tensor(
        tme_model,
        "expert.1.covariance",
        np.array([[1.0, 2.0], [2.0, 1.0]]),
        "covariance",
        "expert.1.covariance",
        "covariance-indefinite",
    )
    edit_tensor(
        tme_model,
        "expert.1.covariance",
        np.zeros((2, 2)),
        "covariance",
        "expert.1.covariance",
        "covariance-zero",
    )
    # Load work: a trr of six modes of 16 (P = 2^24, one output) and rank 64 folds
    # 2^24 x 64 x 2 multiply-adds, over the 2^31 cap, from a 49 KB file.
    t = {"expert.0.bias": np.zeros(1)}
    for d in range(6):
        t[f"expert.0.factor.{d}"] = np.full((1, 64, 16), 0.01)
    add("load-work-over-cap", pack(t, meta("trr", [16] * 6, 1, 1)), "too_large", None)

    # The integrity digest (the one of this file's spec_digest); its own random
    # numbers, so the cases above and below keep their bytes.
    drng = np.random.default_rng(7)
    t, m = tme_model(drng)
    sealed = pack(t, {**m, "digest": spec_digest(t, m)})
    zeroed = sealed[:-64] + bytes(64)
    add("digest-mismatch-zeroed-tail", zeroed, "digest_mismatch", "digest")
    flipped = bytearray(sealed)
    flipped[len(sealed) - 100] ^= 0x10  # inside the data section (of 480 bytes)
    add("digest-mismatch-one-bit", bytes(flipped), "digest_mismatch", "digest")
    t, m = trr_model(drng)
    recorded = spec_digest(t, m)
    changed = {**m, "target_ndim": "2", "digest": recorded}  # valid, but not sealed
    add("digest-mismatch-metadata", pack(t, changed), "digest_mismatch", "digest")
    for value, name in [
        ("sha256:" + "A" * 64, "digest-uppercase"),
        ("sha1:" + "a" * 40, "digest-other-hash"),
        (recorded[:-1], "digest-short"),
    ]:
        add(name, pack(t, {**m, "digest": value}), "invalid_metadata", "digest")

    # Informational metadata: validated by the one reader too.
    for key, value, name in [
        ("n_iter", "x", "n-iter-not-integer"),
        ("n_iter", "-1", "n-iter-negative"),
        ("params", "not json", "params-not-json"),
        ("params", "[1, 2]", "params-not-object"),
        ("fit_info", "{", "fit-info-not-json"),
        ("fit_info", '{"log_likelihood": "high"}', "fit-info-loglik-not-list"),
        ("fit_info", '{"converged": "yes"}', "fit-info-converged-not-bool"),
        ("fit_info", '{"log_likelihood": [1.0, NaN]}', "fit-info-nan"),
        ("target_ndim", "3", "target-ndim-3"),
        ("target_ndim", "1", "target-ndim-1-with-two-outputs"),
        ("classes", '["a", "b"]', "classes-on-tme"),
    ]:
        edit_meta(tme_model, key, value, "invalid_metadata", key, name)
    for value, name in [
        ('["a", "b"]', "classes-too-few"),
        ('["a", "b", "a"]', "classes-duplicate"),
        ('[1, "b", "c"]', "classes-mixed-types"),
        ("[[1], [2], [3]]", "classes-lists"),
        ("a, b, c", "classes-not-json"),
        ("[1, 2.0, 2]", "classes-duplicate-number"),
    ]:
        edit_meta(tlr_model, "classes", value, "invalid_metadata", "classes", name)
    edit_meta(
        tlr_model,
        "target_ndim",
        "2",
        "invalid_metadata",
        "target_ndim",
        "target-ndim-on-tlr",
    )
    return out


def write(directory: Path) -> None:
    """Write every case and the manifest into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    manifest = []
    for name, data, kind, subject in cases():
        (directory / f"{name}.tme").write_bytes(data)
        manifest.append({"file": f"{name}.tme", "kind": kind, "subject": subject})
    text = json.dumps(manifest, indent=1) + "\n"
    (directory / "manifest.json").write_text(text)


if __name__ == "__main__":
    write(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
