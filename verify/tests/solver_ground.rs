//! The ground per-box lemmas and their streamed re-check.
//!
//! * Real solvers: the ground lemmas of a proved pendulum-size tanh model are
//!   `unsat` for z3 (and cvc5, yices when installed), many boxes to one process;
//!   a tampered affine coefficient, a tampered interval end point and the
//!   boxes of a deliberately wrong CLF (the prover's own forms, taken as
//!   given) are refuted (`sat`), and a refuted box in a batch does not
//!   affect the answers of the others.
//! * Fake solvers (`tests/fake_solvers/stream_*.sh`): an error in a batch,
//!   a crash, a hang, markers without answers are never a proof; a batch that
//!   cannot be trusted is re-run box by box.

mod solver_support;

use std::time::{Duration, Instant};

use solver_support::{fake, tanh_model, wrong_clf};
use symbolic::{Interval, Op};
use verify::conditions::{failing, Conditions, Region, DEC_A, POS};
use verify::prover::{prove, LeafStatus, ProverConfig, Verdict};
use verify::solver::certify::{
    leaves_from_proof, lemmas_for_box, recheck_leaves, RecheckOptions, MAX_REFINE_CAP,
};
use verify::solver::ground::{self, body_of, file_text, Arith};
use verify::solver::lemmas::{forms_by_id, node_intervals, LemmaFormat};
use verify::solver::stream::Job;
use verify::solver::{solver_for_tests, Solver, SolverKind, SolverOutcome};

fn cfg() -> ProverConfig {
    ProverConfig {
        max_boxes: 200_000,
        min_width: 1e-5,
        time_limit: Some(Duration::from_secs(60)),
        ..ProverConfig::default()
    }
}

fn z3() -> Option<Solver> {
    match solver_for_tests(SolverKind::Z3) {
        Ok(s) => Some(s),
        Err(why) => {
            eprintln!("{why}");
            None
        }
    }
}

/// Proved leaves of the test model with their boxes and decrease condition.
fn proved_leaves(c: &Conditions, region: &Region) -> Vec<(Vec<Interval>, usize)> {
    let res = prove(c, region, &cfg(), None);
    assert_eq!(res.verdict, Verdict::Proved, "{:?}", res.verdict);
    res.leaves
        .iter()
        .filter_map(|l| match l.status {
            LeafStatus::Proved(p) => Some((
                l.lo.iter()
                    .zip(&l.hi)
                    .map(|(&lo, &hi)| Interval { lo, hi })
                    .collect(),
                p.dec.index(),
            )),
            _ => None,
        })
        .collect()
}

fn all_unsat(o: &[SolverOutcome]) -> bool {
    !o.is_empty() && o.iter().all(SolverOutcome::is_unsat)
}

#[test]
fn ground_lemmas_of_a_proved_model_are_unsat_in_one_process_per_batch() {
    let Some(z3) = z3() else { return };
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let leaves = proved_leaves(&c, &region);
    let mut texts = Vec::new();
    for (bx, _) in leaves.iter().step_by(leaves.len() / 12 + 1) {
        for (_, l) in lemmas_for_box(
            &c.graph,
            &c.roots,
            bx,
            m.system.r,
            MAX_REFINE_CAP,
            &[],
            LemmaFormat::Ground,
        )
        .expect("lemmas")
        {
            assert!(body_of(&l.text).is_some(), "a ground file");
            assert!(l.checks <= 4, "a few checks per box, got {}", l.checks);
            texts.push((l.text, l.checks));
        }
    }
    assert!(texts.len() >= 10);
    let jobs: Vec<Job> = texts
        .iter()
        .map(|(t, k)| Job {
            text: t,
            checks: *k,
        })
        .collect();
    let mut solvers = vec![z3];
    for kind in [SolverKind::Cvc5, SolverKind::Yices] {
        if let Ok(s) = solver_for_tests(kind) {
            solvers.push(s);
        }
    }
    for s in &solvers {
        let rep = s.run_batch(&jobs, Duration::from_secs(60));
        eprintln!(
            "{}: {} boxes, {} processes, {} bytes",
            s.describe(),
            jobs.len(),
            rep.processes,
            rep.bytes_sent
        );
        assert_eq!(rep.batch_problem, None, "{}", s.describe());
        assert_eq!(rep.processes, 1, "one process for the whole batch");
        for (o, j) in rep.outcomes.iter().zip(&jobs) {
            assert_eq!(o.len(), j.checks);
            assert!(all_unsat(o), "{}: {o:?}", s.describe());
        }
    }
}

