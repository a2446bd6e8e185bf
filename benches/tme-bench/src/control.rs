//! `tme-bench control`: `Controller::step` (filter + predict + map) in a loop paced at a
//! fixed rate with absolute deadlines (sleep, then spin), its per-step latency, the
//! missed deadlines and the allocations of the timed loop.

use std::path::Path;
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use tme_core::control::{ControlConfig, ControlStats, Controller, HoldState};
use tme_core::{Model, Predictor};

use crate::args::{ControlArgs, Source, SynthSpec};
use crate::measure::{self, Latency};
use crate::Run;
use tme_testkit::Rng;

/// The synthetic model when no `--model` is given: the tactile size.
fn synthetic_spec() -> SynthSpec {
    SynthSpec {
        shape: vec![8, 40],
        experts: 6,
        outputs: 6,
        rank: 2,
        gate_rank: 2,
    }
}

/// The built-in configuration: outputs 0-3 of the model drive arm forward/backward and
/// hand close/open, the 1 Hz filter of the paper's offline pipeline, holding on.
pub fn default_config(rate_hz: f64) -> String {
    format!(
        r#"{{
  "rate_hz": {rate_hz:?},
  "filter": {{"cutoff_hz": 1.0}},
  "input_scale": 1.0,
  "arm": {{
    "forward": {{"output": 0, "threshold": 0.2, "gain": 0.5}},
    "backward": {{"output": 1, "threshold": 0.2, "gain": 0.5}},
    "max_velocity": 0.25
  }},
  "hand": {{
    "close": {{"output": 2, "threshold": 0.2, "gain": 1.5}},
    "open": {{"output": 3, "threshold": 0.2, "gain": 1.5}},
    "max_rate": 1.0
  }},
  "holding": {{"enabled": true, "release_threshold": 0.3}}
}}"#
    )
}

/// The default loop rate when neither `--rate` nor a configuration file gives one.
const DEFAULT_RATE_HZ: f64 = 1000.0;

/// The fingertips touch the (simulated) object once the hand is half closed.
const CONTACT_POSTURE: f64 = 0.5;

/// The synthetic frame stream: per channel the model's input mean plus a slow sinusoid
/// (0.2 to 1 Hz, amplitude 1, random phase) plus uniform noise of +-0.1. Each frame is
/// computed just before its step (outside the timed region), as a sensor would
/// deliver it: fresh in cache.
struct Synthetic {
    mean: Vec<f64>,
    /// Per channel: the rotation (cos w, sin w) and the oscillator state (c, s).
    rotation: Vec<(f64, f64)>,
    state: Vec<(f64, f64)>,
    rng: Rng,
}

impl Synthetic {
    fn new(model: &Model, rate_hz: f64, seed: u64) -> Synthetic {
        let p = model.n_inputs();
        let mut rng = Rng::new(seed.wrapping_add(17));
        let mean = model
            .input_mean()
            .map_or_else(|| vec![0.0; p], <[f64]>::to_vec);
        let rotation = (0..p)
            .map(|_| {
                let f = 0.6 + 0.4 * rng.uniform();
                let w = 2.0 * std::f64::consts::PI * f / rate_hz;
                (w.cos(), w.sin())
            })
            .collect();
        let state = (0..p)
            .map(|_| {
                let phase = std::f64::consts::PI * rng.uniform();
                (phase.cos(), phase.sin())
            })
            .collect();
        Synthetic {
            mean,
            rotation,
            state,
            rng,
        }
    }

    fn fill(&mut self, step: usize, out: &mut [f64]) {
        // Re-normalise now and then: the rotation's rounding would drift the amplitude.
        let renormalise = step.is_multiple_of(4096);
        for (((o, &m), &(cw, sw)), st) in out
            .iter_mut()
            .zip(&self.mean)
            .zip(&self.rotation)
            .zip(self.state.iter_mut())
        {
            let (c, s) = *st;
            let (mut c, mut s) = (c * cw - s * sw, s * cw + c * sw);
            if renormalise {
                let r = c.hypot(s);
                c /= r;
                s /= r;
            }
            *st = (c, s);
            *o = m + s + 0.1 * self.rng.uniform();
        }
    }
}

