//! First-order affine arithmetic over the state box (a Taylor-model-like
//! enclosure): every intermediate value is held as
//! `c + Σ_i g_i ε_i + e·ε_*` with one noise symbol `ε_i ∈ [−1, 1]` per state
//! variable and one accumulated error term `e ≥ 0`.
//!
//! Why: the conditions compute `A z` with `z = Φ(x)` — N correlated functions
//! of n states multiplied by a matrix with large, cancelling entries. Natural
//! interval evaluation treats the `z_j` as independent and overestimates by
//! orders of magnitude (measured: ±0.5 for a true range of ~10⁻³ on a box of
//! width 1/16); the affine form keeps the first-order correlation exactly,
//! leaving a second-order remainder.
//!
//! Soundness: linear operations are exact over the reals up to f64 rounding,
//! and every rounded f64 result `r` adds `|r|·1.2e-16 + 2^-1074` (more than
//! half an ulp) to `e`; sums of error terms are rounded up with `next_up`.
//! Products add `|c1|e2 + |c2|e1 + r1 r2` (`r = Σ|g| + e`); squares use the
//! sign of `(L + E)² ∈ [0, r²]`. A smooth unary `f` is linearised at the
//! centre `c` by the mean-value theorem: `f(x) = f(c) + α(x − c) + (f'(ξ) − α)(x − c)`
//! with `α` the midpoint of an interval enclosure D of `f'` over
//! `[c − r, c + r]` and `|f'(ξ) − α| ≤ rad(D)`; `f(c)` is enclosed by
//! interval evaluation at the point. With refined steps ([`AffineTape::refined`])
//! `tanh`, `exp` and `atan` may instead be written
//! `f(x) = α x + g(x)` with the chord's slope `α` and `g = f − α·id` enclosed
//! piecewise over the range (`chord_unary`), whichever error term is smaller,
//! and products keep the midpoint of their diagonal terms (`ε_i² ∈ [0, 1]`). Where `f'` is unbounded on that range
//! (division or sqrt near 0, `|x|` across 0) the node falls back to its
//! interval enclosure `mid ± rad`; `sign` is the constant ±1 on one side of
//! 0 and falls back to its interval (`[-1, 1]`) across it. Each node's interval is also intersected
//! with the natural interval of the same node (both enclose the same real).

use symbolic::op::{Domain, IntervalBox};
use symbolic::{Graph, Id, Interval, Op, Tape};

/// A compiled affine evaluator for some roots of a graph over `n` state variables.
#[derive(Clone, Debug)]
pub struct AffineTape {
    tape: Tape,
    n: usize,
    refined: bool,
    /// With second-order forms: per slot whether its range is read by a
    /// step or a caller ([`crate::quadratic::ranges_read`]).
    second_order: Option<Vec<bool>>,
}

#[inline]
pub(crate) fn eb(r: f64) -> f64 {
    r.abs() * 1.2e-16 + f64::from_bits(1)
}

#[inline]
pub(crate) fn add_up(a: f64, b: f64) -> f64 {
    (a + b).next_up()
}

#[inline]
pub(crate) fn mul_up(a: f64, b: f64) -> f64 {
    (a * b).next_up()
}

/// Radius of an interval about its midpoint, rounded up.
pub(crate) fn mid_rad(i: Interval) -> (f64, f64) {
    let m = i.mid();
    let r = ((i.hi - m).max(m - i.lo)).next_up();
    (m, r)
}

/// Scratch storage: per slot, `n + 2` numbers `[c, g_0..g_{n-1}, e]`, the
/// form's radius `Σ|g| + e` (rounded up; computed once per slot, read by every
/// use of the slot as an operand) and the slot's interval.
#[derive(Clone, Debug, Default)]
pub struct AffineScratch {
    pub(crate) aff: Vec<f64>,
    pub(crate) rad: Vec<f64>,
    pub(crate) iv: Vec<Interval>,
    pub(crate) natural_nan: bool,
    /// Per slot the second-order form ([`crate::quadratic`]), when the tape evaluates them.
    pub(crate) quad: Vec<f64>,
    /// Per slot of a second-order pass `(Σ|g|, Σ|q|)`, rounded up.
    pub(crate) radii: Vec<(f64, f64)>,
    /// Work space of a second-order step (three forms), so the hot path
    /// does not allocate.
    pub(crate) spare: Vec<f64>,
}

impl AffineTape {
    /// Compile the roots of `g` (variables `0..n` are the state).
    pub fn new(g: &Graph, roots: &[Id], n: usize) -> Self {
        Self::from_tape(Tape::new(g, roots), n)
    }

    /// The affine evaluator of a compiled tape (variables `0..n` are the state).
    pub fn from_tape(tape: Tape, n: usize) -> Self {
        AffineTape {
            tape,
            n,
            refined: false,
            second_order: None,
        }
    }

    /// The same evaluator with refined steps: the chord linearisation of
    /// the increasing smooth unary operations (`tanh`, `exp`, `atan`; see
    /// `chord_unary`), whose error terms are several times smaller than
    /// the mean-value ones on wide arguments, and products that keep their
    /// diagonal terms apart (`mul_diagonal`). Off by default because the
    /// per-box lemma writer states the plain steps. The closed-loop
    /// conditions used it by default before the second-order forms
    /// ([`AffineTape::second_order`]); they still do with
    /// `closed_loop::AffineSteps::Refined`, which the checker tries for older certificates.
    pub fn refined(mut self) -> Self {
        self.refined = true;
        self
    }

