//! Benchmark: the external per-box re-check of one fixed certificate
//! (`benches/fixtures/pendulum`: the lifted-model certificate of
//! `koopcert run pendulum`, 814 leaves), new path and baseline in the same run.
//!
//! ```sh
//! cargo bench -p koopcert-verify --bench recheck                      # z3, baseline on every 16th leaf
//! cargo bench -p koopcert-verify --bench recheck -- --baseline full   # baseline on all leaves (~15 min)
//! cargo bench -p koopcert-verify --bench recheck -- --solver yices --baseline none
//! cargo bench -p koopcert-verify --bench recheck -- --cert DIR        # another certificate folder
//! cargo bench -p koopcert-verify --bench recheck -- --dump DIR        # write every 16th leaf's ground file
//! ```
//!
//! * **new**: ground lemmas written in memory and streamed to the solver,
//!   [`RECHECK_BATCH`] leaves per process, no files ([`recheck_leaves`]);
//! * **baseline**: the previous path, quantified lemmas written as one file
//!   per box ([`write_per_box`]) and one solver process per file
//!   ([`Solver::run_files`]); by default on every 16th leaf, its figures
//!   scaled to all leaves (marked "scaled").
//!
//! Prints wall time, bytes written and sent, solver processes and
//! `(check-sat)` commands, and one JSON line (`bench-recheck {...}`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use verify::solver::certify::{
    leaves_from_proof, recheck_leaves, write_per_box, RecheckOptions, MAX_REFINE_CAP, RECHECK_BATCH,
};
use verify::solver::lemmas::LemmaFormat;
use verify::solver::{Solver, SolverKind};

