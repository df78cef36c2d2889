//! The affine evaluator encloses the real value: random expression DAGs over
//! two variables, random boxes, dense sampling in f64 (reference: the graph's
//! own f64 evaluator). Also: it is never looser than needed to beat natural
//! intervals on the cancelling pattern it exists for.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::{Graph, Id, Interval};
use verify::affine::{AffineScratch, AffineTape};

fn random_dag(rng: &mut ChaCha8Rng, size: usize) -> (Graph, Id) {
    let mut g = Graph::with_vars(&["x", "y"]);
    let mut pool: Vec<Id> = g.vars();
    for _ in 0..3 {
        let c = rng.random_range(-2.0..2.0);
        pool.push(g.constant(c));
    }
    for _ in 0..size {
        let a = pool[rng.random_range(0..pool.len())];
        let b = pool[rng.random_range(0..pool.len())];
        let id = match rng.random_range(0..13u32) {
            0 => g.add(a, b),
            1 => g.sub(a, b),
            2 => g.mul(a, b),
            3 => g.mul(a, a),
            4 => g.tanh(a),
            5 => g.sin(a),
            6 => g.cos(a),
            7 => {
                let t = g.tanh(a);
                g.exp(t)
            }
            8 => {
                let one = g.constant(1.0);
                let sq = g.mul(b, b);
                let d = g.add(one, sq);
                g.div(a, d)
            }
            9 => {
                let one = g.constant(1.0);
                let sq = g.mul(b, b);
                let d = g.add(one, sq);
                g.sqrt(d)
            }
            10 => g.atan(a),
            11 => {
                // log of a positive argument: |a| + 0.1, or 1 + b²
                let (t, k) = if rng.random_range(0..2u32) == 0 {
                    (g.abs(a), g.constant(0.1))
                } else {
                    (g.mul(b, b), g.constant(1.0))
                };
                let d = g.add(t, k);
                g.log(d)
            }
            _ => g.abs(a),
        };
        pool.push(id);
    }
    let root = *pool.last().expect("nonempty");
    (g, root)
}

/// Which evaluator [`sampled_values_inside`] tests.
#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Plain,
    Refined,
    SecondOrder,
}

#[test]
fn affine_enclosures_contain_sampled_values() {
    sampled_values_inside(Mode::Plain, 99, 0.0);
}

/// The same with the refined steps (chord linearisation of the smooth unary
/// operations, diagonal products: the closed-loop conditions' evaluator), on
/// boxes up to 3× wider, where the chord is chosen over the mean-value step.
#[test]
fn refined_enclosures_contain_sampled_values() {
    sampled_values_inside(Mode::Refined, 98, 0.5);
}

/// The same with second-order forms (the closed-loop conditions'
/// evaluator), on boxes up to 3× wider, where the Taylor, mean-value and
/// chord steps each get chosen; the box's corners are sampled too (where
/// a quadratic form's range is widest).
#[test]
fn second_order_enclosures_contain_sampled_values() {
    sampled_values_inside(Mode::SecondOrder, 97, 0.5);
}

