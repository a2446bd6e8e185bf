//! tme-bench: per-sample latency and batch throughput of tme-core, each also expressed
//! as a fraction of this machine's dense matrix-multiply rate (faer, one thread).
//!
//! `cargo run --release -p tme-bench -- --synthetic 8x40 --experts 6 --outputs 6 --rank 2`
//! or `... -- --model FILE`; `--help` lists the options. `tme-bench control ...` times
//! the control loop instead (`control.rs`), `tme-bench load` the load time of the
//! largest files the caps allow (`load.rs`). See README.md for what each figure means.

mod args;
mod control;
mod control_report;
mod load;
mod machine;
mod measure;
mod report;
mod synth;

use std::io::Write;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tme_core::{Model, ModelKind, Parallelism, Predictor};

use args::{Args, Command, Source};

#[global_allocator]
static ALLOCATOR: tme_testkit::Counting = tme_testkit::Counting;
use measure::{Latency, Repeated};
use tme_testkit::Rng;

/// Batch sizes of the throughput table.
pub const BATCH_SIZES: [usize; 4] = [1, 64, 1024, 65536];
/// Rows per GEMM inside `Model::predict_batch` (tme-core's chunk size).
pub const CORE_CHUNK_ROWS: usize = 1024;
/// Size of the square reference GEMM.
pub const SQUARE_GEMM: usize = 1024;
/// Distinct random samples the latency loops cycle through.
const LATENCY_SAMPLES: usize = 256;
/// Largest input buffer allocated for the batch table (bytes).
const MAX_BATCH_BYTES: usize = 2 << 30;

const MIN_BATCH_WORK: Duration = Duration::from_millis(200);
const MIN_GEMM_WORK: Duration = Duration::from_millis(500);

/// Where the model came from, for the report.
pub struct ModelInfo {
    pub origin: String,
    pub file_bytes: usize,
    pub load_seconds: f64,
}

/// What both benchmarks report first: the command, where it ran, and on which model.
pub struct Run {
    pub command: Vec<String>,
    pub machine: machine::Machine,
    pub kernel: &'static str,
    pub model: Arc<Model>,
    pub info: ModelInfo,
}

impl Run {
    /// A run of `command` on `model`, on this machine (detected now).
    pub fn new(
        command: Vec<String>,
        kernel: &'static str,
        model: Arc<Model>,
        info: ModelInfo,
    ) -> Run {
        Run {
            command,
            machine: machine::detect(),
            kernel,
            model,
            info,
        }
    }
}

/// One row of the latency table.
pub struct LatencyRow {
    pub name: &'static str,
    /// FLOPs counted per call (the matrix-vector product only).
    pub flops: f64,
    pub result: Result<Latency, String>,
}

impl LatencyRow {
    /// The row of a measurement that worked.
    fn measured(name: &'static str, flops: f64, latency: Latency) -> LatencyRow {
        LatencyRow {
            name,
            flops,
            result: Ok(latency),
        }
    }
}

/// One row of the batch table.
pub struct BatchRow {
    pub n: usize,
    pub result: Result<Repeated, String>,
}

/// One GEMM reference rate.
pub struct GemmRow {
    pub label: String,
    pub flops_per_rep: f64,
    pub rep: Repeated,
}

