//! Second-order affine forms over the state box: every intermediate value is
//! held as `c + Σ_i g_i ε_i + Σ_{i≤j} q_ij ε_i ε_j + e·ε_*`, one noise symbol
//! `ε_i ∈ [−1, 1]` per state variable and one accumulated error `e ≥ 0`.
//!
//! Why: in 4 states the first-order pass's error terms are set by its
//! products (measured on the hcw fixture, docs/closed-loop.md "Where the
//! 4-state boxes go"): a product of two forms bounds `L₁L₂` by `r₁r₂`, and
//! the chain rule through the networks and `∇W·f` are products of forms.
//! Here `L₁L₂` is kept exactly as quadratic coefficients, so a product's own
//! error is third order (`L₁Q₂ + Q₁L₂ + Q₁Q₂` and the error terms), and a
//! smooth unary step is a second-order Taylor expansion at the centre with
//! a third-order remainder (or the first-order steps where those are
//! smaller: wide arguments).
//!
//! Soundness: every rounding's error goes into `e`: `|r|·1.2e-16 + 2^-1074`
//! (more than half an ulp) for a single rounded result `r`, or, for a
//! coefficient that sums a few rounded products, an a-priori bound (`γ_k`
//! times the magnitudes summed, with a margin of 2, plus a subnormal per
//! product for underflow); sums of error terms are rounded up. The bounds
//! used: `|Σ g_i ε_i| ≤ Σ|g_i|`, `|Σ q_ij ε_i ε_j| ≤ Σ|q_ij|` (both `ε_i²`
//! and `ε_i ε_j` lie in `[−1, 1]`). A smooth `f` of `X = c + D` is
//! `f(c) + f′(c) D + f″(c) D²/2 + f‴(ξ) D³/6` with `ξ` between `c` and `X`
//! (enclosed over the hull of `c` and the argument's range),
//! `D² = L² + (2LQ + Q² + 2η(L + Q) + η²)`: `L²` goes into the quadratic
//! coefficients, the bracket into `e`; `f(c)`, `f′(c)`, `f″(c)` are enclosed by
//! interval evaluation at the point and `f‴` over the range. Each node's
//! interval is the natural one ∩ the form's range, and the range of the
//! form's argument in a unary step is that interval.
//!
//! The forms are projected to first order for the callers
//! ([`crate::affine::AffineTape::root_form`] reads `[c + ½Σq_ii, g, e + ½Σ|q_ii| + Σ_{i<j}|q_ij|]`),
//! so everything that reads first-order forms reads these unchanged.

use crate::affine::{
    add_up, chord_residual, eb, intersect, interval_mode, mid_rad, mul_up, AffineScratch, SmoothOp,
};
use symbolic::op::{Domain, IntervalBox};
use symbolic::{Interval, Op, Tape};

/// Number of numbers in a second-order form over `n` symbols:
/// `[c, g_0 … g_{n−1}, q_00, q_01, …, q_0(n−1), q_11, …, q_(n−1)(n−1), e]`.
pub(crate) fn width(n: usize) -> usize {
    2 + n + n * (n + 1) / 2
}

/// A bound on the relative rounding error of one f64 operation (the unit
/// roundoff is 2⁻⁵³ ≈ 1.11e-16).
const U: f64 = 1.2e-16;

/// The least positive subnormal: a bound on the absolute error of one
/// product or quotient that underflows.
const TINY: f64 = f64::from_bits(1);

/// An upper bound of the real sum of `k` non-negative numbers whose f64
/// recursive sum is `s` (within a factor `1 + (k−1)·u` of the real one),
/// with a margin of 2.
fn sum_up(s: f64, k: usize) -> f64 {
    add_up(s, mul_up(s, 2.0 * U * (k as f64 + 1.0)))
}

/// `Σ|g_i|`, rounded up.
fn linear_radius(x: &[f64], n: usize) -> f64 {
    sum_up(x[1..=n].iter().map(|g| g.abs()).sum(), n)
}

/// `Σ|q_ij|`, rounded up.
fn quadratic_radius(x: &[f64], n: usize) -> f64 {
    let e = x.len() - 1;
    sum_up(x[n + 1..e].iter().map(|q| q.abs()).sum(), e - n - 1)
}

