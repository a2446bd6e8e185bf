//! Rendering of the results: a text report, or one JSON document.

use serde_json::{json, Value};

use crate::measure::{warmup_calls, Latency, Repeated};
use crate::{GemmRow, Results, Run, CORE_CHUNK_ROWS, SQUARE_GEMM};

/// Quotes an argument for a POSIX shell when it needs it.
fn shell_quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=:,+%@".contains(c));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

pub(crate) fn command_line(args: &[String]) -> String {
    args.iter()
        .map(|a| shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}

pub(crate) fn cargo_equivalent(args: &[String]) -> String {
    let mut s = "cargo run --release -p tme-bench --".to_string();
    for a in args.iter().skip(1) {
        s.push(' ');
        s.push_str(&shell_quote(a));
    }
    s
}

/// GFLOP/s of `flops` done in `seconds`.
fn gflops(flops: f64, seconds: f64) -> f64 {
    flops / seconds / 1e9
}

fn gemm_rate(g: &GemmRow) -> f64 {
    gflops(g.flops_per_rep * g.rep.reps as f64, g.rep.seconds)
}

fn ranks(r: &Results) -> String {
    let ranks = r.run.model.expert_ranks();
    match ranks.first() {
        None => "none".to_string(),
        Some(&first) if ranks.iter().all(|&x| x == first) => {
            format!("{first} (all {})", ranks.len())
        }
        Some(_) => format!("{ranks:?}"),
    }
}

fn columns_formula(r: &Results) -> &'static str {
    match r.run.model.kind() {
        tme_core::ModelKind::Tme => "C = K + K*D_out",
        tme_core::ModelKind::Trr => "C = D_out",
        tme_core::ModelKind::Tlr => "C = K",
    }
}

/// Samples a second of a batch run.
fn samples_per_s(n: usize, rep: &Repeated) -> f64 {
    (n * rep.reps) as f64 / rep.seconds
}

fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

/// The first lines of both text reports: the title with tme-core's version, then the
/// command as given and as a cargo command.
pub fn opening(title: &str, run: &Run) -> String {
    format!(
        "{title} (tme-core {})\ncommand:  {}\n          (= {})\n",
        tme_core::version(),
        command_line(&run.command),
        cargo_equivalent(&run.command)
    )
}

/// The start of the `model:` line of both text reports: kind, origin and sizes.
pub fn model_summary(run: &Run) -> String {
    let m = &run.model;
    format!(
        "model:    {} from {}: input {:?} (P = {}), K = {}, D_out = {}",
        m.kind(),
        run.info.origin,
        m.input_shape(),
        m.n_inputs(),
        m.n_experts(),
        m.n_outputs()
    )
}