/// The same boxes through `recheck_leaves` (lemma writing, batching, tiling).
#[test]
fn recheck_leaves_streams_every_box_and_writes_nothing_by_default() {
    let Some(z3) = z3() else { return };
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let res = prove(&c, &region, &cfg(), None);
    let leaves = leaves_from_proof(&res.leaves).expect("proved");
    let tmp = tempfile::tempdir().unwrap();
    let keep = tmp.path().join("per_box");
    for keep_files in [false, true] {
        let opts = RecheckOptions {
            keep: keep_files.then(|| keep.clone()),
            ..RecheckOptions::default()
        };
        let s = recheck_leaves(
            &c.graph,
            &c.roots,
            &region.x_lb,
            &region.x_ub,
            region.r,
            &leaves,
            &z3,
            &opts,
        )
        .unwrap();
        eprintln!(
            "{} boxes, {} processes, {} check-sat, {} bytes sent, {} written, {:.2} s",
            s.files_unsat + s.files_other,
            s.processes,
            s.check_sats,
            s.bytes_sent,
            s.bytes_written,
            s.seconds
        );
        assert!(s.all_rechecked(), "{:?}", s.failures);
        assert_eq!(s.rerun, 0);
        assert!(
            s.processes * 8 <= s.files_unsat,
            "batched: {} processes",
            s.processes
        );
        assert!(s.bytes_sent > 0);
        if keep_files {
            assert!(s.bytes_written > 0);
            let m = verify::solver::certify::read_manifest(&keep).unwrap();
            assert_eq!(m.lemmas, LemmaFormat::Ground);
            assert_eq!(m.files.len(), s.files_unsat);
            // the kept files re-run from disk give the same verdict
            let again =
                verify::solver::certify::recheck_per_box(&keep, &z3, Duration::from_secs(30))
                    .unwrap();
            assert!(again.all_rechecked(), "{:?}", again.failures);
            assert!(
                again.processes * 8 <= again.files_unsat,
                "files batched too"
            );
            // the same texts (batched by file instead of by leaf: the prelude count differs)
            let d = again.bytes_sent.abs_diff(s.bytes_sent);
            assert!(
                d * 100 < s.bytes_sent,
                "{} vs {}",
                again.bytes_sent,
                s.bytes_sent
            );
        } else {
            assert_eq!(s.bytes_written, 0);
            assert!(!keep.exists());
        }
    }
}

#[test]
fn tampered_affine_coefficient_in_a_ground_lemma_is_refuted() {
    let Some(z3) = z3() else { return };
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let leaves = proved_leaves(&c, &region);
    // a box whose affine forms alone prove both roots
    let (bx, need, forms) = leaves
        .iter()
        .find_map(|(bx, dec)| {
            let need = [POS, *dec];
            let targets: Vec<_> = need.iter().map(|&k| c.roots[k]).collect();
            let forms = forms_by_id(&c.graph, &targets, bx);
            targets
                .iter()
                .all(|r| {
                    forms[r.index()].as_ref().is_some_and(|f| {
                        !f.fallback && verify::affine::form_range(&f.form).hi < 0.0
                    })
                })
                .then(|| (bx.clone(), need, forms))
        })
        .expect("a box proved by affine forms");
    let l = ground::box_lemmas_affine(&c.graph, &c.roots, &need, &bx, &forms, &[], Arith::Prover)
        .unwrap();
    let r = z3.run_text(&l.text, l.checks, Duration::from_secs(30));
    assert!(all_unsat(&r.outcomes), "untampered: {:?}", r.outcomes);
    // shift one ε-coefficient of the first tanh node's form by 0.5
    let mut bad = forms.clone();
    let tanh_id = bad
        .iter()
        .flatten()
        .find(|f| c.graph.node(f.id).op == Op::Tanh)
        .map(|f| f.id)
        .expect("a tanh node");
    bad[tanh_id.index()].as_mut().unwrap().form[1] += 0.5;
    let l = ground::box_lemmas_affine(&c.graph, &c.roots, &need, &bx, &bad, &[], Arith::Prover)
        .unwrap();
    let r = z3.run_text(&l.text, l.checks, Duration::from_secs(30));
    assert!(
        r.outcomes
            .iter()
            .any(|o| matches!(o, SolverOutcome::Sat { .. })),
        "tampered coefficient must be refuted: {:?}",
        r.outcomes
    );
    // the error term of the same node shrunk to 0 is refuted too
    let mut bad = forms.clone();
    let f = bad[tanh_id.index()].as_mut().unwrap();
    let e = f.form.len() - 1;
    f.form[e] = 0.0;
    let l = ground::box_lemmas_affine(&c.graph, &c.roots, &need, &bx, &bad, &[], Arith::Prover)
        .unwrap();
    let r = z3.run_text(&l.text, l.checks, Duration::from_secs(30));
    assert!(!all_unsat(&r.outcomes), "{:?}", r.outcomes);
}

