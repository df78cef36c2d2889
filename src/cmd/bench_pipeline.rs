//! `koopcert bench-pipeline [--baseline BIN]`: the whole-pipeline benchmark.
//!
//! Runs, back to back in one invocation, for the baseline binary (when
//! given) and then for this binary:
//!
//! 1. `BIN run SYSTEM --out DIR/<label>` (the whole pipeline, default
//!    settings), timed from outside (wall clock and the child's CPU time),
//!    with the run's own `timings.json` (per-step seconds) read back;
//! 2. the closed loop from `--samples` random states over X for the spec's
//!    `closed_loop_horizon` (the report's study): `BIN simulate SYSTEM
//!    --controller MODEL --samples K --steps S --saturate`, on the model this
//!    binary's run produced (the same model for both binaries). A binary
//!    whose `simulate` requires `--out` (the baseline before the summaries)
//!    writes its trajectories to `DIR/<label>-closed-loop.csv`, as it must;
//!    this binary prints the summary only.
//!
//! Then it prints a table of both and checks that the two runs' hashed
//! outputs (`model.json`, `cert/certificate.json`, the controller's
//! `src/lib.rs`) are the same bytes, so a speed-up that changed the outputs
//! shows. The machine's other load is not controlled: the CPU seconds (from
//! `/proc/self/stat`, Linux) are the steadier figure on a shared machine.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::Context as _;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The system to run (built-in name or spec file).
    #[arg(default_value = "pendulum")]
    pub system: String,
    /// A baseline `koopcert` binary measured in the same invocation (e.g. a
    /// copy of the release binary of main).
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Working folder for the runs' outputs (default: a fresh temporary one).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Random initial states of the closed-loop measurement.
    #[arg(long, default_value_t = crate::report::DEFAULT_REPORT_SAMPLES)]
    pub samples: usize,
    /// Extra arguments passed to both `run`s (e.g. `--seed 3`), one string.
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    pub run_args: String,
    /// Write the figures as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What one binary measured.
#[derive(serde::Serialize)]
struct Measured {
    label: String,
    binary: String,
    run_wall_s: f64,
    run_cpu_s: Option<f64>,
    run_exit: Option<i32>,
    /// The run's own per-step seconds (`timings.json`).
    timings: serde_json::Value,
    closed_loop_wall_s: f64,
    closed_loop_cpu_s: Option<f64>,
    closed_loop_wrote_csv: bool,
}

/// CPU seconds (user + system) of the waited-for children so far, from
/// `/proc/self/stat` (fields 16 and 17, in USER_HZ = 100 ticks per second);
/// `None` off Linux.
fn children_cpu() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3 (state): cutime is field 16, cstime 17
    let cu: f64 = f.get(13)?.parse().ok()?;
    let cs: f64 = f.get(14)?.parse().ok()?;
    Some((cu + cs) / 100.0)
}

/// Run `cmd` to the end with its output discarded; wall and CPU seconds and
/// the exit code (also for `bench-verify`).
pub(crate) fn timed(mut cmd: Command) -> anyhow::Result<(f64, Option<f64>, Option<i32>)> {
    let cpu0 = children_cpu();
    let t = Instant::now();
    let out = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .output()
        .with_context(|| format!("cannot start {cmd:?}"))?;
    let wall = t.elapsed().as_secs_f64();
    let cpu = children_cpu().zip(cpu0).map(|(b, a)| b - a);
    if !out.status.success() && out.status.code() != Some(2) && out.status.code() != Some(3) {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(5).collect();
        anyhow::bail!(
            "{cmd:?} failed ({}): {}",
            out.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        );
    }
    Ok((wall, cpu, out.status.code()))
}

/// Whether `bin simulate` requires `--out` (its usage line lists it; this
/// binary's does not).
fn simulate_needs_out(bin: &Path) -> bool {
    Command::new(bin)
        .args(["simulate", "--help"])
        .output()
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .find(|l| l.starts_with("Usage:"))
                .is_some_and(|l| l.contains("--out"))
        })
        .unwrap_or(true)
}

/// The pipeline run of one binary.
fn measure_run(label: &str, bin: &Path, args: &Args, dir: &Path) -> anyhow::Result<Measured> {
    let out = dir.join(label);
    let _ = std::fs::remove_dir_all(&out);
    let mut cmd = Command::new(bin);
    cmd.args(["run", &args.system, "--out"]).arg(&out);
    cmd.args(args.run_args.split_whitespace());
    eprintln!("bench: {label}: {} run {} ...", bin.display(), args.system);
    let (wall, cpu, code) = timed(cmd)?;
    let timings = std::fs::read_to_string(out.join("timings.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    Ok(Measured {
        label: label.into(),
        binary: bin.display().to_string(),
        run_wall_s: wall,
        run_cpu_s: cpu,
        run_exit: code,
        timings,
        closed_loop_wall_s: f64::NAN,
        closed_loop_cpu_s: None,
        closed_loop_wrote_csv: false,
    })
}