    /// The same evaluator in second-order forms ([`crate::quadratic`]):
    /// products keep `L₁L₂` as quadratic coefficients and smooth unary
    /// steps take the least error of a second-order Taylor expansion, the
    /// mean-value step, the chord and a parabola fit; the roots' forms are read projected
    /// to first order. Like the refined steps, only the in-tool checker
    /// re-proves what it proves.
    pub fn second_order(mut self) -> Self {
        self.second_order = Some(crate::quadratic::ranges_read(&self.tape));
        self
    }

    /// Number of instructions.
    pub fn len(&self) -> usize {
        self.tape.len()
    }

    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.tape.is_empty()
    }

    /// Enclosures of the roots over the box `b` (one interval per root).
    pub fn eval(&self, b: &[Interval], s: &mut AffineScratch, out: &mut [Interval]) {
        let n = self.n;
        if let Some(read) = &self.second_order {
            crate::quadratic::eval(&self.tape, read, n, b, s);
            for (o, &sl) in out.iter_mut().zip(self.tape.outputs()) {
                *o = s.iv[sl as usize];
            }
            return;
        }
        let w = n + 2;
        s.aff.clear();
        s.aff.resize(self.tape.len() * w, 0.0);
        s.rad.clear();
        s.iv.clear();
        s.natural_nan = false;
        let mut tmp = vec![0.0; w];
        for (k, ins) in self.tape.instrs().iter().enumerate() {
            let (iv, _, nan) = forward_node(
                ins.op,
                (ins.a, ins.b),
                (k, n, self.refined),
                b,
                (&mut s.aff, &mut s.rad),
                &s.iv,
                &mut tmp,
            );
            s.natural_nan |= nan;
            s.iv.push(iv);
        }
        for (o, &sl) in out.iter_mut().zip(self.tape.outputs()) {
            *o = s.iv[sl as usize];
        }
    }

    /// The linear coefficients `g_0..g_{n−1}` of root `j`'s form after
    /// [`AffineTape::eval`] filled `s` (all 0 where the root fell back to its
    /// interval). `|g_i|` is how much of the root's width state `i`'s side
    /// of the box accounts for (the noise symbols are scaled by the box's
    /// radii), which is what the prover's split rule reads.
    pub fn root_slopes<'s>(&self, s: &'s AffineScratch, j: usize) -> &'s [f64] {
        &self.root_form(s, j)[1..=self.n]
    }

    /// Whether a node's natural interval step (on its operands' enclosures)
    /// had a NaN end in the last [`AffineTape::eval`] into `s`: an
    /// expression undefined on part of the box, where the pass's own
    /// enclosure (which then keeps the affine range) proves nothing by itself.
    pub fn saw_natural_nan(&self, s: &AffineScratch) -> bool {
        s.natural_nan
    }

    /// The second-order form of root `j` ([`crate::quadratic`] layout) after
    /// [`AffineTape::eval`] filled `s`; `None` unless the tape is
    /// [`AffineTape::second_order`].
    pub fn root_quadratic_form<'s>(&self, s: &'s AffineScratch, j: usize) -> Option<&'s [f64]> {
        self.second_order.as_ref()?;
        let w = crate::quadratic::width(self.n);
        let sl = self.tape.outputs()[j] as usize;
        s.quad.get(sl * w..sl * w + w)
    }

    /// The whole form `[c, g_0 … g_{n−1}, e]` of root `j` after
    /// [`AffineTape::eval`] filled `s`.
    pub fn root_form<'s>(&self, s: &'s AffineScratch, j: usize) -> &'s [f64] {
        let w = self.n + 2;
        let sl = self.tape.outputs()[j] as usize;
        &s.aff[sl * w..sl * w + w]
    }
}

/// An upper bound, over the box the forms were computed on, of
/// `a − Σ_j t_j b_j` for affine forms `a`, `b_j` of one pass (they share the
/// noise symbols) and f64 weights `t_j`: the combination's form is built
/// with every rounded product and difference adding its error bound, and
/// its range's upper end is rounded up. NaN when a form is not finite.
pub fn combination_upper(a: &[f64], b: &[&[f64]], t: &[f64]) -> f64 {
    let mut hi = 0.0;
    let err = combine_forms(a, b, t, |k, v| {
        hi = if k == 0 { v } else { add_up(hi, v.abs()) };
    });
    let r = add_up(hi, err);
    if r.is_finite() {
        r
    } else {
        f64::NAN
    }
}

/// The coefficients of `a − Σ_j t_j b_j` for forms of one layout (first or
/// second order: the last entry is the error term), handed to `coefficient`
/// as `(k, value)` for every entry but the last, in order; returns the
/// combination's error term, rounded up: `a`'s and the `|t_j|`-scaled `b_j`'s
/// plus a bound of every rounded product and difference. Shared by both
/// orders' `combination_upper`, which differ only in how they bound the
/// range of the result.
pub(crate) fn combine_forms(
    a: &[f64],
    b: &[&[f64]],
    t: &[f64],
    mut coefficient: impl FnMut(usize, f64),
) -> f64 {
    let e = a.len() - 1;
    let mut err = a[e];
    for (bj, &tj) in b.iter().zip(t) {
        err = add_up(err, mul_up(tj.abs(), bj[e]));
    }
    for k in 0..e {
        let mut v = a[k];
        for (bj, &tj) in b.iter().zip(t) {
            let p = tj * bj[k];
            let d = v - p;
            err = add_up(err, add_up(eb(p), eb(d)));
            v = d;
        }
        coefficient(k, v);
    }
    err
}

