//! `tme-bench load`: the time to load (parse, validate and fold) the largest model files
//! that tme-core's caps allow. For each input shape the rank is the largest that
//! `tme_core::check_model_size` accepts for a tme model with one expert and one output
//! (the most folding work per byte of file), so these are the slowest files a hostile
//! or careless writer can hand the core.

use std::time::Instant;

use tme_core::{check_model_size, Model, ModelKind};

use crate::args::SynthSpec;
use crate::machine;
use crate::synth::model_bytes;

/// Input shapes near the caps: two big modes, a trailing mode of 1 (the fold's worst
/// layout), six modes of 16, and the tactile shape.
const SHAPES: [&[usize]; 4] = [&[2048, 2048], &[1 << 22, 1], &[16; 6], &[8, 40]];

/// The largest rank (up to MAX_RANK) for which a tme model of `shape`, K = 1, D_out = 1,
/// passes the caps.
fn largest_rank(shape: &[usize]) -> Option<usize> {
    let ok = |r: usize| check_model_size(ModelKind::Tme, shape, 1, 1, Some(r), &[r]).is_ok();
    (1..=tme_core::limits::MAX_RANK).rev().find(|&r| ok(r))
}

pub fn run() -> Result<String, String> {
    let m = machine::detect();
    let mut out = format!(
        "tme-bench load: largest model files the caps allow\nmachine: {} ({} logical CPUs, {})\n\n",
        m.cpu,
        m.logical_cpus,
        m.flags.join(", ")
    );
    out.push_str("| input shape | rank | file MB | load s |\n| --- | --- | --- | --- |\n");
    for shape in SHAPES {
        let Some(rank) = largest_rank(shape) else {
            continue;
        };
        let spec = SynthSpec {
            shape: shape.to_vec(),
            experts: 1,
            outputs: 1,
            rank,
            gate_rank: rank,
        };
        let bytes = model_bytes(&spec, 1)?;
        // Best of three: the first run also pays for page faults of fresh allocations.
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let start = Instant::now();
            let model = Model::from_bytes(&bytes).map_err(|e| e.to_string())?;
            best = best.min(start.elapsed().as_secs_f64());
            drop(model);
        }
        out.push_str(&format!(
            "| {shape:?} | {rank} | {:.1} | {best:.3} |\n",
            bytes.len() as f64 / 1e6
        ));
    }
    Ok(out)
}
