//! The closed-loop conditions as compiled tapes: W, its gradient, k, Ẇ and
//! the lifted decrease, with their enclosures over a box.

use super::*;
use crate::affine::{best_multiplier, combination_upper};

/// The compiled closed-loop conditions of a model on a plant.
#[derive(Clone, Debug)]
pub struct ClosedLoopConditions {
    /// State dimension n.
    pub n: usize,
    /// The deployed law.
    pub law: ControlLaw,
    /// The IR: the artifact's (built from the simplified a, b) or the raw one.
    pub ir: ClosedLoopIr,
    /// Tape of the [`CL_NUM`] roots.
    pub value_tape: Tape,
    /// Affine evaluator of the roots.
    pub affine_tape: AffineTape,
    /// Tape of W alone (faces, sampling).
    pub w_tape: Tape,
    /// Affine evaluator of W alone.
    pub w_affine: AffineTape,
    /// Tape of the controller in the stable and direct forms (2·m outputs) and the lifted a.
    pub control_tape: Tape,
    /// How [`ClosedLoopConditions::enclose_with`] tightens the upper bound
    /// of `a − ū‖b‖` beyond the root's own forms ([`NormBound::BestMultiplier`]
    /// by default; the others for the checker's second try and the baselines
    /// of `koopcert verify --bench`).
    pub norm_bound: NormBound,
    /// Tape of the plant's domain conditions' arguments (`ClosedLoopIr::domain`),
    /// with what each needs; `None` when the plant has none.
    pub domain_tape: Option<(Tape, Vec<Definedness>)>,
}

/// The extra upper bound of the decrease root `a − ū‖b‖₂` from the affine
/// forms of `a` and the `b_j` (`ū‖b‖ ≥ t·b` for every `‖t‖ ≤ ū`), each a
/// sound bound on its own; the root's own enclosure is always kept too.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NormBound {
    /// None: the root's own natural ∩ affine enclosure only.
    Own,
    /// `t` along b at the box's centre (session 17):
    /// [`ClosedLoopConditions::norm_upper_along_centre`].
    AlongCentre,
    /// The least bound over `‖t‖ ≤ ū` by line searches (the default):
    /// [`ClosedLoopConditions::norm_upper_best_multiplier`].
    BestMultiplier,
}

/// Enclosures of the closed-loop roots on a box, with the argument that gave each upper bound.
#[derive(Clone, Copy, Debug)]
pub struct Enclosure {
    /// Natural ∩ affine enclosure per root.
    pub iv: [Interval; CL_NUM],
    /// The argument whose upper bound is `iv[k].hi`.
    pub arg: [Argument; CL_NUM],
}

impl Enclosure {
    /// The enclosure of a box on which only W was enclosed (`w`): `−W` from
    /// it, every other root unknown.
    pub fn of_w(w: Interval) -> Self {
        let mut iv = [Interval::ENTIRE; CL_NUM];
        iv[CL_W] = w;
        iv[CL_NEG_W] = -w;
        Enclosure {
            iv,
            arg: [Argument::Interval; CL_NUM],
        }
    }
}

/// Intersection of two enclosures of the same real set. A NaN end point in
/// either (an expression undefined somewhere on the box, e.g. a square root
/// of a negative enclosure) makes the result NaN, which proves nothing.
pub(super) fn meet(a: Interval, b: Interval) -> Interval {
    if a.lo.is_nan() || a.hi.is_nan() || b.lo.is_nan() || b.hi.is_nan() {
        return Interval {
            lo: f64::NAN,
            hi: f64::NAN,
        };
    }
    Interval {
        lo: a.lo.max(b.lo),
        hi: a.hi.min(b.hi),
    }
}

/// Which arithmetic the affine evaluators of the closed-loop conditions use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AffineSteps {
    /// The plain first-order steps the lifted prover uses (certificates
    /// before session 19; the baselines of `koopcert verify --bench`).
    Plain,
    /// First order with the refined steps ([`AffineTape::refined`]: chord
    /// linearisation, diagonal products; certificates of sessions 19–21).
    Refined,
    /// Second-order forms ([`AffineTape::second_order`], the default).
    SecondOrder,
}

