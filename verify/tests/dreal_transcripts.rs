//! dReal's real outputs (`tests/fixtures/dreal/`, copied from a dReal
//! 4.21.06.2 run; see its README): the reader on every transcript, a fake
//! dReal (`tests/fake_solvers/dreal_replay.sh`) replaying them, the judge
//! (`unsat` proves, a δ-box point is re-checked before it is a
//! counterexample, otherwise unknown), and the dReal query without `let`.

mod solver_support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use solver_support::{fake, tanh_model, wrong_clf};
use verify::conditions::NUM_CONDITIONS;
use verify::prover::Counterexample;
use verify::solver::dreal::{choose_delta, judge, recheck_point, run_falsification, DRealVerdict};
use verify::solver::queries::Falsification;
use verify::solver::run::{interpret, Solver, SolverKind, SolverOutcome, Watched};
use verify::solver::sexpr::{parse_all, Sexp};
use verify::{prove, Conditions, ProverConfig, Region, Verdict};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dreal/dreal-4.21.06.2")
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn exit_code(p: &Path) -> i32 {
    read(p)
        .trim()
        .strip_prefix("exit ")
        .unwrap()
        .parse()
        .unwrap()
}

fn watched(stdout: String, code: i32) -> Watched {
    Watched {
        stdout,
        stderr: String::new(),
        code: Some(code),
        signal: None,
        timed_out: false,
        spawn_error: None,
        seconds: 0.0,
    }
}

fn names() -> Vec<String> {
    vec!["x1".into(), "x2".into()]
}

/// The box of `sat.smt2` as dReal printed it (all its digits, as the reader reads them).
#[allow(clippy::excessive_precision)]
const SAT_BOX: [(f64, f64); 2] = [
    (0.549306144334054, 0.55018640577090161),
    (-0.00099895070520418668, 0.0),
];

fn assert_sat_box(o: &SolverOutcome) {
    let SolverOutcome::DeltaSat { model, delta } = o else {
        panic!("expected delta-sat, got {o:?}")
    };
    assert_eq!(*delta, Some(0.001));
    for (name, &(lo, hi)) in names().iter().zip(&SAT_BOX) {
        let v = &model.values[name];
        assert_eq!(v.interval, Some((lo, hi)), "{name}");
        assert_eq!(v.approx, Some(0.5 * lo + 0.5 * hi), "{name}");
    }
    assert_eq!(model.values.len(), 2);
}

/// Every output file of every transcript parses to the outcome its query
/// deserves; a transcript without an expectation here fails the test.
#[test]
fn every_shared_transcript_parses_to_the_right_outcome() {
    let dir = fixtures();
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        let file = p.file_name().unwrap().to_string_lossy().into_owned();
        let Some(stem) = file
            .strip_suffix(".nomodel-flag.stdout")
            .or_else(|| file.strip_suffix(".stdout"))
        else {
            continue;
        };
        let code = exit_code(&dir.join(format!("{stem}.exit")));
        assert!(read(&dir.join(format!("{stem}.stderr"))).is_empty());
        let outs = interpret(SolverKind::DReal, &watched(read(&p), code), 1);
        assert_eq!(outs.len(), 1, "{file}");
        match stem {
            "unsat" => assert_eq!(outs[0], SolverOutcome::Unsat, "{file}"),
            // with --model: box lines then the (model …) block; without: the block only
            "sat" => assert_sat_box(&outs[0]),
            other => panic!("transcript '{other}' has no expected outcome in this test"),
        }
        seen += 1;
    }
    assert_eq!(seen, 4, "sat and unsat, each with and without --model");
    assert_eq!(
        read(&dir.join("version.txt")).trim(),
        "dReal v4.21.06.2 (Release Build)"
    );
}