/// The least upper bound [`combination_upper`] gives, over the box the forms
/// were computed on, of `a − Σ_j t_j b_j` for multipliers `t` with
/// `‖t‖₂ ≤ t_max` (the caller's `ū`, so the result bounds `a − ū‖b‖₂` by
/// Cauchy–Schwarz), found by exact line searches.
///
/// Why: the bound along b's direction at the box's centre (`t = ū b(c)/‖b(c)‖`)
/// is poor where b is small or turns across the box, which is next to the
/// set `b = 0`, i.e. near the origin where the margins are second order;
/// there a shorter multiplier can cancel the first-order slopes of `a`
/// against those of `b`, which neither `a < 0` (`t = 0`) nor the centre
/// direction does. The bound is convex and piecewise linear in `t`: along a
/// line it is least at a kink (where one slope `a_k − t·b_k` or one `t_j`
/// changes sign) or at an end, so a line search evaluates those points. One
/// input: one line, the exact least bound. More inputs: the line along b's
/// centre direction, then two sweeps of one line per coordinate; every
/// point tried is a sound bound, so the search need not find the optimum.
/// Points whose computed norm exceeds `t_max·(1 − 10⁻¹³)` are skipped (f64
/// norms are within 10⁻¹⁵ of the real one). NaN when no point gave a finite
/// bound.
pub fn best_multiplier_upper(a: &[f64], b: &[&[f64]], t_max: f64) -> f64 {
    best_multiplier(a, b, t_max).0
}

/// [`best_multiplier_upper`]'s bound with the multipliers that gave it (all
/// 0 when no point gave a finite bound).
pub fn best_multiplier(a: &[f64], b: &[&[f64]], t_max: f64) -> (f64, Vec<f64>) {
    let m = b.len();
    let reach = t_max * (1.0 - 1e-12);
    let cap = t_max * (1.0 - 1e-13);
    let mut best = (f64::NAN, vec![0.0; m]);
    let mut t = vec![0.0; m];
    let mut v = vec![0.0; m];
    let centre_norm = b.iter().map(|f| f[0] * f[0]).sum::<f64>().sqrt();
    if m > 1 && centre_norm > 0.0 && centre_norm.is_finite() {
        for (vj, f) in v.iter_mut().zip(b) {
            *vj = f[0] / centre_norm;
        }
        line_search(a, b, (&t, &v), (-reach, reach), cap, &mut best);
        t.clone_from(&best.1);
    }
    let sweeps = if m == 1 { 1 } else { 2 };
    for _ in 0..sweeps {
        for j in 0..m {
            let rest: f64 = (0..m).filter(|&i| i != j).map(|i| t[i] * t[i]).sum();
            let half = (reach * reach - rest).max(0.0).sqrt();
            v.fill(0.0);
            v[j] = 1.0;
            line_search(a, b, (&t, &v), (-half - t[j], half - t[j]), cap, &mut best);
            if best.0.is_finite() {
                t.clone_from(&best.1);
            }
        }
    }
    best
}

/// The least [`combination_upper`] of `a − (t0 + s·v)·b` over the kinks and
/// the ends of `s ∈ [lo, hi]`, folded into `best` (bound, multipliers).
fn line_search(
    a: &[f64],
    b: &[&[f64]],
    (t0, v): (&[f64], &[f64]),
    (lo, hi): (f64, f64),
    cap: f64,
    best: &mut (f64, Vec<f64>),
) {
    let e = a.len() - 1;
    let mut kinks = vec![lo, hi];
    for k in 1..e {
        let along: f64 = b.iter().zip(v).map(|(f, vj)| vj * f[k]).sum();
        let rest: f64 = a[k] - b.iter().zip(t0).map(|(f, tj)| tj * f[k]).sum::<f64>();
        if along != 0.0 {
            kinks.push(rest / along);
        }
    }
    for (tj, vj) in t0.iter().zip(v) {
        if *vj != 0.0 {
            kinks.push(-tj / vj);
        }
    }
    let mut t = vec![0.0; v.len()];
    for s in kinks {
        if !(s >= lo && s <= hi) {
            continue;
        }
        for ((ti, t0i), vi) in t.iter_mut().zip(t0).zip(v) {
            *ti = t0i + s * vi;
        }
        if t.iter().map(|x| x * x).sum::<f64>().sqrt() > cap {
            continue;
        }
        let u = combination_upper(a, b, &t);
        if u < best.0 || (best.0.is_nan() && u.is_finite()) {
            best.0 = u;
            best.1.clone_from(&t);
        }
    }
}

