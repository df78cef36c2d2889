//! Fuzzing of every reader of outside input (issue 15 item 2): spec TOML,
//! expressions, data CSV, model.json, certificate.json and solver output.
//!
//! cargo-fuzz needs nightly, so this is proptest: arbitrary bytes, a soup of
//! the format's tokens, and structure-aware mutations (delete, duplicate, flip,
//! insert a token, truncate, replace) of the versioned seeds in
//! `fuzz/corpus/<reader>/`. The seed of each reader is fixed, so the same
//! cases run every time. Property: no panic, no hang (inputs are bounded and
//! each case runs under a watchdog), and an error whose message is not empty
//! and, for file readers, names the file.
//!
//! `KOOPCERT_FUZZ_CASES=20000 cargo test --release --test fuzz_readers -- --nocapture`
//! runs a long campaign (see docs/reliability.md).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};

/// Cases per reader in CI; `KOOPCERT_FUZZ_CASES` raises it for a campaign.
const CI_CASES: u32 = 400;

/// One case taking longer than this is a hang (inputs are a few KiB).
const HANG: Duration = Duration::from_secs(20);

fn cases() -> u32 {
    std::env::var("KOOPCERT_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(CI_CASES)
}

/// The seeds of one reader, sorted by file name (so case i is stable).
fn corpus(reader: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(reader);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let seeds: Vec<Vec<u8>> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(!seeds.is_empty(), "no seeds in {}", dir.display());
    seeds
}

/// Tokens that mean something to most of the formats (plus a few that
/// stress number parsing); each reader adds its own.
const COMMON: &[&str] = &[
    "\n",
    " ",
    ",",
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    "(",
    ")",
    "=",
    ":",
    "-",
    "+",
    "*",
    "/",
    "^",
    "0",
    "-0",
    "1",
    "-1",
    "1e308",
    "1e309",
    "-1e309",
    "5e-324",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "18446744073709551616",
    "9999999999999999999999999",
    "0.1",
    "\\",
    "\u{0}",
    "é",
    "\u{202e}",
    "\r\n",
    "#",
    "null",
    "true",
];

/// Values that stress the checks behind a parser.
const EXTREME: &[&str] = &[
    "0",
    "-0",
    "0.0",
    "-1",
    "2",
    "1e308",
    "-1e308",
    "1e309",
    "5e-324",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "18446744073709551616",
    "4294967296",
    "1000000000",
    "3",
];

/// Byte ranges of the number literals of `b` (a digit, then digits, `.`,
/// `e`, `E`, `+`, `-`).
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let boundary = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if b[i].is_ascii_digit() && boundary {
            let s = i;
            while i < b.len() && (b[i].is_ascii_digit() || b"._eE+-".contains(&b[i])) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

/// A case: raw bytes, a soup of tokens, a seed with mutations, or a seed
/// with one token repeated.
#[derive(Clone, Debug)]
enum Case {
    Raw(Vec<u8>),
    Soup(Vec<usize>),
    Mutated {
        seed: usize,
        ops: Vec<(u8, u32, u16, u8)>,
    },
    /// A token repeated many times inside a seed: deep nesting and long
    /// lines, which bounded random bytes never reach (a recursive reader
    /// must refuse them, not overflow its stack).
    Repeat {
        seed: usize,
        pos: u32,
        tok: usize,
        n: u32,
    },
}

fn case_strategy() -> impl Strategy<Value = Case> {
    prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..512).prop_map(Case::Raw),
        1 => prop::collection::vec(any::<usize>(), 0..96).prop_map(Case::Soup),
        6 => (
            any::<usize>(),
            prop::collection::vec((0u8..8, any::<u32>(), 0u16..48, any::<u8>()), 1..5)
        )
            .prop_map(|(seed, ops)| Case::Mutated { seed, ops }),
        1 => (any::<usize>(), any::<u32>(), any::<usize>(), 0u32..20_000)
            .prop_map(|(seed, pos, tok, n)| Case::Repeat { seed, pos, tok, n }),
    ]
}

