//! The op table over its domains: for every op, `der` over f64 duals agrees
//! with central finite differences, interval `apply` encloses dense samples
//! of f64 `apply`, the IR-builder `der` evaluates to the f64 `der`, and the
//! SMT-term domain's output is accepted by z3 (when installed).

use symbolic::op::{Domain, Dual, F64Point, IntervalBox};
use symbolic::smt::{emit_terms, Dialect, Sharing};
use symbolic::{Graph, Interval, Op};

/// Every op kind once (with a few exponents), and a box of arguments where
/// it is smooth (away from 0 for `/`, `abs`, `sqrt`, negative powers,
/// `sign`; `sign` across 0 is in `tests/sign.rs`).
fn ops() -> Vec<(Op, [(f64, f64); 2])> {
    let any = (-1.7, 1.9);
    let pos = (0.3, 2.1);
    vec![
        (Op::Add, [any, any]),
        (Op::Sub, [any, any]),
        (Op::Mul, [any, any]),
        (Op::Div, [any, pos]),
        (Op::Neg, [any, any]),
        (Op::Powi(0), [any, any]),
        (Op::Powi(1), [any, any]),
        (Op::Powi(2), [any, any]),
        (Op::Powi(3), [any, any]),
        (Op::Powi(-2), [pos, any]),
        (Op::Sqrt, [pos, any]),
        (Op::Abs, [pos, any]),
        (Op::Abs, [(-2.0, -0.4), any]),
        (Op::Tanh, [any, any]),
        (Op::Sin, [(-4.0, 4.0), any]),
        (Op::Cos, [(-4.0, 4.0), any]),
        (Op::Exp, [any, any]),
        (Op::Atan, [(-3.0, 3.0), any]),
        (Op::Log, [pos, any]),
        (Op::Sign, [pos, any]),
        (Op::Sign, [(-2.0, -0.4), any]),
    ]
}

fn points(lo: f64, hi: f64, k: usize) -> impl Iterator<Item = f64> {
    (0..=k).map(move |j| (lo + (hi - lo) * j as f64 / k as f64).clamp(lo, hi))
}

#[test]
fn f64_der_matches_central_differences() {
    for (op, dom) in ops() {
        let ar = op.arity();
        for a in points(dom[0].0, dom[0].1, 7) {
            for b in points(dom[1].0, dom[1].1, 5) {
                let x = [a, b];
                let f = |x: [f64; 2]| op.apply(&mut F64Point(&[]), &x);
                for (k, xk) in x.iter().enumerate().take(ar) {
                    // forward mode: tangent 1 in argument k
                    let mut seed = [0.0, 0.0];
                    seed[k] = 1.0;
                    let mut inner = F64Point(&[]);
                    let mut dual = Dual {
                        inner: &mut inner,
                        point: &[],
                        seed: &[],
                    };
                    let args = [(x[0], seed[0]), (x[1], seed[1])];
                    let (v, t) = op.apply(&mut dual, &args);
                    assert_eq!(v.to_bits(), f(x).to_bits(), "{op:?} value at {x:?}");
                    let h = 1e-6 * (1.0 + xk.abs());
                    let (mut xp, mut xm) = (x, x);
                    xp[k] += h;
                    xm[k] -= h;
                    let fd = (f(xp) - f(xm)) / (2.0 * h);
                    let tol = 1e-6 * (1.0 + fd.abs());
                    assert!((t - fd).abs() <= tol, "{op:?} ∂{k} at {x:?}: {t} vs {fd}");
                }
            }
        }
    }
}

#[test]
fn graph_der_evaluates_to_f64_der() {
    for (op, dom) in ops() {
        let ar = op.arity();
        let mut g = Graph::with_vars(&["a", "b"]);
        let vars = [g.var(0), g.var(1)];
        let this = op.apply(&mut g, &vars);
        let parts = op.der(&mut g, &this, &vars[..ar]);
        for a in points(dom[0].0, dom[0].1, 4) {
            for b in points(dom[1].0, dom[1].1, 3) {
                let x = [a, b];
                let mut f = F64Point(&x);
                let v = op.apply(&mut f, &x);
                let want = op.der(&mut f, &v, &x[..ar]);
                let got = g.eval(&parts, &x);
                for k in 0..ar {
                    assert_eq!(got[k].to_bits(), want[k].to_bits(), "{op:?} ∂{k} at {x:?}");
                }
            }
        }
    }
}

#[test]
fn interval_apply_encloses_samples() {
    for (op, dom) in ops() {
        // a few sub-boxes of the argument box, each sampled densely
        for (i, j) in [(0, 1), (1, 3), (2, 2)] {
            let piece = |(lo, hi): (f64, f64), k: usize| {
                let w = (hi - lo) / 4.0;
                Interval::new(lo + w * k as f64, lo + w * (k + 1) as f64)
            };
            let (ia, ib) = (piece(dom[0], i), piece(dom[1], j));
            let enc = op.apply(&mut IntervalBox(&[]), &[ia, ib]);
            for a in points(ia.lo, ia.hi, 40) {
                for b in points(ib.lo, ib.hi, 10) {
                    let v = op.apply(&mut F64Point(&[]), &[a, b]);
                    assert!(enc.contains(v), "{op:?} at ({a}, {b}) = {v} not in {enc:?}");
                }
            }
        }
    }
    // leaves: constants are points, variables read the box
    let b = [Interval::new(-1.0, 2.0)];
    assert_eq!(
        Op::constant(0.25).apply(&mut IntervalBox(&b), &[]),
        Interval::point(0.25)
    );
    assert_eq!(Op::Var(0).apply(&mut IntervalBox(&b), &[]), b[0]);
    assert_eq!(
        Op::Var(1).apply(&mut IntervalBox(&b), &[]),
        Interval::ENTIRE
    );
}