/// An outward-rounded enclosure of the form's range: per symbol the exact
/// range of `g_i ε + q_ii ε²` on `[−1, 1]` (the hull of its ends and, where
/// it lies inside, its vertex; the vertex value is the parabola's extremum,
/// so taking it in is sound anywhere), plus `±(Σ_{i<j}|q_ij| + e)`. The f64
/// sums are widened by an a-priori bound of their rounding errors: at most
/// `2n + 8 + n(n−1)/2` roundings, each within `u` of the magnitudes summed.
pub(crate) fn range(x: &[f64], n: usize) -> Interval {
    let e = x.len() - 1;
    if !x.iter().all(|v| v.is_finite()) {
        return Interval::ENTIRE;
    }
    let (mut lo, mut hi, mut mag) = (x[0], x[0], x[0].abs());
    let mut cross = 0.0;
    let mut k = n + 1;
    for i in 0..n {
        let (g, q) = (x[1 + i], x[k]);
        if q == 0.0 {
            lo -= g.abs();
            hi += g.abs();
            mag += g.abs();
        } else {
            let (a, b) = (q - g, q + g);
            let (mut l, mut h) = (a.min(b), a.max(b));
            if g.abs() <= 2.0 * q.abs() {
                let gg = g * g;
                // the vertex value −g²/(4q); where g² underflows, −sign(q)·|g|/2
                // lies beyond it (|g| ≤ 2|q| gives g²/(4|q|) ≤ |g|/2)
                let v = if gg >= f64::MIN_POSITIVE {
                    -gg / (4.0 * q)
                } else {
                    -q.signum() * 0.5 * g.abs()
                };
                l = l.min(v);
                h = h.max(v);
            }
            lo += l;
            hi += h;
            mag += l.abs().max(h.abs());
        }
        for j in i + 1..n {
            cross += x[k + j - i].abs();
        }
        k += n - i;
    }
    let spread = cross + x[e];
    let roundings = 2 * n + 8 + n * n.saturating_sub(1) / 2;
    let err = add_up(
        mul_up(mag + spread, 2.0 * U * roundings as f64),
        TINY * (4 * n) as f64,
    );
    Interval {
        lo: ((lo - spread) - err).next_down(),
        hi: ((hi + spread) + err).next_up(),
    }
}

/// The first-order form `[c + ½Σq_ii, g, e + ½Σ|q_ii| + Σ_{i<j}|q_ij|]` of a
/// second-order one (`ε_i² ∈ [0, 1]`: its midpoint moves into the centre),
/// written to `out` (`n + 2` numbers), each rounding's error added.
pub(crate) fn project(x: &[f64], n: usize, out: &mut [f64]) {
    let e = x.len() - 1;
    let mut c = x[0];
    let mut err = x[e];
    let mut k = n + 1;
    for i in 0..n {
        for j in i..n {
            let q = x[k];
            if i == j {
                let h = 0.5 * q;
                let c2 = c + h;
                err = add_up(err, add_up(add_up(eb(h), eb(c2)), h.abs()));
                c = c2;
            } else {
                err = add_up(err, q.abs());
            }
            k += 1;
        }
    }
    out[0] = c;
    out[1..=n].copy_from_slice(&x[1..=n]);
    out[n + 1] = err;
}

/// An upper bound, over the box the forms were computed on, of
/// `a − Σ_j t_j b_j` for second-order forms `a`, `b_j` of one pass (over `n`
/// symbols) and f64 weights `t_j`: the combination's form, every rounded
/// product and difference adding its error bound, and the upper end of its
/// `range`. NaN when a form is not finite.
pub fn combination_upper(a: &[f64], b: &[&[f64]], t: &[f64], n: usize) -> f64 {
    let mut d = vec![0.0; a.len()];
    let e = a.len() - 1;
    let err = crate::affine::combine_forms(a, b, t, |k, v| d[k] = v);
    d[e] = err;
    let hi = range(&d, n).hi;
    if hi.is_finite() {
        hi
    } else {
        f64::NAN
    }
}

/// Per slot of `tape`, whether its interval is read beyond the natural
/// interval steps of its users: the roots, the arguments of the unary
/// steps other than negation (their derivative enclosures and chords are
/// taken over it) and divisors. Those slots get the form's tight
/// [`range`]; the others the cheaper `c ± (Σ|g| + Σ|q| + e)`.
pub(crate) fn ranges_read(tape: &Tape) -> Vec<bool> {
    let mut read = vec![false; tape.len()];
    for ins in tape.instrs() {
        match (ins.op.arity(), ins.op) {
            (1, Op::Neg) => {}
            (1, _) => read[ins.a as usize] = true,
            (2, Op::Div) => read[ins.b as usize] = true,
            _ => {}
        }
    }
    for &sl in tape.outputs() {
        read[sl as usize] = true;
    }
    read
}

