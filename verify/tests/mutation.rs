//! Mutation test: 50 seeded random mutations of a proved model. Soundness
//! (no violating mutant is called proved; every proved mutant shows no
//! violation on 10⁵ sampled points) and completeness of the counterexample
//! search (≥ 80 % of violating mutants get a re-checked counterexample).
//! Violations are judged by the independent f64 reference in `common`.

mod common;

use common::{eye, in_region, linear_model, lyapunov, reference};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use symbolic::model::Model;
use symbolic::nn::Clf;
use verify::prover::Verdict;
use verify::{prove, Conditions, ProverConfig, Region};

fn base() -> Model {
    let a = vec![vec![0.3, 1.0], vec![-1.0, 0.3]];
    // P solves the Lyapunov equation of A − 0.8 I with a small right-hand side,
    // so the proved margins are thin and many mutations break the conditions.
    let q = vec![vec![0.2, 0.0], vec![0.0, 0.2]];
    let p = lyapunov(&[vec![-0.5, 1.0], vec![-1.0, -0.5]], &q);
    linear_model(&a, &p, &eye(2), 0.8, 0.1)
}

fn mutate(m: &Model, rng: &mut ChaCha8Rng) -> (Model, String) {
    let mut m = m.clone();
    let t = m.lifted.t;
    let (i, j) = (rng.random_range(0..2usize), rng.random_range(0..2usize));
    let kind = rng.random_range(0..8u32);
    let what = match kind {
        0 => {
            let d = rng.random_range(-2.0..2.0);
            m.encoder.net.layers[0].weight[i][j] += d;
            format!("encoder w[{i}][{j}] += {d:.3}")
        }
        1 => {
            m.encoder.net.layers[0].weight[i][j] *= -1.0;
            format!("encoder w[{i}][{j}] sign flip")
        }
        2 => {
            let d = rng.random_range(-1.5..1.5);
            m.lifted.k_d[i][j] += t * d;
            format!("A[{i}][{j}] += {d:.3}")
        }
        3 => {
            m.lifted.k_d[0][1] *= -1.0;
            m.lifted.k_d[1][0] *= -1.0;
            "A off-diagonal sign flips".into()
        }
        4 => {
            let f = rng.random_range(0.3..1.3);
            m.system.u_bar *= f;
            format!("u_bar *= {f:.3}")
        }
        5 => {
            let k = rng.random_range(0..4usize);
            let d = rng.random_range(-1.0..1.0);
            if let Clf::Quadratic { net, .. } = &mut m.clf {
                net.layers[0].bias[k] += d;
            }
            format!("L[{k}] += {d:.3}")
        }
        6 => {
            let d = rng.random_range(-1.5..1.5);
            m.lifted.b[0][i][j] += t * d;
            format!("Q[{i}][{j}] += {d:.3}")
        }
        _ => {
            let (r, c) = (rng.random_range(0..4usize), rng.random_range(0..2usize));
            let d = rng.random_range(-0.8..0.8);
            if let Clf::Quadratic { net, .. } = &mut m.clf {
                net.layers[0].weight[r][c] += d;
            }
            format!("W(z) weight[{r}][{c}] += {d:.3} (non-quadratic V)")
        }
    };
    (m, what)
}

/// Number of sampled points of R (out of 10⁵ uniform in X) where a condition fails.
fn sampled_violations(m: &Model, seed: u64) -> usize {
    (0..100u64)
        .into_par_iter()
        .map(|chunk| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1000).wrapping_add(chunk));
            let mut bad = 0;
            for _ in 0..1000 {
                let x = [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)];
                if in_region(m, &x) {
                    let (v, dec) = reference(m, &x);
                    let holds = v > 0.0 && dec < 0.0; // NaN counts as a violation
                    if !holds {
                        bad += 1;
                    }
                }
            }
            bad
        })
        .sum()
}

#[test]
fn fifty_mutants_sound_and_mostly_refuted() {
    let b = base();
    let cfg = ProverConfig {
        max_boxes: 60_000,
        min_width: 1e-4,
        max_counterexamples: 8,
        ..ProverConfig::default()
    };
    let res = prove(
        &Conditions::build(&b, true),
        &Region::from_model(&b),
        &cfg,
        None,
    );
    assert_eq!(res.verdict, Verdict::Proved, "base model must be proved");
    assert_eq!(sampled_violations(&b, 7), 0);

    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let (mut proved, mut violating, mut refuted_violating, mut unknown) = (0, 0, 0, 0);
    // KOOPCERT_MUTANTS raises the count for a long campaign (docs/reliability.md)
    let count: u64 = std::env::var("KOOPCERT_MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    for k in 0..count {
        let (m, what) = mutate(&b, &mut rng);
        let res = prove(
            &Conditions::build(&m, true),
            &Region::from_model(&m),
            &cfg,
            None,
        );
        let bad = sampled_violations(&m, 100 + k);
        println!(
            "mutant {k:2}: {what:48} verdict={:14} violations={bad}",
            res.verdict.name()
        );
        match &res.verdict {
            Verdict::Proved => {
                proved += 1;
                assert_eq!(
                    bad, 0,
                    "mutant {k} ({what}) proved but violated at {bad} sampled points"
                );
            }
            Verdict::Counterexample(cexs) => {
                for cx in cexs {
                    let (v, dec) = reference(&m, &cx.x);
                    assert!(in_region(&m, &cx.x));
                    assert!(
                        (cx.positivity_fails && v <= 1e-12) || (cx.decrease_fails && dec >= -1e-9),
                        "mutant {k}: counterexample {:?} not confirmed (V={v}, dec={dec})",
                        cx.x
                    );
                }
            }
            Verdict::Unknown(_) => unknown += 1,
        }
        if bad > 0 {
            violating += 1;
            if matches!(res.verdict, Verdict::Counterexample(_)) {
                refuted_violating += 1;
            }
        }
    }
    println!(
        "lifted mutants: {count} in all, proved={proved} violating={violating} refuted-violating={refuted_violating} unknown={unknown} violating-but-proved=0"
    );
    assert!(
        proved >= 5 && violating >= 5,
        "mutations should give both kinds"
    );
    assert!(
        refuted_violating * 10 >= violating * 8,
        "{refuted_violating}/{violating} violating mutants refuted"
    );
}
