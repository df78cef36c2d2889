//! Fault tests with fake solver scripts (`tests/fake_solvers/*.sh`): garbage
//! output, a solver that never answers, one that kills itself, one that
//! reports an error, one that dies after answering, one that answers `sat`
//! with a bogus model. Every one ends as not proved; only the control
//! (a script answering `unsat` to every check) yields all-unsat.

mod solver_support;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use solver_support::fake;
use verify::solver::run::{Solver, SolverKind, SolverOutcome};
use verify::solver::{recheck_model, SolverError};

fn query_file(dir: &tempfile::TempDir, checks: usize) -> PathBuf {
    let mut s =
        String::from("(set-logic QF_NRA)\n(declare-fun x1 () Real)\n(declare-fun x2 () Real)\n");
    for _ in 0..checks {
        s.push_str("(push 1)\n(assert (> (* x1 x1) 2.0))\n(check-sat)\n(pop 1)\n");
    }
    let p = dir.path().join("q.smt2");
    std::fs::write(&p, s).unwrap();
    p
}

fn fake_solver(name: &str) -> Solver {
    Solver::at(SolverKind::Z3, fake(name)).expect("fake solver answers --version")
}

#[test]
fn garbage_output_is_garbage_never_unsat() {
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 2);
    let r = fake_solver("garbage.sh").run_file(&f, 2, Duration::from_secs(5));
    assert_eq!(r.outcomes.len(), 2);
    assert!(
        r.outcomes
            .iter()
            .all(|o| matches!(o, SolverOutcome::Garbage { .. })),
        "{:?}",
        r.outcomes
    );
    assert!(!r.all_unsat());
}

#[test]
fn a_solver_that_never_answers_is_killed_and_times_out() {
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 3);
    let start = Instant::now();
    let r = fake_solver("sleeper.sh").run_file(&f, 3, Duration::from_secs(1));
    let took = start.elapsed();
    assert!(
        r.outcomes.iter().all(|o| *o == SolverOutcome::Timeout),
        "{:?}",
        r.outcomes
    );
    // watchdog: solver limit 1 s + 1 s grace, plus the kill; never the script's 1000 s
    assert!(took < Duration::from_secs(10), "watchdog took {took:?}");
}

#[test]
fn a_solver_that_kills_itself_is_crashed() {
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 3);
    let r = fake_solver("suicide.sh").run_file(&f, 3, Duration::from_secs(5));
    // even the one unsat printed before dying does not count
    assert!(
        r.outcomes
            .iter()
            .all(|o| matches!(o, SolverOutcome::Crashed { .. })),
        "{:?}",
        r.outcomes
    );
}

#[test]
fn an_error_anywhere_invalidates_the_file() {
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 1);
    let r = fake_solver("error.sh").run_file(&f, 1, Duration::from_secs(5));
    assert!(
        matches!(r.outcomes[0], SolverOutcome::Garbage { .. }),
        "{:?}",
        r.outcomes
    );
}

#[test]
fn answers_followed_by_an_error_exit_do_not_count() {
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 4);
    let r = fake_solver("all_unsat_then_crash.sh").run_file(&f, 4, Duration::from_secs(5));
    assert!(
        r.outcomes
            .iter()
            .all(|o| matches!(o, SolverOutcome::Crashed { .. })),
        "{:?}",
        r.outcomes
    );
    // control: the same answers with a clean exit are all unsat
    let ok = fake_solver("all_unsat.sh").run_file(&f, 4, Duration::from_secs(5));
    assert!(ok.all_unsat(), "{:?}", ok.outcomes);
    // too few answers are garbage
    let few = fake_solver("all_unsat.sh").run_file(&f, 5, Duration::from_secs(5));
    assert!(!few.all_unsat());
    assert!(matches!(few.outcomes[4], SolverOutcome::Garbage { .. }));
}

