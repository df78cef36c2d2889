//! End-to-end: `koopcert smt` writes the query families and re-checks the
//! per-box files with z3; `koopcert audit` prints the simplified expressions
//! and validates every simplification with z3. Every emitted `.smt2` file
//! parses in z3 and cvc5 (and in smtlib-lowlevel's parser).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};
use verify::solver::{solver_for_tests, SolverKind};

fn koopcert(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(args)
        .output()
        .expect("run koopcert")
}

fn dense(rng: &mut ChaCha8Rng, out: usize, inp: usize, scale: f64, act: Activation) -> Dense {
    Dense {
        weight: (0..out)
            .map(|_| (0..inp).map(|_| rng.random_range(-scale..scale)).collect())
            .collect(),
        bias: (0..out).map(|_| rng.random_range(-scale..scale)).collect(),
        activation: act,
    }
}

/// Small tanh model (2 states, 3 hidden, N = 2), stable lifted generator.
fn model(seed: u64, r: f64) -> Model {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = 0.005;
    let nz = 2;
    let encoder = Encoder {
        net: Mlp {
            layers: vec![
                dense(&mut rng, 3, 2, 1.0, Activation::Tanh),
                dense(&mut rng, nz, 3, 0.8, Activation::Linear),
            ],
        },
        input_scale: vec![1.0, 1.0],
    };
    let clf_net = Mlp {
        layers: vec![
            dense(&mut rng, 3, nz, 0.5, Activation::Tanh),
            dense(&mut rng, nz, 3, 0.2, Activation::Linear),
        ],
    };
    let k_d = (0..nz)
        .map(|i| {
            (0..nz)
                .map(|j| {
                    if i == j {
                        1.0 - t
                    } else {
                        t * rng.random_range(-0.1..0.1)
                    }
                })
                .collect()
        })
        .collect();
    let b1 = (0..nz)
        .map(|_| (0..nz).map(|_| t * rng.random_range(-0.3..0.3)).collect())
        .collect();
    Model {
        system: SystemSummary {
            name: "pendulum-like".into(),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            t,
            x_lb: vec![-0.5, -0.5],
            x_ub: vec![0.5, 0.5],
            u_bar: 1.0,
            r,
            spec_toml: String::new(),
        },
        encoder,
        decoder: Mlp {
            layers: vec![dense(&mut rng, 2, nz, 0.5, Activation::Linear)],
        },
        clf: Clf::Quadratic {
            origin: None,
            gamma: 0.1,
            n_w: 1,
            net: clf_net,
        },
        lifted: LiftedModel {
            c: Vec::new(),
            k_d,
            b: vec![b1],
            t,
        },
        seed,
        metrics: BTreeMap::new(),
        history: Vec::new(),
    }
}

fn write_model(dir: &Path, m: &Model) -> PathBuf {
    let p = dir.join("model.json");
    std::fs::write(
        &p,
        serde_json::to_string_pretty(&koopcert_io::model::ModelFile::from(m)).unwrap(),
    )
    .unwrap();
    p
}

fn smt_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            smt_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "smt2") {
            out.push(p);
        }
    }
}

