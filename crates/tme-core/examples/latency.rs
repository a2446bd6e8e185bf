//! Per-sample latency of the predictor on the tactile-sized model (8 x 40 inputs, K = 6
//! experts, D_out = 6 outputs, rank 2): 200,000 calls, each timed with `Instant`.
//!
//! Run with `cargo run --release -p tme-core --example latency`.

use std::collections::HashMap;
use std::hint::black_box;
use std::time::Instant;

use safetensors::{serialize, tensor::TensorView, Dtype};
use tme_core::{Kernel, Model, Parallelism, Predictor};

const SHAPE: [usize; 2] = [8, 40];
const K: usize = 6;
const D_OUT: usize = 6;
const RANK: usize = 2;
const CALLS: usize = 200_000;

/// A small xorshift generator: deterministic values in [-1, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.next()).collect()
    }
}

fn model_bytes() -> Vec<u8> {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut tensors: Vec<(String, Vec<usize>, Vec<f64>)> = Vec::new();
    tensors.push(("input.mean".into(), SHAPE.to_vec(), rng.vec(320, 1.0)));
    tensors.push(("gate.bias".into(), vec![K], rng.vec(K, 1.0)));
    for (d, &dim) in SHAPE.iter().enumerate() {
        tensors.push((
            format!("gate.factor.{d}"),
            vec![K, RANK, dim],
            rng.vec(K * RANK * dim, 0.3),
        ));
    }
    for k in 0..K {
        tensors.push((format!("expert.{k}.bias"), vec![D_OUT], rng.vec(D_OUT, 1.0)));
        for (d, &dim) in SHAPE.iter().enumerate() {
            tensors.push((
                format!("expert.{k}.factor.{d}"),
                vec![D_OUT, RANK, dim],
                rng.vec(D_OUT * RANK * dim, 0.3),
            ));
        }
        let mut cov = vec![0.0; D_OUT * D_OUT];
        for i in 0..D_OUT {
            cov[i * D_OUT + i] = 0.1 + 0.01 * k as f64;
        }
        tensors.push((format!("expert.{k}.covariance"), vec![D_OUT, D_OUT], cov));
    }
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(n, s, v)| (n, s, v.iter().flat_map(|x| x.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(&str, TensorView<'_>)> = bytes
        .iter()
        .map(|(n, s, b)| {
            (
                n.as_str(),
                TensorView::new(Dtype::F64, s.clone(), b).expect("view"),
            )
        })
        .collect();
    let metadata: HashMap<String, String> = [
        ("format", "tme"),
        ("format_version", "1"),
        ("model", "tme"),
        ("input_shape", "[8, 40]"),
        ("n_experts", "6"),
        ("n_outputs", "6"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    serialize(views, Some(metadata)).expect("serialize")
}

fn report(label: &str, mut ns: Vec<u64>) {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() as f64 * q) as usize).min(ns.len() - 1)];
    println!(
        "{label:<34} p50 {:>6} ns  p99 {:>6} ns  p99.9 {:>6} ns  max {:>8} ns",
        at(0.5),
        at(0.99),
        at(0.999),
        ns[ns.len() - 1]
    );
}

fn time_calls(mut call: impl FnMut()) -> Vec<u64> {
    for _ in 0..10_000 {
        call();
    }
    let mut ns = Vec::with_capacity(CALLS);
    for _ in 0..CALLS {
        let t = Instant::now();
        call();
        ns.push(t.elapsed().as_nanos() as u64);
    }
    ns
}

fn main() -> Result<(), tme_core::Error> {
    let model = std::sync::Arc::new(Model::from_bytes(&model_bytes())?);
    let p = model.n_inputs();
    println!(
        "model: tme, input {:?}, K = {K}, D_out = {D_OUT}, rank {RANK}: {} x {} folded weights; {CALLS} calls each",
        model.input_shape(),
        p,
        model.n_columns()
    );
    let mut rng = Rng(42);
    let x = rng.vec(p, 1.0);
    let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let mut y = vec![0.0; D_OUT];
    let mut y32 = vec![0.0f32; D_OUT];
    let mut g = vec![0.0; K];
    let mut cov = vec![0.0; D_OUT * D_OUT];

    for kernel in [Kernel::Avx2Fma, Kernel::Portable] {
        let Ok(mut pr) = Predictor::new(model.clone()).with_kernel(kernel) else {
            println!("kernel {}: not available on this CPU", kernel.name());
            continue;
        };
        let name = kernel.name();
        report(
            &format!("predict f64 [{name}]"),
            time_calls(|| {
                pr.predict(black_box(&x), black_box(&mut y))
                    .expect("predict");
            }),
        );
        report(
            &format!("predict_f32 [{name}]"),
            time_calls(|| {
                pr.predict_f32(black_box(&x32), black_box(&mut y32))
                    .expect("predict_f32");
            }),
        );
        report(
            &format!("gate f64 [{name}]"),
            time_calls(|| {
                pr.gate(black_box(&x), black_box(&mut g)).expect("gate");
            }),
        );
        report(
            &format!("predict_covariance [{name}]"),
            time_calls(|| {
                pr.predict_covariance(black_box(&x), black_box(&mut y), black_box(&mut cov))
                    .expect("cov");
            }),
        );
    }

    let n = 10_000;
    let xs = rng.vec(n * p, 1.0);
    let mut ys = vec![0.0; n * D_OUT];
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        model.predict_batch(&xs, &mut ys, Parallelism::Sequential)?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "predict_batch, {n} samples, sequential: {:.2} ms ({:.0} ns per sample)",
        best * 1e3,
        best * 1e9 / n as f64
    );
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        model.predict_batch(&xs, &mut ys, Parallelism::Threads(0))?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "predict_batch, {n} samples, Threads(0) ({}): {:.2} ms ({:.0} ns per sample)",
        if cfg!(feature = "parallel") {
            "all rayon threads"
        } else {
            "sequential: built without `parallel`"
        },
        best * 1e3,
        best * 1e9 / n as f64
    );
    let mut pr = Predictor::new(model.clone());
    let t = Instant::now();
    for row in xs.chunks_exact(p) {
        pr.predict(row, &mut y)?;
    }
    let el = t.elapsed().as_secs_f64();
    println!(
        "predict in a loop, {n} samples: {:.2} ms ({:.0} ns per sample)",
        el * 1e3,
        el * 1e9 / n as f64
    );
    Ok(())
}