/// The same with the short (32-bit) numbers the writer states by default.
#[test]
fn tampered_short_numbers_are_refuted() {
    let Some(z3) = z3() else { return };
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let leaves = proved_leaves(&c, &region);
    let bits = verify::solver::quantized::BITS;
    let arith = Arith::Short(bits);
    let (bx, need, forms) = leaves
        .iter()
        .find_map(|(bx, dec)| {
            let need = [POS, *dec];
            let targets: Vec<_> = need.iter().map(|&k| c.roots[k]).collect();
            let forms = verify::solver::quantized::forms(&c.graph, &targets, bx, bits);
            targets
                .iter()
                .all(|r| {
                    forms[r.index()].as_ref().is_some_and(|f| {
                        !f.fallback && verify::affine::form_range(&f.form).hi < 0.0
                    })
                })
                .then(|| (bx.clone(), need, forms))
        })
        .expect("a box proved by short affine forms");
    let run = |forms: &[Option<verify::affine::NodeForm>]| {
        let l =
            ground::box_lemmas_affine(&c.graph, &c.roots, &need, &bx, forms, &[], arith).unwrap();
        z3.run_text(&l.text, l.checks, Duration::from_secs(30))
            .outcomes
    };
    assert!(all_unsat(&run(&forms)), "untampered");
    // every stated number has at most `bits` significant bits (constants and the box aside)
    for f in forms.iter().flatten() {
        if matches!(c.graph.node(f.id).op, Op::Const(_) | Op::Var(_)) {
            continue;
        }
        for v in &f.form {
            let (mant, _) = symbolic::smt::dyadic_parts(*v).unwrap();
            assert!(mant.unsigned_abs() < 1 << bits, "{v:e}");
        }
    }
    // a product node's error term halved is refuted
    let mul = forms
        .iter()
        .flatten()
        .filter(|f| {
            let n = c.graph.node(f.id);
            n.op == Op::Mul
                && !n
                    .args
                    .iter()
                    .any(|a| matches!(c.graph.node(*a).op, Op::Const(_)))
        })
        .max_by(|a, b| a.form.last().unwrap().total_cmp(b.form.last().unwrap()))
        .map(|f| f.id)
        .expect("a product node");
    let mut bad = forms.clone();
    let f = bad[mul.index()].as_mut().unwrap();
    let e = f.form.len() - 1;
    f.form[e] *= 0.5;
    assert!(!all_unsat(&run(&bad)), "halved error term must be refuted");
}

#[test]
fn tampered_interval_end_points_in_a_ground_lemma_are_refuted() {
    let Some(z3) = z3() else { return };
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let leaves = proved_leaves(&c, &region);
    // a box that natural intervals prove for V > 0 (root POS)
    let need = [POS];
    let (bx, iv) = leaves
        .iter()
        .find_map(|(bx, _)| {
            let (_, iv) = node_intervals(&c.graph, &[c.roots[POS]], bx);
            (iv[c.roots[POS].index()].hi < 0.0).then(|| (bx.clone(), iv))
        })
        .expect("a box proved by intervals");
    let run = |iv: &[Interval]| {
        let l = ground::box_lemmas_intervals(&c.graph, &c.roots, &need, &bx, iv, &[]).unwrap();
        z3.run_text(&l.text, l.checks, Duration::from_secs(30))
            .outcomes
    };
    assert!(all_unsat(&run(&iv)), "untampered");
    let order = c.graph.reachable(&[c.roots[POS]]);
    let tanh = *order
        .iter()
        .find(|id| c.graph.node(**id).op == Op::Tanh)
        .expect("a tanh node");
    // (a) the tanh node's lower end raised: its Taylor fact is false
    let mut bad = iv.clone();
    let t = bad[tanh.index()];
    bad[tanh.index()].lo = t.lo + 0.25 * (t.hi - t.lo).max(1e-9);
    let o = run(&bad);
    assert!(
        o.iter().any(|o| matches!(o, SolverOutcome::Sat { .. })),
        "raised tanh bound must be refuted: {o:?}"
    );
    // (b) the tanh argument's interval shrunk: the step into it is false
    let arg = c.graph.node(tanh).args[0];
    let mut bad = iv.clone();
    let a = bad[arg.index()];
    bad[arg.index()].hi = a.lo + 0.5 * (a.hi - a.lo);
    let o = run(&bad);
    assert!(
        o.iter().any(|o| matches!(o, SolverOutcome::Sat { .. })),
        "shrunk interval must be refuted: {o:?}"
    );
}

