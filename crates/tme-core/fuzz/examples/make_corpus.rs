//! Writes the seed corpus of the `from_bytes` fuzz target: a few small, valid model
//! files of each kind (tme, trr, tlr), each checked to load with `Model::from_bytes`.
//!
//! `cargo run --example make_corpus [DIR]` (from crates/tme-core/fuzz; DIR defaults to
//! corpus/from_bytes). Deterministic: the same bytes every run (the serializer takes the
//! metadata as a `HashMap`, so the header is rewritten with its keys sorted).

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::process::ExitCode;

use safetensors::{serialize, tensor::TensorView, Dtype};
use tme_core::{Model, ModelKind};

/// xorshift64: values uniform in [-1, 1).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.uniform()).collect()
    }

    /// Symmetric positive definite: A A^T / n + 0.25 I.
    fn spd(&mut self, n: usize) -> Vec<f64> {
        let a = self.vec(n * n);
        let mut s = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let dot: f64 = (0..n).map(|t| a[i * n + t] * a[j * n + t]).sum();
                s[i * n + j] = dot / n as f64 + if i == j { 0.25 } else { 0.0 };
            }
        }
        s
    }
}

struct Seed {
    name: &'static str,
    kind: ModelKind,
    shape: &'static [usize],
    /// Experts (tme) or classes (tlr); 1 for trr.
    k: usize,
    /// Outputs; 0 for tlr.
    d_out: usize,
    gate_rank: usize,
    /// One rank per expert (tme), one for trr, none for tlr.
    expert_ranks: &'static [usize],
    mean: bool,
    covariance: bool,
    extra_metadata: bool,
}

const SEEDS: &[Seed] = &[
    Seed {
        name: "seed-tme-2x3.tme",
        kind: ModelKind::Tme,
        shape: &[2, 3],
        k: 2,
        d_out: 2,
        gate_rank: 2,
        expert_ranks: &[1, 2],
        mean: true,
        covariance: true,
        extra_metadata: true,
    },
    Seed {
        name: "seed-tme-2x2x3.tme",
        kind: ModelKind::Tme,
        shape: &[2, 2, 3],
        k: 3,
        d_out: 1,
        gate_rank: 1,
        expert_ranks: &[1, 1, 2],
        mean: false,
        covariance: true,
        extra_metadata: false,
    },
    Seed {
        name: "seed-trr-3x4-cov.tme",
        kind: ModelKind::Trr,
        shape: &[3, 4],
        k: 1,
        d_out: 2,
        gate_rank: 0,
        expert_ranks: &[2],
        mean: true,
        covariance: true,
        extra_metadata: false,
    },
    Seed {
        name: "seed-trr-5.tme",
        kind: ModelKind::Trr,
        shape: &[5],
        k: 1,
        d_out: 1,
        gate_rank: 0,
        expert_ranks: &[1],
        mean: false,
        covariance: false,
        extra_metadata: true,
    },
    Seed {
        name: "seed-tlr-3x3-4class.tme",
        kind: ModelKind::Tlr,
        shape: &[3, 3],
        k: 4,
        d_out: 0,
        gate_rank: 2,
        expert_ranks: &[],
        mean: true,
        covariance: false,
        extra_metadata: false,
    },
    Seed {
        name: "seed-tlr-6-2class.tme",
        kind: ModelKind::Tlr,
        shape: &[6],
        k: 2,
        d_out: 0,
        gate_rank: 1,
        expert_ranks: &[],
        mean: false,
        covariance: false,
        extra_metadata: false,
    },
];

