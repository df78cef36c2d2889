//! Mutation test of the closed-loop certificate: 40 seeded mutations of a
//! plant and of the controller (lifted model, CLF, encoder, ū). Soundness: no
//! mutant is certified whose dense sampling shows `Ẇ ≥ 0` (or `W ≤ 0`) inside
//! `Ω_c \ B_r`, or `W ≤ c` on ∂X. Violations are judged by an independent f64
//! reference: networks by `Mlp::eval`, gradients by central differences, the
//! plant by plain Rust closures, the law written out here.

mod common;

use common::{eye, linear_model, lyapunov};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use symbolic::model::Model;
use symbolic::nn::Clf;
use symbolic::parse::parse_expr;
use symbolic::plant::{ControlLaw, PlantIr};
use symbolic::Graph;
use verify::closed_loop::{certify_roa, ClosedLoopConditions, RoaConfig, RoaVerdict};
use verify::Region;

/// The plant `ẋ = A x + k3 (x1³, 0) + (Q x + e) u` with its coefficients.
#[derive(Clone, Debug)]
struct Plant {
    a: [[f64; 2]; 2],
    k3: f64,
    q: [[f64; 2]; 2],
    e: [f64; 2],
}

impl Plant {
    fn ir(&self) -> PlantIr {
        let mut g = Graph::with_vars(&["x1", "x2"]);
        let v = g.vars();
        let lit = |x: f64| format!("({x:e})");
        let f1 = format!(
            "{}*x1 + {}*x2 + {}*x1^3",
            lit(self.a[0][0]),
            lit(self.a[0][1]),
            lit(self.k3)
        );
        let f2 = format!("{}*x1 + {}*x2", lit(self.a[1][0]), lit(self.a[1][1]));
        let g1 = format!(
            "{}*x1 + {}*x2 + {}",
            lit(self.q[0][0]),
            lit(self.q[0][1]),
            lit(self.e[0])
        );
        let g2 = format!(
            "{}*x1 + {}*x2 + {}",
            lit(self.q[1][0]),
            lit(self.q[1][1]),
            lit(self.e[1])
        );
        let mut parse = |s: &str| {
            parse_expr(&mut g, s, |_, n| match n {
                "x1" => Some(v[0]),
                "x2" => Some(v[1]),
                _ => None,
            })
            .expect("plant expression parses")
        };
        let f = vec![parse(&f1), parse(&f2)];
        let gc = vec![vec![parse(&g1), parse(&g2)]];
        PlantIr { graph: g, f, g: gc }
    }

    fn deriv(&self, x: &[f64], u: f64) -> [f64; 2] {
        let g = [
            self.q[0][0] * x[0] + self.q[0][1] * x[1] + self.e[0],
            self.q[1][0] * x[0] + self.q[1][1] * x[1] + self.e[1],
        ];
        [
            self.a[0][0] * x[0] + self.a[0][1] * x[1] + self.k3 * x[0].powi(3) + g[0] * u,
            self.a[1][0] * x[0] + self.a[1][1] * x[1] + g[1] * u,
        ]
    }
}

/// A lightly damped oscillator with an additive input on the second state,
/// the lifted model equal to the plant (`c = T·e`), `W = xᵀPx` with P from
/// the Lyapunov equation of A: the whole box is certified up to ∂X.
fn base() -> (Model, Plant) {
    let a = vec![vec![-0.2, 1.0], vec![-1.0, -0.2]];
    let p = lyapunov(&a, &eye(2));
    let zero = vec![vec![0.0; 2]; 2];
    let mut m = linear_model(&a, &p, &zero, 1.0, 0.1);
    m.lifted.c = vec![vec![0.0, m.lifted.t]];
    let plant = Plant {
        a: [[-0.2, 1.0], [-1.0, -0.2]],
        k3: 0.0,
        q: [[0.0, 0.0], [0.0, 0.0]],
        e: [0.0, 1.0],
    };
    (m, plant)
}