#[test]
fn malformed_dreal_output_is_garbage_never_unsat() {
    let sat = read(&fixtures().join("sat.stdout"));
    let bad = [
        "sat\n".to_string(),
        "unsat\n(error \"something else\")\n".to_string(),
        "unsat\n(model\n  (define-fun x1 () Real 0.5)\n)\n".to_string(),
        "unsat\nunsat\n".to_string(),
        "delta-sat with delta = 0.001\nx1 : 0.5 0.6\n".to_string(),
        "delta-sat with delta = abc\n".to_string(),
        // lines and block disagree
        sat.replacen("x1 : [0.549306144334054,", "x1 : [0.5,", 1),
        // a truncated block
        sat.trim_end().trim_end_matches(')').to_string(),
        format!("{sat}(error \"boom\")\n"),
    ];
    for b in &bad {
        let o = interpret(SolverKind::DReal, &watched(b.clone(), 0), 1);
        assert!(
            matches!(o[0], SolverOutcome::Garbage { .. }),
            "{b:?} -> {o:?}"
        );
    }
    // output cut off by our watchdog is a timeout, not garbage
    let mut w = watched(sat[..60].to_string(), 0);
    w.code = None;
    w.signal = Some(9);
    w.timed_out = true;
    assert_eq!(
        interpret(SolverKind::DReal, &w, 1),
        vec![SolverOutcome::Timeout]
    );
    // an error exit is never trusted
    let o = interpret(SolverKind::DReal, &watched("unsat\n".into(), 1), 1);
    assert!(matches!(o[0], SolverOutcome::Crashed { .. }), "{o:?}");
}

/// `tanh(x1) − x2² ≥ t` as the "violation" of the fixture queries, checked in f64.
fn toy_recheck(t: f64) -> impl Fn(&[f64]) -> Option<Counterexample> {
    move |x: &[f64]| {
        let g = x[0].tanh() - x[1] * x[1];
        (g >= t).then(|| Counterexample {
            x: x.to_vec(),
            positivity_fails: false,
            decrease_fails: true,
            values: [g; NUM_CONDITIONS],
        })
    }
}

fn fake_dreal() -> Solver {
    Solver::at(SolverKind::DReal, fake("dreal_replay.sh")).expect("fake dReal answers --version")
}

/// The fake replays the real transcripts on their own queries: `unsat` is a
/// proof; the δ-box of `sat` holds a point that the re-check confirms; the
/// same box judged against a stricter property is unknown.
#[test]
fn fake_dreal_replays_real_transcripts_to_proof_counterexample_and_unknown() {
    let s = fake_dreal();
    assert_eq!(s.version, "dReal v4.21.06.2 (Release Build)");
    let t = Duration::from_secs(10);
    let unsat = s.run_file(&fixtures().join("unsat.smt2"), 1, t);
    assert_eq!(unsat.outcomes, vec![SolverOutcome::Unsat]);
    assert_eq!(
        judge(&unsat.outcomes[0], &names(), toy_recheck(2.5)),
        DRealVerdict::Proved
    );

    let sat = s.run_file(&fixtures().join("sat.smt2"), 1, t);
    assert_sat_box(&sat.outcomes[0]);
    match judge(&sat.outcomes[0], &names(), toy_recheck(0.5)) {
        DRealVerdict::Counterexample(c) => {
            // the box midpoint, re-evaluated: tanh(0.5497…) − 0.0005² ≥ 0.5
            assert_eq!(
                c.x,
                vec![0.5 * SAT_BOX[0].0 + 0.5 * SAT_BOX[0].1, 0.5 * SAT_BOX[1].0]
            );
            assert!(c.x[0].tanh() - c.x[1] * c.x[1] >= 0.5);
        }
        other => panic!("expected a re-checked counterexample, got {other:?}"),
    }
    // max of tanh(x1) − x2² on the box is tanh(0.55019) ≈ 0.50077 < 0.501
    match judge(&sat.outcomes[0], &names(), toy_recheck(0.501)) {
        DRealVerdict::Unknown { reason } => assert!(reason.contains("not a proof"), "{reason}"),
        other => panic!("a delta-sat box without a violating point must be unknown: {other:?}"),
    }
    // a delta-sat without a box (no --model, no get-model) is unknown too
    let bare = SolverOutcome::DeltaSat {
        model: Default::default(),
        delta: Some(1e-3),
    };
    assert!(matches!(
        judge(&bare, &names(), toy_recheck(0.0)),
        DRealVerdict::Unknown { .. }
    ));
    for o in [
        SolverOutcome::Timeout,
        SolverOutcome::Garbage { detail: "x".into() },
        SolverOutcome::Crashed { detail: "x".into() },
    ] {
        assert!(matches!(
            judge(&o, &names(), toy_recheck(0.0)),
            DRealVerdict::Unknown { .. }
        ));
    }
}