/// The text report.
pub fn text(r: &Results) -> String {
    let mut o = opening("tme-bench", &r.run);
    let mut line = |s: String| {
        o.push_str(&s);
        o.push('\n');
    };
    let m = &r.run.model;
    let (p, c, k) = (m.n_inputs(), m.n_columns(), m.n_experts());
    let peak = gemm_rate(&r.gemm_square);

    line(format!(
        "machine:  {}; {} logical CPUs in /proc/cpuinfo, {} available to this process; flags: {}",
        r.run.machine.cpu,
        r.run.machine.logical_cpus,
        r.run.machine.available,
        if r.run.machine.flags.is_empty() {
            "none of avx2/fma/avx512f".to_string()
        } else {
            r.run.machine.flags.join(" ")
        }
    ));
    line(format!(
        "kernel:   {} (Predictor::kernel(), chosen by tme-core at run time); everything below runs on one thread",
        r.run.kernel
    ));
    if cfg!(debug_assertions) {
        line("build:    DEBUG build: figures are meaningless, use --release".to_string());
    }
    line(format!(
        "{}, gate rank {}, expert ranks {}{}",
        model_summary(&r.run),
        m.gate_rank().map_or("none".to_string(), |g| g.to_string()),
        ranks(r),
        if m.input_mean().is_some() {
            ", input.mean"
        } else {
            ""
        },
    ));
    line(format!(
        "          folded weights P x C = {p} x {c} ({}); file {} bytes, loaded in {:.2} ms",
        columns_formula(r),
        r.run.info.file_bytes,
        r.run.info.load_seconds * 1e3
    ));

    line(String::new());
    line(format!(
        "per-sample latency, ns: {} timed calls each after {} warm-up calls, cycling through {} random samples",
        r.timer.calls(),
        warmup_calls(r.timer.calls()),
        r.n_samples
    ));
    line("(x = input mean + U[-1, 1)); one Instant::now() pair per call; the timer overhead is not subtracted".to_string());
    line(format!(
        "{:<22}{:>9}{:>9}{:>9}{:>11}{:>11}{:>11}{:>13}{:>9}",
        "call", "p50", "p99", "p99.9", "max", "mean", "FLOP/call", "GFLOP/s@p50", "of GEMM"
    ));
    let lat_cols = |name: &str, l: &Latency, flops: Option<f64>| {
        let (f, rate, frac) = match flops {
            Some(f) if f > 0.0 => {
                let rate = f / l.quantile(0.5).max(1) as f64;
                (format!("{f:.0}"), format!("{rate:.2}"), pct(rate / peak))
            }
            Some(_) => ("0".into(), "-".into(), "-".into()),
            None => ("-".into(), "-".into(), "-".into()),
        };
        format!(
            "{name:<22}{:>9}{:>9}{:>9}{:>11}{:>11.1}{f:>11}{rate:>13}{frac:>9}",
            l.quantile(0.5),
            l.quantile(0.99),
            l.quantile(0.999),
            l.max(),
            l.mean()
        )
    };
    line(lat_cols("timer (empty region)", &r.timer, None));
    for row in &r.latency {
        match &row.result {
            Ok(l) => line(lat_cols(row.name, l, Some(row.flops))),
            Err(why) => line(format!("{:<22}{why}", row.name)),
        }
    }

    line(String::new());
    line(format!(
        "batch throughput: Model::predict_batch, Parallelism::Sequential, repeated to >= 0.2 s; distinct random rows \
         (the largest input is {} MiB; smaller batches reuse its first rows, so they run from cache)",
        (r.batch.iter().filter(|b| b.result.is_ok()).map(|b| b.n).max().unwrap_or(0) * p * 8) >> 20
    ));
    line(format!(
        "{:<8}{:>8}{:>10}{:>14}{:>12}{:>10}{:>9}",
        "batch", "reps", "seconds", "samples/s", "ns/sample", "GFLOP/s", "of GEMM"
    ));
    for b in &r.batch {
        match &b.result {
            Ok(rep) => {
                let sps = samples_per_s(b.n, rep);
                let rate = r.batch_flops * sps / 1e9;
                line(format!(
                    "{:<8}{:>8}{:>10.3}{:>14.0}{:>12.1}{:>10.2}{:>9}",
                    b.n,
                    rep.reps,
                    rep.seconds,
                    sps,
                    1e9 / sps,
                    rate,
                    pct(rate / peak)
                ));
            }
            Err(why) => line(format!("{:<8}{why}", b.n)),
        }
    }

    line(String::new());
    line("dense GEMM reference: faer 0.24 matmul(dst, Accum::Replace, lhs, rhs, 1.0, Par::Seq), f64, this thread, repeated to >= 0.5 s".to_string());
    line(format!(
        "{:<44}{:>8}{:>10}{:>10}",
        "shape (m x k x n)", "reps", "seconds", "GFLOP/s"
    ));
    let mut gemm_line = |g: &GemmRow| {
        line(format!(
            "{:<44}{:>8}{:>10.3}{:>10.2}",
            g.label,
            g.rep.reps,
            g.rep.seconds,
            gemm_rate(g)
        ))
    };
    gemm_line(&r.gemm_square);
    if let Some((one, chunked)) = &r.gemm_batch {
        gemm_line(one);
        gemm_line(chunked);
    }

    line(String::new());
    line(format!(
        "how close to the hardware: FLOP rate / the {SQUARE_GEMM}^3 GEMM rate ({peak:.2} GFLOP/s)"
    ));
    for row in &r.latency {
        if let Ok(l) = &row.result {
            if row.flops > 0.0 {
                let rate = row.flops / l.quantile(0.5).max(1) as f64;
                line(format!(
                    "  {:<34}{rate:>8.2} GFLOP/s = {:>7}",
                    format!("{} (p50)", row.name),
                    pct(rate / peak)
                ));
            }
        }
    }
    for b in &r.batch {
        if let Ok(rep) = &b.result {
            let rate = r.batch_flops * samples_per_s(b.n, rep) / 1e9;
            line(format!(
                "  {:<34}{rate:>8.2} GFLOP/s = {:>7}",
                format!("predict_batch, batch {}", b.n),
                pct(rate / peak)
            ));
        }
    }
    if let (Some((one, chunked)), Some(b)) = (
        &r.gemm_batch,
        r.batch.iter().rev().find(|b| b.result.is_ok()),
    ) {
        if let Ok(rep) = &b.result {
            let ratio = one.rep.per_rep() / rep.per_rep();
            let target = if ratio >= 0.7 { "met" } else { "NOT met" };
            line(format!(
                "batch {} throughput / bare faer GEMM of the same shape ({} x {p} x {c}, one call): {} (issue target >= 70 %: {target})",
                b.n,
                b.n,
                pct(ratio)
            ));
            line(format!(
                "  (against the same GEMM in {CORE_CHUNK_ROWS}-row chunks, as predict_batch runs it: {})",
                pct(chunked.rep.per_rep() / rep.per_rep())
            ));
        }
    }
    line(String::new());
    line(format!(
        "FLOPs counted: 2 P C = {:.0} per prediction (the product of x with the folded P x C weights); gate 2 P K = {:.0} \
         ({}); bias, softmax (K exp), mixing (K D_out), the finiteness checks and the covariance (K D_out^2) are not counted. \
         predict_f32 is compared with the f64 GEMM rate (an f32 GEMM would peak about twice as high).",
        r.batch_flops,
        2.0 * (p * k) as f64,
        if m.kind() == tme_core::ModelKind::Trr { "0 for trr: its gate is constant" } else { "gate columns only" }
    ));
    o
}