/// Generic code over the trait: one expression, written once, in two domains.
fn poly<D: Domain>(d: &mut D) -> D::Val {
    let x = d.var(0);
    let t = d.tanh(&x);
    let c = d.constant(0.5);
    let p = d.mul(&c, &t);
    d.add(&p, &x)
}

#[test]
fn generic_code_agrees_across_domains() {
    let mut g = Graph::with_vars(&["x"]);
    let root = poly(&mut g);
    for x in points(-2.0, 2.0, 9) {
        let v = poly(&mut F64Point(&[x]));
        assert_eq!(g.eval(&[root], &[x])[0].to_bits(), v.to_bits());
        let iv = poly(&mut IntervalBox(&[Interval::point(x)]));
        assert!(iv.contains(v));
    }
}

/// A graph with one node of every op over the variables a, b (and a
/// negative constant root).
fn every_op_graph() -> (Graph, Vec<symbolic::Id>) {
    let mut g = Graph::with_vars(&["a", "b"]);
    let (a, b) = (g.var(0), g.var(1));
    let mut roots: Vec<_> = ops()
        .into_iter()
        .map(|(op, _)| g.add_node(op, [a, b]))
        .collect();
    roots.push(g.constant(-0.1));
    (g, roots)
}

/// An SMT-LIB script asserting every root ≤ 1000 in `dialect`, with
/// `prelude` after the variable declarations and `end` as its last command.
fn every_op_script(
    g: &Graph,
    roots: &[symbolic::Id],
    dialect: Dialect,
    prelude: &str,
    end: &str,
) -> String {
    let t = emit_terms(g, roots, dialect, Sharing::Let).unwrap();
    let conj = t
        .roots
        .iter()
        .map(|r| format!("(<= {r} 1000.0)"))
        .collect::<Vec<_>>()
        .join(" ");
    format!(
        "(set-logic ALL)\n{}{prelude}{}{}(assert {})\n{end}\n",
        t.var_decls,
        t.decls,
        t.side,
        t.wrap(&format!("(and {conj})"))
    )
}

#[test]
fn smt_terms_of_every_op_parse_in_z3() {
    let Ok(out) = std::process::Command::new("z3").arg("-version").output() else {
        eprintln!("z3 not installed: skipped");
        return;
    };
    assert!(out.status.success());
    let (g, roots) = every_op_graph();
    for dialect in [Dialect::DReal, Dialect::Uninterpreted, Dialect::Polynomial] {
        // z3 has no tanh, sqrt, exp or log: declare dReal's names so the text parses
        let prelude = if dialect == Dialect::DReal {
            "(declare-fun tanh (Real) Real)\n(declare-fun sqrt (Real) Real)\n(declare-fun exp (Real) Real)\n(declare-fun log (Real) Real)\n"
        } else {
            ""
        };
        let s = every_op_script(&g, &roots, dialect, prelude, "(exit)");
        // removed when dropped (a fixed name under /tmp was left behind by every run)
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(format!("{dialect:?}.smt2"));
        std::fs::write(&path, &s).unwrap();
        let out = std::process::Command::new("z3")
            .arg("-smt2")
            .arg(&path)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && !text.contains("error"),
            "{dialect:?}: {text}\n{s}"
        );
    }
}

/// The cvc5 dialect's spelling of every op (`arctan`, log through `exp`,
/// sqrt through a fresh square root) is accepted by cvc5's parser; a
/// misspelt name (dReal's `atan`) is rejected, so the check can fail.
#[test]
fn smt_terms_of_every_op_parse_in_cvc5() {
    let Ok(out) = std::process::Command::new("cvc5").arg("--version").output() else {
        assert!(
            std::env::var_os("KOOPCERT_REQUIRE_SOLVERS").is_none(),
            "cvc5 is required (KOOPCERT_REQUIRE_SOLVERS) but not installed"
        );
        eprintln!("cvc5 not installed: skipped");
        return;
    };
    assert!(out.status.success());
    let (g, roots) = every_op_graph();
    let script = |dialect: Dialect| every_op_script(&g, &roots, dialect, "", "(check-sat)");
    let dir = tempfile::tempdir().unwrap();
    let parses = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out = std::process::Command::new("cvc5")
            .arg("--parse-only")
            .arg(&path)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        (out.status.success() && !said.contains("error"), said)
    };
    let cvc5_text = script(Dialect::Cvc5);
    assert!(cvc5_text.contains("arctan"), "{cvc5_text}");
    let (ok, said) = parses("cvc5.smt2", &cvc5_text);
    assert!(ok, "{said}\n{cvc5_text}");
    // dReal's spelling is not cvc5's: the parser must say so
    let (ok, said) = parses("dreal.smt2", &script(Dialect::DReal));
    assert!(!ok, "cvc5 accepted dReal's atan/log: {said}");
}