fn file_bytes(seed: &Seed, rng: &mut Rng) -> Result<Vec<u8>, String> {
    let shape = seed.shape;
    let p: usize = shape.iter().product();
    let mut tensors: Vec<(String, Vec<usize>, Vec<f64>)> = Vec::new();
    if seed.mean {
        tensors.push(("input.mean".into(), shape.to_vec(), rng.vec(p)));
    }
    if seed.kind != ModelKind::Trr {
        let (k, r) = (seed.k, seed.gate_rank);
        tensors.push(("gate.bias".into(), vec![k], rng.vec(k)));
        for (d, &dim) in shape.iter().enumerate() {
            tensors.push((
                format!("gate.factor.{d}"),
                vec![k, r, dim],
                rng.vec(k * r * dim),
            ));
        }
    }
    for (e, &r) in seed.expert_ranks.iter().enumerate() {
        let n = seed.d_out;
        tensors.push((format!("expert.{e}.bias"), vec![n], rng.vec(n)));
        for (d, &dim) in shape.iter().enumerate() {
            tensors.push((
                format!("expert.{e}.factor.{d}"),
                vec![n, r, dim],
                rng.vec(n * r * dim),
            ));
        }
        if seed.covariance {
            tensors.push((format!("expert.{e}.covariance"), vec![n, n], rng.spd(n)));
        }
    }

    let encoded: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(name, shape, v)| {
            (
                name,
                shape,
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views = encoded
        .iter()
        .map(|(name, shape, bytes)| {
            TensorView::new(Dtype::F64, shape.clone(), bytes).map(|v| (name.as_str(), v))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("{}: {e}", seed.name))?;
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let mut metadata: HashMap<String, String> = [
        ("format", "tme".to_string()),
        ("format_version", "1".to_string()),
        ("model", seed.kind.as_str().to_string()),
        ("input_shape", format!("[{}]", dims.join(", "))),
        ("n_experts", seed.k.to_string()),
        ("n_outputs", seed.d_out.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    if seed.extra_metadata {
        metadata.insert("producer".into(), "tme-core fuzz make_corpus".into());
        metadata.insert("params".into(), "{\"lambda\": 0.1}".into());
    }
    let file = serialize(views, Some(metadata)).map_err(|e| format!("{}: {e}", seed.name))?;
    sorted_header(&file).map_err(|e| format!("{}: {e}", seed.name))
}

/// The same file with its JSON header re-written with sorted keys (the metadata's
/// order is otherwise that of a `HashMap`, different on every run), padded with spaces
/// to a multiple of 8 bytes as the safetensors serializer does. The data is unchanged.
fn sorted_header(file: &[u8]) -> Result<Vec<u8>, String> {
    let (prefix, rest) = file.split_first_chunk::<8>().ok_or("no header length")?;
    let n = usize::try_from(u64::from_le_bytes(*prefix)).map_err(|e| e.to_string())?;
    let (header, data) = (rest.get(..n).ok_or("short header")?, &rest[n..]);
    let mut entries: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| e.to_string())?;
    if let Some(meta) = entries.remove("__metadata__") {
        let meta: BTreeMap<String, String> =
            serde_json::from_value(meta).map_err(|e| e.to_string())?;
        let meta = serde_json::to_value(meta).map_err(|e| e.to_string())?;
        entries.insert("__metadata__".into(), meta);
    }
    let mut text = serde_json::to_string(&entries).map_err(|e| e.to_string())?;
    while text.len() % 8 != 0 {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + data.len());
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(data);
    Ok(out)
}

fn run() -> Result<(), String> {
    let dir = match std::env::args_os().nth(1) {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus/from_bytes"),
    };
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    for seed in SEEDS {
        let bytes = file_bytes(seed, &mut rng)?;
        let model =
            Model::from_bytes(&bytes).map_err(|e| format!("{} does not load: {e}", seed.name))?;
        if model.kind() != seed.kind || model.input_shape() != seed.shape {
            return Err(format!("{}: loaded as {model:?}", seed.name));
        }
        let path = dir.join(seed.name);
        std::fs::write(&path, &bytes).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("{} ({} bytes): {model:?}", path.display(), bytes.len());
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("make_corpus: {e}");
            ExitCode::FAILURE
        }
    }
}