pub struct Results {
    pub run: Run,
    pub seed: u64,
    pub n_samples: usize,
    pub timer: Latency,
    pub latency: Vec<LatencyRow>,
    /// FLOPs counted per sample of a batch (2 P C).
    pub batch_flops: f64,
    pub batch: Vec<BatchRow>,
    pub gemm_square: GemmRow,
    /// The batch GEMM's own shape: one call, then in tme-core's 1024-row chunks.
    pub gemm_batch: Option<(GemmRow, GemmRow)>,
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tme-bench: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<(), String> {
    let command = std::env::args_os()
        .map(|a| {
            a.into_string()
                .map_err(|a| format!("argument {a:?} is not valid UTF-8"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if command.get(1).map(String::as_str) == Some("load") {
        let text = load::run()?;
        return std::io::stdout()
            .lock()
            .write_all(text.as_bytes())
            .map_err(|e| format!("cannot write the report to stdout: {e}"));
    }
    let args = match args::parse(command.iter().skip(1).cloned())? {
        Command::Help => {
            println!("{}", args::USAGE);
            return Ok(());
        }
        Command::ControlHelp => {
            println!("{}", args::CONTROL_USAGE);
            return Ok(());
        }
        Command::Control(args) => {
            let results = control::run(&args, command)?;
            let text = if args.json {
                control_report::json(&results)
            } else {
                control_report::text(&results)
            };
            return std::io::stdout()
                .lock()
                .write_all(text.as_bytes())
                .map_err(|e| format!("cannot write the report to stdout: {e}"));
        }
        Command::Run(args) => args,
    };
    let results = bench(&args, command)?;
    let text = if args.json {
        report::json(&results)
    } else {
        report::text(&results)
    };
    std::io::stdout()
        .lock()
        .write_all(text.as_bytes())
        .map_err(|e| format!("cannot write the report to stdout: {e}"))
}

/// The model of a run: a file, or a synthetic model made from `seed`.
pub fn load(source: &Source, seed: u64) -> Result<(Model, ModelInfo), String> {
    match source {
        Source::File(path) => {
            let file_bytes = std::fs::metadata(path)
                .map(|m| m.len() as usize)
                .map_err(|e| format!("cannot read model file `{}`: {e}", path.display()))?;
            let t0 = Instant::now();
            let model = Model::load(path).map_err(|e| e.to_string())?;
            let info = ModelInfo {
                origin: format!("file {}", path.display()),
                file_bytes,
                load_seconds: t0.elapsed().as_secs_f64(),
            };
            Ok((model, info))
        }
        Source::Synthetic(spec) => {
            let bytes = synth::model_bytes(spec, seed)?;
            let t0 = Instant::now();
            let model = Model::from_bytes(&bytes)
                .map_err(|e| format!("tme-core refused the synthetic model: {e}"))?;
            let info = ModelInfo {
                origin: format!("synthetic (seed {seed})"),
                file_bytes: bytes.len(),
                load_seconds: t0.elapsed().as_secs_f64(),
            };
            Ok((model, info))
        }
    }
}

/// `rows` random samples: the model's input mean (if any) plus uniform [-1, 1) noise.
fn samples(model: &Model, rows: usize, rng: &mut Rng) -> Vec<f64> {
    let p = model.n_inputs();
    let mut xs = rng.vec(rows * p);
    if let Some(mean) = model.input_mean() {
        for row in xs.chunks_exact_mut(p) {
            for (x, m) in row.iter_mut().zip(mean) {
                *x += m;
            }
        }
    }
    xs
}

fn bench(args: &Args, command: Vec<String>) -> Result<Results, String> {
    let (model, info) = load(&args.source, args.seed)?;
    let model = Arc::new(model);
    let mut predictor = Predictor::new(Arc::clone(&model));
    let kernel = predictor.kernel().name();
    let p = model.n_inputs();
    let k = model.n_experts();
    let c = model.n_columns();
    let d_out = model.n_outputs();
    let mut rng = Rng::new(args.seed.wrapping_add(1));

    // Per-sample latency, cycling through a fixed set of samples.
    let n_samples = LATENCY_SAMPLES.min((64 << 20) / (8 * p)).max(1);
    let xs = samples(&model, n_samples, &mut rng);
    let xs32: Vec<f32> = xs.iter().map(|&v| v as f32).collect();
    let mut y = vec![0.0; model.prediction_len()];
    let mut y32 = vec![0.0f32; model.prediction_len()];
    let mut g = vec![0.0; k];
    let mut cov = vec![0.0; d_out * d_out];
    let calls = args.calls;
    let err = |what: &str| {
        let what = what.to_string();
        move |e: tme_core::Error| format!("{what} failed on a random sample: {e}")
    };

    // The row of a measurement that must work: a failure of `what` ends the run.
    let row = |name, what, flops, r: Result<Latency, tme_core::Error>| {
        r.map(|latency| LatencyRow::measured(name, flops, latency))
            .map_err(err(what))
    };

    let timer = measure::timer_overhead(calls);
    let mut latency = Vec::new();
    let mv = 2.0 * (p * c) as f64;
    let r = measure::latency(calls, &xs, p, |x| predictor.predict(x, &mut y));
    latency.push(row("predict (f64)", "predict", mv, r)?);
    let r = measure::latency(calls, &xs32, p, |x| predictor.predict_f32(x, &mut y32));
    latency.push(row("predict_f32", "predict_f32", mv, r)?);
    let gate_flops = match model.kind() {
        ModelKind::Trr => 0.0,
        _ => 2.0 * (p * k) as f64,
    };
    let r = measure::latency(calls, &xs, p, |x| predictor.gate(x, &mut g));
    latency.push(row("gate", "gate", gate_flops, r)?);
    let result = if model.has_predictive_covariance() {
        let r = measure::latency(calls, &xs, p, |x| {
            predictor.predict_covariance(x, &mut y, &mut cov)
        });
        Ok(r.map_err(err("predict_covariance"))?)
    } else {
        Err(format!(
            "not available for this {} model (no expert covariance)",
            model.kind()
        ))
    };
    latency.push(LatencyRow {
        name: "predict_covariance",
        flops: mv,
        result,
    });
    std::hint::black_box((&y, &y32, &g, &cov));

    // Batch throughput. The rows are distinct random samples; the smaller batches are
    // the first rows of the same buffer.
    let fits = |n: usize| n.saturating_mul(p).saturating_mul(8) <= MAX_BATCH_BYTES;
    let max_rows = BATCH_SIZES
        .into_iter()
        .filter(|&n| fits(n))
        .max()
        .unwrap_or(0);
    let big = samples(&model, max_rows, &mut rng);
    let mut batch = Vec::new();
    for n in BATCH_SIZES {
        let result = if n <= max_rows {
            let mut ys = vec![0.0; n * model.prediction_len()];
            let xs = &big[..n * p];
            let r = measure::repeat(MIN_BATCH_WORK, || {
                model.predict_batch(xs, &mut ys, Parallelism::Sequential)
            });
            std::hint::black_box(&ys);
            Ok(r.map_err(err("predict_batch"))?)
        } else {
            Err(format!(
                "skipped: the input alone would take {} MiB",
                n.saturating_mul(p).saturating_mul(8) >> 20
            ))
        };
        batch.push(BatchRow { n, result });
    }

    // GEMM references, last: faer's kernels may leave the upper halves of the vector
    // registers dirty, which would slow down legacy-SSE code timed after them.
    let s = SQUARE_GEMM;
    let gemm_square = GemmRow {
        label: format!("{s} x {s} x {s} (column-major)"),
        flops_per_rep: 2.0 * (s * s * s) as f64,
        rep: measure::gemm_square(s, MIN_GEMM_WORK, &mut rng),
    };
    let gemm_batch = (max_rows >= 1).then(|| {
        let flops = 2.0 * (max_rows * p * c) as f64;
        let one = GemmRow {
            label: format!("{max_rows} x {p} x {c}, one call"),
            flops_per_rep: flops,
            rep: measure::gemm_batch_shape(&big, max_rows, p, c, max_rows, MIN_GEMM_WORK, &mut rng),
        };
        let chunked = GemmRow {
            label: format!("{max_rows} x {p} x {c}, {CORE_CHUNK_ROWS}-row chunks"),
            flops_per_rep: flops,
            rep: measure::gemm_batch_shape(
                &big,
                max_rows,
                p,
                c,
                CORE_CHUNK_ROWS,
                MIN_GEMM_WORK,
                &mut rng,
            ),
        };
        (one, chunked)
    });

    Ok(Results {
        run: Run::new(command, kernel, model, info),
        batch_flops: mv,
        seed: args.seed,
        n_samples,
        timer,
        latency,
        batch,
        gemm_square,
        gemm_batch,
    })
}
