//! Affine-form per-box lemmas re-checked by z3: on leaves of a proved tanh
//! model, lemma files built from the prover's affine forms alone (forcing
//! the affine argument) are answered `unsat` throughout; the same file with
//! one tampered affine coefficient of a tanh node gets a `sat` answer.

mod solver_support;

use std::time::Duration;

use solver_support::tanh_model;
use verify::affine::form_range;
use verify::conditions::{Conditions, Region, POS};
use verify::prover::{prove, LeafStatus, ProverConfig, Verdict};
use verify::solver::lemmas::{box_lemmas_affine, forms_by_id};
use verify::solver::run::{SolverKind, SolverOutcome};
use verify::solver::solver_for_tests;

fn cfg() -> ProverConfig {
    ProverConfig {
        max_boxes: 200_000,
        min_width: 1e-5,
        time_limit: Some(Duration::from_secs(60)),
        ..ProverConfig::default()
    }
}

#[test]
fn affine_lemmas_are_unsat_and_a_tampered_coefficient_is_sat() {
    let z3 = match solver_for_tests(SolverKind::Z3) {
        Ok(s) => s,
        Err(why) => {
            eprintln!("{why}");
            return;
        }
    };
    let m = tanh_model(7, 3, 2, 0.5);
    let c = Conditions::build(&m, false);
    let region = Region::from_model(&m);
    let res = prove(&c, &region, &cfg(), None);
    assert_eq!(res.verdict, Verdict::Proved, "{:?}", res.verdict);
    let tmp = tempfile::tempdir().unwrap();
    let keep = std::env::var("KOOPCERT_KEEP_SMT")
        .ok()
        .map(std::path::PathBuf::from);
    let tmp_path = keep.unwrap_or_else(|| tmp.path().to_path_buf());
    let mut jobs = Vec::new();
    let mut tamper_src = None;
    for (i, leaf) in res.leaves.iter().enumerate() {
        let LeafStatus::Proved(p) = leaf.status else {
            continue;
        };
        let bx: Vec<symbolic::Interval> = leaf
            .lo
            .iter()
            .zip(&leaf.hi)
            .map(|(&lo, &hi)| symbolic::Interval { lo, hi })
            .collect();
        let need = [POS, p.dec.index()];
        let targets: Vec<_> = need.iter().map(|&k| c.roots[k]).collect();
        let forms = forms_by_id(&c.graph, &targets, &bx);
        // only boxes whose affine forms alone prove both roots (no interval fallback)
        let proves = targets.iter().all(|r| {
            forms[r.index()]
                .as_ref()
                .is_some_and(|f| !f.fallback && form_range(&f.form).hi < 0.0)
        });
        if !proves {
            continue;
        }
        let Ok(l) = box_lemmas_affine(&c.graph, &c.roots, &need, &bx, &forms, &[]) else {
            continue;
        };
        assert!(
            l.text.contains("(tanh) affine"),
            "the lemmas cover tanh nodes"
        );
        let f = tmp_path.join(format!("affine_{i:04}.smt2"));
        std::fs::write(&f, &l.text).unwrap();
        jobs.push((f, l.checks));
        if tamper_src.is_none() {
            tamper_src = Some((bx.clone(), need, forms));
        }
        if jobs.len() == 8 {
            break;
        }
    }
    assert!(
        jobs.len() >= 3,
        "expected boxes proved by affine forms alone, got {}",
        jobs.len()
    );
    let reps = z3.run_files(&jobs, Duration::from_secs(30));
    for (rep, (f, k)) in reps.iter().zip(&jobs) {
        assert_eq!(rep.outcomes.len(), *k, "{}", f.display());
        assert!(
            rep.all_unsat(),
            "{}: {:?}",
            f.display(),
            rep.outcomes.iter().find(|o| !o.is_unsat())
        );
    }
    // tamper: shift one ε-coefficient of the first tanh node's form by 0.5
    let (bx, need, mut forms) = tamper_src.unwrap();
    let tanh_id = forms
        .iter()
        .flatten()
        .find(|f| c.graph.node(f.id).op == symbolic::Op::Tanh)
        .map(|f| f.id)
        .expect("a tanh node");
    forms[tanh_id.index()].as_mut().unwrap().form[1] += 0.5;
    let l = box_lemmas_affine(&c.graph, &c.roots, &need, &bx, &forms, &[]).unwrap();
    let f = tmp_path.join("tampered.smt2");
    std::fs::write(&f, &l.text).unwrap();
    let rep = z3.run_files(&[(f, l.checks)], Duration::from_secs(30));
    let sats = rep[0]
        .outcomes
        .iter()
        .filter(|o| matches!(o, SolverOutcome::Sat { .. }))
        .count();
    assert!(
        sats >= 1,
        "tampered coefficient must be refuted: {:?}",
        rep[0].outcomes.len()
    );
}