enum Frames {
    Synthetic(Synthetic),
    /// n frames of `p` values, cycled.
    File {
        data: Vec<f64>,
        p: usize,
    },
}

impl Frames {
    fn fill(&mut self, step: usize, out: &mut [f64]) {
        match self {
            Frames::Synthetic(s) => s.fill(step, out),
            Frames::File { data, p } => {
                let n = data.len() / *p;
                let k = step % n;
                out.copy_from_slice(&data[k * *p..(k + 1) * *p]);
            }
        }
    }
}

fn read_frames(path: &Path, p: usize) -> Result<(Vec<f64>, usize), String> {
    let bytes = std::fs::read(path)
        .map_err(|e| format!("cannot read frames file `{}`: {e}", path.display()))?;
    let row = 8 * p;
    if bytes.is_empty() || !bytes.len().is_multiple_of(row) {
        return Err(format!(
            "frames file `{}`: expected a non-empty multiple of {row} bytes (frames of {p} \
             little-endian f64, as numpy's tofile writes them), found {} bytes",
            path.display(),
            bytes.len()
        ));
    }
    let data = bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect::<Vec<f64>>();
    let n = data.len() / p;
    Ok((data, n))
}

/// The pacing figures.
pub struct Paced {
    pub rate_hz: f64,
    pub spin_us: u64,
    /// Start of each step minus its release time, ns.
    pub wake: Latency,
    /// Steps that finished after their deadline (the next release).
    pub missed: u64,
    /// Runs of consecutive missed steps (one stall of the thread misses several).
    pub episodes: u64,
    /// Missed steps that started after their own deadline (the thread did not run in
    /// time, or was catching up after a stall).
    pub missed_late_start: u64,
    /// The longest step among the missed steps that started in time (a step that ran
    /// past the next release: the thread was preempted during it), ns.
    pub longest_missed_step: Option<u64>,
    /// The largest latenesses: (step, ns past the deadline), largest first, up to 5.
    pub worst: Vec<(usize, u64)>,
}

pub struct ControlResults {
    pub run: Run,
    pub config_origin: String,
    pub config: ControlConfig,
    pub frames_origin: String,
    pub steps: usize,
    pub warmup: usize,
    pub invalid_every: usize,
    pub timer: Latency,
    pub latency: Latency,
    pub paced: Option<Paced>,
    pub stats: ControlStats,
    pub allocations: u64,
    pub elapsed_s: f64,
    /// Steps that ended in each hold state: free, holding, releasing.
    pub hold_steps: [u64; 3],
}

/// Keeps the five largest (step, lateness) pairs, largest first.
fn note_worst(worst: &mut Vec<(usize, u64)>, step: usize, late: u64) {
    if worst.len() < 5 || late > worst[worst.len() - 1].1 {
        let at = worst
            .iter()
            .position(|&(_, l)| late > l)
            .unwrap_or(worst.len());
        worst.insert(at, (step, late));
        worst.truncate(5);
    }
}

