//! Interval enclosure: 10⁴ sampled points of a random box always lie inside
//! the interval result (graph and tape evaluation); widths never grow when
//! the box shrinks, and vanish for tiny boxes on smooth expressions.

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand::RngExt;
use symbolic::{Interval, Tape};

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: RngSeed::Fixed(1802465137), ..ProptestConfig::default() })]

    #[test]
    fn sampled_points_lie_inside_the_interval_result(
        s in steps(), centre in point(),
        half in prop::collection::vec(0.0f64..1.0, NV), seed in any::<u64>()
    ) {
        let (g, root) = build(&s);
        let bx: Vec<Interval> = centre.iter().zip(&half).map(|(c, h)| Interval::new(c - h, c + h)).collect();
        let tape = Tape::new(&g, &[root]);
        let ig = g.eval_interval(&[root], &bx)[0];
        let it = tape.eval_interval(&bx)[0];
        prop_assert_eq!(ig, it);
        let mut r = rng(seed);
        let mut scratch = tape.scratch();
        let mut out = [0.0];
        let mut pt = vec![0.0; NV];
        for _ in 0..10_000 {
            for (p, b) in pt.iter_mut().zip(&bx) {
                *p = if b.lo == b.hi { b.lo } else { r.random_range(b.lo..=b.hi) };
            }
            tape.eval_with(&pt, &mut scratch, &mut out);
            let v = out[0];
            if v.is_nan() {
                // f64 overflow (inf - inf); the real value is finite but unknown here
                continue;
            }
            prop_assert!(ig.contains(v), "{v} at {pt:?} outside [{}, {}] for {}", ig.lo, ig.hi, g.to_infix(root));
        }
        // the box's corners too (extremes of monotone pieces)
        for mask in 0..(1u32 << NV) {
            for (i, (p, b)) in pt.iter_mut().zip(&bx).enumerate() {
                *p = if mask >> i & 1 == 1 { b.hi } else { b.lo };
            }
            let v = tape.eval(&pt)[0];
            prop_assert!(v.is_nan() || ig.contains(v), "corner {pt:?}: {v} outside [{}, {}]", ig.lo, ig.hi);
        }
    }

    #[test]
    fn widths_shrink_with_the_box(s in steps(), centre in point()) {
        let (g, root) = build(&s);
        let fx = g.eval(&[root], &centre)[0];
        prop_assume!(fx.is_finite() && fx.abs() < 1e6);
        let mut prev = f64::INFINITY;
        let mut h = 0.5;
        for _ in 0..40 {
            let bx: Vec<Interval> = centre.iter().map(|c| Interval::new(c - h, c + h)).collect();
            let w = g.eval_interval(&[root], &bx)[0].width();
            prop_assert!(w <= prev, "width {w} > {prev} after halving to h = {h}");
            prev = w;
            h /= 2.0;
        }
        // h = 0.5 · 2^-40 ≈ 4.5e-13: the enclosure is a tight band around f(x)
        prop_assert!(prev <= 1e-6 * fx.abs().max(1.0), "width {prev} for a box of half-width {h}");
    }
}

#[test]
fn point_boxes_enclose_the_f64_value_tightly() {
    // sin/cos over a range that contains an extremum, and away from one
    let r = Interval::new(3.0, 3.3).sin();
    assert!(r.lo <= 3.3f64.sin() && r.hi >= 3.0f64.sin() && r.hi < 1.0 && r.lo > -1.0);
    let r = Interval::new(3.0, 3.3).cos();
    assert_eq!(r.lo, -1.0);
    assert!(r.hi >= 3.3f64.cos());
    let r = Interval::new(-7.0, -6.0).cos();
    assert!(r.hi == 1.0 && r.lo <= (-7.0f64).cos());
    // division by an interval touching 0 is unbounded, never wrong
    assert_eq!(
        Interval::new(1.0, 2.0) / Interval::new(0.0, 1.0),
        Interval::ENTIRE
    );
    // negative powers of an interval containing 0
    assert_eq!(Interval::new(-1.0, 1.0).powi(-2), Interval::ENTIRE);
    assert!(Interval::new(2.0, 3.0).powi(-1).contains(1.0 / 3.0));
    // an exponent whose magnitude does not fit i32 does not overflow
    let r = Interval::new(0.5, 0.75).powi(i32::MIN);
    assert!(r.lo.is_infinite() || r.lo >= 1.0);
    // NaN end points are never silently dropped
    let nan = Interval {
        lo: f64::NAN,
        hi: 2.0,
    };
    assert_eq!(
        nan.abs(),
        Interval {
            lo: 0.0,
            hi: f64::INFINITY
        }
    );
    assert!(nan.hull(Interval::point(0.0)).lo.is_nan());
    assert!(nan.mag().is_nan());
    // midpoints of unbounded intervals are finite and inside
    for i in [
        Interval::ENTIRE,
        Interval::new(f64::NEG_INFINITY, -5.0),
        Interval::new(3.0, f64::INFINITY),
    ] {
        let m = i.mid();
        assert!(m.is_finite() && i.contains(m), "{i:?} mid {m}");
    }
}
