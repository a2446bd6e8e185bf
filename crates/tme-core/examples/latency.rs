//! Per-sample latency of the predictor on the tactile-sized model (8 x 40 inputs, K = 6
//! experts, D_out = 6 outputs, rank 2): 200,000 calls, each timed with `Instant`.
//!
//! Run with `cargo run --release -p tme-core --example latency`.

use std::hint::black_box;
use std::time::Instant;

use tme_core::{Kernel, Model, Parallelism, Predictor};
use tme_testkit::{FileSpec, Rng};

const SHAPE: [usize; 2] = [8, 40];
const K: usize = 6;
const D_OUT: usize = 6;
const RANK: usize = 2;
const CALLS: usize = 200_000;

/// The model file: random factors (a fixed stream, the same every run), diagonal
/// covariances.
fn model_bytes() -> Vec<u8> {
    let mut rng = Rng::from_state(0x9e37_79b9_7f4a_7c15);
    let mut file = FileSpec::new("tme", &SHAPE, K, D_OUT);
    file.push_f64("input.mean", &SHAPE, &rng.vec(320));
    file.push_f64("gate.bias", &[K], &rng.vec(K));
    for (d, &dim) in SHAPE.iter().enumerate() {
        let values = rng.scaled_vec(K * RANK * dim, 0.3);
        file.push_f64(&format!("gate.factor.{d}"), &[K, RANK, dim], &values);
    }
    for k in 0..K {
        file.push_f64(&format!("expert.{k}.bias"), &[D_OUT], &rng.vec(D_OUT));
        for (d, &dim) in SHAPE.iter().enumerate() {
            let values = rng.scaled_vec(D_OUT * RANK * dim, 0.3);
            file.push_f64(
                &format!("expert.{k}.factor.{d}"),
                &[D_OUT, RANK, dim],
                &values,
            );
        }
        let mut cov = vec![0.0; D_OUT * D_OUT];
        for i in 0..D_OUT {
            cov[i * D_OUT + i] = 0.1 + 0.01 * k as f64;
        }
        file.push_f64(&format!("expert.{k}.covariance"), &[D_OUT, D_OUT], &cov);
    }
    file.to_bytes()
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
    let mut rng = Rng::from_state(42);
    let x = rng.vec(p);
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
    let xs = rng.vec(n * p);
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