/// One instruction `k` of the affine pass over the box `b` (shared by
/// [`AffineTape::eval`] and [`node_forms`], so the lemma writer sees exactly
/// the prover's arithmetic): writes node k's form into `aff[k·w..(k+1)·w]`
/// (and `tmp`) and pushes its radius onto `rad`, falls back to the natural
/// interval when the form is not finite, and returns the node's interval
/// (natural ∩ form range) and whether it fell back. `ivs` and `rad` hold the
/// intervals and radii of nodes `0..k`.
#[allow(clippy::too_many_arguments)]
fn forward_node(
    op: Op,
    (ia, ib): (u32, u32),
    (k, n, refined): (usize, usize, bool),
    b: &[Interval],
    (aff, rad): (&mut [f64], &mut Vec<f64>),
    ivs: &[Interval],
    tmp: &mut [f64],
) -> (Interval, bool, bool) {
    let w = n + 2;
    let (ia, ib) = (ia as usize, ib as usize);
    let iva = ivs.get(ia).copied().unwrap_or(Interval::ENTIRE);
    let ivb = ivs.get(ib).copied().unwrap_or(Interval::ENTIRE);
    let nat = op.apply(&mut IntervalBox(b), &[iva, ivb]);
    tmp.iter_mut().for_each(|v| *v = 0.0);
    let ok = {
        let (done, _) = aff.split_at(k * w);
        let xa = if op.arity() >= 1 {
            &done[ia * w..ia * w + w]
        } else {
            &[][..]
        };
        let xb = if op.arity() >= 2 {
            &done[ib * w..ib * w + w]
        } else {
            &[][..]
        };
        let ra = rad.get(ia).copied().unwrap_or(f64::NAN);
        let rb = rad.get(ib).copied().unwrap_or(f64::NAN);
        step(op, (n, refined), (xa, ra), (xb, rb), ia == ib, b, tmp)
    };
    let finite = ok && tmp.iter().all(|v| v.is_finite());
    if !finite {
        interval_mode(nat, tmp);
    }
    let r = radius(tmp);
    let iv = intersect(nat, range_with(tmp, r));
    aff[k * w..k * w + w].copy_from_slice(tmp);
    rad.push(r);
    (iv, !finite, nat.lo.is_nan() || nat.hi.is_nan())
}

pub(crate) fn intersect(a: Interval, b: Interval) -> Interval {
    let lo = a.lo.max(b.lo);
    let hi = a.hi.min(b.hi);
    if lo <= hi {
        Interval { lo, hi }
    } else if a.lo.is_nan() || a.hi.is_nan() {
        b
    } else {
        a
    }
}

/// Interval enclosure of an affine form: `c ± (Σ|g| + e)`, outward rounded.
fn range(x: &[f64]) -> Interval {
    range_with(x, radius(x))
}

/// [`range`] with the form's [`radius`] `r` already computed.
fn range_with(x: &[f64], r: f64) -> Interval {
    if !r.is_finite() || !x[0].is_finite() {
        return Interval::ENTIRE;
    }
    Interval {
        lo: (x[0] - r).next_down(),
        hi: (x[0] + r).next_up(),
    }
}

/// `Σ|g_i| + e`, rounded up.
pub(crate) fn radius(x: &[f64]) -> f64 {
    let n = x.len() - 2;
    let mut r = x[n + 1];
    for &g in &x[1..=n] {
        r = add_up(r, g.abs());
    }
    r
}

/// The form `mid ± rad` of an interval (unbounded: `0 ± ∞`).
pub(crate) fn interval_mode(iv: Interval, out: &mut [f64]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    let e = out.len() - 1;
    if iv.is_bounded() {
        let (m, r) = mid_rad(iv);
        out[0] = m;
        out[e] = r;
    } else {
        out[e] = f64::INFINITY;
    }
}

/// One affine operation; returns false to request the interval fallback.
#[inline]
fn step(
    op: Op,
    (n, refined): (usize, bool),
    (xa, ra): (&[f64], f64),
    (xb, rb): (&[f64], f64),
    same: bool,
    bx: &[Interval],
    out: &mut [f64],
) -> bool {
    let mut dom = AffineStep {
        n,
        refined,
        xa,
        xb,
        ra,
        rb,
        same,
        bx,
        out,
    };
    matches!(op.apply(&mut dom, &[Form::A, Form::B]), Form::Written)
}

/// A form in one [`AffineStep`]: an operand, or the step's result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Form {
    /// The first operand's form.
    A,
    /// The second operand's form.
    B,
    /// The result, written to the step's output.
    Written,
    /// No affine form: the node falls back to its interval enclosure.
    Fallback,
}

/// One instruction of the affine pass as a domain: the operands' forms
/// `xa`, `xb` over `n` noise symbols (`same`: both are one node) are given,
/// each method writes the result form to `out`. `ra`, `rb` are the
/// operands' radii ([`radius`], computed when their nodes were).
struct AffineStep<'a> {
    n: usize,
    refined: bool,
    xa: &'a [f64],
    xb: &'a [f64],
    ra: f64,
    rb: f64,
    same: bool,
    bx: &'a [Interval],
    out: &'a mut [f64],
}