/// The affine evaluators of the roots with the law's `b_i` (sub-expressions
/// of the norm root, so they add no instructions; their forms give the
/// bounds of `a − ū‖b‖` along multipliers) and of W alone, in the arithmetic `steps`.
fn affine_tapes(ir: &ClosedLoopIr, steps: AffineSteps) -> (AffineTape, AffineTape) {
    let n = ir.x.len();
    let mut roots = ir.roots.to_vec();
    roots.extend(&ir.law_b);
    let affine = AffineTape::new(&ir.graph, &roots, n);
    let w = AffineTape::new(&ir.graph, &[ir.roots[CL_W]], n);
    match steps {
        AffineSteps::Plain => (affine, w),
        AffineSteps::Refined => (affine.refined(), w.refined()),
        AffineSteps::SecondOrder => (affine.refined().second_order(), w.refined().second_order()),
    }
}

impl ClosedLoopConditions {
    /// Build and compile the raw closed-loop conditions (no egg; the checker's form).
    pub fn build(model: &Model, plant: &PlantIr, law: ControlLaw) -> Result<Self, PlantMismatch> {
        Ok(Self::compile(ClosedLoopIr::build(model, plant, law)?))
    }

    /// The closed-loop conditions of a compiled artifact (built from the
    /// simplified a, b the crate prints), or `None` when it was built without a plant.
    pub fn from_artifact(art: &CompiledArtifact) -> Option<Self> {
        art.closed_loop.clone().map(Self::compile)
    }

    /// Compile the tapes of a closed-loop IR.
    pub fn compile(ir: ClosedLoopIr) -> Self {
        let law = ir.law;
        let n = ir.x.len();
        let value_tape = Tape::new(&ir.graph, &ir.roots);
        let w_tape = Tape::new(&ir.graph, &[ir.roots[CL_W]]);
        let mut ctl: Vec<_> = ir.control[0].clone();
        ctl.extend(&ir.control[1]);
        ctl.push(ir.roots[CL_LIFT_A]);
        let control_tape = Tape::new(&ir.graph, &ctl);
        let domain_tape = (!ir.domain.is_empty()).then(|| {
            let args: Vec<_> = ir.domain.iter().map(|&(a, _)| a).collect();
            let needs = ir.domain.iter().map(|&(_, d)| d).collect();
            (Tape::new(&ir.graph, &args), needs)
        });
        let (affine_tape, w_affine) = affine_tapes(&ir, AffineSteps::SecondOrder);
        ClosedLoopConditions {
            n,
            law,
            ir,
            value_tape,
            affine_tape,
            w_tape,
            w_affine,
            control_tape,
            domain_tape,
            norm_bound: NormBound::BestMultiplier,
        }
    }

    /// The same conditions in the affine arithmetic `steps`
    /// ([`AffineSteps::SecondOrder`] by default; the others for the
    /// checker's further tries on certificates written before them, and the
    /// baselines of `koopcert verify --bench`).
    pub fn with_steps(mut self, steps: AffineSteps) -> Self {
        (self.affine_tape, self.w_affine) = affine_tapes(&self.ir, steps);
        self
    }

    /// Whether the plant is shown defined on all of box `b` (its `sqrt` and
    /// `log` arguments in their domains by interval evaluation).
    pub fn plant_defined_on(&self, b: &[Interval]) -> bool {
        match &self.domain_tape {
            None => true,
            Some((tape, needs)) => tape
                .eval_interval(b)
                .iter()
                .zip(needs)
                .all(|(&arg, need)| need.holds_on(arg)),
        }
    }

    /// f64 values of the roots at `x`.
    pub fn values(&self, x: &[f64]) -> [f64; CL_NUM] {
        let v = self.value_tape.eval(x);
        let mut out = [0.0; CL_NUM];
        out.copy_from_slice(&v);
        out
    }

    /// The deployed controller's value at `x` in f64, from the IR form the
    /// runtime uses at this point (stable for `a ≤ 0`, direct otherwise; `u = 0`
    /// when both forms are undefined, i.e. `b = 0`), before any projection.
    pub fn control(&self, x: &[f64]) -> Vec<f64> {
        let v = self.control_tape.eval(x);
        let m = (v.len() - 1) / 2;
        let a = v[2 * m];
        let u = if a <= 0.0 { &v[..m] } else { &v[m..2 * m] };
        if u.iter().all(|t| t.is_finite()) {
            u.to_vec()
        } else {
            vec![0.0; m]
        }
    }