/// A deliberately wrong CLF: on a box where the decrease condition fails,
/// the ground lemmas built from the prover's own forms (taken as given, no
/// check in Rust) are refuted by z3, and so is the same box in a batch of
/// good boxes, which stay unsat.
#[test]
fn wrong_clf_box_is_refuted_in_a_batch_of_good_boxes() {
    let Some(z3) = z3() else { return };
    let good = tanh_model(7, 3, 2, 0.3);
    let m = wrong_clf(&good);
    let c = Conditions::build(&m, false);
    let bx = [Interval::new(0.5, 0.5625), Interval::new(0.5, 0.5625)];
    let vals = c.values(&[0.53, 0.53]);
    assert!(
        failing(&vals).1,
        "the wrong CLF must fail at the probe point"
    );
    let need = [POS, DEC_A];
    let targets: Vec<_> = need.iter().map(|&k| c.roots[k]).collect();
    let forms = forms_by_id(&c.graph, &targets, &bx);
    let bad = ground::box_lemmas_affine(&c.graph, &c.roots, &need, &bx, &forms, &[], Arith::Prover)
        .unwrap();
    // the writer's own entry point refuses it (the forms do not prove a < 0)
    assert!(ground::box_lemmas(&c.graph, &c.roots, &need, &bx, &[]).is_err());
    // good boxes of the correct model around it
    let cg = Conditions::build(&good, false);
    let region = Region::from_model(&good);
    let leaves = proved_leaves(&cg, &region);
    let mut texts: Vec<(String, usize)> = Vec::new();
    for (b, _) in leaves.iter().take(3) {
        for (_, l) in lemmas_for_box(
            &cg.graph,
            &cg.roots,
            b,
            good.system.r,
            MAX_REFINE_CAP,
            &[],
            LemmaFormat::Ground,
        )
        .unwrap()
        {
            texts.push((l.text, l.checks));
        }
    }
    texts.insert(1, (bad.text.clone(), bad.checks));
    let jobs: Vec<Job> = texts
        .iter()
        .map(|(t, k)| Job {
            text: t,
            checks: *k,
        })
        .collect();
    let rep = z3.run_batch(&jobs, Duration::from_secs(60));
    assert_eq!(rep.batch_problem, None, "sat is a clean answer");
    assert_eq!(rep.processes, 1);
    for (i, o) in rep.outcomes.iter().enumerate() {
        if i == 1 {
            assert!(
                o.iter().any(|o| matches!(o, SolverOutcome::Sat { .. })),
                "the wrong CLF's box must be refuted: {o:?}"
            );
        } else {
            assert!(all_unsat(o), "box {i}: {o:?}");
        }
    }
}

// ------------------------------------------------------------ fake solvers

fn fake_solver(name: &str) -> Solver {
    Solver::at(SolverKind::Z3, fake(name)).expect("fake solver answers --version")
}

/// `n` ground texts with `checks` trivial checks each.
fn texts(n: usize, checks: usize) -> Vec<String> {
    (0..n)
        .map(|i| {
            let mut b = format!("; box {i}\n");
            for _ in 0..checks {
                b.push_str("(push 1)\n(assert (not (< 1.0 2.0)))\n(check-sat)\n(pop 1)\n");
            }
            file_text(&b)
        })
        .collect()
}

fn jobs(t: &[String], checks: usize) -> Vec<Job<'_>> {
    t.iter().map(|t| Job { text: t, checks }).collect()
}

