"""The integrity digest (docs/format.md, "Digest"): what the writer records is the
SHA-256 the format specifies, every reader refuses a file whose bytes changed, and a
file without a digest is read as before."""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
import tme
import tme.runtime
from tme.io import read_model

sys.path.insert(0, str(Path(__file__).parent / "corpus"))
try:
    from make_malformed import pack, spec_digest, tme_model
finally:
    sys.path.pop(0)


def fitted_bytes(kind: str) -> bytes:
    rng = np.random.default_rng(3)
    X = rng.normal(size=(60, 2, 3))
    y = X[:, 0, 0] - X[:, 1, 2] + 0.1 * rng.normal(size=60)
    est = {
        "tme": tme.TensorMixtureOfExperts(n_experts=2, random_state=0),
        "trr": tme.TensorRidge(),
        "tlr": tme.TensorLogisticRegression(random_state=0),
    }[kind]
    return est.fit(X, (y > 0).astype(int) if kind == "tlr" else y).to_bytes()


def split(data: bytes) -> tuple[dict, int]:
    """The header (as JSON) and where the tensor data starts."""
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + n]), 8 + n


def readers(data: bytes, tmp_path: Path):
    """Every way a user reads a model file: bytes and path, each entry point."""
    path = tmp_path / "m.tme"
    path.write_bytes(data)
    return [
        lambda: read_model(data),
        lambda: tme.load(path),
        lambda: tme.Predictor.from_bytes(data),
        lambda: tme.Predictor.load(path),
        lambda: tme.runtime.load(path),
    ]


@pytest.mark.parametrize("kind", ["tme", "trr", "tlr"])
def test_the_recorded_digest_is_the_specified_sha256(kind):
    data = fitted_bytes(kind)
    header, start = split(data)
    meta = header.pop("__metadata__")
    tensors = {}
    for name, info in header.items():
        lo, hi = info["data_offsets"]
        raw = np.frombuffer(data[start + lo : start + hi], dtype="<f8")
        tensors[name] = raw.reshape(info["shape"])
    assert meta["digest"] == spec_digest(tensors, meta)
    assert tme._core.content_digest(data) == meta["digest"]


def test_a_file_sealed_by_the_spec_alone_loads():
    t, m = tme_model(np.random.default_rng(11))
    data = pack(t, {**m, "digest": spec_digest(t, m)})
    assert read_model(data).metadata["digest"] == spec_digest(t, m)


@pytest.mark.parametrize("kind", ["tme", "trr", "tlr"])
def test_zeroed_last_64_bytes_are_refused_by_every_reader(kind, tmp_path):
    data = fitted_bytes(kind)
    bad = data[:-64] + bytes(64)
    for read in readers(bad, tmp_path):
        with pytest.raises(tme.ModelFormatError, match="do not match the digest") as e:
            read()
        assert (e.value.kind, e.value.subject) == ("digest_mismatch", "digest")


def test_one_changed_bit_in_any_tensor_is_refused():
    data = fitted_bytes("tme")
    header, start = split(data)
    header.pop("__metadata__")
    for name, info in header.items():
        lo, hi = info["data_offsets"]
        for offset in (lo, (lo + hi) // 2, hi - 1):
            bad = bytearray(data)
            bad[start + offset] ^= 0x01
            with pytest.raises(tme.ModelFormatError, match="digest") as e:
                read_model(bytes(bad))
            assert e.value.kind == "digest_mismatch", name


def test_a_file_without_a_digest_is_read_as_before(tmp_path):
    data = fitted_bytes("trr")
    m = read_model(data)
    meta = {k: v for k, v in m.metadata.items() if k != "digest"}
    old = pack(m.tensors, meta)
    for read in readers(old, tmp_path):
        read()
    assert "digest" not in read_model(old).metadata
    X = np.random.default_rng(0).normal(size=(5, 2, 3))
    new = tmp_path / "new.tme"
    new.write_bytes(data)
    np.testing.assert_array_equal(
        tme.load(tmp_path / "m.tme").predict(X), tme.load(new).predict(X)
    )


def test_the_writer_replaces_a_digest_it_is_given():
    t, m = tme_model(np.random.default_rng(12))
    data = tme.io.model_bytes(t, {**m, "digest": "sha256:" + "0" * 64})
    assert read_model(data).metadata["digest"] == spec_digest(t, m)