    /// `Ẇ` at `x` in f64 with the form the runtime uses at this point.
    pub fn wdot(&self, vals: &[f64; CL_NUM]) -> f64 {
        if vals[CL_LIFT_A] <= 0.0 {
            vals[CL_WDOT_STABLE]
        } else {
            vals[CL_WDOT_DIRECT]
        }
    }

    /// Enclosures of every root on the box (natural ∩ affine).
    pub fn enclose(&self, b: &[Interval]) -> Enclosure {
        self.enclose_with(b, &mut AffineScratch::default())
    }

    /// [`ClosedLoopConditions::enclose`], leaving the affine forms in `s`
    /// (for [`ClosedLoopConditions::root_slopes`]).
    pub fn enclose_with(&self, b: &[Interval], s: &mut AffineScratch) -> Enclosure {
        let mut aff = [Interval::ENTIRE; CL_NUM];
        self.affine_tape.eval(b, s, &mut aff);
        // the affine pass meets every node with its natural interval step on
        // the operands' (tighter) enclosures, so a separate natural pass over
        // the same DAG adds nothing, except that its NaN (an expression
        // undefined on part of the box) proves nothing: only then it runs
        let mut nat = [Interval::ENTIRE; CL_NUM];
        if self.affine_tape.saw_natural_nan(s) {
            let mut scratch = Vec::with_capacity(self.value_tape.len());
            self.value_tape
                .eval_interval_with(b, &mut scratch, &mut nat);
        }
        let along = match self.norm_bound {
            NormBound::Own => f64::NAN,
            NormBound::AlongCentre => self.norm_upper_along_centre(s),
            NormBound::BestMultiplier => self.norm_upper_best_multiplier(s),
        };
        if along < aff[CL_LIFT_NORM].hi {
            aff[CL_LIFT_NORM].hi = along;
        }
        let mut iv = [Interval::ENTIRE; CL_NUM];
        let mut arg = [Argument::Interval; CL_NUM];
        for k in 0..CL_NUM {
            iv[k] = meet(nat[k], aff[k]);
            if aff[k].hi < nat[k].hi || nat[k].hi.is_nan() {
                arg[k] = Argument::Affine;
            }
        }
        if !self.plant_defined_on(b) {
            // the enclosures of f and g cover only the part of the box where
            // they are defined: nothing about Ẇ (or the plant's a, b) holds
            let mut plant_roots = vec![CL_WDOT_STABLE, CL_WDOT_DIRECT];
            if self.law.on_plant() {
                plant_roots.extend([CL_LIFT_A, CL_LIFT_SQ, CL_LIFT_NORM]);
            }
            for k in plant_roots {
                iv[k] = Interval::ENTIRE;
                arg[k] = Argument::Interval;
            }
        }
        Enclosure { iv, arg }
    }

