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
        let id = match rng.random_range(0..11u32) {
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
            _ => g.abs(a),
        };
        pool.push(id);
    }
    let root = *pool.last().expect("nonempty");
    (g, root)
}

#[test]
fn affine_enclosures_contain_sampled_values() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut checked = 0usize;
    for _ in 0..300 {
        let size = rng.random_range(3..25);
        let (g, root) = random_dag(&mut rng, size);
        let tape = AffineTape::new(&g, &[root], 2);
        for _ in 0..4 {
            let c = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
            let w = 10f64.powf(rng.random_range(-4.0..0.0));
            let b = [
                Interval::new(c[0] - w, c[0] + w),
                Interval::new(c[1] - w * 0.7, c[1] + w * 0.3),
            ];
            let mut out = [Interval::ENTIRE];
            tape.eval(&b, &mut AffineScratch::default(), &mut out);
            let e = out[0];
            assert!(e.lo <= e.hi, "empty or NaN enclosure");
            for _ in 0..50 {
                let x = [
                    rng.random_range(b[0].lo..=b[0].hi),
                    rng.random_range(b[1].lo..=b[1].hi),
                ];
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