impl<'a> AffineStep<'a> {
    /// The operand form `f` names.
    #[inline]
    fn form(&self, f: &Form) -> &'a [f64] {
        match f {
            Form::A => self.xa,
            Form::B => self.xb,
            Form::Written | Form::Fallback => &[],
        }
    }

    /// The radius of the operand form `f` names.
    #[inline]
    fn radius_of(&self, f: &Form) -> f64 {
        match f {
            Form::A => self.ra,
            Form::B => self.rb,
            Form::Written | Form::Fallback => f64::NAN,
        }
    }

    /// The range of the operand form `f` names ([`range`] without summing
    /// its radius again).
    #[inline]
    fn range_of(&self, f: &Form) -> Interval {
        range_with(self.form(f), self.radius_of(f))
    }

    #[inline]
    fn done(ok: bool) -> Form {
        if ok {
            Form::Written
        } else {
            Form::Fallback
        }
    }

    /// `x + sg·y` (sg = ±1: exact), each rounded coefficient's error added.
    #[inline]
    fn add_signed(&mut self, a: &Form, b: &Form, sg: f64) -> Form {
        let (n, xa, xb) = (self.n, self.form(a), self.form(b));
        let e = n + 1;
        let out = &mut *self.out;
        let mut err = add_up(xa[e], xb[e]);
        for j in 0..=n {
            let v = xa[j] + sg * xb[j];
            err = add_up(err, eb(v));
            out[j] = v;
        }
        out[e] = err;
        Form::Written
    }

    /// `-x` (exact; the error term is kept).
    #[inline]
    fn negate(&mut self, x: &[f64]) -> Form {
        let e = self.n + 1;
        for (o, &v) in self.out[..e].iter_mut().zip(&x[..e]) {
            *o = -v;
        }
        self.out[e] = x[e];
        Form::Written
    }

    /// A smooth unary `f` of the operand `a` with `f(c)` enclosed by `fc` and `f'` by `d`.
    #[inline]
    fn smooth(&mut self, a: &Form, fc: Interval, d: Interval) -> Form {
        let (x, r) = (self.form(a), self.radius_of(a));
        Self::done(unary(self.n, (x, r), fc, d, self.out))
    }

    /// [`AffineStep::smooth`] for an increasing `f` given by its interval
    /// extension `f` and its derivative `fp(x, f(x))` over a range `x` on
    /// which `f` ranges over `f(x)` (tanh′ = 1 − tanh², exp′ = exp read
    /// from f's range, so the chord's pieces cost no extra libm calls): with
    /// refined steps the lesser of the mean-value and the chord linearisation
    /// ([`chord_unary`]), else the mean-value one.
    #[inline]
    fn smooth_increasing(
        &mut self,
        a: &Form,
        f: impl Fn(Interval) -> Interval,
        fp: impl Fn(Interval, Interval) -> Interval,
    ) -> Form {
        let (x, r) = (self.form(a), self.radius_of(a));
        let range = self.range_of(a);
        let fc = f(Interval::point(x[0]));
        let d = fp(range, f(range));
        if !self.refined {
            return Self::done(unary(self.n, (x, r), fc, d, self.out));
        }
        Self::done(chord_unary(
            self.n,
            (x, r),
            range,
            (fc, d),
            SmoothOp { f: &f, fp: &fp },
            self.out,
        ))
    }
}

impl Domain for AffineStep<'_> {
    type Val = Form;
    #[inline]
    fn constant(&mut self, v: f64) -> Form {
        self.out[0] = v;
        Form::Written
    }
    #[inline]
    fn var(&mut self, i: u32) -> Form {
        let (m, r) = mid_rad(self.bx[i as usize]);
        self.out[0] = m;
        self.out[1 + i as usize] = r;
        Form::Written
    }
    #[inline]
    fn add(&mut self, a: &Form, b: &Form) -> Form {
        self.add_signed(a, b, 1.0)
    }
    #[inline]
    fn sub(&mut self, a: &Form, b: &Form) -> Form {
        self.add_signed(a, b, -1.0)
    }
    #[inline]
    fn mul(&mut self, a: &Form, b: &Form) -> Form {
        let (xa, xb) = (self.form(a), self.form(b));
        if self.same {
            square(self.n, (xa, self.ra), self.out);
        } else if self.refined {
            mul_diagonal(self.n, (xa, self.ra), (xb, self.rb), self.out);
        } else {
            mul(self.n, (xa, self.ra), (xb, self.rb), self.out);
        }
        Form::Written
    }
    #[inline]
    fn div(&mut self, a: &Form, b: &Form) -> Form {
        // x / y = x · (1/y)
        let (n, xa, xb) = (self.n, self.form(a), self.form(b));
        let mut r = vec![0.0; n + 2];
        let ry = self.radius_of(b);
        let y = Interval {
            lo: (xb[0] - ry).next_down(),
            hi: (xb[0] + ry).next_up(),
        };
        if !(y.lo > 0.0 || y.hi < 0.0) {
            return Form::Fallback;
        }
        let one = Interval::point(1.0);
        let d = -(one / (y * y));
        if !unary(n, (xb, ry), one / Interval::point(xb[0]), d, &mut r) {
            return Form::Fallback;
        }
        let rr = radius(&r);
        mul(n, (xa, self.radius_of(a)), (&r, rr), self.out);
        Form::Written
    }
    #[inline]
    fn neg(&mut self, a: &Form) -> Form {
        let x = self.form(a);
        self.negate(x)
    }
    #[inline]
    fn powi(&mut self, a: &Form, k: i32) -> Form {
        let xa = self.form(a);
        if k == 2 {
            square(self.n, (xa, self.radius_of(a)), self.out);
            return Form::Written;
        }
        let x = self.range_of(a);
        let d = Interval::point(k as f64) * x.powi(k - 1);
        self.smooth(a, Interval::point(xa[0]).powi(k), d)
    }
    #[inline]
    fn sqrt(&mut self, a: &Form) -> Form {
        let xa = self.form(a);
        let x = self.range_of(a);
        if !(x.lo > 0.0) {
            return Form::Fallback;
        }
        let d = Interval::point(0.5) / x.sqrt();
        self.smooth(a, Interval::point(xa[0]).sqrt(), d)
    }
    #[inline]
    fn abs(&mut self, a: &Form) -> Form {
        let xa = self.form(a);
        let x = self.range_of(a);
        if x.lo > 0.0 {
            self.out.copy_from_slice(xa);
            Form::Written
        } else if x.hi < 0.0 {
            self.negate(xa)
        } else {
            Form::Fallback
        }
    }
    #[inline]
    fn tanh(&mut self, a: &Form) -> Form {
        self.smooth_increasing(a, Interval::tanh, |_, t| {
            let d = Interval::point(1.0) - t * t;
            Interval {
                lo: d.lo.max(0.0),
                hi: d.hi.min(1.0),
            }
        })
    }
    #[inline]
    fn sin(&mut self, a: &Form) -> Form {
        // the mean-value step only: the chord brought nothing measurable on
        // the plants' angles (pendulum, cart-pole fixtures) and costs trig
        // evaluations per piece
        let xa = self.form(a);
        self.smooth(a, Interval::point(xa[0]).sin(), self.range_of(a).cos())
    }
    #[inline]
    fn cos(&mut self, a: &Form) -> Form {
        let xa = self.form(a);
        self.smooth(a, Interval::point(xa[0]).cos(), -self.range_of(a).sin())
    }
    #[inline]
    fn exp(&mut self, a: &Form) -> Form {
        self.smooth_increasing(a, Interval::exp, |_, e| e)
    }
    #[inline]
    fn atan(&mut self, a: &Form) -> Form {
        self.smooth_increasing(a, Interval::atan, |x, _| {
            let one = Interval::point(1.0);
            let d = one / (one + x.powi(2));
            Interval {
                lo: d.lo.max(0.0),
                hi: d.hi.min(1.0),
            }
        })
    }
    #[inline]
    fn log(&mut self, a: &Form) -> Form {
        let xa = self.form(a);
        let x = self.range_of(a);
        if !(x.lo > 0.0) {
            return Form::Fallback;
        }
        let d = Interval::point(1.0) / x;
        self.smooth(a, Interval::point(xa[0]).ln(), d)
    }
    #[inline]
    fn sign(&mut self, a: &Form) -> Form {
        // a constant form where the argument is on one side of 0, else the
        // interval fallback (the natural enclosure, `[-1, 1]` across 0)
        let x = self.range_of(a);
        if x.lo > 0.0 {
            self.out[0] = 1.0;
            Form::Written
        } else if x.hi < 0.0 {
            self.out[0] = -1.0;
            Form::Written
        } else {
            Form::Fallback
        }
    }
}