fn sampled_values_inside(mode: Mode, seed: u64, max_log_width: f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut checked = 0usize;
    for _ in 0..300 {
        let size = rng.random_range(3..25);
        let (g, root) = random_dag(&mut rng, size);
        let tape = AffineTape::new(&g, &[root], 2);
        let tape = match mode {
            Mode::Plain => tape,
            Mode::Refined => tape.refined(),
            Mode::SecondOrder => tape.refined().second_order(),
        };
        for _ in 0..4 {
            let c = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
            let w = 10f64.powf(rng.random_range(-4.0..max_log_width));
            let b = [
                Interval::new(c[0] - w, c[0] + w),
                Interval::new(c[1] - w * 0.7, c[1] + w * 0.3),
            ];
            let mut out = [Interval::ENTIRE];
            tape.eval(&b, &mut AffineScratch::default(), &mut out);
            let e = out[0];
            assert!(e.lo <= e.hi, "empty or NaN enclosure");
            for k in 0..50 {
                let x = if k < 4 && mode == Mode::SecondOrder {
                    [
                        if k & 1 == 0 { b[0].lo } else { b[0].hi },
                        if k & 2 == 0 { b[1].lo } else { b[1].hi },
                    ]
                } else {
                    [
                        rng.random_range(b[0].lo..=b[0].hi),
                        rng.random_range(b[1].lo..=b[1].hi),
                    ]
                };
                let v = g.eval(&[root], &x)[0];
                if !v.is_finite() {
                    continue;
                }
                let tol = 1e-12 * (1.0 + v.abs());
                assert!(
                    e.lo - tol <= v && v <= e.hi + tol,
                    "{v} outside [{}, {}] on {b:?} for {}",
                    e.lo,
                    e.hi,
                    g.to_infix(root)
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 40_000);
}

/// The chord step is never looser than the mean-value one on an increasing
/// smooth unary operation of an affine argument (it keeps the smaller error
/// term), and on wide arguments it is much tighter: `f(3x − 2y + c)` for
/// tanh, exp and atan on random boxes.
#[test]
fn chord_step_is_never_looser_and_tighter_on_wide_arguments() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for op in 0..3 {
        let mut g = Graph::with_vars(&["x", "y"]);
        let v = g.vars();
        let three = g.constant(3.0);
        let two = g.constant(2.0);
        let a = g.mul(three, v[0]);
        let b = g.mul(two, v[1]);
        let arg = g.sub(a, b);
        let f = match op {
            0 => g.tanh(arg),
            1 => g.exp(arg),
            _ => g.atan(arg),
        };
        let mv = AffineTape::new(&g, &[f], 2);
        let chord = AffineTape::new(&g, &[f], 2).refined();
        let mut much_tighter = 0;
        for _ in 0..200 {
            let c = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let w = 10f64.powf(rng.random_range(-3.0..0.0));
            let bx = [
                Interval::new(c[0] - w, c[0] + w),
                Interval::new(c[1] - w, c[1] + w),
            ];
            // the forms' error terms (the part of the width that loses the
            // correlation with x and y; the intervals themselves are the
            // natural ones here, a monotone op of one argument)
            let (mut s_mv, mut s_ch) = (AffineScratch::default(), AffineScratch::default());
            let mut out = [Interval::ENTIRE];
            mv.eval(&bx, &mut s_mv, &mut out);
            chord.eval(&bx, &mut s_ch, &mut out);
            let (f_mv, f_ch) = (mv.root_form(&s_mv, 0), chord.root_form(&s_ch, 0));
            let (w_mv, w_ch) = (f_mv[3], f_ch[3]);
            assert!(
                w_ch <= w_mv,
                "op {op}: chord error {w_ch} above the mean value's {w_mv} on {bx:?}"
            );
            if w > 0.3 && w_ch < 0.8 * w_mv {
                much_tighter += 1;
            }
        }
        assert!(
            much_tighter > 10,
            "op {op}: much tighter on {much_tighter} boxes"
        );
    }
}

/// The refined product of two affine arguments keeps the midpoint of its
/// diagonal terms: its range is never wider than the plain product's, it is
/// narrower when the arguments lean on the same variable, and it contains
/// dense samples. `(p₁x + q₁y + c₁)(p₂x + q₂y + c₂)` with random coefficients.
#[test]
fn refined_product_is_never_looser_and_contains_samples() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut narrower = 0;
    for _ in 0..300 {
        let mut g = Graph::with_vars(&["x", "y"]);
        let v = g.vars();
        let affine_arg = |g: &mut Graph, rng: &mut ChaCha8Rng| {
            let p = g.constant(rng.random_range(-3.0..3.0));
            let q = g.constant(rng.random_range(-3.0..3.0));
            let c = g.constant(rng.random_range(-1.0..1.0));
            let px = g.mul(p, v[0]);
            let qy = g.mul(q, v[1]);
            let s = g.add(px, qy);
            g.add(s, c)
        };
        let a = affine_arg(&mut g, &mut rng);
        let b = affine_arg(&mut g, &mut rng);
        let f = g.mul(a, b);
        let c = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let w = 10f64.powf(rng.random_range(-2.0..0.3));
        let bx = [
            Interval::new(c[0] - w, c[0] + w),
            Interval::new(c[1] - w, c[1] + w),
        ];
        let (mut plain, mut refined) = ([Interval::ENTIRE], [Interval::ENTIRE]);
        AffineTape::new(&g, &[f], 2).eval(&bx, &mut AffineScratch::default(), &mut plain);
        AffineTape::new(&g, &[f], 2).refined().eval(
            &bx,
            &mut AffineScratch::default(),
            &mut refined,
        );
        let (wp, wr) = (plain[0].hi - plain[0].lo, refined[0].hi - refined[0].lo);
        assert!(
            wr <= wp * (1.0 + 1e-12),
            "refined {refined:?} wider than {plain:?}"
        );
        if wr < 0.95 * wp {
            narrower += 1;
        }
        for _ in 0..100 {
            let x = [
                rng.random_range(bx[0].lo..=bx[0].hi),
                rng.random_range(bx[1].lo..=bx[1].hi),
            ];
            let val = g.eval(&[f], &x)[0];
            assert!(
                refined[0].lo <= val && val <= refined[0].hi,
                "{val} outside {refined:?} on {bx:?}"
            );
        }
    }
    assert!(narrower > 50, "narrower on only {narrower} of 300 boxes");
}

#[test]
fn affine_form_keeps_correlation_that_intervals_lose() {
    // f = 5 tanh(x + y) − 5 tanh(x + y + 1e-3): true range ≈ −5e-3·tanh'(·), tiny.
    let mut g = Graph::with_vars(&["x", "y"]);
    let v = g.vars();
    let s = g.add(v[0], v[1]);
    let k = g.constant(1e-3);
    let s2 = g.add(s, k);
    let t1 = g.tanh(s);
    let t2 = g.tanh(s2);
    let five = g.constant(5.0);
    let a = g.mul(five, t1);
    let b = g.mul(five, t2);
    let f = g.sub(a, b);
    let bx = [Interval::new(0.2, 0.21), Interval::new(-0.01, 0.0)];
    let nat = g.eval_interval(&[f], &bx)[0];
    let mut out = [Interval::ENTIRE];
    AffineTape::new(&g, &[f], 2).eval(&bx, &mut AffineScratch::default(), &mut out);
    assert!(out[0].hi < 0.0, "affine proves f < 0: {:?}", out[0]);
    assert!(nat.hi > 0.0, "natural intervals cannot: {nat:?}");
}

/// The internal `sign` (the derivative of `abs`): the affine enclosures of
/// `sign(x − y)`, `sign(x)·y` and the gradient of the drag term `|x|·x·y`
/// contain dense samples on boxes on one side of 0 and across it (the
/// reference is the analytic gradient `(2|x| y, |x| x)`).
#[test]
fn affine_enclosures_of_sign_and_of_the_gradient_of_abs_drag_contain_samples() {
    let mut g = Graph::with_vars(&["x", "y"]);
    let (x, y) = (g.var(0), g.var(1));
    let d = g.sub(x, y);
    let s1 = g.sign(d);
    let sx = g.sign(x);
    let s2 = g.mul(sx, y);
    let ax = g.abs(x);
    let axx = g.mul(ax, x);
    let f = g.mul(axx, y);
    let gr = g.grad(f, &[x, y]);
    let roots = [s1, s2, gr[0], gr[1]];
    let tape = AffineTape::new(&g, &roots, 2);
    let reference = |p: [f64; 2]| {
        let sg = |v: f64| {
            if v > 0.0 {
                1.0
            } else if v < 0.0 {
                -1.0
            } else {
                0.0
            }
        };
        [
            sg(p[0] - p[1]),
            sg(p[0]) * p[1],
            2.0 * p[0].abs() * p[1],
            p[0].abs() * p[0],
        ]
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut one_sided = 0;
    for k in 0..400 {
        let c = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let w = 10f64.powf(rng.random_range(-3.0..0.0));
        let c0 = if k % 3 == 0 { 0.0 } else { c[0] };
        let b = [
            Interval::new(c0 - w, c0 + w),
            Interval::new(c[1] - w, c[1] + w * 0.5),
        ];
        let mut out = [Interval::ENTIRE; 4];
        tape.eval(&b, &mut AffineScratch::default(), &mut out);
        if b[0].lo > 0.0 || b[0].hi < 0.0 {
            // one side of 0: sign(x) is the constant ±1, exactly
            one_sided += 1;
            let s = if b[0].lo > 0.0 { 1.0 } else { -1.0 };
            let ys = Interval::point(s) * b[1];
            assert!(out[1].lo >= ys.lo - 1e-12 && out[1].hi <= ys.hi + 1e-12);
        }
        let mut pts: Vec<[f64; 2]> = (0..200)
            .map(|_| {
                [
                    rng.random_range(b[0].lo..=b[0].hi),
                    rng.random_range(b[1].lo..=b[1].hi),
                ]
            })
            .collect();
        if b[0].contains(0.0) {
            pts.push([0.0, b[1].lo]);
            pts.push([0.0, b[1].hi]);
        }
        for p in pts {
            let want = reference(p);
            let got = g.eval(&roots, &p);
            for r in 0..4 {
                let e = out[r];
                assert!(e.lo <= e.hi, "root {r}: empty enclosure on {b:?}");
                for v in [want[r], got[r]] {
                    let tol = 1e-12 * (1.0 + v.abs());
                    assert!(
                        e.lo - tol <= v && v <= e.hi + tol,
                        "root {r}: {v} at {p:?} outside [{}, {}] on {b:?}",
                        e.lo,
                        e.hi
                    );
                }
            }
        }
    }
    assert!(one_sided > 100);
}

/// A random tanh layer in 4 states and the products that a CLF's gradient
/// and `∇W·f` make of it: `y = Σ_k v_k h_k (p_k·x) + Σ_k s_k (1 − h_k²)`,
/// `h_k = tanh(w_k·x + b_k)`. On random boxes the second-order enclosure
/// contains dense samples and the box's 16 corners, and on every box of
/// half-width below 10^-0.5 it is tighter than the refined first-order
/// one; on boxes below 10^-1.5 its overestimation (the width beyond the
/// sampled range) is a fraction of the first-order one's (its error is
/// third order where the first-order one is second order). On the widest boxes
/// it may be up to about 10 % looser (the products' `L·Q` remainders).
#[test]
fn second_order_tanh_layer_in_four_states_is_sound_and_tighter() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut g = Graph::with_vars(&["a", "b", "c", "d"]);
    let x = g.vars();
    let dot = |g: &mut Graph, rng: &mut ChaCha8Rng, bias: bool| {
        let mut acc = if bias {
            g.constant(rng.random_range(-0.5..0.5))
        } else {
            g.constant(0.0)
        };
        for &xi in &x {
            let w = g.constant(rng.random_range(-1.0..1.0));
            let t = g.mul(w, xi);
            acc = g.add(acc, t);
        }
        acc
    };
    let mut y = g.constant(0.0);
    for _ in 0..6 {
        let pre = dot(&mut g, &mut rng, true);
        let h = g.tanh(pre);
        let px = dot(&mut g, &mut rng, false);
        let v = g.constant(rng.random_range(-1.0..1.0));
        let hv = g.mul(v, h);
        let term = g.mul(hv, px);
        y = g.add(y, term);
        let one = g.constant(1.0);
        let hh = g.mul(h, h);
        let d = g.sub(one, hh);
        let s = g.constant(rng.random_range(-1.0..1.0));
        let sd = g.mul(s, d);
        y = g.add(y, sd);
    }
    let first = AffineTape::new(&g, &[y], 4).refined();
    let second = AffineTape::new(&g, &[y], 4).refined().second_order();
    let (mut tighter, mut total) = (0usize, 0usize);
    let mut ratio_small = Vec::new();
    for _ in 0..400 {
        let log_w = rng.random_range(-2.5..0.0);
        let w = 10f64.powf(log_w);
        let bx: Vec<Interval> = (0..4)
            .map(|_| {
                let c = rng.random_range(-2.0..2.0);
                Interval::new(c - w, c + w)
            })
            .collect();
        let (mut o1, mut o2) = ([Interval::ENTIRE], [Interval::ENTIRE]);
        first.eval(&bx, &mut AffineScratch::default(), &mut o1);
        second.eval(&bx, &mut AffineScratch::default(), &mut o2);
        let e = o2[0];
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..80 {
            let p: Vec<f64> = (0..4)
                .map(|d| {
                    if k < 16 {
                        if (k >> d) & 1 == 0 {
                            bx[d].lo
                        } else {
                            bx[d].hi
                        }
                    } else {
                        rng.random_range(bx[d].lo..=bx[d].hi)
                    }
                })
                .collect();
            let v = g.eval(&[y], &p)[0];
            let tol = 1e-12 * (1.0 + v.abs());
            assert!(
                e.lo - tol <= v && v <= e.hi + tol,
                "{v} outside {e:?} on {bx:?}"
            );
            (lo, hi) = (lo.min(v), hi.max(v));
        }
        let (w1, w2) = (o1[0].hi - o1[0].lo, e.hi - e.lo);
        if log_w < -0.5 {
            total += 1;
            if w2 < w1 {
                tighter += 1;
            }
        }
        if log_w < -1.5 {
            // the overestimation: the width beyond the sampled range
            ratio_small.push((w2 - (hi - lo)) / (w1 - (hi - lo)));
        }
    }
    assert!(
        tighter == total && total > 200,
        "tighter on {tighter} of {total} boxes"
    );
    ratio_small.sort_by(f64::total_cmp);
    let median = ratio_small[ratio_small.len() / 2];
    assert!(
        median < 0.5,
        "median overestimation ratio {median} on small boxes"
    );
}