/// Put a transcript next to `query` so the fake replays it for that query.
fn stage_transcript(query: &Path, stdout: &str) {
    let stem = query.with_extension("");
    std::fs::write(stem.with_extension("stdout"), stdout).unwrap();
    std::fs::write(stem.with_extension("nomodel-flag.stdout"), stdout).unwrap();
    std::fs::write(stem.with_extension("stderr"), "").unwrap();
    std::fs::write(stem.with_extension("exit"), "exit 0\n").unwrap();
}

fn box_transcript(x: &[f64], half: f64) -> String {
    let mut s = String::from("delta-sat with delta = 1e-05\n");
    for (i, v) in x.iter().enumerate() {
        s.push_str(&format!("x{} : [{:?}, {:?}]\n", i + 1, v - half, v + half));
    }
    s.push_str("(model\n");
    for (i, v) in x.iter().enumerate() {
        s.push_str(&format!(
            "  (define-fun x{} () Real [{:?}, {:?}])\n",
            i + 1,
            v - half,
            v + half
        ));
    }
    s.push_str(")\n");
    s
}

/// On a real model's query: the unsat transcript is a proof; a δ-box around a
/// point where the wrong CLF fails is a re-checked counterexample; the same
/// box on the correct model is unknown.
#[test]
fn fake_dreal_on_the_model_query_reaches_proof_and_rechecked_counterexample() {
    let good = tanh_model(7, 3, 2, 0.5);
    let bad = wrong_clf(&good);
    let region = Region::from_model(&good);
    let cg = Conditions::build(&good, true);
    let cb = Conditions::build(&bad, true);
    let res = prove(&cg, &region, &ProverConfig::default(), None);
    assert_eq!(
        res.verdict,
        Verdict::Proved,
        "the test model must be provable"
    );
    let delta = choose_delta(Some(&res.margins));
    assert!(delta.below_margin, "{delta:?}");

    let d = tempfile::tempdir().unwrap();
    let w = verify::solver::certify::write_queries(
        d.path(),
        &cg,
        &region,
        None,
        0,
        Some(&res.margins),
        verify::solver::lemmas::LemmaFormat::Ground,
    )
    .unwrap();
    assert_eq!(w.delta, delta);
    let s = fake_dreal();
    let names = good.system.states.clone();
    let t = Duration::from_secs(10);

    stage_transcript(&w.dreal, &read(&fixtures().join("unsat.stdout")));
    let rec = run_falsification(&s, &w.dreal, &delta, &cg, &region, &names, t);
    assert_eq!(rec.outcome, Some(SolverOutcome::Unsat));
    assert_eq!(rec.verdict, Some(DRealVerdict::Proved));
    assert_eq!(
        rec.solver.as_deref(),
        Some("dReal v4.21.06.2 (Release Build)")
    );

    // a point of R where the wrong CLF's conditions fail (confirmed by intervals)
    let x = (0..=40)
        .flat_map(|i| (0..=40).map(move |j| vec![-1.0 + 0.05 * i as f64, -1.0 + 0.05 * j as f64]))
        .find(|x| recheck_point(&cb, &region, x).is_some())
        .expect("the wrong CLF fails somewhere in R");
    stage_transcript(&w.dreal, &box_transcript(&x, 1e-6));
    let rec = run_falsification(&s, &w.dreal, &delta, &cb, &region, &names, t);
    match rec.verdict {
        Some(DRealVerdict::Counterexample(c)) => {
            assert!((c.x[0] - x[0]).abs() <= 1e-6 && (c.x[1] - x[1]).abs() <= 1e-6);
            assert!(recheck_point(&cb, &region, &c.x).is_some());
        }
        other => panic!("expected a re-checked counterexample, got {other:?}"),
    }
    let rec = run_falsification(&s, &w.dreal, &delta, &cg, &region, &names, t);
    assert!(
        matches!(rec.verdict, Some(DRealVerdict::Unknown { .. })),
        "{:?}",
        rec.verdict
    );
    // the record next to the query names δ
    let j: serde_json::Value =
        serde_json::from_str(&read(&d.path().join("smt/falsify_dreal.json"))).unwrap();
    assert_eq!(j["delta"]["delta"].as_f64(), Some(delta.delta));
}

