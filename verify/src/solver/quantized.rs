//! Short numbers for the ground lemmas: the box's intervals and affine forms
//! evaluated again by the prover's arithmetic, with every stated number
//! rounded to [`BITS`] significant bits (interval ends and error terms
//! outward, centres and coefficients to nearest with the difference added to
//! the error term), and tanh steps taken over a range and with end-point
//! values rounded the same way.
//!
//! Why: the solver decides the ground lemmas by exact rational arithmetic,
//! whose cost grows with the numbers' sizes, and a tanh fact `tanh(p) ≥ q`
//! needs a Taylor degree that grows with `log(1/|tanh(p) − q|)`. Measured
//! with z3 on one pendulum box: the facts ~4x and the whole box ~20 %
//! cheaper than with the prover's 53-bit numbers (bounds one ulp away).
//!
//! Soundness does not depend on this module: every stated number is checked
//! by the solver like the prover's own (a wrong one makes a lemma `sat`).
//! The enclosures are slightly wider than the prover's; where they no longer
//! prove a root, the writer uses the prover's numbers instead
//! ([`super::ground::box_lemmas`]).

use symbolic::op::{IntervalBox, LemmaStep};
use symbolic::{Graph, Id, Interval, Op};

use crate::affine::{centre_radius, form_range, step_form, NodeForm, TanhStep};

/// Significant bits of the stated numbers.
pub const BITS: u32 = 32;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Dir {
    Nearest,
    Down,
    Up,
}

/// `v` rounded to `bits` significant bits (exact result; a subnormal or
/// non-finite `v` is returned as it is).
fn round_bits(v: f64, bits: u32, dir: Dir) -> f64 {
    if !v.is_finite() || v == 0.0 {
        return v;
    }
    let e = ((v.to_bits() >> 52) & 0x7ff) as i32;
    if e == 0 {
        return v;
    }
    // ulp of a `bits`-bit mantissa at v's binade: 2^(e − 1023 − bits + 1)
    let k = e - 1023 - bits as i32 + 1;
    if !(-1000..=1000).contains(&k) {
        return v;
    }
    let ulp = 2f64.powi(k);
    let m = v / ulp; // exact: division by a power of two
    let r = match dir {
        Dir::Nearest => m.round(),
        Dir::Down => m.floor(),
        Dir::Up => m.ceil(),
    };
    r * ulp
}

/// Round an interval outward to `bits` bits.
fn outward(i: Interval, bits: u32) -> Interval {
    Interval {
        lo: round_bits(i.lo, bits, Dir::Down),
        hi: round_bits(i.hi, bits, Dir::Up),
    }
}

fn add_up(a: f64, b: f64) -> f64 {
    (a + b).next_up()
}

fn mul_up(a: f64, b: f64) -> f64 {
    (a * b).next_up()
}

/// More than half an ulp of `r` (the prover's rounding bound).
fn eb(r: f64) -> f64 {
    r.abs() * 1.2e-16 + f64::from_bits(1)
}

/// `Σ|g| + e`, rounded up.
fn radius(x: &[f64]) -> f64 {
    let n = x.len() - 2;
    x[1..=n].iter().fold(x[n + 1], |r, g| add_up(r, g.abs()))
}

/// Round the centre and coefficients of a form to nearest and its error
/// term up, adding the differences to the error term: the new form
/// encloses every value the old one does.
fn quantize_form(f: &mut [f64], bits: u32) {
    let n = f.len() - 2;
    let mut acc = 0.0f64;
    for v in &mut f[..=n] {
        let q = round_bits(*v, bits, Dir::Nearest);
        acc = add_up(acc, (*v - q).abs());
        *v = q;
    }
    f[n + 1] = round_bits(add_up(f[n + 1], acc), bits, Dir::Up);
}

/// Natural interval of every node reachable from `roots` over `bx`, each
/// rounded outward to `bits` bits (same operations as the prover's).
pub fn intervals(g: &Graph, roots: &[Id], bx: &[Interval], bits: u32) -> Vec<Interval> {
    let mut val = vec![Interval::ENTIRE; g.len()];
    for id in g.reachable(roots) {
        let n = g.node(id);
        let args = [val[n.args[0].index()], val[n.args[1].index()]];
        let v = n.op.apply(&mut IntervalBox(bx), &args);
        // leaves are exact (the box's ends, constants); results are rounded
        val[id.index()] = if n.op.arity() == 0 {
            v
        } else {
            outward(v, bits)
        };
    }
    val
}

