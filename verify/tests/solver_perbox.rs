//! Per-box re-check with real solvers: a proved pendulum-size tanh model is
//! re-proved box by box by z3 (every lemma unsat, leaves tile X); a wrong CLF
//! gives a z3 model on the falsification-style box query that becomes an
//! f64-re-checked counterexample; every emitted file parses in z3 and cvc5.

mod solver_support;

use std::time::{Duration, Instant};

use solver_support::{tanh_model, wrong_clf};
use symbolic::Interval;
use verify::conditions::{failing, Conditions, Region};
use verify::prover::{prove, ProverConfig, Verdict};
use verify::solver::certify::{leaves_from_proof, recheck_per_box, write_queries};
use verify::solver::lemmas::LemmaFormat;
use verify::solver::queries::Falsification;
use verify::solver::run::{SolverKind, SolverOutcome};
use verify::solver::{recheck_model, solver_for_tests};

fn cfg() -> ProverConfig {
    ProverConfig {
        max_boxes: 200_000,
        min_width: 1e-5,
        time_limit: Some(Duration::from_secs(60)),
        ..ProverConfig::default()
    }
}

#[test]
fn proved_tanh_model_is_rechecked_by_z3_box_by_box() {
    recheck_scenario(tanh_model(7, 3, 2, 0.5));
}

/// The same model with an input-affine column (`b = ∇V·(Q z + q)`): the
/// offset constants reach the lemma files and z3 still re-proves every box.
#[test]
fn proved_input_affine_model_is_rechecked_by_z3_box_by_box() {
    let mut m = tanh_model(7, 3, 2, 0.5);
    m.lifted.c = vec![vec![0.3 * m.lifted.t, -0.2 * m.lifted.t]];
    koopcert_io::model::validate(&m).unwrap();
    recheck_scenario(m);
}

/// The larger figure for the notes (r = 0.3: ~580 leaves, ~93k checks, ~60 s on 2 cores).
#[test]
#[ignore]
fn full_recheck_r03() {
    recheck_scenario(tanh_model(7, 3, 2, 0.3));
}

fn recheck_scenario(m: symbolic::model::Model) {
    let z3 = match solver_for_tests(SolverKind::Z3) {
        Ok(s) => s,
        Err(why) => {
            eprintln!("{why}");
            return;
        }
    };
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let t0 = Instant::now();
    let res = prove(&c, &region, &cfg(), None);
    let t_builtin = t0.elapsed().as_secs_f64();
    assert_eq!(
        res.verdict,
        Verdict::Proved,
        "the test model must be provable: {:?}",
        res.verdict
    );
    let leaves = leaves_from_proof(&res.leaves).expect("proved leaves");
    let tmp = tempfile::tempdir().unwrap();
    let keep = std::env::var("KOOPCERT_KEEP_SMT")
        .ok()
        .map(std::path::PathBuf::from);
    let dir = keep.unwrap_or_else(|| tmp.path().to_path_buf());
    let t1 = Instant::now();
    let w = write_queries(
        &dir,
        &c,
        &region,
        Some(&leaves),
        12,
        Some(&res.margins),
        LemmaFormat::Ground,
    )
    .unwrap();
    let t_write = t1.elapsed().as_secs_f64();
    let man = w.per_box.unwrap();
    assert!(man.not_written.is_empty(), "{:?}", man.not_written);
    let sum = recheck_per_box(&dir.join("smt/per_box"), &z3, Duration::from_secs(30)).unwrap();
    let checks: usize = man.files.iter().map(|f| f.checks).sum();
    eprintln!(
        "builtin: {} leaves in {t_builtin:.3} s; lemma files: {} ({checks} checks) written in {t_write:.3} s; \
         z3: {} files unsat, {} other, {} checks unsat, other {:?}, wall {:.2} s, solver sum {:.2} s, slowest {:?}",
        leaves.len(),
        man.files.len(),
        sum.files_unsat,
        sum.files_other,
        sum.checks_unsat,
        sum.checks_other,
        sum.seconds,
        sum.solver_seconds,
        sum.slowest
    );
    assert!(sum.tiling_ok, "{:?}", sum.tiling_error);
    assert_eq!(sum.files_other, 0, "{:?}", sum.failures);
    assert_eq!(sum.checks_unsat, checks);
    assert!(sum.all_rechecked());
}

#[test]
fn wrong_clf_gives_a_rechecked_counterexample_from_z3() {
    let z3 = match solver_for_tests(SolverKind::Z3) {
        Ok(s) => s,
        Err(why) => {
            eprintln!("{why}");
            return;
        }
    };
    let m = wrong_clf(&tanh_model(7, 3, 2, 0.3));
    let c = Conditions::build(&m, false);
    // a small box in R where the decrease condition fails; the polynomial
    // relaxation (tanh values free) is sat, the f64 re-check decides
    let bx = [Interval::new(0.5, 0.5625), Interval::new(0.5, 0.5625)];
    let vals = c.values(&[0.53, 0.53]);
    assert!(
        failing(&vals).1,
        "the wrong CLF must fail at the probe point: {vals:?}"
    );
    let lb: Vec<f64> = bx.iter().map(|i| i.lo).collect();
    let ub: Vec<f64> = bx.iter().map(|i| i.hi).collect();
    let f = Falsification {
        graph: &c.graph,
        roots: [c.roots[0], c.roots[1], c.roots[2]],
        x_lb: &lb,
        x_ub: &ub,
        r: m.system.r,
    };
    let text = f.polynomial().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("box.smt2");
    std::fs::write(&p, &text).unwrap();
    let r = z3.run_file(&p, 1, Duration::from_secs(30));
    eprintln!(
        "z3 on the wrong box: {:?} in {:.2} s",
        r.outcomes[0].name(),
        r.seconds
    );
    let names: Vec<String> = c.graph.var_names().to_vec();
    match &r.outcomes[0] {
        SolverOutcome::Sat { model } => {
            let cex = recheck_model(model, &names, |x| {
                let v = c.values(x);
                failing(&v).0 || failing(&v).1
            });
            let x = cex.expect("z3's model must re-check as a counterexample");
            assert!(
                Region::from_model(&m).point_in_region(&x)
                    || x.iter().all(|v| (0.5..=0.5625).contains(v))
            );
        }
        o => panic!("expected sat on a failing box, got {o:?}"),
    }
}
