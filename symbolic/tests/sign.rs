//! The internal `sign` op, the derivative of `abs`: f64 `sign` is exactly 0
//! at ±0; a plant with quadratic drag `|p|·p` linearises at the origin to its
//! analytic Jacobian (it was NaN with `d|a| = a/|a|`); the interval
//! extension of `sign` and of the gradient of `|x|·x` encloses dense samples
//! over random boxes (many containing 0); the mean-value form of `|x|·x`
//! encloses it across 0; egg keeps `0 / a` (the derivative of sign) and
//! applies only rules that hold at 0. References are independent of the op
//! table: the analytic derivatives written out by hand.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::op::{sign_f64, Domain, F64Point, IntervalBox};
use symbolic::parse::parse_expr;
use symbolic::plant::PlantIr;
use symbolic::simplify::{simplify, Limits};
use symbolic::{Graph, Id, Interval, Op};

/// `sign` as a reference, written with `match` on the ordering (not the
/// code under test).
fn sign_ref(x: f64) -> f64 {
    match x.partial_cmp(&0.0) {
        Some(std::cmp::Ordering::Greater) => 1.0,
        Some(std::cmp::Ordering::Less) => -1.0,
        Some(std::cmp::Ordering::Equal) => 0.0,
        None => f64::NAN,
    }
}

#[test]
fn f64_sign_is_zero_at_zero_not_signum() {
    assert_eq!(sign_f64(0.0).to_bits(), 0.0f64.to_bits());
    assert_eq!(sign_f64(-0.0).to_bits(), 0.0f64.to_bits());
    assert_eq!(sign_f64(2.5), 1.0);
    assert_eq!(sign_f64(-1e-300), -1.0);
    assert_eq!(sign_f64(f64::INFINITY), 1.0);
    assert_eq!(sign_f64(f64::NEG_INFINITY), -1.0);
    assert!(sign_f64(f64::NAN).is_nan());
    // f64::signum differs exactly at ±0
    assert_eq!((-0.0f64).signum(), -1.0);
    assert_eq!(Op::Sign.eval(-0.0, 0.0), 0.0);
    assert_eq!(Op::Sign.name(), "sign");
    // internal: not a function of the expression syntax
    assert!(Op::function("sign").is_none());
    assert!(!Op::FUNCTIONS.contains(&Op::Sign));
    // d|a| at 0 is sign(0) = 0 (a member of the Clarke gradient [-1, 1])
    let mut d = F64Point(&[]);
    let [da, _] = Op::Abs.der(&mut d, &0.0, &[0.0]);
    assert_eq!(da, 0.0);
    // d sign = 0 / a: 0 away from 0, undefined (NaN) at 0
    let [ds, _] = Op::Sign.der(&mut d, &1.0, &[3.0]);
    assert_eq!(ds, 0.0);
    let [ds0, _] = Op::Sign.der(&mut d, &0.0, &[0.0]);
    assert!(ds0.is_nan());
}

fn drag_plant() -> PlantIr {
    let mut graph = Graph::with_vars(&["phi", "p"]);
    let names = ["phi", "p"];
    let parse = |g: &mut Graph, src: &str| {
        parse_expr(g, src, |g, name| {
            names
                .iter()
                .position(|n| *n == name)
                .map(|i| g.var(i as u32))
        })
        .unwrap()
    };
    let f = vec![
        parse(&mut graph, "p"),
        parse(&mut graph, "-phi + 0.3*p - 0.8*abs(p)*p"),
    ];
    let g = vec![vec![parse(&mut graph, "0"), parse(&mut graph, "2")]];
    PlantIr { graph, f, g }
}

#[test]
fn quadratic_drag_linearises_to_the_analytic_jacobian() {
    let lin = drag_plant().linearisation();
    // d/dp (-0.8 |p| p) = -1.6 |p| = 0 at p = 0
    assert_eq!(lin.a, vec![vec![0.0, 1.0], vec![-1.0, 0.3]]);
    assert_eq!(lin.b, vec![vec![0.0], vec![2.0]]);
    assert!(lin.a.iter().flatten().all(|v| v.is_finite()));
}

#[test]
fn quadratic_drag_gradient_matches_the_analytic_jacobian_everywhere() {
    let plant = drag_plant();
    let mut g = plant.graph.clone();
    let vars = g.vars();
    let grad = g.grad(plant.f[1], &vars);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut pts: Vec<[f64; 2]> = (0..500)
        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.5..1.5)])
        .collect();
    pts.extend([[0.0, 0.0], [0.3, 0.0], [0.0, -0.0], [-0.2, 1e-300]]);
    for x in pts {
        let got = g.eval(&grad, &x);
        let want = [-1.0, 0.3 - 1.6 * x[1].abs()];
        for k in 0..2 {
            assert!(
                (got[k] - want[k]).abs() <= 1e-15 * (1.0 + want[k].abs()),
                "∂f/∂x{k} at {x:?}: {} vs {}",
                got[k],
                want[k]
            );
        }
    }
}