/// The tanh step on an argument form `x` with short numbers: the range
/// rounded outward, `tanh` of it and of the centre rounded outward, the
/// derivative enclosure `α ± δ` with `α` rounded to nearest and `δ` grown to
/// cover the difference.
pub fn tanh_step(x: &[f64], bits: u32) -> TanhStep {
    let range = outward(form_range(x), bits);
    let t = outward(range.tanh(), bits);
    let t = Interval {
        lo: t.lo.max(-1.0),
        hi: t.hi.min(1.0),
    };
    let d = Interval::point(1.0) - t * t;
    let d = Interval {
        lo: d.lo.max(0.0),
        hi: d.hi.min(1.0),
    };
    let (a, r) = centre_radius(d);
    let alpha = round_bits(a, bits, Dir::Nearest);
    let delta = round_bits(add_up(r, (a - alpha).abs()), bits, Dir::Up);
    TanhStep {
        range,
        t,
        fc: outward(Interval::point(x[0]).tanh(), bits),
        alpha,
        delta,
    }
}

/// The affine form of every node reachable from `targets` over `bx`, by
/// node id: the prover's step on the (already rounded) operand forms, then
/// `quantize_form`; tanh by [`tanh_step`]. A node the prover's arithmetic
/// cannot form (division or sqrt near 0, `|x|` across 0) is marked
/// `fallback`, and so is everything that depends on it.
pub fn forms(g: &Graph, targets: &[Id], bx: &[Interval], bits: u32) -> Vec<Option<NodeForm>> {
    let n = bx.len();
    let w = n + 2;
    let mut out: Vec<Option<NodeForm>> = vec![None; g.len()];
    let zero = vec![0.0; w];
    for id in g.reachable(targets) {
        let node = g.node(id);
        let arg = |k: usize| -> Option<&NodeForm> {
            (node.op.arity() > k)
                .then(|| out[node.args[k].index()].as_ref())
                .flatten()
        };
        let (fa, fb) = (arg(0), arg(1));
        let bad = fa.is_some_and(|f| f.fallback) || fb.is_some_and(|f| f.fallback);
        let mut f = vec![0.0; w];
        let ok = !bad
            && match node.op.lemma_step() {
                // the lemmas' tanh step on short numbers (their (D) and MVT facts)
                LemmaStep::Tanh => match fa {
                    Some(a) => {
                        let st = tanh_step(&a.form, bits);
                        let (c, rc) = centre_radius(st.fc);
                        let ra = radius(&a.form);
                        f[0] = c;
                        let mut err = add_up(rc, mul_up(st.delta, ra));
                        err = add_up(err, mul_up(st.alpha.abs(), a.form[n + 1]));
                        for (fj, gj) in f[1..=n].iter_mut().zip(&a.form[1..=n]) {
                            let v = st.alpha * gj;
                            err = add_up(err, eb(v));
                            *fj = v;
                        }
                        f[n + 1] = err;
                        [st.range.lo, st.range.hi, st.alpha, st.delta, c, rc]
                            .iter()
                            .all(|v| v.is_finite())
                    }
                    None => false,
                },
                // every other step is the prover's own
                LemmaStep::Constant
                | LemmaStep::Variable(_)
                | LemmaStep::Add
                | LemmaStep::Sub
                | LemmaStep::Neg
                | LemmaStep::Mul
                | LemmaStep::Square
                | LemmaStep::Abs
                | LemmaStep::Unsupported => {
                    let op = node.op;
                    let xa = fa.map_or(&zero[..0], |f| &f.form[..]);
                    let xb = fb.map_or(&zero[..0], |f| &f.form[..]);
                    let same = op.arity() >= 2 && node.args[0] == node.args[1];
                    step_form(op, xa, xb, same, bx, &mut f)
                }
            };
        let ok = ok && f.iter().all(|v| v.is_finite());
        if ok && !matches!(node.op, Op::Var(_) | Op::Const(_)) {
            quantize_form(&mut f, bits);
        }
        out[id.index()] = Some(NodeForm {
            id,
            form: f.clone(),
            fallback: !ok,
            interval: if ok { form_range(&f) } else { Interval::ENTIRE },
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_directed_and_short() {
        let v = 0.1f64;
        let (d, u, n) = (
            round_bits(v, 20, Dir::Down),
            round_bits(v, 20, Dir::Up),
            round_bits(v, 20, Dir::Nearest),
        );
        assert!(d <= v && v <= u && d < u);
        assert!(d <= n && n <= u);
        for x in [d, u, n] {
            let (m, _) = symbolic::smt::dyadic_parts(x).unwrap();
            assert!(m.unsigned_abs() < 1 << 20, "{x:e}: mantissa {m}");
        }
        assert_eq!(round_bits(-0.75, 20, Dir::Down), -0.75);
        assert!(round_bits(-0.1, 20, Dir::Down) <= -0.1);
        assert_eq!(round_bits(0.0, 20, Dir::Up), 0.0);
    }

    #[test]
    fn a_quantized_form_encloses_the_original() {
        let mut f = vec![0.123456789012345, -1.0e-3 / 3.0, 2.0 / 7.0, 1e-12];
        let orig = f.clone();
        quantize_form(&mut f, 24);
        let dev: f64 = (0..3).map(|j| (orig[j] - f[j]).abs()).sum::<f64>() + orig[3];
        assert!(dev <= f[3], "{dev:e} > {:e}", f[3]);
    }
}