/// Evaluate `tape` over the box `b` in second-order forms: `s.quad` gets the
/// forms, `s.aff` the roots' first-order projections, `s.iv` the node
/// intervals (the tight range where `read` says so, [`ranges_read`]).
pub(crate) fn eval(tape: &Tape, read: &[bool], n: usize, b: &[Interval], s: &mut AffineScratch) {
    let (w1, w2) = (n + 2, width(n));
    let len = tape.len();
    s.aff.clear();
    s.aff.resize(len * w1, 0.0);
    // every slot is zeroed and written in turn below
    if s.quad.len() < len * w2 {
        s.quad.resize(len * w2, 0.0);
    }
    s.rad.clear();
    s.radii.clear();
    s.iv.clear();
    s.natural_nan = false;
    if s.spare.len() < 3 * w2 {
        s.spare.resize(3 * w2, 0.0);
    }
    for (k, ins) in tape.instrs().iter().enumerate() {
        let (ia, ib) = (ins.a as usize, ins.b as usize);
        let iva = s.iv.get(ia).copied().unwrap_or(Interval::ENTIRE);
        let ivb = s.iv.get(ib).copied().unwrap_or(Interval::ENTIRE);
        let nat = ins.op.apply(&mut IntervalBox(b), &[iva, ivb]);
        s.natural_nan |= nat.lo.is_nan() || nat.hi.is_nan();
        let (done, rest) = s.quad.split_at_mut(k * w2);
        let tmp = &mut rest[..w2];
        tmp.fill(0.0);
        let written = {
            let operand = |i: usize, used: bool| {
                if used {
                    &done[i * w2..i * w2 + w2]
                } else {
                    &[][..]
                }
            };
            let radii = |i: usize| s.radii.get(i).copied().unwrap_or((f64::NAN, f64::NAN));
            let mut step = QuadStep {
                n,
                xa: operand(ia, ins.op.arity() >= 1),
                xb: operand(ib, ins.op.arity() >= 2),
                ra: radii(ia),
                rb: radii(ib),
                iva,
                ivb,
                same: ia == ib,
                bx: b,
                out: &mut *tmp,
                spare: &mut s.spare,
            };
            matches!(ins.op.apply(&mut step, &[Q::A, Q::B]), Q::Written)
        };
        // v·0 is NaN exactly for an infinite or NaN v
        if !(written && tmp.iter().fold(0.0, |z, v| z + v * 0.0) == 0.0) {
            interval_mode(nat, tmp);
        }
        let (l, q) = (linear_radius(tmp, n), quadratic_radius(tmp, n));
        s.radii.push((l, q));
        let own = if read[k] {
            range(tmp, n)
        } else {
            let r = add_up(add_up(l, q), tmp[w2 - 1]);
            if tmp[0].is_finite() && r.is_finite() {
                Interval {
                    lo: (tmp[0] - r).next_down(),
                    hi: (tmp[0] + r).next_up(),
                }
            } else {
                Interval::ENTIRE
            }
        };
        s.iv.push(intersect(nat, own));
    }
    // only the roots' first-order forms are read
    for &sl in tape.outputs() {
        let sl = sl as usize;
        project(
            &s.quad[sl * w2..sl * w2 + w2],
            n,
            &mut s.aff[sl * w1..sl * w1 + w1],
        );
    }
}

/// A form in one [`QuadStep`]: an operand, or the step's result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Q {
    A,
    B,
    Written,
    Fallback,
}

/// One instruction of the second-order pass as a domain: operand forms
/// `xa`, `xb` with their node intervals `iva`, `ivb`; each method writes the
/// result form to `out` (zeroed by the caller).
struct QuadStep<'a> {
    n: usize,
    xa: &'a [f64],
    xb: &'a [f64],
    /// The operands' `(Σ|g|, Σ|q|)`, rounded up (computed once per node).
    ra: (f64, f64),
    rb: (f64, f64),
    iva: Interval,
    ivb: Interval,
    same: bool,
    bx: &'a [Interval],
    out: &'a mut [f64],
    /// Work space of three forms ([`AffineScratch::spare`]).
    spare: &'a mut [f64],
}

/// Enclosures of a smooth unary `f` for [`QuadStep::smooth`]: at the centre
/// `c` of the argument `f(c)`, `f′(c)`, `f″(c)`; over the argument's range
/// `f′` and `f‴`.
struct Derivatives {
    fc: Interval,
    d1c: Interval,
    d2c: Interval,
    d1: Interval,
    d3: Interval,
}

impl Derivatives {
    /// From `f(c)` and the enclosures `(f′, f″, f‴)` at the centre and over
    /// the range.
    fn of(
        fc: Interval,
        (d1c, d2c, _): (Interval, Interval, Interval),
        (d1, _, d3): (Interval, Interval, Interval),
    ) -> Self {
        Derivatives {
            fc,
            d1c,
            d2c,
            d1,
            d3,
        }
    }
}

impl<'a> QuadStep<'a> {
    fn form(&self, f: &Q) -> (&'a [f64], Interval) {
        match f {
            Q::A => (self.xa, self.iva),
            Q::B => (self.xb, self.ivb),
            Q::Written | Q::Fallback => (&[], Interval::ENTIRE),
        }
    }