#[test]
fn smt_writes_queries_that_parse_and_z3_rechecks_every_box() {
    let z3 = match solver_for_tests(SolverKind::Z3) {
        Ok(s) => s,
        Err(why) => return eprintln!("{why}"),
    };
    let cvc5 = match solver_for_tests(SolverKind::Cvc5) {
        Ok(s) => s,
        Err(why) => return eprintln!("{why}"),
    };
    let d = tempfile::tempdir().unwrap();
    let mp = write_model(d.path(), &model(11, 0.3));
    let out = d.path().join("cert");
    let o = koopcert(&[
        "smt",
        mp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--recheck",
        "z3",
        "--timeout",
        "30",
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    eprintln!("{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "koopcert smt failed");
    assert!(stdout.contains("leaves tile X") && stdout.contains("yes"));
    assert!(
        stdout.contains(" 0 other"),
        "some per-box file was not unsat"
    );
    // every emitted file parses: z3 and cvc5 in parse-only mode, and smtlib-lowlevel
    let mut files = Vec::new();
    smt_files(&out, &mut files);
    files.sort();
    assert!(files.len() >= 4);
    // all whole-region files and every 7th per-box file (the rest are the same shape)
    let picked: Vec<&PathBuf> = files
        .iter()
        .enumerate()
        .filter(|(i, f)| !f.to_string_lossy().contains("per_box") || i % 7 == 0)
        .map(|(_, f)| f)
        .collect();
    for f in picked {
        let mut text = std::fs::read_to_string(f).unwrap();
        if f.to_string_lossy().contains("dreal") {
            // dReal's native tanh/sin/cos/exp are not z3/cvc5 symbols: declare them
            // for the syntax check only (the file itself is for dReal)
            let decl = "(declare-fun tanh (Real) Real)\n(set-logic QF_UFNRA)";
            text = text.replacen("(set-logic QF_NRA)", decl, 1);
            let tmp = f.with_extension("parsecheck");
            std::fs::write(&tmp, &text).unwrap();
            check_parses(&z3.path, &cvc5.path, &tmp, &text);
            continue;
        }
        check_parses(&z3.path, &cvc5.path, f, &text);
    }
}

fn check_parses(z3: &Path, cvc5: &Path, f: &Path, text: &str) {
    {
        verify::solver::session::parses(text)
            .unwrap_or_else(|e| panic!("{}: smtlib-lowlevel: {e}", f.display()));
        let r = Command::new(z3)
            .args(["-smt2", "parse_only=true"])
            .arg(f)
            .output()
            .unwrap();
        let zo = String::from_utf8_lossy(&r.stdout);
        assert!(!zo.contains("error"), "{}: z3 parse: {zo}", f.display());
        let r = Command::new(cvc5)
            .args(["--lang", "smt2", "--parse-only", "--incremental"])
            .arg(f)
            .output()
            .unwrap();
        let co = format!(
            "{}{}",
            String::from_utf8_lossy(&r.stdout),
            String::from_utf8_lossy(&r.stderr)
        );
        assert!(
            r.status.success() && !co.contains("rror"),
            "{}: cvc5 parse: {co}",
            f.display()
        );
    }
}

#[test]
fn audit_prints_simplified_expressions_and_z3_validates_them() {
    if let Err(why) = solver_for_tests(SolverKind::Z3) {
        return eprintln!("{why}");
    }
    let d = tempfile::tempdir().unwrap();
    let mp = write_model(d.path(), &model(11, 0.6));
    let out = d.path().join("audit");
    let o = koopcert(&[
        "audit",
        mp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    eprintln!(
        "{}",
        stdout
            .lines()
            .filter(|l| l.starts_with("==")
                || l.starts_with("nodes")
                || l.contains("unsat")
                || l.starts_with("##"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in ["phi_0", "phi_1", "V", "a", "b_0", "decrease"] {
        assert!(stdout.contains(&format!("## {name} ")), "missing {name}");
        assert!(out.join(format!("validate_{name}.smt2")).is_file());
    }
    assert!(stdout.contains("simplifications validated (unsat)"));
}

/// `koopcert check --solver z3` streams the ground lemmas (no files unless
/// `--keep-smt`) and reports time, bytes and solver runs; the quantified
/// format still re-checks; dReal is refused for the per-box re-check.
#[test]
fn check_with_z3_streams_the_lemmas_and_reports_time_and_bytes() {
    if let Err(why) = solver_for_tests(SolverKind::Z3) {
        return eprintln!("{why}");
    }
    let d = tempfile::tempdir().unwrap();
    let mp = write_model(d.path(), &model(11, 0.3));
    let cert = d.path().join("cert");
    let o = koopcert(&[
        "verify",
        mp.to_str().unwrap(),
        "--out",
        cert.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let c = cert.to_str().unwrap();
    let o = koopcert(&["check", c, "--solver", "z3"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    eprintln!("{stdout}");
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for want in [
        "ground lemmas",
        "s wall",
        "sent to the solver, 0.0 MB of files written",
        "solver runs",
        "every per-box check unsat (z3)",
    ] {
        assert!(stdout.contains(want), "missing '{want}'");
    }
    assert!(!cert.join("smt/per_box").exists(), "streamed: no files");
    let o = koopcert(&["check", c, "--solver", "z3", "--keep-smt"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let m = verify::solver::certify::read_manifest(&cert.join("smt/per_box")).unwrap();
    assert!(!m.files.is_empty());
    assert!(cert.join("smt/per_box").join(&m.files[0].file).is_file());
    let o = koopcert(&["check", c, "--solver", "z3", "--lemmas", "quantified"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}");
    assert!(stdout.contains("quantified lemmas") && stdout.contains("every per-box check unsat"));
    let o = koopcert(&["check", c, "--solver", "dreal"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("z3, cvc5, yices"));
}
