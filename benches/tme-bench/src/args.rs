//! Command-line arguments, parsed by hand: `--flag value` or `--flag=value`.

use std::path::PathBuf;

pub const USAGE: &str = "\
usage: tme-bench (--model FILE | --synthetic I0xI1x... [--experts K] [--outputs D_OUT]
                  [--rank R] [--gate-rank R_G]) [--calls N] [--seed S] [--json]
       tme-bench control [--help] ...   (the control loop; see `tme-bench control --help`)
       tme-bench load                   (load time of the largest files the caps allow)

  --model FILE        benchmark a model file (tme, trr or tlr, format v1)
  --synthetic SHAPE   benchmark a random tme model on inputs of this shape, e.g. 8x40
  --experts K         synthetic: number of experts (default 6)
  --outputs D_OUT     synthetic: number of outputs (default 6)
  --rank R            synthetic: CP rank of every expert (default 2)
  --gate-rank R_G     synthetic: CP rank of the gate (default: the expert rank)
  --calls N           timed calls per latency figure (default 200000)
  --seed S            seed of the random model and samples (default 1)
  --json              print the figures as one JSON document instead of text
  --help              print this help";

/// What to benchmark.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    File(PathBuf),
    Synthetic(SynthSpec),
}

/// A random tme model to generate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SynthSpec {
    pub shape: Vec<usize>,
    pub experts: usize,
    pub outputs: usize,
    pub rank: usize,
    pub gate_rank: usize,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Args {
    pub source: Source,
    pub calls: usize,
    pub seed: u64,
    pub json: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    Run(Args),
    Help,
    /// `tme-bench control ...`: the control-loop benchmark.
    Control(ControlArgs),
    ControlHelp,
}

pub const CONTROL_USAGE: &str = "\
usage: tme-bench control [--model FILE] [--config FILE] [--frames FILE] [--rate HZ]
                         [--steps N] [--spin-us US] [--invalid-every N] [--seed S] [--json]