    fn done(ok: bool) -> Q {
        if ok {
            Q::Written
        } else {
            Q::Fallback
        }
    }

    fn add_signed(&mut self, a: &Q, b: &Q, sg: f64) -> Q {
        let ((xa, _), (xb, _)) = (self.form(a), self.form(b));
        let e = xa.len() - 1;
        // one rounding per coefficient, each within u·|result|
        let mut sum = 0.0;
        for j in 0..e {
            let v = xa[j] + sg * xb[j];
            sum += v.abs();
            self.out[j] = v;
        }
        let rounding = add_up(mul_up(sum_up(sum, e), U), TINY * e as f64);
        self.out[e] = add_up(add_up(xa[e], xb[e]), rounding);
        Q::Written
    }

    fn negate(&mut self, x: &[f64]) -> Q {
        let e = x.len() - 1;
        for (o, &v) in self.out[..e].iter_mut().zip(&x[..e]) {
            *o = -v;
        }
        self.out[e] = x[e];
        Q::Written
    }

    /// `x·y` of two forms into `out`. Each coefficient is a sum of at most
    /// four rounded products; its rounding error is bounded a priori by
    /// `γ₄ ≈ 4u` times the sum of the products' magnitudes (taken with a
    /// margin of 2), plus one subnormal per product for underflow.
    fn product(
        n: usize,
        (x, rx): (&[f64], (f64, f64)),
        (y, ry): (&[f64], (f64, f64)),
        out: &mut [f64],
    ) {
        let e = x.len() - 1;
        // a constant operand (most products of a network: weight × value)
        // scales the other form
        if ry == (0.0, 0.0) && y[e] == 0.0 {
            Self::scale(x, y[0], out);
            return;
        }
        if rx == (0.0, 0.0) && x[e] == 0.0 {
            Self::scale(y, x[0], out);
            return;
        }
        let (c1, c2) = (x[0], y[0]);
        let c = c1 * c2;
        out[0] = c;
        let mut terms = c.abs();
        for j in 1..=n {
            let (t1, t2) = (c1 * y[j], c2 * x[j]);
            terms += t1.abs() + t2.abs();
            out[j] = t1 + t2;
        }
        let mut k = n + 1;
        for i in 0..n {
            for j in i..n {
                let (t1, t2) = (c1 * y[k], c2 * x[k]);
                let p = x[1 + i] * y[1 + j];
                let mut v = t1 + t2 + p;
                terms += t1.abs() + t2.abs() + p.abs();
                if i != j {
                    let p2 = x[1 + j] * y[1 + i];
                    v += p2;
                    terms += p2.abs();
                }
                out[k] = v;
                k += 1;
            }
        }
        let mut err = add_up(mul_up(sum_up(terms, 4 * e), 8.0 * U), TINY * (4 * e) as f64);
        let ((l1, q1), e1) = (rx, x[e]);
        let ((l2, q2), e2) = (ry, y[e]);
        // L₁Q₂ + Q₁L₂ + Q₁Q₂
        err = add_up(err, mul_up(l1, q2));
        err = add_up(err, mul_up(q1, l2));
        err = add_up(err, mul_up(q1, q2));
        // η₁·Y + η₂·(X − η₁)
        let y_all = add_up(add_up(add_up(c2.abs(), l2), q2), e2);
        let x_rest = add_up(add_up(c1.abs(), l1), q1);
        err = add_up(err, mul_up(e1, y_all));
        err = add_up(err, mul_up(e2, x_rest));
        out[e] = err;
    }

    /// `k·x` for an f64 `k` into `out`: one rounding per coefficient.
    fn scale(x: &[f64], k: f64, out: &mut [f64]) {
        let e = x.len() - 1;
        let mut sum = 0.0;
        for (o, &v) in out[..e].iter_mut().zip(&x[..e]) {
            *o = k * v;
            sum += o.abs();
        }
        let rounding = add_up(mul_up(sum_up(sum, e), U), TINY * e as f64);
        out[e] = add_up(mul_up(k.abs(), x[e]), rounding);
    }

    /// A smooth unary `f` of the operand `a` (second-order Taylor at the
    /// centre, the mean-value step, or the chord `(α, f − α·id)` when
    /// given: whichever has the least error term).
    fn smooth(&mut self, a: &Q, d: Derivatives, chord: Option<(f64, Interval)>) -> Q {
        let (x, rr) = self.form(a);
        Self::done(smooth_form(self.n, (x, rr), d, chord, self.out))
    }