pub(crate) fn latency_json(l: &Latency) -> Value {
    json!({
        "calls": l.calls(),
        "p50_ns": l.quantile(0.5),
        "p99_ns": l.quantile(0.99),
        "p999_ns": l.quantile(0.999),
        "max_ns": l.max(),
        "min_ns": l.min(),
        "mean_ns": l.mean(),
    })
}

fn gemm_json(g: &GemmRow) -> Value {
    json!({
        "shape": g.label,
        "flops_per_call": g.flops_per_rep,
        "reps": g.rep.reps,
        "seconds": g.rep.seconds,
        "gflops": gemm_rate(g),
    })
}

/// The JSON document (same figures as the text report).
pub fn json(r: &Results) -> String {
    let m = &r.run.model;
    let peak = gemm_rate(&r.gemm_square);
    let latency: Vec<Value> = r
        .latency
        .iter()
        .map(|row| match &row.result {
            Ok(l) => {
                let mut v = latency_json(l);
                let rate = row.flops / l.quantile(0.5).max(1) as f64;
                v["name"] = json!(row.name);
                v["flops_per_call"] = json!(row.flops);
                v["gflops_at_p50"] = json!(rate);
                v["fraction_of_gemm"] = json!(rate / peak);
                v
            }
            Err(why) => json!({ "name": row.name, "skipped": why }),
        })
        .collect();
    let batch: Vec<Value> = r
        .batch
        .iter()
        .map(|b| match &b.result {
            Ok(rep) => {
                let sps = samples_per_s(b.n, rep);
                let rate = r.batch_flops * sps / 1e9;
                json!({
                    "batch": b.n,
                    "reps": rep.reps,
                    "seconds": rep.seconds,
                    "samples_per_s": sps,
                    "ns_per_sample": 1e9 / sps,
                    "gflops": rate,
                    "fraction_of_gemm": rate / peak,
                })
            }
            Err(why) => json!({ "batch": b.n, "skipped": why }),
        })
        .collect();
    let last = r.batch.iter().rev().find_map(|b| b.result.as_ref().ok());
    let (gemm_batch, ratio, ratio_chunked) = match (&r.gemm_batch, last) {
        (Some((one, chunked)), Some(rep)) => (
            json!([gemm_json(one), gemm_json(chunked)]),
            json!(one.rep.per_rep() / rep.per_rep()),
            json!(chunked.rep.per_rep() / rep.per_rep()),
        ),
        _ => (json!([]), Value::Null, Value::Null),
    };
    let doc = json!({
        "tme_core_version": tme_core::version(),
        "command": command_line(&r.run.command),
        "cargo_command": cargo_equivalent(&r.run.command),
        "debug_build": cfg!(debug_assertions),
        "machine": {
            "cpu": r.run.machine.cpu,
            "logical_cpus": r.run.machine.logical_cpus,
            "available_parallelism": r.run.machine.available,
            "flags": r.run.machine.flags,
            "kernel": r.run.kernel,
        },
        "model": {
            "origin": r.run.info.origin,
            "kind": m.kind().as_str(),
            "input_shape": m.input_shape(),
            "n_inputs": m.n_inputs(),
            "n_experts": m.n_experts(),
            "n_outputs": m.n_outputs(),
            "n_columns": m.n_columns(),
            "gate_rank": m.gate_rank(),
            "expert_ranks": m.expert_ranks(),
            "file_bytes": r.run.info.file_bytes,
            "load_seconds": r.run.info.load_seconds,
            "seed": r.seed,
        },
        "latency": {
            "warmup_calls": warmup_calls(r.timer.calls()),
            "samples": r.n_samples,
            "timer_overhead": latency_json(&r.timer),
            "calls": latency,
        },
        "batch": { "flops_per_sample": r.batch_flops, "rows": batch },
        "gemm": { "square": gemm_json(&r.gemm_square), "batch_shape": gemm_batch },
        "batch_over_bare_gemm": ratio,
        "batch_over_chunked_gemm": ratio_chunked,
    });
    let mut s =
        serde_json::to_string_pretty(&doc).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"));
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting() {
        assert_eq!(shell_quote("--synthetic"), "--synthetic");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        let args = [
            "target/release/tme-bench".to_string(),
            "--model".into(),
            "x y".into(),
        ];
        assert_eq!(
            cargo_equivalent(&args),
            "cargo run --release -p tme-bench -- --model 'x y'"
        );
    }
}