/// `f(x)` from `f(c)` (enclosed by `fc`) and an enclosure `d` of `f'` over `[c − r, c + r]`.
fn unary(n: usize, (x, r): (&[f64], f64), fc: Interval, d: Interval, out: &mut [f64]) -> bool {
    if !fc.is_bounded() || !d.is_bounded() {
        return false;
    }
    let e = n + 1;
    let (c, rc) = mid_rad(fc);
    let (alpha, delta) = mid_rad(d);
    out[0] = c;
    let mut err = add_up(rc, mul_up(delta, r));
    err = add_up(err, mul_up(alpha.abs(), x[e]));
    for j in 1..=n {
        let v = alpha * x[j];
        err = add_up(err, eb(v));
        out[j] = v;
    }
    out[e] = err;
    true
}

/// An increasing smooth unary operation for [`chord_unary`]: the interval
/// extension of `f` and of its derivative `fp(x, f(x))`.
#[derive(Clone, Copy)]
pub(crate) struct SmoothOp<'f> {
    pub(crate) f: &'f dyn Fn(Interval) -> Interval,
    pub(crate) fp: &'f dyn Fn(Interval, Interval) -> Interval,
}

/// Pieces of the argument's range on which [`chord_unary`] encloses the residual.
const CHORD_PIECES: usize = 4;

/// The chord linearisation of an increasing smooth unary `f` (`op`) of the form `x` (radius `r`, range `range`): `f(x) =
/// α·x + g(x)` with `α` the slope of the chord over the range and `g = f −
/// α·id` enclosed over the range by the hull, over [`CHORD_PIECES`] equal
/// pieces, of the natural enclosure ∩ the mean-value form at the piece's
/// midpoint. Every `α` is sound (the enclosure of `g` is), the chord's is
/// the least-error slope of a convex or concave `f`. The mean-value step
/// (`fc`, `d`: [`unary`]) is computed too, and the form with the smaller
/// error term is kept, so the result is never worse than [`unary`]'s.
fn chord_unary(
    n: usize,
    (x, r): (&[f64], f64),
    range: Interval,
    (fc, d): (Interval, Interval),
    op: SmoothOp<'_>,
    out: &mut [f64],
) -> bool {
    let mv = unary(n, (x, r), fc, d, out);
    let e = n + 1;
    let Some((alpha, g)) = chord_residual(range, &op) else {
        return mv;
    };
    let (gc, gr) = mid_rad(g);
    let mut err = add_up(gr, mul_up(alpha.abs(), x[e]));
    let c = alpha * x[0];
    let c0 = c + gc;
    err = add_up(err, add_up(eb(c), eb(c0)));
    for &xj in &x[1..=n] {
        err = add_up(err, eb(alpha * xj));
    }
    if mv && !(err < out[e]) {
        return true;
    }
    out[0] = c0;
    for j in 1..=n {
        out[j] = alpha * x[j];
    }
    out[e] = err;
    true
}

