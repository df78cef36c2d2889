//! Crash safety (issue 15 item 5): a `koopcert run` killed with SIGKILL at
//! random moments leaves every output absent, in its previous version, or
//! complete — never torn. Each file kind is checked for completeness by a
//! parser or by its closing token; hidden files (`.NAME.tmp…`) are leftovers
//! of the atomic writer and are not outputs.
#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Kill runs; with the full run first and [`WORKERS`] at a time this is
/// ≈ 1 + RUNS/(2·WORKERS) full-run times.
const RUNS: usize = 24;

fn run_cmd(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_koopcert"));
    c.args(["run", "pendulum", "--out"])
        .arg(out)
        .args([
            "--epochs",
            "2",
            "--max-rounds",
            "1",
            "--max-boxes",
            "500",
            "--samples",
            "5",
            "--round-epochs",
            "1",
            "--threads",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

/// Every file under `dir`, split into outputs and hidden leftovers.
fn walk(dir: &Path, outputs: &mut Vec<PathBuf>, hidden: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd {
        let e = e.unwrap();
        let p = e.path();
        if e.file_type().unwrap().is_dir() {
            walk(&p, outputs, hidden);
        } else if e.file_name().to_string_lossy().starts_with('.') {
            hidden.push(p);
        } else {
            outputs.push(p);
        }
    }
}

/// Why `path` is torn, or `None` if it is complete.
fn torn(path: &Path) -> Option<String> {
    let bytes = std::fs::read(path).unwrap();
    let text = || String::from_utf8(bytes.clone()).map_err(|e| e.to_string());
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    let check: Result<(), String> = match ext.as_str() {
        "json" => serde_json::from_slice::<serde_json::Value>(&bytes)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        "csv" => text().and_then(|t| {
            let mut lines = t.lines();
            let header = lines.next().ok_or("empty")?;
            let n = header.split(',').count();
            if !t.ends_with('\n') || !header.chars().next().is_some_and(|c| c.is_alphabetic()) {
                return Err("no header or no final newline".into());
            }
            match lines.position(|l| l.split(',').count() != n) {
                Some(i) => Err(format!("line {} has the wrong field count", i + 2)),
                None => Ok(()),
            }
        }),
        "smt2" => text().and_then(|t| {
            t.trim_end()
                .ends_with("(exit)")
                .then_some(())
                .ok_or("no (exit)".into())
        }),
        "toml" => text().and_then(|t| {
            t.parse::<toml::Table>()
                .map(|_| ())
                .map_err(|e| e.to_string())
        }),
        "rs" => text().and_then(|t| syn::parse_file(&t).map(|_| ()).map_err(|e| e.to_string())),
        "svg" => text().and_then(|t| {
            t.trim_end()
                .ends_with("</svg>")
                .then_some(())
                .ok_or("no </svg>".into())
        }),
        // The last chunk of a PNG is IEND (4-byte type, then a 4-byte CRC).
        "png" => (bytes.len() >= 12 && &bytes[bytes.len() - 8..bytes.len() - 4] == b"IEND")
            .then_some(())
            .ok_or("no IEND chunk".into()),
        // Text outputs end with a newline; a torn write would cut it off.
        "md" | "txt" => text().and_then(|t| {
            (!t.is_empty() && t.ends_with('\n'))
                .then_some(())
                .ok_or("no final newline".into())
        }),
        _ => Err(format!(
            "unknown output kind {name}: add a completeness check"
        )),
    };
    check.err()
}

/// Kill runs at once (each run uses one thread).
const WORKERS: usize = 2;

/// What one worker's kill runs found.
struct KillRuns {
    checked: usize,
    torn: Vec<String>,
    leftovers: usize,
    killed: usize,
}

/// Worker `w`'s share of the [`RUNS`] kill runs: each starts `run` and
/// SIGKILLs it at a seeded random moment within 1.05 × `full`, alternating a
/// fresh folder (outputs absent or complete) and `shared` (previous version
/// or complete), then checks every output for completeness.
fn kill_runs(w: usize, base: &Path, shared: &Path, full: Duration) -> KillRuns {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0015 + w as u64);
    let mut r = KillRuns {
        checked: 0,
        torn: Vec::new(),
        leftovers: 0,
        killed: 0,
    };
    for i in (w..RUNS).step_by(WORKERS) {
        let out = if (i / WORKERS) % 2 == 0 {
            base.join(format!("fresh{i}"))
        } else {
            shared.to_path_buf()
        };
        let at = full.mul_f64(rng.random_range(0.0..1.05));
        let mut child = run_cmd(&out).spawn().unwrap();
        let start = Instant::now();
        loop {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            if start.elapsed() >= at {
                child.kill().unwrap(); // SIGKILL on unix
                r.killed += 1;
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        child.wait().unwrap();
        let (mut outputs, mut hidden) = (Vec::new(), Vec::new());
        walk(&out, &mut outputs, &mut hidden);
        r.leftovers += hidden.len();
        for p in outputs {
            r.checked += 1;
            if let Some(why) = torn(&p) {
                r.torn
                    .push(format!("run {i} ({at:?}): {}: {why}", p.display()));
            }
        }
    }
    r
}

#[test]
fn sigkill_at_random_moments_never_tears_an_output() {
    let base = tempfile::tempdir().unwrap();
    // A full run: its duration spans the kill times, and its folder is the
    // "previous version" that later killed runs overwrite.
    // Full runs, one per worker and all at once (as the kill runs will be):
    // the longest one's duration spans the kill times, and each folder is
    // the "previous version" that its worker's killed runs overwrite.
    let shared_of: Vec<PathBuf> = (0..WORKERS)
        .map(|w| base.path().join(format!("shared{w}")))
        .collect();
    let t0 = Instant::now();
    let mut children: Vec<_> = shared_of
        .iter()
        .map(|d| run_cmd(d).spawn().unwrap())
        .collect();
    let mut full = Duration::ZERO;
    for c in &mut children {
        let st = c.wait().unwrap();
        full = full.max(t0.elapsed());
        // 0 proved, 2 counterexample, 3 unknown: all finish with every output; 1 is an error.
        assert!(
            matches!(st.code(), Some(0 | 2 | 3)),
            "a full run failed: {st}"
        );
    }
    let per_worker: Vec<KillRuns> = std::thread::scope(|scope| {
        let handles: Vec<_> = shared_of
            .iter()
            .enumerate()
            .map(|(w, shared)| {
                let base = base.path();
                scope.spawn(move || kill_runs(w, base, shared, full))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let (mut checked, mut torn_files, mut leftovers, mut killed) =
        (0usize, Vec::new(), 0usize, 0usize);
    for r in per_worker {
        checked += r.checked;
        torn_files.extend(r.torn);
        leftovers += r.leftovers;
        killed += r.killed;
    }
    eprintln!(
        "crash safety: {RUNS} runs ({killed} killed, full run {full:?}), {checked} output files checked, \
         {} torn, {leftovers} hidden temp leftovers",
        torn_files.len()
    );
    assert!(
        torn_files.is_empty(),
        "torn outputs:\n{}",
        torn_files.join("\n")
    );
    assert!(
        killed >= RUNS / 2,
        "too few runs were killed ({killed}) to test anything"
    );
}

/// The completeness checks do see a torn file of each kind (so 0 torn above
/// is a measurement, not a blind spot).
#[test]
fn the_checks_see_torn_files() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &[u8])] = &[
        ("model.json", b"{\"a\": [1, 2"),
        ("data.csv", b"t,x0\n0.0,1.0\n0.1"),
        ("q.smt2", b"(set-logic QF_NRA)\n(check-sat)\n"),
        ("Cargo.toml", b"[package]\nname = \"x"),
        ("lib.rs", b"pub fn f() -> f64 {\n    1.0\n"),
        ("a.svg", b"<svg><rect/>"),
        ("a.png", b"\x89PNG\r\n\x1a\n0000IHDR00000000"),
        ("report.md", b"# Report\n\nhalf a li"),
        ("x.bin", b"?"),
    ];
    for (name, bytes) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        assert!(torn(&p).is_some(), "{name} not seen as torn");
    }
}