    /// [`QuadStep::smooth`] for an increasing `f` (`tanh`, `exp`, `atan`),
    /// with the chord of its interval extension `f` and derivative `fp`.
    fn smooth_increasing(
        &mut self,
        a: &Q,
        d: Derivatives,
        f: &dyn Fn(Interval) -> Interval,
        fp: &dyn Fn(Interval, Interval) -> Interval,
    ) -> Q {
        let (x, rr) = self.form(a);
        let op = SmoothOp { f, fp };
        let chord = chord_residual(rr, &op);
        let done = self.smooth(a, d, chord);
        let e = x.len() - 1;
        if let Some(fit) = parabola_residual(rr, &op) {
            let (alt, work) = self.spare.split_at_mut(x.len());
            if parabola_form(self.n, x, fit, alt, work)
                && (done == Q::Fallback || alt[e] < self.out[e])
            {
                self.out.copy_from_slice(alt);
                return Q::Written;
            }
        }
        done
    }

    /// The form's centre `c` as a point interval and the hull of `c` and
    /// the operand's range: the Taylor and mean-value remainders take their
    /// `ξ` between `c` and the value, and `c` may lie outside the node's
    /// interval (natural ∩ form range).
    fn centre_range(&self, a: &Q) -> (Interval, Interval) {
        let (x, rr) = self.form(a);
        let c = Interval::point(x[0]);
        (c, rr.hull(c))
    }
}

/// A smooth unary `f` of the form `x` whose values lie in `rr`, from the
/// enclosures `d` (taken at the centre `c` and over `rr ∪ {c}`): the
/// second-order Taylor step at `c`, the mean-value step, or the chord `(α,
/// f − α·id over rr)` when given, whichever has the least error term,
/// written to `out`. False where no step gave a finite form.
fn smooth_form(
    n: usize,
    (x, rr): (&[f64], Interval),
    d: Derivatives,
    chord: Option<(f64, Interval)>,
    out: &mut [f64],
) -> bool {
    let e = x.len() - 1;
    let c = x[0];
    let (l, q, ex) = (linear_radius(x, n), quadratic_radius(x, n), x[e]);
    let r_sum = add_up(add_up(l, q), ex);
    let r_range = (rr - Interval::point(c)).mag();
    let r = if r_range.is_finite() {
        r_sum.min(r_range)
    } else {
        r_sum
    };
    // the rounding error of scaling every coefficient by one α
    let scale_rounding = |alpha: f64| x[1..e].iter().fold(0.0, |s, &v| add_up(s, eb(alpha * v)));
    let mut best: Option<(f64, f64, f64)> = None; // (err, α, centre)
    if d.fc.is_bounded() && d.d1.is_bounded() {
        let (fc, rc) = mid_rad(d.fc);
        let (alpha, delta) = mid_rad(d.d1);
        let mut err = add_up(rc, mul_up(delta, r));
        err = add_up(err, mul_up(alpha.abs(), ex));
        err = add_up(err, scale_rounding(alpha));
        best = Some((err, alpha, fc));
    }
    if let Some((alpha, g)) = chord {
        let (gc, gr) = mid_rad(g);
        let ac = alpha * c;
        let c0 = ac + gc;
        let mut err = add_up(gr, mul_up(alpha.abs(), ex));
        err = add_up(err, add_up(eb(ac), eb(c0)));
        err = add_up(err, scale_rounding(alpha));
        if best.is_none_or(|(b, _, _)| err < b) {
            best = Some((err, alpha, c0));
        }
    }
    let taylor = [d.fc, d.d1c, d.d2c, d.d3].iter().all(|i| i.is_bounded());
    if taylor {
        let (fc, rc) = mid_rad(d.fc);
        let (a1, d1) = mid_rad(d.d1c);
        let (a2, d2) = mid_rad(d.d2c);
        let m3 = d.d3.mag();
        // h·L² is written with the coefficients h (diagonal) and 2h
        // (exact doubling); |f″(c)/2 − h| ≤ d₂/2 + |a₂/2 − h|
        let h = 0.5 * a2;
        let half_rad = add_up((0.5 * d2).next_up(), eb(h));
        let mut err = rc;
        out[0] = fc;
        for j in 1..=n {
            let v = a1 * x[j];
            err = add_up(err, eb(v));
            out[j] = v;
        }
        let mut k = n + 1;
        for i in 0..n {
            for j in i..n {
                let t1 = a1 * x[k];
                let gg = x[1 + i] * x[1 + j];
                let coef = if i == j { h } else { 2.0 * h };
                let t2 = coef * gg;
                let v = t1 + t2;
                let gg_err = mul_up(coef.abs(), eb(gg));
                err = add_up(err, add_up(add_up(eb(t1), gg_err), add_up(eb(t2), eb(v))));
                out[k] = v;
                k += 1;
            }
        }
        // f′(c)·D: α₁ is exact on L, Q; its η and its own enclosure's radius
        err = add_up(err, mul_up(a1.abs(), ex));
        err = add_up(err, mul_up(d1, r));
        // f″(c)/2·D²: the part of D² beyond L², and f″'s radius on all of it
        let rest = add_up(
            add_up(mul_up(2.0 * l, q), mul_up(q, q)),
            mul_up(ex, add_up(mul_up(2.0, add_up(l, q)), ex)),
        );
        let r2 = mul_up(r, r);
        err = add_up(err, mul_up(h.abs().next_up(), rest));
        err = add_up(err, mul_up(half_rad, r2));
        // f‴(ξ)/6·D³
        err = add_up(err, (mul_up(m3, mul_up(r2, r)) / 6.0).next_up());
        out[e] = err;
        if best.is_none_or(|(b, _, _)| !(b < err)) {
            return err.is_finite();
        }
    }
    let Some((err, alpha, centre)) = best else {
        return false;
    };
    out[0] = centre;
    for j in 1..e {
        out[j] = alpha * x[j];
    }
    out[e] = err;
    err.is_finite()
}