/// The chord of an increasing smooth unary `op` over `range`: its slope `α`
/// and an enclosure of `f − α·id` over the range, the hull over
/// [`CHORD_PIECES`] equal pieces of the natural enclosure ∩ the mean-value
/// form at the piece's midpoint. `None` on an unbounded or point range, or
/// where an enclosure is not finite.
pub(crate) fn chord_residual(range: Interval, op: &SmoothOp<'_>) -> Option<(f64, Interval)> {
    let SmoothOp { f, fp } = *op;
    if !range.is_bounded() || !(range.hi > range.lo) {
        return None;
    }
    let (l, u) = (range.lo, range.hi);
    let (fl, fu) = (f(Interval::point(l)), f(Interval::point(u)));
    let alpha = (fu.mid() - fl.mid()) / (u - l);
    if !alpha.is_finite() {
        return None;
    }
    let ai = Interval::point(alpha);
    let mut g = Interval {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
    };
    let (mut lo, mut f_lo) = (l, fl);
    for i in 1..=CHORD_PIECES {
        let (hi, f_hi) = if i == CHORD_PIECES {
            (u, fu)
        } else {
            let hi = l + (u - l) * (i as f64 / CHORD_PIECES as f64);
            (hi, f(Interval::point(hi)))
        };
        let piece = Interval { lo, hi };
        let m = 0.5 * (lo + hi);
        let mp = Interval::point(m);
        let at_m = f(mp) - ai * mp;
        // f is increasing: its range on the piece is spanned by its values
        // at the ends (computed once per boundary)
        let f_piece = Interval {
            lo: f_lo.lo,
            hi: f_hi.hi,
        };
        let slope = fp(piece, f_piece) - ai;
        let mean_value = at_m + slope * (piece - mp);
        let natural = f_piece - ai * piece;
        let gi = Interval {
            lo: mean_value.lo.max(natural.lo),
            hi: mean_value.hi.min(natural.hi),
        };
        if !(gi.lo <= gi.hi) {
            return None;
        }
        g = Interval {
            lo: g.lo.min(gi.lo),
            hi: g.hi.max(gi.hi),
        };
        (lo, f_lo) = (hi, f_hi);
    }
    g.is_bounded().then_some((alpha, g))
}

/// The linear coefficients `c₁h_j + c₂g_j` of a product of the forms `x`,
/// `y` written to `out[1..=n]`; returns `err` plus their rounding errors.
fn product_slopes(n: usize, x: &[f64], y: &[f64], mut err: f64, out: &mut [f64]) -> f64 {
    let (c1, c2) = (x[0], y[0]);
    for j in 1..=n {
        let t1 = c1 * y[j];
        let t2 = c2 * x[j];
        let v = t1 + t2;
        err = add_up(err, add_up(add_up(eb(t1), eb(t2)), eb(v)));
        out[j] = v;
    }
    err
}

fn mul(n: usize, (x, r1): (&[f64], f64), (y, r2): (&[f64], f64), out: &mut [f64]) {
    let e = n + 1;
    let (c1, c2) = (x[0], y[0]);
    let c = c1 * c2;
    out[0] = c;
    let mut err = product_slopes(n, x, y, eb(c), out);
    err = add_up(err, mul_up(c1.abs(), y[e]));
    err = add_up(err, mul_up(c2.abs(), x[e]));
    err = add_up(err, mul_up(r1, r2));
    out[e] = err;
}

/// [`mul`] with the product's diagonal terms kept apart: of `L₁L₂ = Σ_i g_i
/// h_i ε_i² + Σ_{i≠j} g_i h_j ε_i ε_j`, the diagonal lies in `[Σ min(0, g_i
/// h_i), Σ max(0, g_i h_i)]` because `ε_i² ∈ [0, 1]`, so its midpoint `½Σ g_i
/// h_i` moves into the centre and the error term is `r₁r₂ − ½Σ|g_i h_i|`
/// instead of `r₁r₂` (the off-diagonal and error products are bounded as in
/// [`mul`]). The sum of `|g_i h_i|` is taken rounded down, the shift's
/// rounding is added to the error.
fn mul_diagonal(n: usize, (x, r1): (&[f64], f64), (y, r2): (&[f64], f64), out: &mut [f64]) {
    let e = n + 1;
    let (c1, c2) = (x[0], y[0]);
    let mut err = product_slopes(n, x, y, 0.0, out);
    let (mut diag, mut diag_abs) = (0.0f64, 0.0f64);
    for (&g, &h) in x[1..=n].iter().zip(&y[1..=n]) {
        let p = g * h;
        diag += p;
        diag_abs += p.abs();
    }
    // n rounded products and n rounded sums: the computed Σ g_i h_i is within
    // 2n·1.2e-16·Σ|g_i h_i| of the real one (a priori bound, taken with
    // margin), plus n·2^-1074 for products that underflow; the computed
    // Σ|g_i h_i| within the same relative amount, so the lower bound below
    let rel = 2.4e-16 * (n as f64 + 1.0);
    let diag_err = add_up(
        mul_up(diag_abs, rel * 1.01),
        f64::from_bits(1) * (n as f64 + 1.0),
    );
    let diag_abs_lo = (diag_abs * (1.0 - rel)).max(0.0);
    let c = c1 * c2;
    let c_all = c + 0.5 * diag;
    err = add_up(err, add_up(add_up(eb(c), eb(c_all)), diag_err));
    out[0] = c_all;
    err = add_up(err, mul_up(c1.abs(), y[e]));
    err = add_up(err, mul_up(c2.abs(), x[e]));
    let quadratic = (mul_up(r1, r2) - 0.5 * diag_abs_lo).next_up().max(0.0);
    err = add_up(err, quadratic);
    out[e] = err;
}

