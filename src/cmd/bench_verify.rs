//! `koopcert bench-verify MODEL… --baseline BIN`: the prover benchmark on
//! fixed models, before and after in one invocation.
//!
//! For each model and each repetition, runs `BIN verify MODEL --out …` for
//! the baseline binary and then for this one (alternated, so that a change in
//! the machine's load falls on both), timed from outside (wall clock and the
//! child's CPU time), and reads back each certificate's search figures: the
//! lifted-model boxes, and the closed-loop boxes, level and certified and
//! sampled ROA. It prints one table per model with the medians of the
//! timings, and says whether both binaries reached the same boxes and level
//! (a speed-up that changed the search shows). Box counts and levels do not
//! depend on the load unless a time limit ends a search.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context as _;

use super::bench_pipeline::timed;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The models to verify (`model.json` files, e.g. the fixtures in
    /// `verify/benches/fixtures/*/model.json`).
    #[arg(required = true)]
    pub models: Vec<PathBuf>,
    /// The baseline `koopcert` binary measured beside this one (e.g. a copy
    /// of the release binary of main).
    #[arg(long)]
    pub baseline: PathBuf,
    /// Runs of each binary on each model (the timings' medians are printed).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Extra arguments passed to every `verify` (e.g. `--threads 1`), one string.
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    pub verify_args: String,
    /// Working folder for the certificates (default: a fresh temporary one).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Write the figures as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The search figures of one certificate.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
struct Figures {
    lifted_boxes: Option<u64>,
    closed_loop_boxes: Option<u64>,
    level: Option<f64>,
    certified_roa_percent: Option<f64>,
    sampled_roa_percent: Option<f64>,
}

/// What one binary measured on one model.
#[derive(serde::Serialize)]
struct Measured {
    model: String,
    label: String,
    binary: String,
    wall_s: Vec<f64>,
    cpu_s: Vec<f64>,
    /// The figures of each repetition (the same unless a time limit bound).
    figures: Vec<Figures>,
}

/// Read the figures of the certificate in `dir`.
fn figures(dir: &Path) -> anyhow::Result<Figures> {
    let path = dir.join("certificate.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let cl = v.get("closed_loop").filter(|c| !c.is_null());
    let num = |c: Option<&serde_json::Value>, k: &str| c.and_then(|c| c.get(k)?.as_f64());
    Ok(Figures {
        lifted_boxes: v.get("boxes").and_then(|b| b.as_u64()),
        closed_loop_boxes: cl.and_then(|c| c.get("boxes")?.as_u64()),
        level: num(cl, "c"),
        certified_roa_percent: num(cl, "certified_roa_percent"),
        sampled_roa_percent: num(cl, "sampled_roa_percent"),
    })
}

/// The median of `v` (NaN when empty).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// A model's label: the name of its folder (`…/hcw/model.json` → `hcw`),
/// else the file's stem.
fn model_label(model: &Path) -> String {
    model
        .parent()
        .and_then(|p| p.file_name())
        .or_else(|| model.file_stem())
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into())
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let me = std::env::current_exe().context("cannot find this binary")?;
    let dir = match &args.dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("koopcert-bench-verify-{}", std::process::id())),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let repeats = args.repeats.max(1);
    let bins = [("baseline", args.baseline.clone()), ("this", me)];
    let mut all: Vec<Measured> = Vec::new();
    for (mi, model) in args.models.iter().enumerate() {
        if !model.is_file() {
            anyhow::bail!("{}: no such model file", model.display());
        }
        let name = model_label(model);
        let mut rows: Vec<Measured> = bins
            .iter()
            .map(|(label, bin)| Measured {
                model: model.display().to_string(),
                label: (*label).into(),
                binary: bin.display().to_string(),
                wall_s: Vec::new(),
                cpu_s: Vec::new(),
                figures: Vec::new(),
            })
            .collect();
        for rep in 0..repeats {
            for (row, (label, bin)) in rows.iter_mut().zip(&bins) {
                let out = dir.join(format!("{mi}-{name}-{label}"));
                let _ = std::fs::remove_dir_all(&out);
                let mut cmd = Command::new(bin);
                cmd.arg("verify").arg(model).arg("--out").arg(&out);
                cmd.args(args.verify_args.split_whitespace());
                eprintln!("bench: {name}, {label}, run {} of {repeats} ...", rep + 1);
                let (wall, cpu, _) = timed(cmd)?;
                row.wall_s.push(wall);
                row.cpu_s.push(cpu.unwrap_or(f64::NAN));
                row.figures.push(figures(&out)?);
            }
        }
        print_model(&name, model, &rows, repeats);
        all.extend(rows);
    }
    if let Some(p) = &args.json {
        let v = serde_json::json!({ "repeats": repeats, "measured": all });
        koopcert_io::write_atomic(p, serde_json::to_string_pretty(&v)?.as_bytes())?;
    }
    Ok(())
}

/// One model's table.
fn print_model(name: &str, model: &Path, rows: &[Measured], repeats: usize) {
    let opt = |v: Option<u64>| v.map_or("-".into(), |v| v.to_string());
    let optf = |v: Option<f64>, p: usize| v.map_or("-".into(), |v| format!("{v:.p$}"));
    println!(
        "prover benchmark: {name} ({}), {repeats} run{} per binary, alternated; medians",
        model.display(),
        if repeats == 1 { "" } else { "s" }
    );
    println!(
        "{:<10} {:>12} {:>12} {:>12} {:>11} {:>10} {:>9} {:>9}",
        "binary", "lifted boxes", "closed boxes", "level c", "certified", "sampled", "wall", "CPU"
    );
    for r in rows {
        let f = r.figures.last().cloned().unwrap_or_default();
        println!(
            "{:<10} {:>12} {:>12} {:>12} {:>10}% {:>9}% {:>8.2}s {:>8.2}s{}",
            r.label,
            opt(f.lifted_boxes),
            opt(f.closed_loop_boxes),
            f.level.map_or("-".into(), |c| format!("{c:.5e}")),
            optf(f.certified_roa_percent, 2),
            optf(f.sampled_roa_percent, 2),
            median(&r.wall_s),
            median(&r.cpu_s),
            if r.figures.windows(2).all(|w| w[0] == w[1]) {
                ""
            } else {
                "  (figures varied between runs)"
            }
        );
    }
    if let [a, b] = rows {
        let (fa, fb) = (a.figures.last(), b.figures.last());
        let same = fa.zip(fb).is_some_and(|(x, y)| {
            x.lifted_boxes == y.lifted_boxes
                && x.closed_loop_boxes == y.closed_loop_boxes
                && x.level == y.level
        });
        let ratio = |x: &[f64], y: &[f64]| median(y) / median(x);
        println!(
            "{}; this / baseline: wall {:.3}, CPU {:.3}",
            if same {
                "same boxes and level in both"
            } else {
                "boxes or level DIFFER"
            },
            ratio(&a.wall_s, &b.wall_s),
            ratio(&a.cpu_s, &b.cpu_s)
        );
    }
}
