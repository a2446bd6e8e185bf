//! Writes the seed corpus of the `from_bytes` fuzz target: a few small, valid model
//! files of each kind (tme, trr, tlr), each checked to load with `Model::from_bytes`.
//!
//! `cargo run --example make_corpus [DIR]` (from crates/tme-core/fuzz; DIR defaults to
//! corpus/from_bytes). Deterministic: the same bytes every run (tme-testkit writes the
//! header with its keys sorted).

use std::path::PathBuf;
use std::process::ExitCode;

use tme_core::{Model, ModelKind};
use tme_testkit::{random_model, Rng, Spec};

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

/// The bytes of one seed file: a random model drawn from `rng` (uniform factors in
/// [-1, 1), covariances A A^T / n + 0.25 I), with `producer` and `params` only when the
/// seed asks for extra metadata.
fn file_bytes(seed: &Seed, rng: &mut Rng) -> Vec<u8> {
    let spec = Spec {
        kind: seed.kind.as_str(),
        input_shape: seed.shape.to_vec(),
        n_experts: seed.k,
        n_outputs: seed.d_out,
        gate_rank: seed.gate_rank,
        expert_ranks: seed.expert_ranks.to_vec(),
        mean: seed.mean,
        trr_covariance: seed.covariance,
        covariance_shift: 0.25,
        seed: 0, // unused: the draws come from `rng`
    };
    let mut file = random_model(&spec, rng);
    if seed.kind == ModelKind::Tlr {
        file.remove_meta("classes");
    }
    if seed.extra_metadata {
        file.set_meta("producer", "tme-core fuzz make_corpus");
    } else {
        file.remove_meta("producer").remove_meta("params");
    }
    file.to_bytes()
}

fn run() -> Result<(), String> {
    let dir = match std::env::args_os().nth(1) {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus/from_bytes"),
    };
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut rng = Rng::from_state(0x2545_f491_4f6c_dd1d);
    for seed in SEEDS {
        let bytes = file_bytes(seed, &mut rng);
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