fn square(n: usize, (x, r1): (&[f64], f64), out: &mut [f64]) {
    let e = n + 1;
    let c1 = x[0];
    // (L + E)² ∈ [0, r1²]: centre h ≥ r1²/2, half-width h
    let h = (mul_up(r1, r1) * 0.5).next_up();
    let cc = c1 * c1;
    let c = cc + h;
    let mut err = add_up(add_up(eb(cc), eb(c)), h);
    out[0] = c;
    for j in 1..=n {
        let v = (2.0 * c1) * x[j];
        err = add_up(err, eb(v));
        out[j] = v;
    }
    err = add_up(err, mul_up((2.0 * c1).abs(), x[e]));
    out[e] = err;
}

/// The affine form of one graph node over a box, as the prover computes it
/// (exported for the external per-box re-check, [`crate::solver::lemmas`]).
#[derive(Clone, Debug, PartialEq)]
pub struct NodeForm {
    /// The graph node.
    pub id: Id,
    /// `[c, g_0, …, g_{n−1}, e]`: the value is `c + Σ g_i ε_i + η` with
    /// `ε_i = (x_i − m_i)/r_i ∈ [−1, 1]` and `|η| ≤ e`.
    pub form: Vec<f64>,
    /// True if the node fell back to its interval enclosure `mid ± rad`
    /// (that enclosure depends on the intersected intervals of the children).
    pub fallback: bool,
    /// The node's interval (natural interval ∩ range of the form), as the prover keeps it.
    pub interval: Interval,
}

/// The affine forms of every node reachable from `roots` over the box `b`,
/// children first, computed by exactly the arithmetic of [`AffineTape::eval`].
pub fn node_forms(g: &Graph, roots: &[Id], b: &[Interval]) -> Vec<NodeForm> {
    let n = b.len();
    let tape = AffineTape::new(g, roots, n);
    let ids = g.reachable(roots);
    let w = n + 2;
    let mut aff = vec![0.0; tape.len() * w];
    let mut rad = Vec::with_capacity(tape.len());
    let mut ivs: Vec<Interval> = Vec::with_capacity(tape.len());
    let mut out = Vec::with_capacity(tape.len());
    let mut tmp = vec![0.0; w];
    for (k, ins) in tape.tape.instrs().iter().enumerate() {
        let (iv, fallback, _) = forward_node(
            ins.op,
            (ins.a, ins.b),
            (k, n, false),
            b,
            (&mut aff, &mut rad),
            &ivs,
            &mut tmp,
        );
        ivs.push(iv);
        out.push(NodeForm {
            id: ids[k],
            form: tmp.clone(),
            fallback,
            interval: iv,
        });
    }
    out
}

/// Interval enclosure `c ± (Σ|g| + e)` of an affine form, outward rounded
/// (the range the prover uses).
pub fn form_range(x: &[f64]) -> Interval {
    range(x)
}

/// The range of the noise symbol of a side `b` (`x = m + r ε`, as
/// [`AffineTape::eval`] builds it) over its part `sub`, rounded outward and
/// clamped to `[−1, 1]` (all of it when the side has no width).
pub fn noise_range(b: Interval, sub: Interval) -> (f64, f64) {
    let (m, r) = mid_rad(b);
    if !(r > 0.0 && r.is_finite()) {
        return (-1.0, 1.0);
    }
    let lo = ((sub.lo - m).next_down() / r).next_down();
    let hi = ((sub.hi - m).next_up() / r).next_up();
    (lo.max(-1.0), hi.min(1.0))
}

/// The centre and radius (rounded up) of an interval, as the affine step uses them.
pub fn centre_radius(i: Interval) -> (f64, f64) {
    mid_rad(i)
}

/// One affine operation of the prover's arithmetic on the operand forms
/// `xa`, `xb` (`[c, g_0 … g_{n−1}, e]`; `same`: the two operands are one
/// node) over the box `bx`, written to `out`. Returns false where the prover
/// falls back to an interval enclosure (no affine form). For re-evaluations
/// that must reproduce the prover's rounding behaviour ([`crate::solver`]).
pub fn step_form(
    op: Op,
    xa: &[f64],
    xb: &[f64],
    same: bool,
    bx: &[Interval],
    out: &mut [f64],
) -> bool {
    out.iter_mut().for_each(|v| *v = 0.0);
    let radius_of = |x: &[f64]| if x.len() >= 2 { radius(x) } else { f64::NAN };
    step(
        op,
        (bx.len(), false),
        (xa, radius_of(xa)),
        (xb, radius_of(xb)),
        same,
        bx,
        out,
    ) && out.iter().all(|v| v.is_finite())
}

/// The pieces of the affine tanh step on an argument form `x`: the argument's
/// range `R`, `t = tanh(R)`, the enclosure `fc` of `tanh(c)` at the centre,
/// and `α ± δ` enclosing `tanh' = 1 − tanh²` over `R`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TanhStep {
    /// Range of the argument form.
    pub range: Interval,
    /// `tanh` of that range (outward rounded).
    pub t: Interval,
    /// Enclosure of `tanh(c)`.
    pub fc: Interval,
    /// Midpoint of the derivative enclosure.
    pub alpha: f64,
    /// Its radius (rounded up).
    pub delta: f64,
}

/// The tanh step's pieces for the argument form `x` (same arithmetic as the prover's step).
pub fn tanh_step(x: &[f64]) -> TanhStep {
    let r = range(x);
    let t = r.tanh();
    let d = Interval::point(1.0) - t * t;
    let d = Interval {
        lo: d.lo.max(0.0),
        hi: d.hi.min(1.0),
    };
    let (alpha, delta) = mid_rad(d);
    TanhStep {
        range: r,
        t,
        fc: Interval::point(x[0]).tanh(),
        alpha,
        delta,
    }
}