/// Random boxes in [-2, 2]: general ones, ones with an end at 0, ones
/// straddling 0, the point 0 and tiny boxes around 0.
fn boxes(rng: &mut ChaCha8Rng) -> Vec<Interval> {
    let mut out = vec![
        Interval::point(0.0),
        Interval::new(0.0, 1.0),
        Interval::new(-1.0, 0.0),
        Interval::new(-1e-300, 1e-300),
        Interval::new(1e-300, 1e-200),
    ];
    for k in 0..400 {
        let (a, b): (f64, f64) = match k % 4 {
            0 => (rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)),
            1 => (0.0, rng.random_range(-2.0..2.0)),
            2 => (-rng.random_range(0.0..2.0), rng.random_range(0.0..2.0)),
            _ => (rng.random_range(-1e-3..1e-3), rng.random_range(-1e-3..1e-3)),
        };
        out.push(Interval::new(a.min(b), a.max(b)));
    }
    out
}

/// Dense samples of `b`, its ends and 0 if it contains 0.
fn samples(b: Interval) -> Vec<f64> {
    let mut s: Vec<f64> = (0..=200)
        .map(|j| (b.lo + (b.hi - b.lo) * j as f64 / 200.0).clamp(b.lo, b.hi))
        .collect();
    s.extend([b.lo, b.hi]);
    if b.contains(0.0) {
        s.extend([0.0, -0.0]);
    }
    s
}

#[test]
fn interval_sign_and_gradient_of_abs_x_times_x_enclose_samples() {
    let mut g = Graph::with_vars(&["x"]);
    let x = g.var(0);
    let ax = g.abs(x);
    let f = g.mul(ax, x);
    let grad = g.grad(f, &[x])[0];
    let s = g.sign(x);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for b in boxes(&mut rng) {
        let enc = b.sign();
        assert_eq!(Op::Sign.interval(b, Interval::point(0.0)), enc);
        assert_eq!(g.eval_interval(&[s], &[b])[0], enc);
        let genc = g.eval_interval(&[grad], &[b])[0];
        assert!(genc.is_bounded(), "gradient over {b:?}: {genc:?}");
        for v in samples(b) {
            assert!(enc.contains(sign_ref(v)), "sign({v}) not in {enc:?}");
            // d/dx (|x| x) = 2|x|, the analytic reference
            let d = 2.0 * v.abs();
            assert!(genc.contains(d), "2|{v}| = {d} not in {genc:?} over {b:?}");
            let gv = g.eval(&[grad], &[v])[0];
            assert!(
                genc.contains(gv),
                "f64 gradient {gv} at {v} not in {genc:?}"
            );
        }
        // the stated enclosures: exact on one side, [-1, 1] across 0
        if b.lo > 0.0 {
            assert_eq!(enc, Interval::point(1.0));
        } else if b.hi < 0.0 {
            assert_eq!(enc, Interval::point(-1.0));
        } else if b.lo == 0.0 && b.hi == 0.0 {
            assert_eq!(enc, Interval::point(0.0));
        } else {
            assert_eq!(enc, Interval::new(-1.0, 1.0));
        }
    }
    // unknown in, unknown out (as x / |x| gave)
    assert_eq!(
        Interval {
            lo: f64::NAN,
            hi: 1.0
        }
        .sign(),
        Interval::ENTIRE
    );
}

/// `f(c) + Σ_i ∇f_i(B) (B_i − c_i)`, the prover's centred form.
fn mean_value(g: &Graph, f: Id, grad: &[Id], b: &[Interval]) -> Interval {
    let c: Vec<f64> = b.iter().map(|i| i.mid()).collect();
    let cb: Vec<Interval> = c.iter().map(|&v| Interval::point(v)).collect();
    let mut acc = g.eval_interval(&[f], &cb)[0];
    let gi = g.eval_interval(grad, b);
    for ((gk, bk), ck) in gi.iter().zip(b).zip(&c) {
        acc = acc + *gk * (*bk - Interval::point(*ck));
    }
    acc
}