fn mutate(m: &Model, p: &Plant, rng: &mut ChaCha8Rng) -> (Model, Plant, String) {
    let mut m = m.clone();
    let mut p = p.clone();
    let t = m.lifted.t;
    let (i, j) = (rng.random_range(0..2usize), rng.random_range(0..2usize));
    let what = match rng.random_range(0..9u32) {
        0 => {
            let d = rng.random_range(-1.0..2.0);
            p.a[i][j] += d;
            format!("plant A[{i}][{j}] += {d:.3}")
        }
        1 => {
            let k = rng.random_range(-3.0..3.0);
            p.k3 = k;
            format!("plant k3 = {k:.3}")
        }
        2 => {
            if rng.random_range(0..2u32) == 0 {
                let f = rng.random_range(-1.5..1.5);
                p.e[1] = f;
                format!("plant input e2 = {f:.3}")
            } else {
                let f = rng.random_range(-2.0..2.0);
                p.q[i][j] = f;
                format!("plant input Q[{i}][{j}] = {f:.3}")
            }
        }
        3 => {
            let d = rng.random_range(-1.5..1.5);
            m.lifted.k_d[i][j] += t * d;
            format!("model A[{i}][{j}] += {d:.3}")
        }
        4 => {
            let d = rng.random_range(-1.5..1.5);
            m.lifted.c[0][i] = t * d;
            format!("model input column q[{i}] = {d:.3}")
        }
        5 => {
            let f = rng.random_range(0.2..1.5);
            m.system.u_bar *= f;
            format!("u_bar *= {f:.3}")
        }
        6 => {
            let d = rng.random_range(-1.0..1.0);
            if let Clf::Quadratic { net, .. } = &mut m.clf {
                let k = rng.random_range(0..4usize);
                net.layers[0].bias[k] += d;
            }
            format!("CLF bias += {d:.3}")
        }
        7 => {
            let d = rng.random_range(-1.0..1.0);
            m.encoder.net.layers[0].weight[i][j] += d;
            format!("encoder w[{i}][{j}] += {d:.3}")
        }
        _ => {
            let f = rng.random_range(0.2..3.0);
            m.system.r *= f;
            format!("r *= {f:.3}")
        }
    };
    (m, p, what)
}

fn w_of(m: &Model, x: &[f64]) -> f64 {
    m.clf.eval(&m.encoder.eval(x))
}

/// Independent `(W, Ẇ, a − ū|b|)` at x under Lin–Sontag (central differences,
/// h = 1e-6), with `a, b` the lifted model's or, for a plant law, the plant's
/// `∇W·f`, `∇W·g` (the plant's closures).
fn reference(m: &Model, p: &Plant, x: &[f64], law: ControlLaw) -> (f64, f64, f64) {
    let h = 1e-6;
    let w = w_of(m, x);
    let mut gw = [0.0; 2];
    for d in 0..2 {
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[d] += h;
        xm[d] -= h;
        gw[d] = (w_of(m, &xp) - w_of(m, &xm)) / (2.0 * h);
    }
    let z = m.encoder.eval(x);
    let nz = z.len();
    let mut gv = vec![0.0; nz];
    for d in 0..nz {
        let (mut zp, mut zm) = (z.clone(), z.clone());
        zp[d] += h;
        zm[d] -= h;
        gv[d] = (m.clf.eval(&zp) - m.clf.eval(&zm)) / (2.0 * h);
    }
    let am = m.lifted.a_matrix();
    let qm = &m.lifted.q_matrices()[0];
    let qo = &m.lifted.q_offsets()[0];
    let dot = |row: &[f64]| row.iter().zip(&z).map(|(a, b)| a * b).sum::<f64>();
    let (a, b) = if law.on_plant() {
        let f0 = p.deriv(x, 0.0);
        let f1 = p.deriv(x, 1.0);
        let a = gw[0] * f0[0] + gw[1] * f0[1];
        (a, gw[0] * f1[0] + gw[1] * f1[1] - a)
    } else {
        (
            (0..nz).map(|k| gv[k] * dot(&am[k])).sum(),
            (0..nz).map(|k| gv[k] * (dot(&qm[k]) + qo[k])).sum(),
        )
    };
    // Lin–Sontag, written out (m = 1)
    let ub = m.system.u_bar;
    let beta = ub * b;
    let s = beta * beta;
    let u = if s == 0.0 {
        0.0
    } else {
        let r = (a * a + s * s).sqrt();
        let d = 1.0 + (1.0 + s).sqrt();
        let k = if a <= 0.0 {
            s / ((r - a) * d)
        } else {
            (a + r) / (s * d)
        };
        (-ub * beta * k).clamp(-ub, ub)
    };
    let f = p.deriv(x, u);
    (w, gw[0] * f[0] + gw[1] * f[1], a - ub * b.abs())
}

