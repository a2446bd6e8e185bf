//! The report of `tme-bench control`: the text table and the JSON document of a run.

use serde_json::{json, Value};
use tme_core::control::ControlConfig;

use crate::control::ControlResults;
use crate::measure::Latency;
use crate::report;

fn us(ns: u64) -> String {
    format!("{:.1} us", ns as f64 / 1e3)
}

fn config_summary(c: &ControlConfig) -> String {
    format!(
        "rate_hz {}, filter {}, input_scale {}, outputs fwd/back/close/open {}/{}/{}/{}, \
         holding {}",
        c.rate_hz,
        c.filter
            .map_or("none".to_string(), |f| format!("{} Hz", f.cutoff_hz)),
        c.input_scale,
        c.arm.forward.output,
        c.arm.backward.output,
        c.hand.close.output,
        c.hand.open.output,
        if c.holding.enabled { "on" } else { "off" }
    )
}

pub fn text(r: &ControlResults) -> String {
    let mut o = report::opening("tme-bench control", &r.run);
    let mut line = |s: String| {
        o.push_str(&s);
        o.push('\n');
    };
    let m = &r.run.model;
    line(format!(
        "machine:  {}; {} logical CPUs in /proc/cpuinfo, {} available to this process; kernel {}",
        r.run.machine.cpu, r.run.machine.logical_cpus, r.run.machine.available, r.run.kernel
    ));
    if cfg!(debug_assertions) {
        line("build:    DEBUG build: figures are meaningless, use --release".to_string());
    }
    line(format!(
        "{}, folded {} x {}",
        report::model_summary(&r.run),
        m.n_inputs(),
        m.n_columns()
    ));
    line(format!(
        "config:   {}: {}",
        r.config_origin,
        config_summary(&r.config)
    ));
    line(format!("frames:   {}", r.frames_origin));
    if r.invalid_every > 0 {
        line(format!(
            "          every {}-th frame made invalid (a NaN)",
            r.invalid_every
        ));
    }
    let pacing = match &r.paced {
        Some(p) => format!(
            "paced at {} Hz (period {:.1} us; absolute deadlines; sleep until {} us before each \
             release, then spin)",
            p.rate_hz,
            1e6 / p.rate_hz,
            p.spin_us
        ),
        None => "unpaced (back to back)".to_string(),
    };
    line(format!(
        "loop:     {} timed steps after {} untimed warm-up steps; {pacing}",
        r.steps, r.warmup
    ));
    line(format!(
        "          {:.2} s, {:.0} steps/s; {} allocations in the timed loop",
        r.elapsed_s,
        r.steps as f64 / r.elapsed_s,
        r.allocations
    ));
    line(String::new());
    line(
        "per-step latency of Controller::step (filter + predict + map), one Instant::now() pair a step:"
            .to_string(),
    );
    line(format!(
        "{:<24}{:>9}{:>9}{:>9}{:>11}{:>11}",
        "ns", "p50", "p99", "p99.9", "max", "mean"
    ));
    let row = |name: &str, l: &Latency| {
        format!(
            "{name:<24}{:>9}{:>9}{:>9}{:>11}{:>11.1}",
            l.quantile(0.5),
            l.quantile(0.99),
            l.quantile(0.999),
            l.max(),
            l.mean()
        )
    };
    line(row("step", &r.latency));
    line(row("timer (empty region)", &r.timer));
    if let Some(p) = &r.paced {
        line(row("wake-up (start - release)", &p.wake));
        line(String::new());
        line(format!(
            "deadlines (a step must finish before the next release): {} missed of {} ({:.4} %), \
             in {} episodes; worst lateness {}",
            p.missed,
            r.steps,
            100.0 * p.missed as f64 / r.steps as f64,
            p.episodes,
            p.worst.first().map_or("-".to_string(), |&(_, l)| us(l))
        ));
        if p.missed > 0 {
            line(format!(
                "          {} of them started after their deadline (the thread did not run in \
                 time); the others started in time, and the longest of those steps took {}",
                p.missed_late_start,
                p.longest_missed_step.map_or("-".to_string(), us)
            ));
        }
        if !p.worst.is_empty() {
            let list: Vec<String> = p
                .worst
                .iter()
                .map(|&(k, l)| format!("step {k}: {}", us(l)))
                .collect();
            line(format!("          largest: {}", list.join(", ")));
        }
    }
    line(String::new());
    let s = &r.stats;
    line(format!(
        "controller: {} steps, {} invalid inputs, {} failed predictions",
        s.steps, s.invalid_inputs, s.failed_predictions
    ));
    let n = r.steps.max(1) as f64;
    line(format!(
        "hold state after the step: free {:.1} %, holding {:.1} %, releasing {:.1} %",
        100.0 * r.hold_steps[0] as f64 / n,
        100.0 * r.hold_steps[1] as f64 / n,
        100.0 * r.hold_steps[2] as f64 / n
    ));
    o
}

pub fn json(r: &ControlResults) -> String {
    let m = &r.run.model;
    let paced = match &r.paced {
        Some(p) => json!({
            "rate_hz": p.rate_hz,
            "spin_us": p.spin_us,
            "wake_up": report::latency_json(&p.wake),
            "missed_deadlines": p.missed,
            "miss_episodes": p.episodes,
            "missed_late_start": p.missed_late_start,
            "longest_missed_step_ns": p.longest_missed_step,
            "worst_lateness_ns": p.worst.first().map(|&(_, l)| l),
            "largest_latenesses": p.worst.iter().map(|&(k, l)| json!({"step": k, "ns": l})).collect::<Vec<_>>(),
        }),
        None => Value::Null,
    };
    let doc = json!({
        "tme_core_version": tme_core::version(),
        "command": r.run.command,
        "debug_build": cfg!(debug_assertions),
        "machine": {
            "cpu": r.run.machine.cpu,
            "logical_cpus": r.run.machine.logical_cpus,
            "available_parallelism": r.run.machine.available,
            "kernel": r.run.kernel,
        },
        "model": {
            "origin": r.run.info.origin,
            "kind": m.kind().as_str(),
            "input_shape": m.input_shape(),
            "n_experts": m.n_experts(),
            "n_outputs": m.n_outputs(),
        },
        "config": {
            "origin": r.config_origin,
            "document": serde_json::from_str::<Value>(&r.config.to_json()).unwrap_or(Value::Null),
        },
        "frames": r.frames_origin,
        "invalid_every": r.invalid_every,
        "steps": r.steps,
        "warmup_steps": r.warmup,
        "elapsed_s": r.elapsed_s,
        "allocations": r.allocations,
        "step_latency": report::latency_json(&r.latency),
        "timer": report::latency_json(&r.timer),
        "paced": paced,
        "stats": {
            "steps": r.stats.steps,
            "invalid_inputs": r.stats.invalid_inputs,
            "failed_predictions": r.stats.failed_predictions,
        },
        "hold_steps": {"free": r.hold_steps[0], "holding": r.hold_steps[1], "releasing": r.hold_steps[2]},
    });
    let mut text = serde_json::to_string_pretty(&doc).unwrap_or_default();
    text.push('\n');
    text
}