    /// Tighten the upper bounds of the decrease roots (the law's three
    /// disjuncts and Ẇ's two forms) in `e` to bounds that hold on the part
    /// of box `b` where `floor ≤ W ≤ level`, from the affine forms the
    /// enclosure of `b` left in `s` (`floor = −∞` or `level = +∞`: that side
    /// is not used). Returns whether a bound fell.
    ///
    /// Why: the claim asks the decrease only on `Ω_c` outside `Ω_{c_r}`. A
    /// box that straddles the level set `W = c` needs it only where `W ≤ c`,
    /// and next to that level the decrease may fail on the box's other part
    /// (that is what limits c); a box that straddles `W = c_r` needs it only
    /// where `W ≥ c_r`, and next to the ball the margins are second order.
    /// The whole-box bound keeps such boxes open, and the search splits them
    /// down to the level sets.
    ///
    /// Soundness (weak duality): for every `λ ≥ 0`, where `W ≤ L`,
    /// `D ≤ D − λ(W − L) = (D − λW) + λL`, and where `W ≥ F`,
    /// `D ≤ D + λ(W − F) = (D + λW) − λF`: with a signed multiplier `ν`,
    /// `D ≤ (D − νW) + ν·(ν > 0 ? L : F)`. The first term is bounded over
    /// the whole box by [`combination_upper`] on the forms of D and W (one
    /// pass, the same noise symbols; every rounding into the error term), the
    /// second rounded up. Any multiplier gives a sound bound, so those tried
    /// need not be optimal: `ν = d_i/w_i` for each state (the kinks of the
    /// first-order bound, where its least value lies). For `a − ū‖b‖₂` the
    /// same is done with `D = a − t·b` for the multipliers `t` the whole-box
    /// bound uses. Roots whose enclosure is NaN stay as they are, and nothing
    /// is tightened where the plant is not shown defined on the box.
    pub fn tighten_to_band(
        &self,
        b: &[Interval],
        s: &AffineScratch,
        e: &mut Enclosure,
        floor: f64,
        level: f64,
    ) -> bool {
        let band = (
            if floor.is_finite() { floor } else { f64::NAN },
            if level.is_finite() { level } else { f64::NAN },
        );
        if (band.0.is_nan() && band.1.is_nan())
            || e.iv[CL_W].lo.is_nan()
            || !self.plant_defined_on(b)
        {
            return false;
        }
        let mut fell = false;
        let mut lower = |e: &mut Enclosure, k: usize, ub: f64| {
            // (below the box's lower end only where no point is in the band)
            if ub < e.iv[k].hi && !e.iv[k].lo.is_nan() {
                e.iv[k] = Interval {
                    lo: e.iv[k].lo.min(ub),
                    hi: ub,
                };
                e.arg[k] = Argument::Affine;
                fell = true;
            }
        };
        for k in [
            CL_LIFT_A,
            CL_LIFT_SQ,
            CL_LIFT_NORM,
            CL_WDOT_STABLE,
            CL_WDOT_DIRECT,
        ] {
            let ub = self.band_upper(s, k, &[], &[], band);
            lower(e, k, ub);
        }
        let m = self.ir.law_b.len();
        if m > 0 {
            let b_roots: Vec<usize> = (0..m).map(|j| CL_NUM + j).collect();
            for t in self.norm_multipliers(s) {
                let ub = self.band_upper(s, CL_LIFT_A, &b_roots, &t, band);
                lower(e, CL_LIFT_NORM, ub);
            }
        }
        fell
    }

    /// The multipliers `t` (`‖t‖ ≤ ū`) whose `a − t·b` bounds `a − ū‖b‖₂`
    /// in the whole-box bound: along b at the centre, and the line search's.
    fn norm_multipliers(&self, s: &AffineScratch) -> Vec<Vec<f64>> {
        let Some((a, b)) = self.decrease_forms(s) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        let norm = b.iter().map(|f| f[0] * f[0]).sum::<f64>().sqrt();
        if norm > 0.0 && norm.is_finite() {
            let k = self.ir.u_bar * (1.0 - 1e-12) / norm;
            out.push(b.iter().map(|f| k * f[0]).collect());
        }
        if self.norm_bound == NormBound::BestMultiplier {
            let (best, t) = best_multiplier(a, &b, self.ir.u_bar);
            if best.is_finite() {
                out.push(t);
            }
        }
        out
    }

    /// The least sound upper bound, over the part of the box where
    /// `band.0 ≤ W ≤ band.1` (NaN: that side unused), of
    /// `D = root(a) − Σ_j t_j root(b_j)` over the multipliers `ν` of
    /// [`ClosedLoopConditions::tighten_to_band`]: `(D − νW) + ν·(ν > 0 ?
    /// band.1 : band.0)`, on the first-order forms and, when the pass is
    /// second order, on the second-order ones too. NaN when no multiplier
    /// gives a finite bound.
    fn band_upper(
        &self,
        s: &AffineScratch,
        a: usize,
        b: &[usize],
        t: &[f64],
        band: (f64, f64),
    ) -> f64 {
        let n = self.n;
        let form = |k: usize| self.affine_tape.root_form(s, k);
        let quad = |k: usize| self.affine_tape.root_quadratic_form(s, k);
        let w = form(CL_W);
        let fa = form(a);
        // the target's first-order slopes (f64; they only choose ν)
        let d: Vec<f64> = (1..=n)
            .map(|i| fa[i] - b.iter().zip(t).map(|(&r, tj)| tj * form(r)[i]).sum::<f64>())
            .collect();
        let mut best = f64::NAN;
        for (di, wi) in d.iter().zip(&w[1..=n]) {
            let nu = di / wi;
            // the side of the band the multiplier's sign reads
            let edge = if nu > 0.0 { band.1 } else { band.0 };
            if !(nu != 0.0 && nu.is_finite() && edge.is_finite()) {
                continue;
            }
            let mut ts = t.to_vec();
            ts.push(nu);
            let mut bs: Vec<&[f64]> = b.iter().map(|&r| form(r)).collect();
            bs.push(w);
            let mut ub = combination_upper(fa, &bs, &ts);
            if let (Some(qa), Some(qw)) = (quad(a), quad(CL_W)) {
                let qb: Option<Vec<&[f64]>> = b.iter().map(|&r| quad(r)).collect();
                if let Some(mut qb) = qb {
                    qb.push(qw);
                    let q = crate::quadratic::combination_upper(qa, &qb, &ts, n);
                    if q < ub || ub.is_nan() {
                        ub = q;
                    }
                }
            }
            let ub = crate::affine::add_up(ub, crate::affine::mul_up(nu, edge));
            if ub.is_finite() && (ub < best || best.is_nan()) {
                best = ub;
            }
        }
        best
    }