struct Figures {
    seconds: f64,
    /// CPU seconds of this process and of its (finished) children, the solvers.
    cpu_self: f64,
    cpu_solvers: f64,
    bytes_written: u64,
    bytes_sent: u64,
    processes: usize,
    check_sats: usize,
    boxes: usize,
    all_unsat: bool,
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn mb(b: u64) -> f64 {
    b as f64 / 1e6
}

/// `(own, children)` CPU seconds (user + system) from `/proc/self/stat`
/// (children: those already waited for); zeros where it cannot be read.
fn cpu_times() -> (f64, f64) {
    let tck = std::process::Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| {
            String::from_utf8_lossy(&o.stdout)
                .trim()
                .parse::<f64>()
                .ok()
        })
        .unwrap_or(100.0);
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<f64> = stat
        .rsplit_once(')')
        .map(|(_, r)| r)
        .unwrap_or("")
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    let g = |i: usize| f.get(i).copied().unwrap_or(0.0) / tck;
    // after the command name: state(3) … utime(14) stime(15) cutime(16) cstime(17)
    (g(11) + g(12), g(13) + g(14))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cert_dir = arg(&args, "--cert").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/fixtures/pendulum")
    });
    let solver_name = arg(&args, "--solver").unwrap_or_else(|| "z3".into());
    let baseline = arg(&args, "--baseline").unwrap_or_else(|| "sample".into());
    let stride: usize = arg(&args, "--stride")
        .and_then(|s| s.parse().ok())
        .unwrap_or(16);
    let kind = SolverKind::from_name(&solver_name).expect("--solver z3|cvc5|yices");
    let solver = match Solver::detect(kind) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("bench-recheck skipped: {e}");
            return;
        }
    };
    let cert = verify::certificate::read_certificate(&cert_dir).expect("certificate");
    let (model, _) = koopcert_io::load_model(&cert_dir.join(&cert.model_file)).expect("model");
    let c = verify::Conditions::build(&model, !cert.simplify.is_empty());
    let region = verify::Region::from_model(&model);
    let leaves = leaves_from_proof(&cert.leaves).expect("a proved certificate");
    let timeout = Duration::from_secs(30);
    if let Some(dir) = arg(&args, "--dump") {
        // write the ground files of every `--stride`-th leaf (for inspection) and stop
        let sample: Vec<_> = leaves.iter().step_by(stride.max(1)).cloned().collect();
        let m = write_per_box(
            std::path::Path::new(&dir),
            &c.graph,
            &c.roots,
            &region.x_lb,
            &region.x_ub,
            region.r,
            &sample,
            MAX_REFINE_CAP,
            LemmaFormat::Ground,
        )
        .expect("ground files");
        println!("wrote {} files to {dir}", m.files.len());
        return;
    }
    println!(
        "bench-recheck: {} ({} leaves), {}",
        cert_dir.display(),
        leaves.len(),
        solver.describe()
    );

    // ---- new: ground lemmas, streamed, no files
    let t0 = Instant::now();
    let (own0, kids0) = cpu_times();
    let s = recheck_leaves(
        &c.graph,
        &c.roots,
        &region.x_lb,
        &region.x_ub,
        region.r,
        &leaves,
        &solver,
        &RecheckOptions {
            timeout,
            ..RecheckOptions::default()
        },
    )
    .expect("re-check");
    let (own1, kids1) = cpu_times();
    let new = Figures {
        seconds: t0.elapsed().as_secs_f64(),
        cpu_self: own1 - own0,
        cpu_solvers: kids1 - kids0,
        bytes_written: s.bytes_written,
        bytes_sent: s.bytes_sent,
        processes: s.processes,
        check_sats: s.check_sats,
        boxes: s.files_unsat + s.files_other,
        all_unsat: s.all_rechecked(),
    };

    // ---- baseline: quantified lemmas, one file and one process per box
    let base = (baseline != "none").then(|| {
        let stride = if baseline == "full" { 1 } else { stride.max(1) };
        let sample: Vec<_> = leaves.iter().step_by(stride).cloned().collect();
        let tmp = tempfile::tempdir().expect("temp dir");
        let dir = tmp.path().join("per_box");
        let t1 = Instant::now();
        let (own0, kids0) = cpu_times();
        let m = write_per_box(
            &dir,
            &c.graph,
            &c.roots,
            &region.x_lb,
            &region.x_ub,
            region.r,
            &sample,
            MAX_REFINE_CAP,
            LemmaFormat::Quantified,
        )
        .expect("baseline files");
        let jobs: Vec<(PathBuf, usize)> = m
            .files
            .iter()
            .map(|f| (dir.join(&f.file), f.checks))
            .collect();
        let written: u64 = jobs
            .iter()
            .map(|(p, _)| std::fs::metadata(p).map_or(0, |m| m.len()))
            .sum();
        let reps = solver.run_files(&jobs, timeout);
        let all_unsat = reps.iter().all(|r| r.all_unsat()) && m.not_written.is_empty();
        let (own1, kids1) = cpu_times();
        let scale = leaves.len() as f64 / sample.len() as f64;
        let f = Figures {
            seconds: t1.elapsed().as_secs_f64() * scale,
            cpu_self: (own1 - own0) * scale,
            cpu_solvers: (kids1 - kids0) * scale,
            bytes_written: (written as f64 * scale) as u64,
            bytes_sent: 0,
            processes: (jobs.len() as f64 * scale).round() as usize,
            check_sats: (jobs.iter().map(|(_, k)| k).sum::<usize>() as f64 * scale).round()
                as usize,
            boxes: (m.files.len() as f64 * scale).round() as usize,
            all_unsat,
        };
        (f, sample.len(), stride)
    });

    println!(
        "{:<34} {:>8} {:>8} {:>8} {:>11} {:>9} {:>10} {:>10} {:>6} {:>6}",
        "",
        "wall s",
        "cpu s",
        "solv. s",
        "written MB",
        "sent MB",
        "processes",
        "check-sat",
        "boxes",
        "unsat"
    );
    let row = |name: &str, f: &Figures| {
        println!(
            "{:<34} {:>8.1} {:>8.1} {:>8.1} {:>11.1} {:>9.1} {:>10} {:>10} {:>6} {:>6}",
            name,
            f.seconds,
            f.cpu_self,
            f.cpu_solvers,
            mb(f.bytes_written),
            mb(f.bytes_sent),
            f.processes,
            f.check_sats,
            f.boxes,
            f.all_unsat
        )
    };
    row("new (ground, streamed)", &new);
    println!(
        "{:<34} {:.1} s writing lemmas (all threads), {:.1} s in the solver (sum over boxes)",
        "", s.lemma_seconds, s.solver_seconds
    );
    if let Some((b, n, stride)) = &base {
        let name = if *stride == 1 {
            "baseline (quantified, files)".to_string()
        } else {
            format!("baseline, {n} leaves scaled x{stride}")
        };
        row(&name, b);
        println!(
            "speed-up {:.1}x, bytes {:.0}x smaller",
            b.seconds / new.seconds,
            b.bytes_written as f64 / (new.bytes_written + new.bytes_sent).max(1) as f64
        );
    }
    let json = |f: &Figures| {
        format!(
            "{{\"seconds\":{:.2},\"cpu_self\":{:.2},\"cpu_solvers\":{:.2},\"bytes_written\":{},\"bytes_sent\":{},\"processes\":{},\"check_sats\":{},\"boxes\":{},\"all_unsat\":{}}}",
            f.seconds, f.cpu_self, f.cpu_solvers, f.bytes_written, f.bytes_sent, f.processes, f.check_sats, f.boxes, f.all_unsat
        )
    };
    println!(
        "bench-recheck {{\"solver\":\"{}\",\"leaves\":{},\"batch\":{},\"new\":{},\"baseline\":{}}}",
        solver.describe(),
        leaves.len(),
        RECHECK_BATCH,
        json(&new),
        base.as_ref()
            .map_or("null".to_string(), |(b, _, stride)| format!(
                "{{\"stride\":{stride},\"figures\":{}}}",
                json(b)
            ))
    );
}