pub fn run(args: &ControlArgs, command: Vec<String>) -> Result<ControlResults, String> {
    let source = match &args.model {
        Some(path) => Source::File(path.clone()),
        None => Source::Synthetic(synthetic_spec()),
    };
    let (model, info) = crate::load(&source, args.seed)?;
    let model = Arc::new(model);
    let (config, config_origin) = match &args.config {
        Some(path) => (
            ControlConfig::load(path).map_err(|e| e.to_string())?,
            format!("file {}", path.display()),
        ),
        None => {
            let rate = match args.rate_hz {
                Some(r) if r > 0.0 => r,
                _ => DEFAULT_RATE_HZ,
            };
            let config = ControlConfig::from_json(&default_config(rate))
                .map_err(|e| format!("the built-in configuration: {e}"))?;
            (config, "built-in (tme-bench control --help)".to_string())
        }
    };
    let rate_hz = args.rate_hz.unwrap_or(config.rate_hz);
    let predictor = Predictor::new(Arc::clone(&model));
    let kernel = predictor.kernel().name();
    let mut controller = Controller::with_predictor(predictor, config)
        .map_err(|e| format!("the configuration does not fit the model: {e}"))?;

    let p = model.n_inputs();
    let stream_rate = if rate_hz > 0.0 {
        rate_hz
    } else {
        config.rate_hz
    };
    let (mut frames, frames_origin) = match &args.frames {
        Some(path) => {
            let (data, n) = read_frames(path, p)?;
            (
                Frames::File { data, p },
                format!("file {} ({n} frames of {p} values, cycled)", path.display()),
            )
        }
        None => (
            Frames::Synthetic(Synthetic::new(&model, stream_rate, args.seed)),
            format!(
                "synthetic (seed {}): input mean + sinusoids of 0.2-1 Hz, amplitude 1, \
                 + U(-0.1, 0.1) noise; contact while the posture is >= {CONTACT_POSTURE}",
                args.seed
            ),
        ),
    };

    let steps = args.steps;
    let timer = measure::timer_overhead(100_000);
    let mut frame = vec![0.0; p];
    let mut contact = false;
    let mut prepare = |k: usize, frame: &mut [f64]| {
        frames.fill(k, frame);
        if args.invalid_every > 0 && (k + 1).is_multiple_of(args.invalid_every) {
            frame[0] = f64::NAN;
        }
    };

    // Warm-up (unpaced, untimed), then back to the state after construction.
    let warmup = measure::warmup_calls(steps);
    for k in 0..warmup {
        prepare(k, &mut frame);
        let cmd = controller.step(std::hint::black_box(&frame), contact);
        contact = cmd.hand_posture >= CONTACT_POSTURE;
    }
    controller.reset();
    contact = false;

    let mut latency = vec![0u64; steps];
    let paced = rate_hz > 0.0;
    let mut wake = if paced { vec![0u64; steps] } else { Vec::new() };
    let period = if paced {
        Duration::from_secs_f64(1.0 / rate_hz)
    } else {
        Duration::ZERO
    };
    let spin = Duration::from_micros(args.spin_us);
    let (mut missed, mut episodes, mut was_late) = (0u64, 0u64, false);
    let (mut missed_late_start, mut longest_missed_step) = (0u64, None::<u64>);
    let mut worst: Vec<(usize, u64)> = Vec::with_capacity(6);
    let mut hold_steps = [0u64; 3];

    let allocations_before = tme_testkit::allocations();
    let start = Instant::now();
    let mut release = start + period;
    for k in 0..steps {
        prepare(k, &mut frame);
        if paced {
            let now = Instant::now();
            if release > now + spin {
                thread::sleep(release - now - spin);
            }
            while Instant::now() < release {
                std::hint::spin_loop();
            }
        }
        let t0 = Instant::now();
        let cmd = controller.step(std::hint::black_box(&frame), contact);
        let t1 = Instant::now();
        latency[k] = t1.duration_since(t0).as_nanos() as u64;
        contact = cmd.hand_posture >= CONTACT_POSTURE;
        hold_steps[match cmd.hold {
            HoldState::Free => 0,
            HoldState::Holding => 1,
            HoldState::Releasing => 2,
        }] += 1;
        if paced {
            wake[k] = t0.saturating_duration_since(release).as_nanos() as u64;
            let deadline = release + period;
            let late = t1 > deadline;
            if late {
                missed += 1;
                if t0 >= deadline {
                    missed_late_start += 1;
                } else {
                    longest_missed_step = longest_missed_step.max(Some(latency[k]));
                }
                note_worst(&mut worst, k, t1.duration_since(deadline).as_nanos() as u64);
                if !was_late {
                    episodes += 1;
                }
            }
            was_late = late;
            release = deadline;
        }
    }
    let elapsed_s = start.elapsed().as_secs_f64();
    let allocations = (tme_testkit::allocations() - allocations_before) as u64;

    let latency = Latency::from_samples(latency).ok_or("--steps must be at least 1")?;
    let paced = if paced {
        Some(Paced {
            rate_hz,
            spin_us: args.spin_us,
            wake: Latency::from_samples(wake).ok_or("no steps")?,
            missed,
            episodes,
            missed_late_start,
            longest_missed_step,
            worst,
        })
    } else {
        None
    };
    Ok(ControlResults {
        run: Run::new(command, kernel, model, info),
        config_origin,
        config,
        frames_origin,
        steps,
        warmup,
        invalid_every: args.invalid_every,
        timer,
        latency,
        paced,
        stats: controller.stats(),
        allocations,
        elapsed_s,
        hold_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control_report::{json, text};
    use serde_json::Value;

    fn args(steps: usize) -> ControlArgs {
        ControlArgs {
            model: None,
            config: None,
            frames: None,
            rate_hz: Some(0.0),
            steps,
            spin_us: 200,
            invalid_every: 0,
            seed: 1,
            json: false,
        }
    }

    #[test]
    fn unpaced_run_counts_and_does_not_allocate() {
        let mut a = args(3000);
        a.invalid_every = 100;
        let r = run(&a, vec!["tme-bench".into(), "control".into()]).unwrap();
        assert_eq!(r.stats.steps, 3000);
        assert_eq!(r.stats.invalid_inputs, 30);
        assert_eq!(r.stats.failed_predictions, 0);
        assert_eq!(r.allocations, 0);
        assert_eq!(r.latency.calls(), 3000);
        assert!(r.paced.is_none());
        assert_eq!(r.hold_steps.iter().sum::<u64>(), 3000);
        let t = text(&r);
        assert!(
            t.contains("30 invalid inputs") && t.contains("unpaced"),
            "{t}"
        );
        let v: Value = serde_json::from_str(&json(&r)).unwrap();
        assert_eq!(v["stats"]["invalid_inputs"], 30);
        assert_eq!(v["allocations"], 0);
    }

    #[test]
    fn paced_run_reports_deadlines() {
        let mut a = args(200);
        a.rate_hz = Some(2000.0);
        let r = run(&a, vec![]).unwrap();
        let p = r.paced.as_ref().unwrap();
        assert_eq!(p.wake.calls(), 200);
        assert!(p.missed <= 200 && p.episodes <= p.missed);
        assert!(r.elapsed_s >= 200.0 / 2000.0 * 0.99, "{}", r.elapsed_s);
        assert!(text(&r).contains("deadlines"));
    }

    #[test]
    fn frames_from_a_file_and_bad_files() {
        let dir = std::env::temp_dir().join(format!("tme-bench-control-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("frames.f64");
        let frames: Vec<u8> = (0..3 * 320)
            .flat_map(|i| (i as f64 * 1e-3).to_le_bytes())
            .collect();
        std::fs::write(&path, &frames).unwrap();
        let mut a = args(10);
        a.frames = Some(path.clone());
        let r = run(&a, vec![]).unwrap();
        assert!(r.frames_origin.contains("3 frames"));
        assert_eq!(r.stats.invalid_inputs, 0);
        std::fs::write(&path, &frames[..100]).unwrap();
        let err = run(&a, vec![]).err().unwrap();
        assert!(err.contains("multiple of 2560 bytes"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn worst_latenesses_are_kept_in_order() {
        let mut w = Vec::new();
        for (k, l) in [
            (0, 5),
            (1, 9),
            (2, 1),
            (3, 7),
            (4, 3),
            (5, 8),
            (6, 2),
            (7, 10),
        ] {
            note_worst(&mut w, k, l);
        }
        assert_eq!(w, vec![(7, 10), (1, 9), (5, 8), (3, 7), (0, 5)]);
    }

    #[test]
    fn the_built_in_configuration_fits_the_synthetic_model() {
        let c = ControlConfig::from_json(&default_config(1000.0)).unwrap();
        assert_eq!(c.rate_hz, 1000.0);
        let bytes = crate::synth::model_bytes(&synthetic_spec(), 1).unwrap();
        let model = Model::from_bytes(&bytes).unwrap();
        assert!(c.check_model(&model).is_ok());
    }
}