/// The bytes of a case.
fn realize(case: &Case, seeds: &[Vec<u8>], dict: &[&str]) -> Vec<u8> {
    let tok = |i: usize| dict[i % dict.len()].as_bytes();
    match case {
        Case::Raw(b) => b.clone(),
        Case::Soup(ix) => ix.iter().flat_map(|&i| tok(i).to_vec()).collect(),
        Case::Repeat {
            seed,
            pos,
            tok: t,
            n,
        } => {
            let mut b = seeds[seed % seeds.len()].clone();
            let at = *pos as usize % (b.len() + 1);
            b.splice(at..at, tok(*t).repeat(*n as usize));
            b
        }
        Case::Mutated { seed, ops } => {
            let mut b = seeds[seed % seeds.len()].clone();
            for &(op, pos, len, byte) in ops {
                let at = pos as usize % (b.len() + 1);
                let end = (at + len as usize).min(b.len());
                match op {
                    0 => {
                        b.drain(at..end);
                    }
                    1 => {
                        let dup = b[at..end].to_vec();
                        b.splice(end..end, dup);
                    }
                    2 if at < b.len() => b[at] ^= byte.max(1),
                    3 => {
                        b.splice(at..at, tok(byte as usize).to_vec());
                    }
                    4 => b.truncate(at),
                    5 => {
                        b.splice(at..end, tok(byte as usize).to_vec());
                    }
                    // Keep the syntax, change a value: the k-th number becomes
                    // an extreme one (reaches the checks behind the parser).
                    _ => {
                        let nums = numbers(&b);
                        if !nums.is_empty() {
                            let (s, e) = nums[pos as usize % nums.len()];
                            let v = EXTREME[byte as usize % EXTREME.len()];
                            b.splice(s..e, v.bytes());
                        }
                    }
                }
                // Bounded growth: duplication cannot blow a case up.
                b.truncate(64 * 1024);
            }
            b
        }
    }
}

/// Run `check` on `cases()` inputs of `reader`: a panic, a hang or an `Err`
/// from `check` (a property violation) fails the test with the input.
/// `check` returns whether the reader accepted the input (counted, so a
/// report shows how deep the mutations reach).
fn fuzz<F>(reader: &str, extra: &[&str], seed: u64, check: F)
where
    F: Fn(&[u8]) -> Result<bool, String> + Send + Sync + 'static,
{
    let seeds = corpus(reader);
    let dict: Vec<&str> = COMMON.iter().chain(extra).copied().collect();
    let check = Arc::new(check);
    let runs = AtomicU64::new(0);
    let accepted = AtomicU64::new(0);
    let config = Config {
        cases: cases(),
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..Config::default()
    };
    let mut runner = TestRunner::new(config);
    // The seeds themselves first: the readers must accept or cleanly reject them.
    let seed_cases = (0..seeds.len()).map(|i| Case::Mutated {
        seed: i,
        ops: vec![(2, 0, 0, 0)],
    });
    for c in seed_cases {
        let ok =
            guarded(&check, realize(&c, &seeds, &dict)).unwrap_or_else(|e| panic!("{reader}: {e}"));
        accepted.fetch_add(u64::from(ok), Ordering::Relaxed);
    }
    let result = runner.run(&case_strategy(), |case| {
        runs.fetch_add(1, Ordering::Relaxed);
        let bytes = realize(&case, &seeds, &dict);
        let ok = guarded(&check, bytes.clone()).map_err(|e| {
            TestCaseError::fail(format!("{e}\ninput: {:?}", String::from_utf8_lossy(&bytes)))
        })?;
        accepted.fetch_add(u64::from(ok), Ordering::Relaxed);
        Ok(())
    });
    eprintln!(
        "fuzz {reader}: {} executions ({} accepted), {} crashes",
        runs.load(Ordering::Relaxed) + seeds.len() as u64,
        accepted.load(Ordering::Relaxed),
        u32::from(result.is_err())
    );
    if let Err(e) = result {
        panic!("fuzz {reader}: {e}");
    }
}

/// `check(bytes)` on a watchdog thread: a panic or a hang becomes an `Err`.
fn guarded<F>(check: &Arc<F>, bytes: Vec<u8>) -> Result<bool, String>
where
    F: Fn(&[u8]) -> Result<bool, String> + Send + Sync + 'static,
{
    let (tx, rx) = mpsc::channel();
    let check = Arc::clone(check);
    std::thread::spawn(move || {
        let _ = tx.send(check(&bytes));
    });
    match rx.recv_timeout(HANG) {
        Ok(r) => r,
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!("hang: no answer in {HANG:?}")),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err("the reader panicked".into()),
    }
}