#[test]
fn mean_value_form_of_abs_drag_encloses_samples_across_zero() {
    // |x|·x and the drag term |y|·y − 0.5 |x|·y over boxes containing 0
    let mut g = Graph::with_vars(&["x", "y"]);
    let (x, y) = (g.var(0), g.var(1));
    let ax = g.abs(x);
    let f1 = g.mul(ax, x);
    let ay = g.abs(y);
    let yy = g.mul(ay, y);
    let xy = g.mul(ax, y);
    let h = g.constant(0.5);
    let t = g.mul(h, xy);
    let f2 = g.sub(yy, t);
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for k in 0..300 {
        let side = |rng: &mut ChaCha8Rng| {
            let lo: f64 = -rng.random_range(0.0..1.5);
            let hi = rng.random_range(0.0..1.5);
            if k % 5 == 0 {
                Interval::new(lo.min(0.0), 0.0)
            } else {
                Interval::new(lo, hi)
            }
        };
        let b = [side(&mut rng), side(&mut rng)];
        for (f, ref_f) in [
            (f1, (|p: [f64; 2]| p[0].abs() * p[0]) as fn([f64; 2]) -> f64),
            (f2, |p: [f64; 2]| {
                p[1].abs() * p[1] - 0.5 * (p[0].abs() * p[1])
            }),
        ] {
            let grad = g.grad(f, &[x, y]);
            let mv = mean_value(&g, f, &grad, &b);
            assert!(mv.is_bounded(), "mean-value form over {b:?}: {mv:?}");
            for px in samples(b[0]).into_iter().step_by(7) {
                for py in samples(b[1]).into_iter().step_by(7) {
                    let v = ref_f([px, py]);
                    assert!(
                        mv.contains(v),
                        "f({px}, {py}) = {v} not in {mv:?} over {b:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn egg_keeps_zero_over_a_and_uses_only_rules_true_at_zero() {
    let mut g = Graph::with_vars(&["x", "y"]);
    let (x, y) = (g.var(0), g.var(1));
    let zero = g.constant(0.0);
    // the derivative of sign: 0 / x must stay undefined at 0
    let zx = g.div(zero, x);
    let zxy = g.mul(zx, y);
    // |x|·sign(x) = x, sign(-x) = -sign(x), sign(sign x) = sign x: true at 0 too
    let ax = g.abs(x);
    let sx = g.sign(x);
    let r1 = g.mul(ax, sx);
    let nx = g.neg(x);
    let snx = g.sign(nx);
    let ssx = g.sign(sx);
    let r2 = g.add(snx, ssx);
    // the gradient of |x|·x·y (contains sign(x) and, via the product, no 0/x)
    let axx = g.mul(ax, x);
    let f = g.mul(axx, y);
    let gr = g.grad(f, &[x, y]);
    // second derivative of |x|: d sign = 0 / x
    let s2 = g.grad(sx, &[x])[0];
    let roots = [zx, zxy, r1, r2, gr[0], gr[1], s2];
    let out = simplify(&g, &roots, &Limits::default());
    let pts = [
        [0.0, 0.0],
        [0.0, 1.5],
        [-0.0, -2.0],
        [0.7, -0.3],
        [-1.2, 0.4],
    ];
    for p in pts {
        let a = g.eval(&roots, &p);
        let b = out.graph.eval(&out.roots, &p);
        for (k, (u, v)) in a.iter().zip(&b).enumerate() {
            assert!(
                u.to_bits() == v.to_bits() || (u == v) || (u.is_nan() && v.is_nan()),
                "root {k} at {p:?}: {u} before, {v} after ({})",
                out.graph.to_infix(out.roots[k])
            );
        }
    }
    // 0 / x and (0 / x)·y stay NaN at x = 0; d sign too
    let at0 = out.graph.eval(&out.roots, &[0.0, 1.0]);
    assert!(at0[0].is_nan() && at0[1].is_nan() && at0[6].is_nan());
    // |x|·sign(x) became x
    assert_eq!(out.graph.node(out.roots[2]).op, Op::Var(0));
    // the printed form names sign
    assert_eq!(g.to_infix(sx), "sign(x)");
}

#[test]
fn generic_code_over_sign_agrees_across_domains() {
    fn e<D: Domain>(d: &mut D) -> D::Val {
        let x = d.var(0);
        let s = d.sign(&x);
        let a = d.abs(&x);
        d.mul(&s, &a)
    }
    let mut g = Graph::with_vars(&["x"]);
    let root = e(&mut g);
    for x in [-1.0, -0.0, 0.0, 0.5, 3.0] {
        let v = e(&mut F64Point(&[x]));
        assert_eq!(v, x);
        assert_eq!(g.eval(&[root], &[x])[0].to_bits(), v.to_bits());
        assert!(e(&mut IntervalBox(&[Interval::point(x)])).contains(v));
    }
}