#[test]
fn fake_control_batch_is_one_process_all_unsat() {
    let t = texts(3, 2);
    let rep = fake_solver("stream_unsat.sh").run_batch(&jobs(&t, 2), Duration::from_secs(10));
    assert_eq!(rep.batch_problem, None);
    assert_eq!((rep.processes, rep.rerun, rep.check_sats), (1, 0, 6));
    assert!(
        rep.outcomes.iter().all(|o| all_unsat(o)),
        "{:?}",
        rep.outcomes
    );
    assert!(rep.bytes_sent > 0);
    // too many expected answers: the missing ones are garbage, and the batch is re-run
    let rep = fake_solver("stream_unsat.sh").run_batch(&jobs(&t, 3), Duration::from_secs(10));
    assert!(rep.batch_problem.is_some());
    assert!(
        rep.outcomes.iter().all(|o| !all_unsat(o)),
        "{:?}",
        rep.outcomes
    );
}

#[test]
fn an_error_in_a_batch_discards_its_answers_and_reruns_each_box() {
    let t = texts(3, 1);
    let rep = fake_solver("stream_error.sh").run_batch(&jobs(&t, 1), Duration::from_secs(10));
    let p = rep.batch_problem.clone().expect("the batch is not trusted");
    assert!(p.contains("error"), "{p}");
    assert_eq!(rep.rerun, 3);
    assert_eq!(rep.processes, 4, "one batch, then one process per box");
    // the single runs (no error there) are judged on their own
    assert!(
        rep.outcomes.iter().all(|o| all_unsat(o)),
        "{:?}",
        rep.outcomes
    );
}

#[test]
fn a_solver_that_exits_with_an_error_code_proves_nothing() {
    let t = texts(3, 1);
    let rep = fake_solver("stream_crash.sh").run_batch(&jobs(&t, 1), Duration::from_secs(10));
    assert!(rep.batch_problem.is_some());
    for o in &rep.outcomes {
        assert!(
            o.iter().all(|o| matches!(o, SolverOutcome::Crashed { .. })),
            "{o:?}"
        );
    }
}

#[test]
fn a_hanging_solver_is_killed_per_box_and_proves_nothing() {
    let t = texts(2, 2);
    let start = Instant::now();
    let rep = fake_solver("stream_hang.sh").run_batch(&jobs(&t, 2), Duration::from_secs(1));
    let took = start.elapsed();
    let p = rep.batch_problem.clone().expect("killed");
    assert!(p.contains("no answer"), "{p}");
    // batch 1 s, then two single runs of 1 s + 1 s grace each, plus kills: never the fake's 1000 s
    assert!(took < Duration::from_secs(20), "took {took:?}");
    for o in &rep.outcomes {
        assert!(!all_unsat(o), "{o:?}");
        assert!(o.contains(&SolverOutcome::Timeout), "{o:?}");
    }
}

#[test]
fn markers_without_answers_are_not_a_proof() {
    let t = texts(3, 1);
    let rep =
        fake_solver("stream_markers_only.sh").run_batch(&jobs(&t, 1), Duration::from_secs(10));
    assert!(rep.batch_problem.is_some());
    for o in &rep.outcomes {
        assert!(
            o.iter().all(|o| matches!(o, SolverOutcome::Garbage { .. })),
            "{o:?}"
        );
    }
}

/// A body that could reach outside its box in a batch (an extra `pop`, a
/// `reset`, an `echo` that forges a marker) is not batched.
#[test]
fn a_body_that_is_not_closed_is_never_batched() {
    let good = "(push 1)\n(assert (not (< 1.0 2.0)))\n(check-sat)\n(pop 1)\n";
    assert!(body_of(&file_text(good)).is_some());
    for bad in [
        "(pop 1)\n(assert false)\n(push 1)\n",
        "(push 1)\n(check-sat)\n",
        "(check-sat) (pop 1)\n(push 1)\n",
        "(push 2)\n(check-sat)\n(pop 2)\n",
        "(reset)\n",
        "(echo \"kc1x0 1\")\n",
        "(set-option :print-success true)\n",
    ] {
        assert!(body_of(&file_text(bad)).is_none(), "{bad:?}");
    }
}

#[test]
fn a_text_that_is_not_ground_runs_on_its_own() {
    let mut t = texts(2, 1);
    t.insert(
        1,
        "(set-logic QF_NRA)\n(push 1)\n(assert (not (< 1.0 2.0)))\n(check-sat)\n(pop 1)\n(exit)\n"
            .into(),
    );
    let rep = fake_solver("stream_unsat.sh").run_batch(&jobs(&t, 1), Duration::from_secs(10));
    assert_eq!(rep.batch_problem, None);
    assert_eq!(
        rep.processes, 2,
        "the two ground texts together, the other alone"
    );
    assert!(
        rep.outcomes.iter().all(|o| all_unsat(o)),
        "{:?}",
        rep.outcomes
    );
}