    /// An upper bound of `a − ū‖b‖₂` on the box whose affine forms are in
    /// `s` (after [`ClosedLoopConditions::enclose_with`]), along the
    /// direction of b at the box's centre: with
    /// `t = ū (1 − 10⁻¹²) b(c)/‖b(c)‖` (so `‖t‖ ≤ ū` despite rounding),
    /// Cauchy–Schwarz gives `ū‖b‖ ≥ t·b`, so `a − ū‖b‖ ≤ a − t·b`, whose
    /// affine form is linear in the forms of a and b: no square, no square
    /// root, and no fallback where b crosses 0 (where the root's own form,
    /// through `|b|` or `sqrt`, falls back to its interval). With
    /// second-order forms the same `t` is also bounded on them, and the
    /// lesser bound kept. NaN when b vanishes at the centre or a form is not
    /// finite.
    pub fn norm_upper_along_centre(&self, s: &AffineScratch) -> f64 {
        let Some((a, b)) = self.decrease_forms(s) else {
            return f64::NAN;
        };
        let norm = b.iter().map(|f| f[0] * f[0]).sum::<f64>().sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return f64::NAN;
        }
        let k = self.ir.u_bar * (1.0 - 1e-12) / norm;
        let t: Vec<f64> = b.iter().map(|f| k * f[0]).collect();
        let bound = combination_upper(a, &b, &t);
        self.lesser_with_second_order(s, &t, bound)
    }

    /// The lesser of `bound` and the upper bound of `a − t·b` on the
    /// second-order forms (their quadratic parts may cancel, and each `ε_i²`
    /// term is bounded on its parabola); `bound` when the pass is first order.
    fn lesser_with_second_order(&self, s: &AffineScratch, t: &[f64], bound: f64) -> f64 {
        let Some((a2, b2)) = self.decrease_quadratic_forms(s) else {
            return bound;
        };
        let q = crate::quadratic::combination_upper(a2, &b2, t, self.n);
        if q < bound || bound.is_nan() {
            q
        } else {
            bound
        }
    }

    /// An upper bound of `a − ū‖b‖₂` on the box whose affine forms are in
    /// `s`: the least of `a − t·b` over multipliers `‖t‖ ≤ ū` that
    /// [`crate::affine::best_multiplier_upper`] finds (its points include `t = 0`, so it is
    /// never above `a`'s own form, and with one input it is the least over
    /// every multiplier; with second-order forms that `t` is also bounded
    /// on them, the lesser kept), or the bound along b's centre direction
    /// when that is lower. NaN when a form is not finite or the law has no b.
    pub fn norm_upper_best_multiplier(&self, s: &AffineScratch) -> f64 {
        let Some((a, b)) = self.decrease_forms(s) else {
            return f64::NAN;
        };
        let (best, t) = best_multiplier(a, &b, self.ir.u_bar);
        // never above the centre direction's bound (its multiplier is on the
        // first line searched, up to rounding), so every box the session-17
        // bound proved is still proved
        let centre = self.norm_upper_along_centre(s);
        let best = self.lesser_with_second_order(s, &t, best);
        if centre < best || best.is_nan() {
            centre
        } else {
            best
        }
    }

    /// The second-order forms of the law's `a` and of each `b_j` in `s`;
    /// `None` when the law has no b or the pass is first order.
    fn decrease_quadratic_forms<'s>(
        &self,
        s: &'s AffineScratch,
    ) -> Option<(&'s [f64], Vec<&'s [f64]>)> {
        let m = self.ir.law_b.len();
        if m == 0 {
            return None;
        }
        let a = self.affine_tape.root_quadratic_form(s, CL_LIFT_A)?;
        let b = (0..m)
            .map(|j| self.affine_tape.root_quadratic_form(s, CL_NUM + j))
            .collect::<Option<Vec<_>>>()?;
        Some((a, b))
    }

    /// The affine forms of the law's `a` and of each `b_j` in `s`; `None`
    /// when the law has no b.
    fn decrease_forms<'s>(&self, s: &'s AffineScratch) -> Option<(&'s [f64], Vec<&'s [f64]>)> {
        let m = self.ir.law_b.len();
        if m == 0 {
            return None;
        }
        let a = self.affine_tape.root_form(s, CL_LIFT_A);
        let b = (0..m)
            .map(|j| self.affine_tape.root_form(s, CL_NUM + j))
            .collect();
        Some((a, b))
    }

    /// The linear coefficients of root `k`'s affine form on the box that
    /// [`ClosedLoopConditions::enclose_with`] last enclosed into `s`.
    pub fn root_slopes<'s>(&self, s: &'s AffineScratch, k: usize) -> &'s [f64] {
        self.affine_tape.root_slopes(s, k)
    }

    /// W's affine form on the box that [`ClosedLoopConditions::enclose_with`]
    /// last enclosed into `s`: the second-order one ([`crate::quadratic`]
    /// layout) when the pass is second order, else `[c, g_0 … g_{n−1}, e]`.
    pub fn w_form<'s>(&self, s: &'s AffineScratch) -> &'s [f64] {
        self.affine_tape
            .root_quadratic_form(s, CL_W)
            .unwrap_or_else(|| self.affine_tape.root_form(s, CL_W))
    }

    /// The root that keeps a box with enclosure `e` from being proved:
    /// `−W` when positivity is open, else the decrease root closest to a
    /// proof (the law's disjuncts where they decide the decrease, else the
    /// Ẇ forms).
    pub fn blocking_root(&self, e: &Enclosure) -> usize {
        let lowest = |roots: &[usize]| {
            roots
                .iter()
                .copied()
                .min_by(|&i, &j| e.iv[i].hi.total_cmp(&e.iv[j].hi))
                .expect("roots")
        };
        let disjuncts = [CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ];
        if !(e.iv[CL_NEG_W].hi < 0.0) {
            CL_NEG_W
        } else if self.law.decrease_implies_wdot()
            || (self.law.needs_lifted_decrease() && !self.disjunct_holds(|k| e.iv[k].hi))
        {
            lowest(&disjuncts)
        } else {
            lowest(&[CL_WDOT_STABLE, CL_WDOT_DIRECT])
        }
    }

    /// Enclosure of W alone on a box (the affine pass, each node met with its
    /// natural interval step).
    pub fn enclose_w(&self, b: &[Interval]) -> Interval {
        self.enclose_w_with(b, &mut AffineScratch::default())
    }

    /// [`ClosedLoopConditions::enclose_w`] with the caller's scratch (no
    /// allocation once it has grown).
    pub fn enclose_w_with(&self, b: &[Interval], s: &mut AffineScratch) -> Interval {
        let mut aff = [Interval::ENTIRE];
        self.w_affine.eval(b, s, &mut aff);
        // as in `enclose_with`: the natural pass only where it may say NaN
        if self.w_affine.saw_natural_nan(s) {
            return meet(self.w_tape.eval_interval(b)[0], aff[0]);
        }
        aff[0]
    }

    /// The decrease `a < ū‖b‖₂` of the law's a, b from upper bounds of the
    /// closed-loop roots (any of its three disjuncts below 0); always true for
    /// laws that do not need it. With Lin–Sontag it makes the runtime's
    /// projection the identity.
    pub fn lifted_holds(&self, upper: impl Fn(usize) -> f64) -> bool {
        !self.law.needs_lifted_decrease() || self.disjunct_holds(&upper)
    }

    /// Whether one of the three decrease disjuncts has an upper bound below 0.
    pub fn disjunct_holds(&self, upper: impl Fn(usize) -> f64) -> bool {
        [CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ]
            .into_iter()
            .any(|k| upper(k) < 0.0)
    }

    /// `Ẇ < 0` on a box by the proof's form: the form's enclosure, or under
    /// a plant law ([`ClForm::Implied`]) a decrease disjunct.
    pub fn decrease_holds(&self, form: ClForm, upper: impl Fn(usize) -> f64) -> bool {
        match form.root() {
            Some(k) => upper(k) < 0.0,
            None => self.law.decrease_implies_wdot() && self.disjunct_holds(&upper),
        }
    }

    /// Re-check a failure at a point by interval evaluation there: returns
    /// `(W ≤ 0 confirmed, Ẇ ≥ 0 confirmed)`, the decrease judged with the form
    /// the runtime uses at the point and only where (Lin–Sontag) no
    /// projection applies, and the upper bound of W at the point.
    pub fn confirm_at_point(&self, x: &[f64]) -> (bool, bool, f64) {
        let p: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
        let pe = self.value_tape.eval_interval(&p);
        let pos_sure = pe[CL_NEG_W].lo >= 0.0;
        let form = if pe[CL_LIFT_A].hi <= 0.0 {
            Some(CL_WDOT_STABLE)
        } else if pe[CL_LIFT_A].lo > 0.0 {
            Some(CL_WDOT_DIRECT)
        } else {
            None
        };
        let dec_sure = if self.law.on_plant() && self.law.bounded() {
            // a − ū‖b‖ ≥ 0 on the plant's own a, b: every input with
            // ‖u‖ ≤ ū (the deployed one is projected into that ball) gives
            // Ẇ = a + b·u ≥ a − ū‖b‖ ≥ 0 (Cauchy–Schwarz)
            pe[CL_LIFT_NORM].lo >= 0.0
        } else {
            self.lifted_holds(|k| pe[k].hi) && form.is_some_and(|k| pe[k].lo >= 0.0)
        };
        (pos_sure, dec_sure, pe[CL_W].hi)
    }

    /// Which obligations hold on a box with enclosure `e`, if all do.
    pub fn obligations(&self, e: &Enclosure) -> Option<ClProof> {
        if !(e.iv[CL_NEG_W].hi < 0.0) {
            return None;
        }
        let pos = e.arg[CL_NEG_W];
        // the first decrease disjunct of the law's a, b below 0, if any
        let disjunct = [CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ]
            .into_iter()
            .find(|&k| e.iv[k].hi < 0.0);
        if let (true, Some(k)) = (self.law.decrease_implies_wdot(), disjunct) {
            // the disjunct proves Ẇ < 0 by itself, but its bound is not a
            // bound of Ẇ: record the forms' own enclosure of Ẇ (each finite
            // one is valid on the box), which may be loose here, or ∞
            let wdot_hi = [CL_WDOT_STABLE, CL_WDOT_DIRECT]
                .into_iter()
                .map(|r| e.iv[r].hi)
                .filter(|h| h.is_finite())
                .fold(f64::INFINITY, f64::min);
            return Some(ClProof {
                pos,
                form: ClForm::Implied,
                dec_arg: e.arg[k],
                dec_upper: wdot_hi,
                lifted: Some((LiftedDisjunct::of_root(k), e.arg[k])),
                level: None,
                floor: None,
            });
        }
        let (form, root) = [
            (ClForm::Stable, CL_WDOT_STABLE),
            (ClForm::Direct, CL_WDOT_DIRECT),
        ]
        .into_iter()
        .find(|&(_, r)| e.iv[r].hi < 0.0)?;
        let lifted = if self.law.needs_lifted_decrease() {
            Some(disjunct.map(|k| (LiftedDisjunct::of_root(k), e.arg[k]))?)
        } else {
            None
        };
        Some(ClProof {
            pos,
            form,
            dec_arg: e.arg[root],
            dec_upper: e.iv[root].hi,
            lifted,
            level: None,
            floor: None,
        })
    }
}