#[test]
fn a_bogus_sat_model_is_not_a_counterexample() {
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 1);
    let r = fake_solver("bogus_sat.sh").run_file(&f, 1, Duration::from_secs(5));
    let SolverOutcome::Sat { model } = &r.outcomes[0] else {
        panic!("expected sat, got {:?}", r.outcomes)
    };
    let names = vec!["x1".to_string(), "x2".to_string()];
    assert_eq!(model.point(&names), Some(vec![0.5, -0.25]));
    // the query claims x1² > 2; the f64 re-check rejects the model
    let cex = recheck_model(model, &names, |x| x[0] * x[0] > 2.0);
    assert!(cex.is_none());
}

#[test]
fn a_missing_binary_says_how_to_install() {
    std::env::set_var("KOOPCERT_CVC5", "/nonexistent/cvc5-binary");
    let e = Solver::detect(SolverKind::Cvc5).unwrap_err();
    std::env::remove_var("KOOPCERT_CVC5");
    let msg = e.to_string();
    assert!(matches!(e, SolverError::Missing { .. }));
    assert!(msg.contains("apt-get install -y cvc5"), "{msg}");
    // running a binary that vanished is a crash outcome, not a panic or a proof
    let gone = Solver {
        kind: SolverKind::Z3,
        path: "/nonexistent/z3".into(),
        version: "none".into(),
    };
    let d = tempfile::tempdir().unwrap();
    let f = query_file(&d, 2);
    let r = gone.run_file(&f, 2, Duration::from_secs(2));
    assert!(r
        .outcomes
        .iter()
        .all(|o| matches!(o, SolverOutcome::Crashed { .. })));
}

#[test]
fn session_driver_times_out_on_a_dead_solver() {
    // the smtlib-lowlevel Driver over our watched backend must not spin
    let start = Instant::now();
    let out = verify::solver::session::run_script(
        SolverKind::Z3,
        &fake("sleeper.sh"),
        "(set-logic QF_NRA)\n(declare-fun x () Real)\n(assert (> x 1.0))\n(check-sat)\n",
        Duration::from_secs(1),
    );
    assert!(start.elapsed() < Duration::from_secs(10));
    assert!(out.iter().all(|o| !o.is_unsat()), "{out:?}");
    assert!(!out.is_empty());
}

/// A translation-validation script: `(= lhs rhs)` negated, one check.
fn validation_query(lhs: &str, rhs: &str) -> (String, String) {
    (
        "q".to_string(),
        format!(
            "(set-logic QF_UFNRA)\n(declare-fun x () Real)\n(declare-fun f_tanh (Real) Real)\n(assert (not (= {lhs} {rhs})))\n(check-sat)\n(exit)\n"
        ),
    )
}

#[test]
fn translation_validation_through_the_session_needs_unsat_from_a_real_solver() {
    let z3 = match verify::solver::solver_for_tests(SolverKind::Z3) {
        Ok(s) => s,
        Err(why) => {
            eprintln!("{why}");
            return;
        }
    };
    let t = Duration::from_secs(20);
    let queries = [
        // a true rewrite (x + x = 2x), a false one (tanh(x) + x = 2x), and a script that does not parse
        validation_query("(+ (f_tanh x) (f_tanh x))", "(* 2.0 (f_tanh x))"),
        validation_query("(+ (f_tanh x) x)", "(* 2.0 x)"),
        ("bad".to_string(), "(assert (= x".to_string()),
    ];
    let r = verify::solver::recheck::validate_translation(&z3, &queries, t);
    assert_eq!(r.len(), 3);
    assert!(r[0].validated(), "{:?}", r[0]);
    assert!(!r[1].validated(), "{:?}", r[1]);
    assert_eq!(r[1].answer(), "sat");
    assert!(!r[2].validated(), "{:?}", r[2]);
}

#[test]
fn translation_validation_through_the_session_rejects_a_faulty_solver() {
    let q = [validation_query("x", "x")];
    for name in ["garbage.sh", "suicide.sh", "error.sh"] {
        let r = verify::solver::recheck::validate_translation(
            &fake_solver(name),
            &q,
            Duration::from_secs(5),
        );
        assert!(!r[0].validated(), "{name}: {:?}", r[0]);
    }
    // (the control, a real solver answering unsat, is the test above: the
    // file-mode fakes do not speak the interactive protocol)
}
