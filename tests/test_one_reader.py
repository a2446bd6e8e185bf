"""One reader of model files: tme.load / tme.read_model and tme.Predictor reach the
same verdict on every file, because both go through the Rust core's validator.

The malformed corpus (tests/corpus/malformed, shared with cargo test), a sweep of
near-singular covariances over the whole floating-point range, non-regular paths,
the size caps, and the writer refusing what the reader refuses.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tme
from tme.io import model_bytes

CORPUS = Path(__file__).parent / "corpus"
MANIFEST = json.loads((CORPUS / "malformed" / "manifest.json").read_text())


def test_corpus_is_what_its_generator_writes(tmp_path):
    sys.path.insert(0, str(CORPUS))
    try:
        import make_malformed
    finally:
        sys.path.remove(str(CORPUS))
    make_malformed.write(tmp_path)
    committed = sorted(p.name for p in (CORPUS / "malformed").iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == committed
    for name in committed:
        assert (tmp_path / name).read_bytes() == (
            CORPUS / "malformed" / name
        ).read_bytes(), name


def verdicts(path: Path) -> list[tuple[str, str | None] | str]:
    """(kind, subject) of the ModelFormatError each way of reading raises, or
    'accepted'."""
    data = path.read_bytes()
    readers = [
        lambda: tme.read_model(path),
        lambda: tme.read_model(data),
        lambda: tme.load(path),
        lambda: tme.Predictor.load(path),
        lambda: tme.Predictor.from_bytes(data),
    ]
    out: list[tuple[str, str | None] | str] = []
    for read in readers:
        try:
            read()
            out.append("accepted")
        except tme.ModelFormatError as exc:
            out.append((exc.kind, exc.subject))
    return out


@pytest.mark.parametrize("entry", MANIFEST, ids=[e["file"] for e in MANIFEST])
def test_corpus_file_refused_alike_by_every_reader(entry):
    expected = (entry["kind"], entry["subject"])
    assert verdicts(CORPUS / "malformed" / entry["file"]) == [expected] * 5


def covariance_file(cov: np.ndarray) -> bytes:
    """A tme model file (1 expert, input shape [2]) whose covariance is ``cov``."""
    n = cov.shape[0]
    tensors = {
        "gate.bias": np.zeros(1),
        "gate.factor.0": np.ones((1, 1, 2)),
        "expert.0.bias": np.zeros(n),
        "expert.0.factor.0": np.ones((n, 1, 2)),
        "expert.0.covariance": cov,
    }
    meta = {
        "format": "tme",
        "format_version": "1",
        "model": "tme",
        "input_shape": "[2]",
        "n_experts": "1",
        "n_outputs": str(n),
    }
    return model_bytes(tensors, meta)


def near_singular(rng: np.random.Generator, n: int) -> np.ndarray:
    """A symmetric matrix with eigenvalues from 1 down to about 1e-18, some exactly
    zero or slightly negative: on both sides of positive definiteness in float64."""
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    eig = np.ones(n)
    eig[-1] = rng.choice([1.0, -1.0, 0.0], p=[0.6, 0.3, 0.1]) * 10.0 ** rng.uniform(
        -18, -10
    )
    s = (q * eig) @ q.T
    return 0.5 * (s + s.T)


def verdict_pair(data: bytes, path: Path) -> tuple[str, str]:
    """(tme.load, tme.Predictor.load) verdicts for one file, written at ``path``."""
    path.write_bytes(data)

    def run(read):
        try:
            read(path)
            return "accepted"
        except tme.ModelFormatError as exc:
            return exc.kind

    return run(tme.load), run(tme.Predictor.load)


ISSUE_CASES = [
    [[0.007102056078107936, -0.007419835909506654],
     [-0.007419835909506654, 0.007751834724835263]],
    [[84.48479097273508, 73.97318199340936], [73.97318199340936, 64.76942880755894]],
    [[1e308, 0.0], [0.0, 1e308]],
    [[1.7e308, 1e308], [1e308, 1.7e308]],
]  # fmt: skip


def sweep_matrices() -> list[np.ndarray]:
    rng = np.random.default_rng(9)
    mats = [np.array(c) for c in ISSUE_CASES]
    mats += [near_singular(rng, 2) for _ in range(60)]
    mats += [near_singular(rng, 3) for _ in range(40)]
    return mats


def test_near_singular_covariance_sweep_same_verdict_everywhere(tmp_path):
    # Decimal scales 1e-300 .. 1e300: every file gets one verdict from both readers.
    scales = 10.0 ** np.arange(-300, 301, 25)
    seen = set()
    n_cases = 0
    for base in sweep_matrices():
        for s in scales:
            with np.errstate(over="ignore"):
                cov = base * s
            if not np.all(np.isfinite(cov)):
                continue
            load_verdict, core_verdict = verdict_pair(
                covariance_file(cov), tmp_path / "m.tme"
            )
            n_cases += 1
            assert load_verdict == core_verdict, (base.tolist(), s)
            seen.add(load_verdict)
    assert n_cases > 2000
    # The sweep straddles the boundary: some files accepted, some refused.
    assert seen == {"accepted", "covariance"}


def test_covariance_verdict_does_not_depend_on_scale(tmp_path):
    # Scaling by a power of two is exact, so the rule (Cholesky of S / max|S| with a
    # pivot margin of n eps) must give one verdict at every such scale that keeps
    # the entries normal floats (docs/format.md). Without the division by the
    # largest entry, the squares in the factorization overflow above 2^512 and
    # underflow below 2^-512.
    for base in sweep_matrices():
        nonzero = np.abs(base[base != 0])
        fi = np.finfo(float)
        low = int(np.ceil(np.log2(fi.tiny) - np.log2(nonzero.min()))) + 1
        high = int(np.floor(np.log2(fi.max) - np.log2(nonzero.max()))) - 1
        exps = np.unique(np.linspace(low, high, 25).astype(int))
        found = {
            bytes_verdict(tme.Predictor.from_bytes, covariance_file(np.ldexp(base, e)))
            for e in exps.tolist()
        }
        assert len(found) == 1, (base.tolist(), found)


def rebuild(data: bytes):
    """What tme.load does, from bytes: read with the one reader, then rebuild."""
    return tme.loading.from_model_file(tme.read_model(data))


def bytes_verdict(read, data: bytes) -> str:
    try:
        read(data)
        return "accepted"
    except tme.ModelFormatError as exc:
        return exc.kind


def test_bytes_versions_agree_on_a_sample_of_the_sweep(tmp_path):
    rng = np.random.default_rng(3)
    for i in range(40):
        cov = near_singular(rng, 2 + i % 2) * 10.0 ** rng.integers(-300, 300)
        data = covariance_file(cov)
        by_bytes = (
            bytes_verdict(
                lambda d: tme.loading.from_model_file(tme.read_model(d)), data
            ),
            bytes_verdict(tme.Predictor.from_bytes, data),
        )
        assert by_bytes == verdict_pair(data, tmp_path / f"m{i}.tme")


def test_unknown_metadata_keys_are_kept_by_both(tmp_path):
    X = np.random.default_rng(0).normal(size=(30, 2, 3))
    est = tme.TensorRidge().fit(X, X[:, 0, 0])
    m = tme.read_model(est.to_bytes())
    data = model_bytes(m.tensors, {**m.metadata, "note": "session 2, left arm"})
    assert tme.read_model(data).metadata["note"] == "session 2, left arm"
    assert tme.Predictor.from_bytes(data).n_outputs == 1


@pytest.mark.parametrize(
    ("labels", "dtype"),
    [
        ([0, 2**63 + 1], np.uint64),
        ([2**64 - 1, 5], np.uint64),
        ([-(2**63), 7], np.int64),
    ],
)
def test_integer_class_labels_round_trip_exactly(tmp_path, labels, dtype):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(60, 3))
    y = np.array(labels * 30, dtype=dtype)
    est = tme.TensorLogisticRegression().fit(X, y)
    path = tmp_path / "tlr.tme"
    est.save(path)
    back = tme.load(path)
    assert back.classes_.dtype == est.classes_.dtype
    assert back.classes_.tolist() == est.classes_.tolist() == sorted(labels)
    assert back.predict(X).tolist() == est.predict(X).tolist()


# ------------------------------------------------------------------ paths and sizes

READERS = {
    "read_model": tme.read_model,
    "load": tme.load,
    "Predictor.load": lambda p: tme.Predictor.load(p),
}


@pytest.mark.parametrize("reader", list(READERS))
def test_directory_and_device_are_refused_by_type(tmp_path, reader):
    for path, what in [(tmp_path, "a directory"), ("/dev/zero", "a character device")]:
        with pytest.raises(tme.PathError, match=what):
            READERS[reader](path)


@pytest.mark.parametrize("reader", list(READERS))
def test_fifo_is_refused_without_blocking(tmp_path, reader):
    # In a subprocess with a timeout: before the fix, opening the FIFO blocked forever.
    fifo = tmp_path / "model.fifo"
    os.mkfifo(fifo)
    code = (
        "import sys, tme\n"
        f"read = {{'read_model': tme.read_model, 'load': tme.load,"
        f" 'Predictor.load': tme.Predictor.load}}[{reader!r}]\n"
        "try:\n"
        "    read(sys.argv[1])\n"
        "except tme.PathError as e:\n"
        "    print('PathError', e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(fifo)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert out.stdout.startswith("PathError"), out
    assert "a FIFO" in out.stdout and "model.fifo" in out.stdout


@pytest.mark.parametrize("reader", list(READERS))
def test_missing_file_is_file_not_found(tmp_path, reader):
    with pytest.raises(tme.ModelFileNotFoundError):
        READERS[reader](tmp_path / "nope.tme")


@pytest.mark.parametrize("reader", list(READERS))
def test_oversized_file_refused_by_its_size(tmp_path, reader):
    # A sparse file one byte over the cap: refused from its size, not read.
    path = tmp_path / "huge.tme"
    with open(path, "wb") as fh:
        fh.truncate(tme.io.limits()["max_file_bytes"] + 1)
    with pytest.raises(tme.ModelFormatError, match="file size") as info:
        READERS[reader](path)
    assert info.value.kind == "too_large"


def test_writer_refuses_what_the_reader_refuses():
    X = np.random.default_rng(0).normal(size=(30, 2, 3))
    est = tme.TensorRidge().fit(X, X[:, 0, 0])
    est.bias_ = np.array([np.inf])
    with pytest.raises(tme.ModelFormatError, match="cannot be written") as info:
        est.to_bytes()
    assert info.value.kind == "non_finite"


def _caps_cases():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(300, 2, 3))
    y = X[:, 0, 0]
    wide = rng.normal(size=(300, 257))  # 257 outputs
    deep = rng.normal(size=(300,) + (1,) * 17)  # 17 input modes
    labels = (y > 0).astype(int)
    return [
        ("trr-rank", tme.TensorRidge(rank=300), X, y, "found 300"),
        ("trr-outputs", tme.TensorRidge(), X, wide, "found 257"),
        ("trr-modes", tme.TensorRidge(), deep, deep[:, 0].reshape(300), "found 17"),
        ("tlr-rank", tme.TensorLogisticRegression(rank=257), X, labels, "found 257"),
        ("tme-gate-rank", tme.TensorMixtureOfExperts(gate_rank=257), X, y, "257"),
        ("tme-rank", tme.TensorMixtureOfExperts(expert_rank=(1, 999)), X, y, "999"),
        ("tme-experts", tme.TensorMixtureOfExperts(n_experts=257), X, y, "257"),
        ("tme-outputs", tme.TensorMixtureOfExperts(), X, wide, "found 257"),
    ]


@pytest.mark.parametrize("case", _caps_cases(), ids=lambda c: c[0])
def test_fit_refuses_sizes_beyond_the_file_caps_before_fitting(case):
    _, est, X, y, found = case
    with pytest.raises(ValueError, match="cap of the model file format") as info:
        est.fit(X, y)
    assert found in str(info.value)
    assert not hasattr(est, "n_iter_")  # refused before any work