/// The parabola through `f` at the ends and the midpoint `m` of a range,
/// `p(x) = p₀ + s₁(x − m) + s₂(x − m)²`, and an enclosure of `f − p` over the
/// range.
#[derive(Clone, Copy, Debug)]
struct ParabolaFit {
    m: f64,
    p0: f64,
    s1: f64,
    s2: f64,
    residual: Interval,
}

/// [`ParabolaFit`] of an increasing smooth `op` over `range`: the residual
/// is the hull, over [`PARABOLA_PIECES`] equal pieces, of the natural
/// enclosure ∩ the mean-value form at the piece's midpoint (as the chord's,
/// [`chord_residual`]). Any `p` is sound: the residual encloses `f − p`.
/// `None` on an unbounded or point range or where an enclosure is not finite.
fn parabola_residual(range: Interval, op: &SmoothOp<'_>) -> Option<ParabolaFit> {
    let SmoothOp { f, fp } = *op;
    if !range.is_bounded() || !(range.hi > range.lo) {
        return None;
    }
    let (l, u) = (range.lo, range.hi);
    let m = 0.5 * (l + u);
    let h = 0.5 * (u - l);
    let (fl, fm, fu) = (
        f(Interval::point(l)).mid(),
        f(Interval::point(m)).mid(),
        f(Interval::point(u)).mid(),
    );
    let s1 = (fu - fl) / (u - l);
    let s2 = (fu - 2.0 * fm + fl) / (2.0 * h * h);
    if !(s1.is_finite() && s2.is_finite()) {
        return None;
    }
    let (mi, p0i, s1i, s2i) = (
        Interval::point(m),
        Interval::point(fm),
        Interval::point(s1),
        Interval::point(s2),
    );
    let p = |x: Interval| {
        let d = x - mi;
        p0i + s1i * d + s2i * d.powi(2)
    };
    let dp = |x: Interval| s1i + Interval::point(2.0) * s2i * (x - mi);
    let mut g = Interval {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
    };
    let (mut lo, mut f_lo) = (l, f(Interval::point(l)));
    for i in 1..=PARABOLA_PIECES {
        let hi = if i == PARABOLA_PIECES {
            u
        } else {
            l + (u - l) * (i as f64 / PARABOLA_PIECES as f64)
        };
        let f_hi = f(Interval::point(hi));
        let piece = Interval { lo, hi };
        let pm = Interval::point(0.5 * (lo + hi));
        // f is increasing: its range on the piece is spanned by its ends
        let f_piece = Interval {
            lo: f_lo.lo,
            hi: f_hi.hi,
        };
        let slope = fp(piece, f_piece) - dp(piece);
        let mean_value = (f(pm) - p(pm)) + slope * (piece - pm);
        let natural = f_piece - p(piece);
        let gi = Interval {
            lo: mean_value.lo.max(natural.lo),
            hi: mean_value.hi.min(natural.hi),
        };
        if !(gi.lo <= gi.hi) {
            return None;
        }
        g = g.hull(gi);
        (lo, f_lo) = (hi, f_hi);
    }
    g.is_bounded().then_some(ParabolaFit {
        m,
        p0: fm,
        s1,
        s2,
        residual: g,
    })
}

/// Pieces of the argument's range on which [`parabola_residual`] encloses the residual.
const PARABOLA_PIECES: usize = 6;