#[test]
fn no_certified_mutant_violates_inside_its_region() {
    campaign(ControlLaw::LinSontag, 40, 5);
}

/// The same campaign with the plant law (Lin–Sontag on the plant's `∇W·f`,
/// `∇W·g`), whose decrease is proved through `a − ū|b| < 0` alone.
#[test]
fn no_certified_mutant_violates_inside_its_region_plant_law() {
    // model mutations do not change this law's controller, so fewer mutants
    // are refuted: more of them, and a lower bar for the refuted count
    campaign(ControlLaw::PlantLinSontag, 80, 3);
}

/// `count` seeded mutants under `law`; at least 5 certified and `min_refuted` refuted.
fn campaign(law: ControlLaw, count: usize, min_refuted: usize) {
    let (m0, p0) = base();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // KOOPCERT_MUTANTS / KOOPCERT_MUTANT_SAMPLES raise the counts for a long campaign
    let env = |k: &str, d: usize| -> usize {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let count = env("KOOPCERT_MUTANTS", count);
    let samples = env("KOOPCERT_MUTANT_SAMPLES", 20_000);
    let mutants: Vec<(Model, Plant, String)> =
        (0..count).map(|_| mutate(&m0, &p0, &mut rng)).collect();
    let results: Vec<(String, String, bool)> = mutants
        .par_iter()
        .enumerate()
        .map(|(k, (m, p, what))| {
            let cond = ClosedLoopConditions::build(m, &p.ir(), law).unwrap();
            let region = Region::from_model(m);
            let mut cfg = RoaConfig::for_region(&region);
            cfg.threads = 1;
            cfg.max_boxes = 40_000;
            cfg.samples = 1000;
            let res = certify_roa(&cond, &region, &cfg, None);
            let mut violated = false;
            if res.verdict == RoaVerdict::Proved {
                let c = res.c.unwrap();
                let mut srng = ChaCha8Rng::seed_from_u64(1000 + k as u64);
                for s in 0..samples {
                    // uniform over X, and every fourth point near the ball's edge
                    let x: Vec<f64> = if s % 4 == 0 {
                        let ang: f64 = srng.random_range(0.0..std::f64::consts::TAU);
                        let rad = m.system.r * srng.random_range(1.0..1.3);
                        vec![rad * ang.cos(), rad * ang.sin()]
                    } else {
                        (0..2).map(|_| srng.random_range(-1.0..1.0)).collect()
                    };
                    let norm = (x[0] * x[0] + x[1] * x[1]).sqrt();
                    let (w, wdot, lifted) = reference(m, p, &x, law);
                    if w <= c && norm >= m.system.r && (wdot > 1e-7 || w <= 0.0 || lifted > 1e-7) {
                        violated = true;
                    }
                    // boundary of X
                    let e = s as f64 / samples as f64 * 2.0 - 1.0;
                    for xb in [[e, -1.0], [e, 1.0], [-1.0, e], [1.0, e]] {
                        if w_of(m, &xb) < c - 1e-9 {
                            violated = true;
                        }
                    }
                }
            }
            (what.clone(), res.verdict.name().to_string(), violated)
        })
        .collect();
    let proved = results.iter().filter(|r| r.1 == "proved").count();
    let refuted = results.iter().filter(|r| r.1 == "counterexample").count();
    for r in &results {
        assert!(!r.2, "mutant '{}' certified but violates inside Ω_c", r.0);
    }
    eprintln!(
        "closed-loop mutants ({}): {} certified, {} refuted, {} unknown of {}, violating-but-certified 0 ({samples} samples each)",
        law.name(),
        proved,
        refuted,
        results.len() - proved - refuted,
        results.len()
    );
    // the test has teeth: both outcomes occur
    assert!(proved >= 5, "{results:?}");
    assert!(refuted >= min_refuted, "{results:?}");
}

/// Tampered closed-loop certificates: every change to the leaves, the level
/// or the ball bound of a proved certificate is rejected by the checker.
#[test]
fn tampered_certificates_are_rejected() {
    use verify::check::check_closed_loop;
    use verify::closed_loop::{ClForm, ClLeafStatus, ClProof, ClosedLoopCertificate};
    let (m, p0) = base();
    // a plant with a failing region, so the certificate has bounding leaves too
    let p = Plant { k3: 1.5, ..p0 };
    let ir = p.ir();
    let region = Region::from_model(&m);
    let cond = ClosedLoopConditions::build(&m, &ir, ControlLaw::LinSontag).unwrap();
    let res = certify_roa(&cond, &region, &RoaConfig::for_region(&region), None);
    assert_eq!(res.verdict, RoaVerdict::Proved);
    let cert = ClosedLoopCertificate::new(&res, ControlLaw::LinSontag, &region, m.system.u_bar, 0);
    assert!(check_closed_loop(&cert, &m, &ir).confirmed);
    let count: usize = std::env::var("KOOPCERT_MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut accepted = Vec::new();
    for k in 0..count {
        let mut t = cert.clone();
        let n = t.leaves.len();
        let i = rng.random_range(0..n);
        let what = match k % 7 {
            0 => {
                t.leaves.remove(i);
                "drop a leaf".to_string()
            }
            1 => {
                let l = t.leaves[i].clone();
                t.leaves.push(l);
                "duplicate a leaf".into()
            }
            2 => {
                let d = rng.random_range(0..2usize);
                let l = &mut t.leaves[i];
                l.hi[d] = l.lo[d] + 0.5 * (l.hi[d] - l.lo[d]);
                "shrink a leaf (gap)".into()
            }
            3 => {
                let d = rng.random_range(0..2usize);
                let l = &mut t.leaves[i];
                l.hi[d] = (l.hi[d] + 0.25 * (l.hi[d] - l.lo[d])).min(1.0);
                if l.hi[d] == 1.0 {
                    l.lo[d] -= 0.25 * (l.hi[d] - l.lo[d]);
                }
                "enlarge a leaf (overlap)".into()
            }
            4 => {
                let Some(j) = t
                    .leaves
                    .iter()
                    .position(|l| matches!(l.status, ClLeafStatus::Bounding { .. }))
                else {
                    continue;
                };
                t.leaves[j].status = ClLeafStatus::Proved(ClProof {
                    pos: verify::prover::Argument::Interval,
                    form: ClForm::Stable,
                    dec_arg: verify::prover::Argument::Interval,
                    dec_upper: -1.0,
                    lifted: None,
                    level: None,
                    floor: None,
                });
                t.c = Some(t.leaves.iter().map(|l| l.w_hi).fold(0.0, f64::max));
                "relabel a bounding leaf as proved and raise c".into()
            }
            5 => {
                let f = rng.random_range(1.001..2.0);
                t.c = t.c.map(|c| c * f);
                format!("c *= {f:.3}")
            }
            _ => {
                let f = rng.random_range(0.0..0.9);
                t.c_r *= f;
                format!("c_r *= {f:.3}")
            }
        };
        if check_closed_loop(&t, &m, &ir).confirmed {
            accepted.push(what);
        }
    }
    assert!(
        accepted.is_empty(),
        "accepted tampered certificates: {accepted:?}"
    );
}