/// An error message must say something and, for a file reader, name the file.
fn judge_message(msg: &str, file: Option<&str>) -> Result<(), String> {
    if msg.trim().is_empty() {
        return Err("empty error message".into());
    }
    match file {
        Some(f) if !msg.contains(f) => Err(format!("the message does not name {f}: {msg}")),
        _ => Ok(()),
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn fuzz_spec_toml() {
    let extra = &[
        "[system]",
        "[parameters]",
        "[training]",
        "[verify]",
        "name = ",
        "states = ",
        "inputs = ",
        "f = ",
        "g = ",
        "X = ",
        "U = ",
        "[[",
        "]]",
        "sin(",
        "sqrt(",
        "/ 0",
        "x1",
        "theta",
        "u1",
        "\"\"\"",
        "T = ",
        "epochs = ",
    ];
    fuzz("spec", extra, 0x15_0001, |b| {
        let origin = "fuzz/spec.toml";
        match frontend::spec::SystemSpec::from_toml_str(&text(b), origin) {
            Ok(spec) => {
                // What loads must be usable: the next steps of every command.
                let _ = spec.summary();
                // (a data-only spec, without f and g, has no plant to step)
                if let Some(p) = &spec.plant {
                    let plant = frontend::sim::Plant::new(p);
                    let _ = plant.step(&vec![0.1; spec.n()], &vec![0.0; spec.m()], 0.01);
                }
                Ok(true)
            }
            Err(e) => judge_message(&e.to_string(), Some(origin)).map(|()| false),
        }
    });
}

#[test]
fn fuzz_expr() {
    let extra = &[
        "sin(", "cos(", "tanh(", "exp(", "sqrt(", "abs(", "x1", "x2", "u1", "theta", "m", "^-",
        "^0.5", "((((((((", "))))))))", "1/0", "e", "E", ".", "..", "1e", "2.5e-3",
    ];
    fuzz("expr", extra, 0x15_0002, |b| {
        let mut g = symbolic::Graph::with_vars(&["x1", "x2", "u1"]);
        let vars = g.vars();
        let resolve = |g: &mut symbolic::Graph, name: &str| match name {
            "x1" | "theta" => Some(vars[0]),
            "x2" | "omega" | "thetadot" => Some(vars[1]),
            "u1" => Some(vars[2]),
            "m" | "g" | "l" | "m_p" | "m_c" => Some(g.constant(1.5)),
            _ => None,
        };
        match symbolic::parse::parse_expr(&mut g, &text(b), resolve) {
            Ok(id) => {
                // What parses must evaluate without panicking (NaN is allowed).
                let _ = g.eval(&[id], &[0.3, -0.2, 0.1]);
                Ok(true)
            }
            Err(e) => judge_message(&e.to_string(), None).map(|()| false),
        }
    });
}

#[test]
fn fuzz_data_csv() {
    let extra = &[
        "traj,x1,x2,u1\n",
        "traj",
        "x1",
        "u1",
        ",,",
        "0,",
        "1,",
        "\n0,0.1,0.2,0.3",
    ];
    fuzz("csv", extra, 0x15_0003, |b| {
        let origin = "fuzz/data.csv";
        match frontend::data::Dataset::from_csv_str(&text(b), origin, 2, 1) {
            Ok(d) => d
                .validate()
                .map(|()| true)
                .map_err(|e| format!("accepted but invalid: {e}")),
            Err(e) => judge_message(&e.to_string(), Some(origin)).map(|()| false),
        }
    });
}

#[test]
fn fuzz_model_json() {
    let extra = &[
        "\"weights\"",
        "\"bias\"",
        "[]",
        "[[]]",
        "{}",
        "\"activation\"",
        "\"tanh\"",
        "\"relu\"",
        "\"names\"",
        "\"x1\"",
        "1.0,",
        "[1.0]",
    ];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.json");
    fuzz("model", extra, 0x15_0004, move |b| {
        // serde + validate, as every subcommand does, then use what passed.
        if let Ok(f) = serde_json::from_slice::<koopcert_io::model::ModelFile>(b) {
            match symbolic::model::Model::try_from(f) {
                Ok(m) => {
                    let _ = verify::Conditions::build(&m, false);
                }
                Err(e) => judge_message(&e.to_string(), None)?,
            }
        }
        std::fs::write(&path, b).unwrap();
        match koopcert_io::load_model(&path) {
            Ok(_) => Ok(true),
            Err(e) => {
                judge_message(&e.to_string(), Some(&path.display().to_string())).map(|()| false)
            }
        }
    });
}

#[test]
fn fuzz_certificate_json() {
    let extra = &[
        "\"verdict\"",
        "\"proved\"",
        "\"format\"",
        "\"system\"",
        "\"model_file\"",
        "\"../x\"",
        "\"/etc/passwd\"",
        "\"r\"",
        "[]",
        "{}",
    ];
    let dir = tempfile::tempdir().unwrap();
    fuzz("certificate", extra, 0x15_0005, move |b| {
        std::fs::write(dir.path().join("certificate.json"), b).unwrap();
        match verify::certificate::read_certificate(dir.path()) {
            Ok(_) => Ok(true),
            Err(e) => judge_message(&e.to_string(), Some("certificate.json")).map(|()| false),
        }
    });
}

/// A process result around `stdout`, its flags varied by the input length
/// (so the timeout / crash paths see garbage too).
fn watched(b: &[u8]) -> verify::solver::run::Watched {
    let n = b.len();
    verify::solver::run::Watched {
        stdout: text(b),
        stderr: String::new(),
        code: if n % 7 == 3 { Some(1) } else { Some(0) },
        signal: if n % 11 == 5 { Some(9) } else { None },
        timed_out: n % 5 == 2,
        spawn_error: None,
        seconds: 0.0,
    }
}

/// `interpret` gives one outcome per `(check-sat)` (one if none was expected).
fn judge_interpret(kind: verify::solver::run::SolverKind, b: &[u8]) -> Result<(), String> {
    let expected = b.len() % 4;
    let out = verify::solver::run::interpret(kind, &watched(b), expected);
    if out.len() < expected || out.len() > expected.max(1) {
        return Err(format!("{} outcomes for {expected} (check-sat)", out.len()));
    }
    Ok(())
}

#[test]
fn fuzz_solver_dreal() {
    let extra = &[
        "delta-sat with delta = ",
        "unsat",
        "delta-sat",
        "x1 : [",
        "x2 : [",
        "(model",
        "(define-fun",
        " () Real [",
        "(error ",
        "0.001",
        "]\n",
    ];
    fuzz("solver_dreal", extra, 0x15_0006, |b| {
        let parsed = verify::solver::run::parse_dreal(&text(b));
        if let Err(e) = &parsed {
            judge_message(e, None)?;
        }
        judge_interpret(verify::solver::run::SolverKind::DReal, b)?;
        Ok(parsed.is_ok())
    });
}

#[test]
fn fuzz_solver_smt() {
    let extra = &[
        "sat",
        "unsat",
        "unknown",
        "timeout",
        "success",
        "(model",
        "(define-fun",
        " () Real ",
        "(- ",
        "(/ ",
        "(error \"",
        ":reason-unknown",
        "|x 1|",
        ";",
        "((((((((",
        "))))))))",
    ];
    fuzz("solver_smt", extra, 0x15_0007, |b| {
        let (_, err) = verify::solver::sexpr::parse_all(&text(b));
        for kind in [
            verify::solver::run::SolverKind::Z3,
            verify::solver::run::SolverKind::Cvc5,
            verify::solver::run::SolverKind::Yices,
        ] {
            judge_interpret(kind, b)?;
        }
        Ok(err.is_none())
    });
}

/// The streamed re-check's reader: a batch's standard output split at the
/// box markers (nonce `kc7x0`, three boxes of 2 checks each). Accepted
/// output gives each box exactly its answers, none of them garbage.
#[test]
fn fuzz_solver_stream() {
    let extra = &[
        "kc7x0 0\n",
        "kc7x0 1\n",
        "kc7x0 2\n",
        "\"kc7x0 1\"\n",
        "kc7x0 3\n",
        "unsat\n",
        "sat\n",
        "unknown\n",
        "(error \"",
        "(:reason-unknown \"x\")",
    ];
    fuzz("solver_stream", extra, 0x15_000a, |b| {
        let checks = [2usize, 2, 2];
        let mut accepted = false;
        for kind in [
            verify::solver::run::SolverKind::Z3,
            verify::solver::run::SolverKind::Cvc5,
            verify::solver::run::SolverKind::Yices,
        ] {
            match verify::solver::stream::judge_batch(kind, &text(b), "kc7x0", &checks) {
                Ok(o) => {
                    accepted = true;
                    if o.len() != 3 || o.iter().any(|a| a.len() != 2) {
                        return Err(format!("accepted with the wrong shape: {o:?}"));
                    }
                    if o.iter().flatten().any(|a| {
                        matches!(
                            a,
                            verify::solver::SolverOutcome::Garbage { .. }
                                | verify::solver::SolverOutcome::Crashed { .. }
                        )
                    }) {
                        return Err(format!("accepted garbage: {o:?}"));
                    }
                }
                Err(e) => judge_message(&e, None)?,
            }
        }
        Ok(accepted)
    });
}

#[test]
fn fuzz_per_box_manifest() {
    let extra = &[
        "\"file\"",
        "\"../leaf.smt2\"",
        "\"/tmp/x.smt2\"",
        "\"checks\"",
        "\"leaf\"",
        "\"lo\"",
        "[]",
        "{}",
        "\"format\"",
    ];
    let dir = tempfile::tempdir().unwrap();
    fuzz("manifest", extra, 0x15_0008, move |b| {
        std::fs::write(dir.path().join("manifest.json"), b).unwrap();
        match verify::solver::certify::read_manifest(dir.path()) {
            Ok(m) => {
                // Every file the recheck would run lies inside the folder.
                match m
                    .files
                    .iter()
                    .find(|f| f.file.contains('/') || f.file == "..")
                {
                    Some(f) => Err(format!("accepted a file outside the folder: {:?}", f.file)),
                    None => Ok(true),
                }
            }
            Err(e) => judge_message(&e.to_string(), Some("manifest.json")).map(|()| false),
        }
    });
}

/// Crashes found around the fuzz targets, kept as regression tests.
mod regressions {
    use super::*;

    fn parse(src: &str) -> Result<(), String> {
        let mut g = symbolic::Graph::with_vars(&["x1"]);
        let v = g.vars()[0];
        symbolic::parse::parse_expr(&mut g, src, |_, n| (n == "x1").then_some(v))
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// 100 000 nested parentheses overflowed the recursive parser's stack
    /// (SIGABRT, not an error); now the nesting is bounded.
    #[test]
    fn deeply_nested_expressions_are_an_error_not_a_stack_overflow() {
        let n = symbolic::parse::MAX_NESTING;
        for depth in [n + 1, 100_000] {
            for src in [
                format!("{}x1{}", "(".repeat(depth), ")".repeat(depth)),
                format!("{}x1", "-".repeat(depth)),
                format!("{}x1{}", "sin(".repeat(depth), ")".repeat(depth)),
            ] {
                let e = parse(&src).unwrap_err();
                assert!(e.contains("nested more than"), "{e}");
            }
        }
        // Within the bound, nesting still parses.
        let d = n - 1;
        parse(&format!("{}x1{}", "(".repeat(d), ")".repeat(d))).unwrap();
        parse(&format!("{}x1{}", "cos(".repeat(d), ")".repeat(d))).unwrap();
    }

    /// The same through a spec file: the error names the file and the field.
    #[test]
    fn deeply_nested_spec_expression() {
        let base = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/spec/pendulum.toml"),
        )
        .unwrap();
        let deep = format!("\"{}omega{}\"", "(".repeat(100_000), ")".repeat(100_000));
        let src = base.replacen("f = [\"omega\"", &format!("f = [{deep}"), 1);
        assert_ne!(src, base);
        let e = frontend::spec::SystemSpec::from_toml_str(&src, "deep.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("deep.toml") && msg.contains("nested more than"),
            "{msg}"
        );
    }

    /// A long flat sum is not nested: it parses, and the spec checks behind
    /// the parser handle the deep graph it makes.
    #[test]
    fn long_flat_expression_in_a_spec() {
        let base = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/spec/pendulum.toml"),
        )
        .unwrap();
        let long = format!("\"omega{}\"", " + 0 * omega".repeat(20_000));
        let src = base.replacen("f = [\"omega\"", &format!("f = [{long}"), 1);
        assert_ne!(src, base);
        frontend::spec::SystemSpec::from_toml_str(&src, "long.toml").unwrap();
    }

    /// A per-box manifest naming a file outside its folder (absolute or
    /// `..`) would make the recheck run that file; it is refused.
    #[test]
    fn manifest_files_stay_inside_the_folder() {
        let seed = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/manifest/two_leaves.json"),
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let ok = dir.path().join("manifest.json");
        std::fs::write(&ok, &seed).unwrap();
        verify::solver::certify::read_manifest(dir.path()).unwrap();
        for evil in ["/tmp/leaf.smt2", "../leaf.smt2", "sub/leaf.smt2", ".."] {
            std::fs::write(&ok, seed.replacen("leaf_000001.smt2", evil, 1)).unwrap();
            let e = verify::solver::certify::read_manifest(dir.path())
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("manifest.json") && e.contains("not a file name"),
                "{e}"
            );
        }
    }
}