/// `p(X) + (f − p)(X)` for the form `x` and a [`ParabolaFit`] over its
/// range: `D = X − m` and `D²` in second-order arithmetic, then
/// `p₀ + s₁D + s₂D² ± rad(residual)`, into `out`; `work` holds `D` and `D²`
/// (two forms). False when not finite.
fn parabola_form(n: usize, x: &[f64], fit: ParabolaFit, out: &mut [f64], work: &mut [f64]) -> bool {
    let e = x.len() - 1;
    let (d, d2) = work.split_at_mut(x.len());
    let d2 = &mut d2[..x.len()];
    d.copy_from_slice(x);
    d[0] = x[0] - fit.m;
    d[e] = add_up(x[e], eb(d[0]));
    let rd = (linear_radius(d, n), quadratic_radius(d, n));
    QuadStep::product(n, (d, rd), (d, rd), d2);
    let (gc, gr) = mid_rad(fit.residual);
    let mut sum = 0.0;
    for k in 0..e {
        let (t1, t2) = (fit.s1 * d[k], fit.s2 * d2[k]);
        let v = t1 + t2;
        sum += t1.abs() + t2.abs();
        out[k] = v;
    }
    let c = out[0] + fit.p0;
    let c = c + gc;
    sum += c.abs() + fit.p0.abs() + gc.abs();
    out[0] = c;
    let mut err = add_up(gr, mul_up(fit.s1.abs(), d[e]));
    err = add_up(err, mul_up(fit.s2.abs(), d2[e]));
    // at most 5 roundings per coefficient, each within u of the magnitudes
    err = add_up(err, mul_up(sum_up(sum, 3 * e), 6.0 * U));
    err = add_up(err, TINY * (2 * e) as f64);
    out[e] = err;
    out.iter().all(|v| v.is_finite())
}

/// `1/y` of the form `y` whose values lie in `rr` into `out`; false where
/// `rr ∪ {c}` holds 0 or no step gave a finite form.
fn reciprocal(n: usize, (y, rr): (&[f64], Interval), out: &mut [f64]) -> bool {
    let c = Interval::point(y[0]);
    let around = rr.hull(c);
    if !(around.lo > 0.0 || around.hi < 0.0) {
        return false;
    }
    let one = Interval::point(1.0);
    let d = Derivatives {
        fc: one / c,
        d1c: -(one / c.powi(2)),
        d2c: Interval::point(2.0) / c.powi(3),
        d1: -(one / around.powi(2)),
        d3: -(Interval::point(6.0) / around.powi(4)),
    };
    smooth_form(n, (y, rr), d, None, out)
}

/// tanh's derivatives as polynomials of `t = tanh(x)`: `1 − t²`,
/// `−2t(1 − t²)`, `−2 + 8t² − 6t⁴` (clamped to their true ranges `[0, 1]` and
/// `[−2, 2/3]`).
fn tanh_derivatives(t: Interval) -> (Interval, Interval, Interval) {
    let one = Interval::point(1.0);
    let s = t.powi(2);
    let d1 = one - s;
    let d1 = Interval {
        lo: d1.lo.max(0.0),
        hi: d1.hi.min(1.0),
    };
    let d2 = Interval::point(-2.0) * t * d1;
    let d3 = Interval::point(-2.0) + s * (Interval::point(8.0) - Interval::point(6.0) * s);
    let d3 = Interval {
        lo: d3.lo.max(-2.0),
        hi: d3.hi.min(0.6667),
    };
    (d1, d2, d3)
}

/// atan's derivatives at `x`: `1/(1+x²)`, `−2x/(1+x²)²`, `(6x² − 2)/(1+x²)³`
/// (the first and third clamped to their true ranges `[0, 1]`, `[−2, 1/2]`).
fn atan_derivatives(x: Interval) -> (Interval, Interval, Interval) {
    let one = Interval::point(1.0);
    let p = one + x.powi(2);
    let d1 = one / p;
    let d1 = Interval {
        lo: d1.lo.max(0.0),
        hi: d1.hi.min(1.0),
    };
    let d2 = Interval::point(-2.0) * x / p.powi(2);
    let d3 = (Interval::point(6.0) * x.powi(2) - Interval::point(2.0)) / p.powi(3);
    let d3 = Interval {
        lo: d3.lo.max(-2.0),
        hi: d3.hi.min(0.5),
    };
    (d1, d2, d3)
}