/// Evaluate a numeric term of the dReal query, expanding `define-fun` macros.
fn eval_term(
    t: &Sexp,
    env: &BTreeMap<String, f64>,
    defs: &BTreeMap<String, (Vec<String>, Sexp)>,
) -> f64 {
    match t {
        Sexp::Atom(a) => env
            .get(a)
            .copied()
            .unwrap_or_else(|| a.parse().unwrap_or_else(|_| panic!("atom {a}"))),
        Sexp::List(l) => {
            let head = l[0].atom().unwrap();
            let args: Vec<f64> = l[1..].iter().map(|a| eval_term(a, env, defs)).collect();
            match (head, args.as_slice()) {
                ("+", a) => a.iter().sum(),
                ("*", a) => a.iter().product(),
                ("-", [a]) => -a,
                ("-", [a, b]) => a - b,
                ("/", [a, b]) => a / b,
                ("tanh", [a]) => a.tanh(),
                ("exp", [a]) => a.exp(),
                ("sin", [a]) => a.sin(),
                ("cos", [a]) => a.cos(),
                ("sqrt", [a]) => a.sqrt(),
                (f, a) => {
                    let (params, body) = defs.get(f).unwrap_or_else(|| panic!("unknown {f}"));
                    assert_eq!(params.len(), a.len(), "arity of {f}");
                    let local: BTreeMap<String, f64> =
                        params.iter().cloned().zip(a.iter().copied()).collect();
                    eval_term(body, &local, defs)
                }
            }
        }
    }
}

/// The dReal query has no `let` and no parameterless `define-fun` (each would
/// be a new dReal variable), and its macros expand to the condition values.
#[test]
fn dreal_query_uses_macros_over_the_states_only() {
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, true);
    let region = Region::from_model(&m);
    let f = Falsification {
        graph: &c.graph,
        roots: [c.roots[0], c.roots[1], c.roots[2]],
        x_lb: &region.x_lb,
        x_ub: &region.x_ub,
        r: region.r,
    };
    let delta = choose_delta(None);
    let text = f.dreal(&delta).unwrap();
    assert!(
        !text.contains("(let "),
        "dReal makes let bindings variables"
    );
    assert!(text.contains("(set-option :precision 0.001"));
    assert!(text.contains(&delta.note));
    verify::solver::session::parses(&text).expect("SMT-LIB syntax");
    let (items, err) = parse_all(&text);
    assert!(err.is_none());
    let mut defs = BTreeMap::new();
    let mut declared = Vec::new();
    let mut asserts = Vec::new();
    for it in &items {
        let l = it.list().unwrap();
        match l[0].atom().unwrap() {
            "declare-fun" => declared.push(l[1].atom().unwrap().to_string()),
            "define-fun" => {
                let params: Vec<String> = l[2]
                    .list()
                    .unwrap()
                    .iter()
                    .map(|p| p.list().unwrap()[0].atom().unwrap().to_string())
                    .collect();
                assert_eq!(params, names(), "every macro takes exactly the states");
                defs.insert(l[1].atom().unwrap().to_string(), (params, l[4].clone()));
            }
            "assert" => asserts.push(l[1].clone()),
            "set-option" | "set-logic" | "check-sat" | "get-model" | "exit" => {}
            other => panic!("unexpected command {other}"),
        }
    }
    assert_eq!(declared, names(), "only the states are variables");
    assert!(defs.len() > 5, "shared terms are macros: {}", defs.len());
    // the last assertion: (and (>= norm r2) (or (>= t0 0) (and (>= t1 0) (>= t2 0))))
    let body = asserts.last().unwrap().list().unwrap().to_vec();
    let or = body[2].list().unwrap();
    let t0 = or[1].list().unwrap()[1].clone();
    let and = or[2].list().unwrap();
    let t1 = and[1].list().unwrap()[1].clone();
    let t2 = and[2].list().unwrap()[1].clone();
    for x in [[0.5, -0.25], [-0.9, 0.7], [0.1, 0.95]] {
        let env: BTreeMap<String, f64> = names().into_iter().zip(x).collect();
        let want = c.values(&x);
        for (k, t) in [t0.clone(), t1.clone(), t2.clone()].iter().enumerate() {
            let got = eval_term(t, &env, &defs);
            assert!(
                (got - want[k]).abs() <= 1e-9 * (1.0 + want[k].abs()),
                "root {k} at {x:?}: {got} vs {}",
                want[k]
            );
        }
    }
}