Runs tme_core::control::Controller::step (filter + predict + map) in a loop and reports
the per-step latency and, when paced, the missed deadlines.

  --model FILE        a model file (default: a synthetic tme model, 8x40 inputs, K = 6,
                      D_out = 6, rank 2, as `--synthetic 8x40`)
  --config FILE       a control configuration (JSON; default: a built-in one for the
                      synthetic model's outputs 0-3, 1 Hz filter, holding on)
  --frames FILE       frames as raw little-endian f64, n x n_inputs (numpy's tofile),
                      cycled; default: a synthetic stream (slow sinusoids + noise around
                      the model's input mean)
  --rate HZ           pace the loop at HZ with absolute deadlines (default: the
                      configuration's rate_hz, 1000 for the built-in one); 0 = unpaced
  --steps N           timed steps (default 1000000)
  --spin-us US        sleep until US microseconds before each release, then spin
                      (default 200)
  --invalid-every N   make every N-th frame invalid (a NaN), to time the safe path
                      (default 0: none)
  --seed S            seed of the synthetic model and stream (default 1)
  --json              print one JSON document instead of the text report
  --help              print this help";

/// What `tme-bench control` runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlArgs {
    pub model: Option<PathBuf>,
    pub config: Option<PathBuf>,
    pub frames: Option<PathBuf>,
    /// `None`: the configuration's rate; `Some(0.0)`: unpaced.
    pub rate_hz: Option<f64>,
    pub steps: usize,
    pub spin_us: u64,
    pub invalid_every: usize,
    pub seed: u64,
    pub json: bool,
}

pub const DEFAULT_CONTROL_STEPS: usize = 1_000_000;
const DEFAULT_SPIN_US: u64 = 200;

/// `--flag=value` as (`--flag`, Some(value)); anything else as (arg, None).
fn split_flag(arg: &str) -> (String, Option<String>) {
    match arg.split_once('=') {
        Some((f, v)) if f.starts_with("--") => (f.to_string(), Some(v.to_string())),
        _ => (arg.to_string(), None),
    }
}

/// The `--json` switch, which takes no value.
fn json_switch(inline: &Option<String>) -> Result<bool, String> {
    match inline {
        Some(_) => Err("--json takes no value".into()),
        None => Ok(true),
    }
}

/// The value of `flag`: its inline `=value`, else the next argument.
fn flag_value(
    flag: &str,
    inline: Option<String>,
    rest: &mut impl Iterator<Item = String>,
    help: &str,
) -> Result<String, String> {
    match inline {
        Some(v) => Ok(v),
        None => rest
            .next()
            .ok_or_else(|| format!("{flag}: missing value (see {help})")),
    }
}

/// Parses the arguments after `control`.
fn parse_control(args: impl IntoIterator<Item = String>) -> Result<Command, String> {
    let mut a = ControlArgs {
        model: None,
        config: None,
        frames: None,
        rate_hz: None,
        steps: DEFAULT_CONTROL_STEPS,
        spin_us: DEFAULT_SPIN_US,
        invalid_every: 0,
        seed: 1,
        json: false,
    };
    let mut seen: Vec<String> = Vec::new();
    let mut it = args.into_iter();
    while let Some(arg) = it.next() {
        let (flag, inline) = split_flag(&arg);
        match flag.as_str() {
            "--help" | "-h" => return Ok(Command::ControlHelp),
            "--json" => {
                a.json = json_switch(&inline)?;
                continue;
            }
            "--model" | "--config" | "--frames" | "--rate" | "--steps" | "--spin-us"
            | "--invalid-every" | "--seed" => {}
            other if other.starts_with('-') => {
                return Err(format!("unknown option `{other}` (see control --help)"))
            }
            other => {
                return Err(format!(
                    "unexpected argument `{other}` (see control --help)"
                ))
            }
        }
        if seen.contains(&flag) {
            return Err(format!("{flag} given twice"));
        }
        seen.push(flag.clone());
        let value = flag_value(&flag, inline, &mut it, "control --help")?;
        let integer = |min: u64| match value.parse::<u64>() {
            Ok(n) if n >= min => Ok(n),
            _ => Err(format!(
                "{flag}: expected an integer >= {min}, found `{value}`"
            )),
        };
        match flag.as_str() {
            "--model" => a.model = Some(PathBuf::from(&value)),
            "--config" => a.config = Some(PathBuf::from(&value)),
            "--frames" => a.frames = Some(PathBuf::from(&value)),
            "--rate" => match value.parse::<f64>() {
                Ok(r) if r.is_finite() && r >= 0.0 => a.rate_hz = Some(r),
                _ => {
                    return Err(format!(
                        "--rate: expected a frequency in Hz >= 0 (0: unpaced), found `{value}`"
                    ))
                }
            },
            "--steps" => a.steps = integer(1)? as usize,
            "--spin-us" => a.spin_us = integer(0)?,
            "--invalid-every" => a.invalid_every = integer(0)? as usize,
            _ => a.seed = integer(0)?,
        }
    }
    Ok(Command::Control(a))
}

const DEFAULT_CALLS: usize = 200_000;

fn parse_count(flag: &str, value: &str) -> Result<usize, String> {
    match value.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!(
            "{flag}: expected a positive integer, found `{value}`"
        )),
    }
}

fn parse_shape(value: &str) -> Result<Vec<usize>, String> {
    let bad = || {
        format!(
            "--synthetic: expected a shape of positive integers joined by `x` such as 8x40, found `{value}`"
        )
    };
    value
        .split('x')
        .map(|d| match d.parse::<usize>() {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(bad()),
        })
        .collect()
}

/// Parses the arguments after the program name.
pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Command, String> {
    let mut args = args.into_iter().peekable();
    if args.peek().map(String::as_str) == Some("control") {
        args.next();
        return parse_control(args);
    }
    let mut model: Option<PathBuf> = None;
    let mut shape: Option<Vec<usize>> = None;
    let mut experts = None;
    let mut outputs = None;
    let mut rank = None;
    let mut gate_rank = None;
    let mut calls = None;
    let mut seed = None;
    let mut json = false;

    let mut it = args;
    while let Some(arg) = it.next() {
        let (flag, inline) = split_flag(&arg);
        match flag.as_str() {
            "--help" | "-h" => return Ok(Command::Help),
            "--json" => {
                json = json_switch(&inline)?;
                continue;
            }
            "--model" | "--synthetic" | "--experts" | "--outputs" | "--rank" | "--gate-rank"
            | "--calls" | "--seed" => {}
            other if other.starts_with('-') => {
                return Err(format!("unknown option `{other}` (see --help)"))
            }
            other => return Err(format!("unexpected argument `{other}` (see --help)")),
        }
        let value = flag_value(&flag, inline, &mut it, "--help")?;
        let twice = || format!("{flag} given twice");
        match flag.as_str() {
            "--model" => {
                if model.replace(PathBuf::from(&value)).is_some() {
                    return Err(twice());
                }
            }
            "--synthetic" => {
                if shape.replace(parse_shape(&value)?).is_some() {
                    return Err(twice());
                }
            }
            "--seed" => {
                let s = value
                    .parse::<u64>()
                    .map_err(|_| format!("--seed: expected an integer, found `{value}`"))?;
                if seed.replace(s).is_some() {
                    return Err(twice());
                }
            }
            _ => {
                let n = parse_count(&flag, &value)?;
                let slot = match flag.as_str() {
                    "--experts" => &mut experts,
                    "--outputs" => &mut outputs,
                    "--rank" => &mut rank,
                    "--gate-rank" => &mut gate_rank,
                    _ => &mut calls,
                };
                if slot.replace(n).is_some() {
                    return Err(twice());
                }
            }
        }
    }

    let source = match (model, shape) {
        (Some(_), Some(_)) => return Err("give either --model or --synthetic, not both".into()),
        (None, None) => return Err("give --model FILE or --synthetic SHAPE (see --help)".into()),
        (Some(path), None) => {
            let synth_only = [
                ("--experts", experts),
                ("--outputs", outputs),
                ("--rank", rank),
                ("--gate-rank", gate_rank),
            ];
            if let Some((flag, _)) = synth_only.iter().find(|(_, v)| v.is_some()) {
                return Err(format!(
                    "{flag} only applies to --synthetic (a model file has its own sizes)"
                ));
            }
            Source::File(path)
        }
        (None, Some(shape)) => {
            let rank = rank.unwrap_or(2);
            Source::Synthetic(SynthSpec {
                shape,
                experts: experts.unwrap_or(6),
                outputs: outputs.unwrap_or(6),
                rank,
                gate_rank: gate_rank.unwrap_or(rank),
            })
        }
    };
    Ok(Command::Run(Args {
        source,
        calls: calls.unwrap_or(DEFAULT_CALLS),
        seed: seed.unwrap_or(1),
        json,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(args: &[&str]) -> Result<Args, String> {
        match parse(args.iter().map(|s| s.to_string()))? {
            Command::Run(a) => Ok(a),
            _ => Err("not a run".into()),
        }
    }

    fn control(args: &[&str]) -> Result<ControlArgs, String> {
        let mut all = vec!["control".to_string()];
        all.extend(args.iter().map(|s| s.to_string()));
        match parse(all)? {
            Command::Control(a) => Ok(a),
            _ => Err("not control".into()),
        }
    }

    #[test]
    fn control_defaults_and_options() {
        let a = control(&[]).unwrap();
        assert_eq!(
            (a.model, a.config, a.frames, a.rate_hz),
            (None, None, None, None)
        );
        assert_eq!(
            (a.steps, a.spin_us, a.invalid_every, a.seed, a.json),
            (1_000_000, 200, 0, 1, false)
        );
        let a = control(&[
            "--model",
            "m.tme",
            "--config=c.json",
            "--frames",
            "f.bin",
            "--rate",
            "0",
            "--steps",
            "10",
            "--spin-us",
            "0",
            "--invalid-every",
            "7",
            "--seed",
            "3",
            "--json",
        ])
        .unwrap();
        assert_eq!(a.model, Some("m.tme".into()));
        assert_eq!(a.config, Some("c.json".into()));
        assert_eq!(a.frames, Some("f.bin".into()));
        assert_eq!(a.rate_hz, Some(0.0));
        assert_eq!(
            (a.steps, a.spin_us, a.invalid_every, a.seed, a.json),
            (10, 0, 7, 3, true)
        );
        assert_eq!(
            parse(["control".to_string(), "--help".to_string()]),
            Ok(Command::ControlHelp)
        );
        for bad in [
            &["--rate", "-1"][..],
            &["--rate", "inf"],
            &["--rate", "fast"],
            &["--steps", "0"],
            &["--steps", "1.5"],
            &["--spin-us", "-2"],
            &["--steps", "3", "--steps", "4"],
            &["--synthetic", "8x40"],
            &["extra"],
            &["--model"],
            &["--json=1"],
        ] {
            assert!(control(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn synthetic_with_defaults_and_overrides() {
        let a = run(&["--synthetic", "8x40", "--experts=3", "--rank", "4"]).unwrap();
        assert_eq!(
            a.source,
            Source::Synthetic(SynthSpec {
                shape: vec![8, 40],
                experts: 3,
                outputs: 6,
                rank: 4,
                gate_rank: 4,
            })
        );
        assert_eq!((a.calls, a.seed, a.json), (200_000, 1, false));
    }

    #[test]
    fn model_file() {
        let a = run(&[
            "--model", "m.tme", "--calls", "1000", "--json", "--seed", "9",
        ])
        .unwrap();
        assert_eq!(a.source, Source::File("m.tme".into()));
        assert_eq!((a.calls, a.seed, a.json), (1000, 9, true));
    }

    #[test]
    fn errors_are_messages() {
        for bad in [
            &[][..],
            &["--model", "a", "--synthetic", "2x2"],
            &["--model", "a", "--rank", "2"],
            &["--synthetic", "8x0"],
            &["--synthetic", "8x"],
            &["--synthetic", "2", "--calls", "0"],
            &["--synthetic", "2", "--calls", "-3"],
            &["--synthetic"],
            &["--synthetic", "2", "--frobnicate"],
            &["--synthetic", "2", "extra"],
            &["--synthetic", "2", "--seed", "x"],
            &["--synthetic", "2", "--rank", "1", "--rank", "2"],
            &["--synthetic", "2", "--json=yes"],
        ] {
            assert!(run(bad).is_err(), "{bad:?}");
        }
        assert_eq!(parse(["--help".to_string()]), Ok(Command::Help));
    }
}