impl Domain for QuadStep<'_> {
    type Val = Q;
    fn constant(&mut self, v: f64) -> Q {
        self.out[0] = v;
        Q::Written
    }
    fn var(&mut self, i: u32) -> Q {
        let (m, r) = mid_rad(self.bx[i as usize]);
        self.out[0] = m;
        self.out[1 + i as usize] = r;
        Q::Written
    }
    fn add(&mut self, a: &Q, b: &Q) -> Q {
        self.add_signed(a, b, 1.0)
    }
    fn sub(&mut self, a: &Q, b: &Q) -> Q {
        self.add_signed(a, b, -1.0)
    }
    fn mul(&mut self, a: &Q, b: &Q) -> Q {
        let ((xa, _), (xb, _)) = (self.form(a), self.form(b));
        let (xb, rb) = if self.same {
            (xa, self.ra)
        } else {
            (xb, self.rb)
        };
        Self::product(self.n, (xa, self.ra), (xb, rb), self.out);
        Q::Written
    }
    fn div(&mut self, a: &Q, b: &Q) -> Q {
        // x / y = x · (1/y)
        let ((xa, _), yb) = (self.form(a), self.form(b));
        let inv = &mut self.spare[..xa.len()];
        inv.fill(0.0);
        if !(reciprocal(self.n, yb, inv) && inv.iter().all(|v| v.is_finite())) {
            return Q::Fallback;
        }
        let ri = (linear_radius(inv, self.n), quadratic_radius(inv, self.n));
        Self::product(self.n, (xa, self.ra), (inv, ri), self.out);
        Q::Written
    }
    fn neg(&mut self, a: &Q) -> Q {
        let (x, _) = self.form(a);
        self.negate(x)
    }
    fn powi(&mut self, a: &Q, k: i32) -> Q {
        if k == 2 {
            let (x, _) = self.form(a);
            Self::product(self.n, (x, self.ra), (x, self.ra), self.out);
            return Q::Written;
        }
        let (c, rr) = self.centre_range(a);
        let kf = |m: i32| Interval::point(f64::from(m));
        let d = Derivatives {
            fc: c.powi(k),
            d1c: kf(k) * c.powi(k - 1),
            d2c: kf(k) * kf(k - 1) * c.powi(k - 2),
            d1: kf(k) * rr.powi(k - 1),
            d3: kf(k) * kf(k - 1) * kf(k - 2) * rr.powi(k - 3),
        };
        self.smooth(a, d, None)
    }
    fn sqrt(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        if !(rr.lo > 0.0) {
            return Q::Fallback;
        }
        let sc = c.sqrt();
        let d = Derivatives {
            fc: sc,
            d1c: Interval::point(0.5) / sc,
            d2c: -(Interval::point(0.25) / (c * sc)),
            d1: Interval::point(0.5) / rr.sqrt(),
            d3: Interval::point(0.375) / (rr.powi(2) * rr.sqrt()),
        };
        self.smooth(a, d, None)
    }
    fn abs(&mut self, a: &Q) -> Q {
        let (x, rr) = self.form(a);
        if rr.lo > 0.0 {
            self.out.copy_from_slice(x);
            Q::Written
        } else if rr.hi < 0.0 {
            self.negate(x)
        } else {
            Q::Fallback
        }
    }
    fn tanh(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        let tc = c.tanh();
        let d = Derivatives::of(tc, tanh_derivatives(tc), tanh_derivatives(rr.tanh()));
        self.smooth_increasing(a, d, &Interval::tanh, &|_, t| tanh_derivatives(t).0)
    }
    fn sin(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        let d = Derivatives {
            fc: c.sin(),
            d1c: c.cos(),
            d2c: -c.sin(),
            d1: rr.cos(),
            d3: -rr.cos(),
        };
        self.smooth(a, d, None)
    }
    fn cos(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        let d = Derivatives {
            fc: c.cos(),
            d1c: -c.sin(),
            d2c: -c.cos(),
            d1: -rr.sin(),
            d3: rr.sin(),
        };
        self.smooth(a, d, None)
    }
    fn exp(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        let ec = c.exp();
        let er = rr.exp();
        let d = Derivatives {
            fc: ec,
            d1c: ec,
            d2c: ec,
            d1: er,
            d3: er,
        };
        self.smooth_increasing(a, d, &Interval::exp, &|_, e| e)
    }
    fn atan(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        let d = Derivatives::of(c.atan(), atan_derivatives(c), atan_derivatives(rr));
        self.smooth_increasing(a, d, &Interval::atan, &|x, _| atan_derivatives(x).0)
    }
    fn log(&mut self, a: &Q) -> Q {
        let (c, rr) = self.centre_range(a);
        if !(rr.lo > 0.0) {
            return Q::Fallback;
        }
        let one = Interval::point(1.0);
        let d = Derivatives {
            fc: c.ln(),
            d1c: one / c,
            d2c: -(one / c.powi(2)),
            d1: one / rr,
            d3: Interval::point(2.0) / rr.powi(3),
        };
        self.smooth(a, d, None)
    }
    fn sign(&mut self, a: &Q) -> Q {
        let (_, rr) = self.form(a);
        if rr.lo > 0.0 {
            self.out[0] = 1.0;
            Q::Written
        } else if rr.hi < 0.0 {
            self.out[0] = -1.0;
            Q::Written
        } else {
            Q::Fallback
        }
    }
}