/// The closed-loop measurement of one binary on `model`.
fn measure_closed_loop(
    m: &mut Measured,
    bin: &Path,
    args: &Args,
    model: &Path,
    steps: usize,
    dir: &Path,
) -> anyhow::Result<()> {
    let mut cmd = Command::new(bin);
    cmd.args(["simulate", &args.system, "--controller"])
        .arg(model)
        .args(["--samples", &args.samples.to_string()])
        .args(["--steps", &steps.to_string(), "--saturate"]);
    let csv = dir.join(format!("{}-closed-loop.csv", m.label));
    m.closed_loop_wrote_csv = simulate_needs_out(bin);
    if m.closed_loop_wrote_csv {
        cmd.arg("--out").arg(&csv);
    }
    eprintln!(
        "bench: {}: closed loop, {} starts × {steps} steps ...",
        m.label, args.samples
    );
    let (wall, cpu, _) = timed(cmd)?;
    let _ = std::fs::remove_file(&csv);
    m.closed_loop_wall_s = wall;
    m.closed_loop_cpu_s = cpu;
    Ok(())
}

/// A timing of `timings.json` by name.
fn timing(m: &Measured, key: &str) -> Option<f64> {
    m.timings.get(key).and_then(|v| v.as_f64())
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let me = std::env::current_exe().context("cannot find this binary")?;
    let tmp;
    let dir = match &args.dir {
        Some(d) => d.clone(),
        None => {
            tmp = std::env::temp_dir().join(format!("koopcert-bench-{}", std::process::id()));
            tmp
        }
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let spec = frontend::spec::load(&args.system)?;
    let steps = (spec.closed_loop_horizon / spec.t).ceil() as usize;
    let mut all = Vec::new();
    if let Some(b) = &args.baseline {
        all.push(measure_run("baseline", b, &args, &dir)?);
    }
    all.push(measure_run("this", &me, &args, &dir)?);
    let model = dir.join("this").join("model.json");
    let bins: Vec<PathBuf> = args
        .baseline
        .iter()
        .cloned()
        .chain(std::iter::once(me.clone()))
        .collect();
    for (m, bin) in all.iter_mut().zip(&bins) {
        measure_closed_loop(m, bin, &args, &model, steps, &dir)?;
    }
    let same = if args.baseline.is_some() {
        let files = [
            "model.json",
            "cert/certificate.json",
            "controller/src/lib.rs",
        ];
        let diff: Vec<&str> = files
            .iter()
            .copied()
            .filter(|f| {
                std::fs::read(dir.join("baseline").join(f)).ok()
                    != std::fs::read(dir.join("this").join(f)).ok()
            })
            .collect();
        Some(diff)
    } else {
        None
    };

    let cpu = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1}"));
    println!(
        "pipeline benchmark: {} ({} random starts × {steps} steps in the closed loop), outputs in {}",
        args.system,
        args.samples,
        dir.display()
    );
    println!(
        "{:<10} {:>10} {:>9} {:>10} {:>14} {:>12} {:>10} {:>9}",
        "binary",
        "run wall",
        "run CPU",
        "training",
        "run − training",
        "closed loop",
        "CL CPU",
        "CL CSV"
    );
    for m in &all {
        let train = timing(m, "CEGIS: training");
        println!(
            "{:<10} {:>9.1}s {:>8}s {:>9}s {:>13}s {:>11.1}s {:>9}s {:>9}",
            m.label,
            m.run_wall_s,
            cpu(m.run_cpu_s),
            train.map_or("-".into(), |t| format!("{t:.1}")),
            train.map_or("-".into(), |t| format!("{:.1}", m.run_wall_s - t)),
            m.closed_loop_wall_s,
            cpu(m.closed_loop_cpu_s),
            if m.closed_loop_wrote_csv {
                "written"
            } else {
                "none"
            }
        );
    }
    if let Some(t) = all.last().map(|m| &m.timings) {
        if let Some(o) = t.as_object() {
            println!("this binary's steps (timings.json, seconds):");
            for (k, v) in o {
                if let Some(v) = v.as_f64() {
                    println!("  {k:<55} {v:>8.2}");
                }
            }
        }
    }
    if let Some(diff) = &same {
        if diff.is_empty() {
            println!("outputs: model.json, cert/certificate.json and controller/src/lib.rs are the same bytes");
        } else {
            println!("outputs DIFFER: {}", diff.join(", "));
        }
    }
    if let Some(p) = &args.json {
        let v = serde_json::json!({
            "system": args.system,
            "samples": args.samples,
            "steps": steps,
            "measured": all,
            "differing_outputs": same,
        });
        koopcert_io::write_atomic(p, serde_json::to_string_pretty(&v)?.as_bytes())?;
    }
    Ok(())
}
