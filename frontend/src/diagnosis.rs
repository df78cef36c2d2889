//! Why a run did not end `proved`, or what limits its certified region, in
//! the user's terms: where the failing points lie, whether the controller
//! saturates there, the model's error in dW/dt there, whether the CLF or the
//! model is the problem, and which spec keys to change.
//!
//! Every point is re-evaluated in f64 on the model, the deployed controller
//! and (when f and g are known) the true plant:
//!
//! - `Ẇ_true = ∇ₓW·(f(x) + G(x)k(x))`, `Ẇ_model = a + b·k(x)` (the lifted
//!   model's prediction), and `min_{‖u‖≤ū} Ẇ_true = ∇ₓW·f − ū‖∇ₓW·G‖₂`;
//! - a decrease failure with `min Ẇ_true ≥ 0` cannot be fixed by any
//!   admissible controller: W itself is not a CLF of the plant there (or ū is
//!   too small) — **the CLF**;
//! - one where the model predicts a decrease (`Ẇ_model < 0`) that the plant
//!   does not have — **the model**;
//! - one where the model predicts no decrease either — **the CLF on the
//!   model** (the training did not make W decrease on the lifted model there).
//!
//! A diagnosis is advice, not a claim: nothing here is used by a proof.

use symbolic::controller::{ControllerIr, ControllerTapes};
use symbolic::model::Model;
use symbolic::{Graph, Tape};

use crate::sim::Plant;

/// Which condition failed at a point, as the verifier reported it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    /// Closed loop on the true plant: W ≤ 0 outside the ball.
    ClosedLoopPositivity,
    /// Closed loop on the true plant: Ẇ ≥ 0 under the deployed controller.
    ClosedLoopDecrease,
    /// Lifted model: V ≤ 0 outside the ball.
    LiftedPositivity,
    /// Lifted model: the CLF decrease condition fails.
    LiftedDecrease,
}

impl Failure {
    fn is_positivity(self) -> bool {
        matches!(
            self,
            Failure::ClosedLoopPositivity | Failure::LiftedPositivity
        )
    }
}

/// One point where a condition failed (a re-checked counterexample).
#[derive(Clone, Debug, PartialEq)]
pub struct FailurePoint {
    /// The state.
    pub x: Vec<f64>,
    /// What failed there.
    pub failure: Failure,
}

/// The likely cause at one point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Cause {
    /// W (or V) is not positive there: the CLF's shape.
    NotPositive,
    /// No input with ‖u‖ ≤ ū decreases W on the true plant: the CLF (or ū).
    NoAdmissibleInput,
    /// The lifted model predicts a decrease the plant does not have: the model.
    ModelMismatch,
    /// W does not decrease on the lifted model either: the CLF's training.
    ClfOnModel,
}

impl Cause {
    /// All causes, in report order.
    pub const ALL: [Cause; 4] = [
        Cause::NotPositive,
        Cause::NoAdmissibleInput,
        Cause::ModelMismatch,
        Cause::ClfOnModel,
    ];

    /// One-line description of the cause.
    pub fn describe(self) -> &'static str {
        match self {
            Cause::NotPositive => "W is not positive there (the CLF's shape)",
            Cause::NoAdmissibleInput => {
                "no input with |u| <= u_bar decreases W on the true plant there \
                 (W is not a CLF of the plant there, or u_bar is too small)"
            }
            Cause::ModelMismatch => {
                "the lifted model predicts a decrease of W that the true plant does not have \
                 (the model is wrong there)"
            }
            Cause::ClfOnModel => {
                "W does not decrease on the lifted model either (the CLF's training)"
            }
        }
    }

    /// What to try, with the spec keys and flags to change.
    pub fn advice(self) -> &'static [&'static str] {
        match self {
            Cause::NotPositive => &[
                "raise `r` (the excluded ball) if the points lie near the origin",
                "`[network] clf_origin = \"riccati\"` (the default when f and g are known) \
                 makes W positive near 0 by construction",
                "more training: `[training] epochs`, `--round-epochs`, `--max-rounds`",
            ],
            Cause::NoAdmissibleInput => &[
                "raise `u_bar` if the actuator allows it, or shrink X (`x_lb`, `x_ub`) \
                 to the states you need",
                "reshape W: more training (`[training] epochs`, `--max-rounds`) or a larger \
                 CLF (`[network] clf_hidden`, `clf_rows`)",
            ],
            Cause::ModelMismatch => &[
                "more data where the points lie: `[training] trajectories`, `horizon`",
                "a richer lifted model: `[network] lifted_dim`, `encoder_hidden`",
                "weigh the dynamics loss more: `[loss] alpha2`; near the origin \
                 `[loss] dyn_weight = \"relative\"`",
            ],
            Cause::ClfOnModel => &[
                "more training: `[training] epochs`, `--round-epochs`, `--max-rounds`",
                "weigh the CLF loss more: `[loss] alpha3`, or a larger margin `[loss] eta`",
            ],
        }
    }
}

/// f64 evaluation of one point.
#[derive(Clone, Debug, PartialEq)]
pub struct PointReport {
    /// The point and what failed there.
    pub point: FailurePoint,
    /// W(x) = V(Φ(x)).
    pub w: f64,
    /// The deployed controller's input k(x).
    pub u: Vec<f64>,
    /// ‖k(x)‖₂ / ū.
    pub saturation: f64,
    /// The lifted model's Ẇ = a + b·k.
    pub wdot_model: f64,
    /// The true Ẇ under k (None without a plant).
    pub wdot_true: Option<f64>,
    /// `min_{‖u‖₂ ≤ ū}` of the true Ẇ (None without a plant).
    pub best_true: Option<f64>,
    /// The likely cause.
    pub cause: Cause,
}

pub use symbolic::model::{place, Place, BOUNDARY_BAND};

/// ‖k‖/ū from which the controller counts as saturating (Lin–Sontag's
/// bounded law stays below 1 by construction).
pub const SATURATION: f64 = 0.9;

/// Grid points per box behind [`LimitingBox`] (at most; `k^n` with
/// `k = ⌊4096^{1/n}⌋ ≥ 2`).
pub const BOX_SAMPLES: usize = 4096;

/// The unproved leaf of the closed-loop search that sets the level c (the
/// lowest proved lower bound of W among the leaves not proved decreasing),
/// sampled on a grid with the true plant.
#[derive(Clone, Debug, PartialEq)]
pub struct LimitingBox {
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// The search's proved lower bound of W on the box.
    pub w_lo: f64,
    /// Why the search left it unproved (the certificate's reason).
    pub reason: String,
    /// Grid points sampled (those outside the ball `‖x‖ ≤ r`).
    pub samples: usize,
    /// Largest sampled true Ẇ under the deployed controller, and where
    /// (not sampled, `-inf`, when the level is set by ∂X).
    pub max_wdot: (f64, Vec<f64>),
    /// The level is set by W on the box's faces on ∂X, not by its decrease.
    pub on_boundary: bool,
}

impl LimitingBox {
    /// Whether a sampled point of the box really fails the decrease.
    pub fn fails(&self) -> bool {
        !self.on_boundary && self.max_wdot.0 >= 0.0
    }
}

/// The diagnosis of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnosis {
    /// State names.
    pub states: Vec<String>,
    /// Every point, evaluated.
    pub points: Vec<PointReport>,
    /// Points near the ball, near ∂X and inside.
    pub places: [usize; 3],
    /// Per face of X (state index, upper face?) the number of points near it.
    pub faces: Vec<(usize, bool, usize)>,
    /// Smallest box around the points (lower, upper corner).
    pub bbox: Option<(Vec<f64>, Vec<f64>)>,
    /// Median `|Ẇ_model − Ẇ_true|` at the points (None without a plant).
    pub model_error_at_points: Option<f64>,
    /// Median `|Ẇ_model − Ẇ_true|` over seeded uniform samples of X, for scale.
    pub model_error_typical: Option<f64>,
    /// Points per cause, in [`Cause::ALL`] order.
    pub causes: [usize; 4],
    /// Points where ‖k‖/ū ≥ [`SATURATION`].
    pub saturating: usize,
    /// The box that sets the certified level, if the run names one.
    pub limiting: Option<LimitingBox>,
    /// What sets the best level when the limiting box is `above-level`.
    pub ceiling: Option<Ceiling>,
    /// The ball is too large for W: its bound `c_r` reaches W's least
    /// sampled value on ∂X, so no level fits between them ([`Diagnosis::set_ball`]).
    pub ball: Option<BallTooLarge>,
}

/// The excluded ball's bound of W at or above W's least sampled value on ∂X.
#[derive(Clone, Debug, PartialEq)]
pub struct BallTooLarge {
    /// The ball's radius.
    pub r: f64,
    /// The proved upper bound of W on the ball.
    pub c_r: f64,
    /// The least W sampled on ∂X ...
    pub boundary_w: f64,
    /// ... and where.
    pub x: Vec<f64>,
}

/// The f64 evaluators behind a diagnosis.
pub struct Probe<'a> {
    tapes: ControllerTapes,
    grad_w: Tape,
    plant: Option<&'a Plant>,
    u_bar: f64,
    r: f64,
    n: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

impl<'a> Probe<'a> {
    /// Evaluators for `model` with its deployed controller (Lin–Sontag with
    /// `saturate`, else Sontag) and, if known, the true plant.
    pub fn new(
        model: &Model,
        controller: &ControllerIr,
        saturate: bool,
        plant: Option<&'a Plant>,
    ) -> Self {
        let states = &model.system.states;
        let mut g = Graph::with_vars(states);
        let xv = g.vars();
        let phi = model.encoder.build(&mut g, &xv);
        let w = model.clf.build(&mut g, &phi);
        let grad = g.grad(w, &xv);
        Probe {
            tapes: ControllerTapes::new(controller, saturate),
            grad_w: Tape::new(&g, &grad),
            plant,
            u_bar: model.system.u_bar,
            r: model.system.r,
            n: states.len(),
        }
    }

    /// `(W, k, ‖k‖/ū, Ẇ_model, Ẇ_true, min Ẇ_true)` at x.
    #[allow(clippy::type_complexity)]
    fn eval(&self, x: &[f64]) -> (f64, Vec<f64>, f64, f64, Option<f64>, Option<f64>) {
        let e = self.tapes.eval(x);
        let norm_u = e.u.iter().map(|v| v * v).sum::<f64>().sqrt();
        let wdot_model = e.a + dot(&e.b, &e.u);
        let (wdot_true, best_true) = match self.plant {
            Some(p) => {
                let grad = self.grad_w.eval(x);
                let m = p.m();
                let f = p.deriv(x, &vec![0.0; m]);
                let a_true = dot(&grad, &f);
                // the plant is input-affine: column i of G is deriv(x, e_i) − f
                let mut b_true = vec![0.0; m];
                for (i, bi) in b_true.iter_mut().enumerate() {
                    let mut ei = vec![0.0; m];
                    ei[i] = 1.0;
                    let col: Vec<f64> =
                        p.deriv(x, &ei).iter().zip(&f).map(|(a, b)| a - b).collect();
                    *bi = dot(&grad, &col);
                }
                let wdot = a_true + dot(&b_true, &e.u);
                let best = a_true - self.u_bar * b_true.iter().map(|v| v * v).sum::<f64>().sqrt();
                (Some(wdot), Some(best))
            }
            None => (None, None),
        };
        (
            e.v,
            e.u,
            norm_u / self.u_bar,
            wdot_model,
            wdot_true,
            best_true,
        )
    }

    /// The f64 report of one failing point.
    pub fn point(&self, p: &FailurePoint) -> PointReport {
        let (w, u, saturation, wdot_model, wdot_true, best_true) = self.eval(&p.x);
        let cause = if p.failure.is_positivity() {
            Cause::NotPositive
        } else if p.failure == Failure::ClosedLoopDecrease && best_true.is_some_and(|b| b >= 0.0) {
            Cause::NoAdmissibleInput
        } else if p.failure == Failure::ClosedLoopDecrease && wdot_model < 0.0 {
            Cause::ModelMismatch
        } else {
            Cause::ClfOnModel
        };
        PointReport {
            point: p.clone(),
            w,
            u,
            saturation,
            wdot_model,
            wdot_true,
            best_true,
            cause,
        }
    }

    /// `|Ẇ_model − Ẇ_true|` at x (None without a plant).
    fn model_error(&self, x: &[f64]) -> Option<f64> {
        let (_, _, _, wm, wt, _) = self.eval(x);
        wt.map(|wt| (wm - wt).abs())
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Number of uniform samples behind [`Diagnosis::model_error_typical`].
pub const TYPICAL_SAMPLES: usize = 512;

/// Diagnose the failing points of a run on `model`.
pub fn diagnose(model: &Model, probe: &Probe<'_>, points: &[FailurePoint], seed: u64) -> Diagnosis {
    let (lb, ub, r) = (&model.system.x_lb, &model.system.x_ub, model.system.r);
    let reports: Vec<PointReport> = points.iter().map(|p| probe.point(p)).collect();
    let places = symbolic::model::places(reports.iter().map(|p| p.point.x.as_slice()), lb, ub, r);
    let mut faces: Vec<(usize, bool, usize)> = Vec::new();
    for p in &reports {
        for (i, &v) in p.point.x.iter().enumerate() {
            let band = BOUNDARY_BAND * (ub[i] - lb[i]);
            for (upper, near) in [(false, v - lb[i] <= band), (true, ub[i] - v <= band)] {
                if near {
                    match faces.iter_mut().find(|f| f.0 == i && f.1 == upper) {
                        Some(f) => f.2 += 1,
                        None => faces.push((i, upper, 1)),
                    }
                }
            }
        }
    }
    faces.sort_by(|a, b| b.2.cmp(&a.2).then(a.0.cmp(&b.0)).then(a.1.cmp(&b.1)));
    let bbox = reports.first().map(|first| {
        let mut lo = first.point.x.clone();
        let mut hi = first.point.x.clone();
        for p in &reports {
            for i in 0..lo.len() {
                lo[i] = lo[i].min(p.point.x[i]);
                hi[i] = hi[i].max(p.point.x[i]);
            }
        }
        (lo, hi)
    });
    let mut causes = [0usize; 4];
    for p in &reports {
        causes[Cause::ALL.iter().position(|c| *c == p.cause).unwrap_or(0)] += 1;
    }
    let saturating = reports
        .iter()
        .filter(|p| p.saturation >= SATURATION)
        .count();
    let at_points = median(
        reports
            .iter()
            .filter_map(|p| p.wdot_true.map(|t| (p.wdot_model - t).abs()))
            .collect(),
    );
    // the scale: states of X no higher in W than the points (all of X when
    // fewer than 32 of the samples are), so both medians see similar |Ẇ|
    let w_max = reports
        .iter()
        .map(|p| p.w)
        .fold(f64::NEG_INFINITY, f64::max);
    let typical = probe.plant.and_then(|_| {
        let xs = crate::closed_loop::sample_states(lb, ub, TYPICAL_SAMPLES, seed);
        let low: Vec<&Vec<f64>> = xs
            .iter()
            .filter(|x| probe.tapes.eval(x).v <= w_max)
            .collect();
        let pool: Vec<&Vec<f64>> = if low.len() >= 32 {
            low
        } else {
            xs.iter().collect()
        };
        median(pool.iter().filter_map(|x| probe.model_error(x)).collect())
    });
    debug_assert!(reports.iter().all(|p| p.point.x.len() == probe.n));
    Diagnosis {
        states: model.system.states.clone(),
        points: reports,
        places,
        faces,
        bbox,
        model_error_at_points: at_points,
        model_error_typical: typical,
        causes,
        saturating,
        limiting: None,
        ceiling: None,
        ball: None,
    }
}

impl Diagnosis {
    /// Record the ball as the limit when its proved bound `c_r` of W (radius
    /// `r`) is at least W's least sampled value on ∂X: then no level `c` with
    /// `c_r < c` and `W > c` on ∂X exists for this W and ball, whatever the
    /// search proves.
    pub fn set_ball(&mut self, probe: &Probe<'_>, model: &Model, r: f64, c_r: f64) {
        let (w, x) = boundary_min_w(probe, &model.system.x_lb, &model.system.x_ub);
        self.ball = (c_r >= w).then_some(BallTooLarge {
            r,
            c_r,
            boundary_w: w,
            x,
        });
    }

    /// Set the limiting box and, for an `above-level` box, what sets the
    /// best level of W: the lowest counterexample W or the least W on ∂X.
    pub fn set_limit(&mut self, probe: &Probe<'_>, model: &Model, limiting: Option<LimitingBox>) {
        self.ceiling = limiting
            .as_ref()
            .filter(|b| b.reason == ABOVE_LEVEL)
            .map(|_| {
                let (w, x) = boundary_min_w(probe, &model.system.x_lb, &model.system.x_ub);
                let cex = self
                    .points
                    .iter()
                    .filter(|p| !p.point.failure.is_positivity())
                    .min_by(|a, b| a.w.total_cmp(&b.w));
                match cex {
                    Some(p) if p.w < w => Ceiling::Counterexample {
                        w: p.w,
                        x: p.point.x.clone(),
                    },
                    _ => Ceiling::Boundary { w, x },
                }
            });
        self.limiting = limiting;
    }
}

/// Sample the box `[lo, hi]` that limits the level (`w_lo` its proved lower
/// bound of W, `reason` why it is unproved) with the true plant: `None`
/// without a plant.
pub fn probe_box(
    probe: &Probe<'_>,
    lo: &[f64],
    hi: &[f64],
    w_lo: f64,
    reason: &str,
) -> Option<LimitingBox> {
    probe.plant?;
    if reason == ON_BOUNDARY {
        return Some(LimitingBox {
            lo: lo.to_vec(),
            hi: hi.to_vec(),
            w_lo,
            reason: reason.to_string(),
            samples: 0,
            max_wdot: (f64::NEG_INFINITY, Vec::new()),
            on_boundary: true,
        });
    }
    let n = lo.len();
    let k = ((BOX_SAMPLES as f64).powf(1.0 / n as f64).floor() as usize).max(2);
    let total = k.pow(n as u32);
    let mut best = (f64::NEG_INFINITY, lo.to_vec());
    let mut x = vec![0.0; n];
    let mut sampled = 0;
    for idx in 0..total {
        let mut rest = idx;
        for i in 0..n {
            let j = rest % k;
            rest /= k;
            x[i] = lo[i] + (hi[i] - lo[i]) * j as f64 / (k - 1) as f64;
        }
        // the conditions hold outside the ball only (Ẇ = 0 at the origin)
        if x.iter().map(|v| v * v).sum::<f64>().sqrt() <= probe.r {
            continue;
        }
        sampled += 1;
        let (_, _, _, _, wdot, _) = probe.eval(&x);
        if let Some(w) = wdot.filter(|w| *w > best.0) {
            best = (w, x.clone());
        }
    }
    Some(LimitingBox {
        lo: lo.to_vec(),
        hi: hi.to_vec(),
        w_lo,
        reason: reason.to_string(),
        samples: sampled,
        max_wdot: best,
        on_boundary: false,
    })
}

/// Grid points per face of X behind [`boundary_min_w`] (at most).
pub const FACE_SAMPLES: usize = 1024;

/// The least W sampled on ∂X (a grid of at most [`FACE_SAMPLES`] points per
/// face) and where: an estimate of the largest level Ω_c can reach inside X.
pub fn boundary_min_w(probe: &Probe<'_>, lb: &[f64], ub: &[f64]) -> (f64, Vec<f64>) {
    let n = lb.len();
    let mut best = (f64::INFINITY, lb.to_vec());
    if n == 0 {
        return best;
    }
    let k = if n == 1 {
        1
    } else {
        ((FACE_SAMPLES as f64).powf(1.0 / (n - 1) as f64).floor() as usize).max(2)
    };
    let per_face = k.pow((n - 1) as u32);
    let mut x = vec![0.0; n];
    for face in 0..n {
        for value in [lb[face], ub[face]] {
            for idx in 0..per_face {
                let mut rest = idx;
                for i in (0..n).filter(|&i| i != face) {
                    let j = rest % k;
                    rest /= k;
                    x[i] = lb[i] + (ub[i] - lb[i]) * j as f64 / (k - 1).max(1) as f64;
                }
                x[face] = value;
                let w = probe.tapes.eval(&x).v;
                if w < best.0 {
                    best = (w, x.clone());
                }
            }
        }
    }
    best
}

/// What sets the best level of W when the limiting box is one the search
/// chose not to refine (`above-level`: proving it could raise c by at most
/// the search's relative tolerance).
#[derive(Clone, Debug, PartialEq)]
pub enum Ceiling {
    /// A re-checked counterexample just above c.
    Counterexample {
        /// W there.
        w: f64,
        /// The point.
        x: Vec<f64>,
    },
    /// W on the boundary of X.
    Boundary {
        /// The least W sampled on ∂X.
        w: f64,
        /// Where.
        x: Vec<f64>,
    },
}

/// The `reason` of [`probe_box`] for a box the search did not refine because
/// proving it could not raise c by more than its relative tolerance.
pub const ABOVE_LEVEL: &str = "above-level";

/// The `reason` of [`probe_box`] for a box left when the search's budget ended.
pub const BUDGET: &str = "budget";

/// The `reason` of [`probe_box`] for a level set by W on ∂X.
pub const ON_BOUNDARY: &str = "boundary of X";

impl Diagnosis {
    /// The dominant cause (most points; ties in [`Cause::ALL`] order).
    pub fn main_cause(&self) -> Option<Cause> {
        let (k, &count) = self
            .causes
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0)))?;
        (count > 0).then_some(Cause::ALL[k])
    }

    /// The diagnosis as plain lines (the run's last lines, and report.md).
    pub fn lines(&self) -> Vec<String> {
        let n = self.points.len();
        let mut out = Vec::new();
        if let Some(b) = &self.ball {
            out.push(format!(
                "limit: the ball is too large for W: W on B_r (r = {}) is up to c_r = {:.4e}, at \
                 least W's least sampled value on the boundary of X ({:.4e} at x = [{}]), so no \
                 level c with c_r < c and W > c on the boundary exists for this W and ball",
                b.r,
                b.c_r,
                b.boundary_w,
                b.x.iter()
                    .map(|v| format!("{v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            out.push(
                "try: a smaller `r` (W is lower on a smaller ball), or a W with rounder level sets \
                 (its elongation sets how far the ball's bound reaches)"
                    .into(),
            );
        }
        if let Some(b) = self.limiting.as_ref().filter(|b| b.on_boundary) {
            out.push(format!(
                "limit: the level is set by W on the boundary of X (W >= {:.4e} on a face there): \
                 Omega_c reaches the edge of X",
                b.w_lo
            ));
            out.push(
                "try: a larger X (`x_lb`, `x_ub`), or a W more nearly constant on the boundary \
                 (`[loss] alpha_level`)"
                    .into(),
            );
        }
        let fmt_x = |x: &[f64]| {
            x.iter()
                .map(|v| format!("{v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if let Some(ceiling) = &self.ceiling {
            let b = self.limiting.as_ref().map_or(f64::NAN, |b| b.w_lo);
            out.push(format!(
                "limit: c is within the search's relative tolerance of the best level this W allows \
                 (the last unproved box has W >= {b:.4e}; the search does not refine boxes that \
                 cannot raise c by more)"
            ));
            match ceiling {
                Ceiling::Boundary { w, x } => {
                    out.push(format!(
                        "       that level is set by the boundary of X: least sampled W on it = {w:.4e} at x = [{}]",
                        fmt_x(x)
                    ));
                    out.push(
                        "try: a larger X (`x_lb`, `x_ub`), or a W more nearly constant on the \
                         boundary (`[loss] alpha_level`)"
                            .into(),
                    );
                }
                Ceiling::Counterexample { w, x } => out.push(format!(
                    "       that level is set by the counterexamples just above it: W = {w:.4e} at x = [{}] (causes below)",
                    fmt_x(x)
                )),
            }
        }
        if let Some(b) = self
            .limiting
            .as_ref()
            .filter(|b| !b.on_boundary && self.ceiling.is_none())
        {
            let corners: Vec<String> = self
                .states
                .iter()
                .enumerate()
                .map(|(i, s)| format!("{s} in [{:.4}, {:.4}]", b.lo[i], b.hi[i]))
                .collect();
            out.push(format!(
                "limit: the level is set by an unproved box ({}; W >= {:.4e} there): {}",
                b.reason,
                b.w_lo,
                corners.join(", ")
            ));
            let at: Vec<String> = b.max_wdot.1.iter().map(|v| format!("{v:.4}")).collect();
            if b.reason == BUDGET {
                out.push("       the search's budget ended before this box was processed".into());
                out.push("try: a larger proof budget (`--max-boxes`, `--prove-time-limit`)".into());
            } else if b.samples == 0 {
                out.push("       no grid point of the box lies outside the ball".into());
            } else if b.fails() {
                out.push(format!(
                    "       the decrease really fails there: sampled dW/dt = {:.3e} >= 0 at x = [{}] \
                     ({} grid points): a property of the controller and W, not of the prover",
                    b.max_wdot.0,
                    at.join(", "),
                    b.samples
                ));
            } else {
                out.push(format!(
                    "       dW/dt < 0 at all {} sampled grid points of the box (largest {:.3e} at [{}]): \
                     the decrease margin there is too thin for the prover's bounds at this box size",
                    b.samples,
                    b.max_wdot.0,
                    at.join(", ")
                ));
                out.push(
                    "try: a finer search (`--max-boxes`), or a larger decrease margin in training \
                     (`[loss] eta`, more `[training] epochs`)"
                        .into(),
                );
            }
        }
        if n == 0 && self.limiting.is_some() {
            return out;
        }
        if n == 0 {
            out.push(
                "where: no re-checked counterexample is on record: the search ended without a \
                 refutation (a budget or a stop; the verdict's reason says which)"
                    .into(),
            );
            out.push(
                "try: a larger proof budget (`--prove-time-limit`, `--max-boxes`) or run budget \
                 (`--time-limit`, `--max-rounds`)"
                    .into(),
            );
            return out;
        }
        out.push(format!(
            "where: {n} failing points: {} near the ball (|x| <= 2r), {} near the boundary of X, {} inside",
            self.places[0], self.places[1], self.places[2]
        ));
        if let Some((lo, hi)) = &self.bbox {
            let parts: Vec<String> = self
                .states
                .iter()
                .enumerate()
                .map(|(i, s)| format!("{s} in [{:.3}, {:.3}]", lo[i], hi[i]))
                .collect();
            out.push(format!("       they span {}", parts.join(", ")));
        }
        if let Some(&(i, upper, count)) = self.faces.first() {
            let face = format!(
                "the {} face of {}",
                if upper { "upper" } else { "lower" },
                self.states[i]
            );
            // "most" only when it is most of the points
            out.push(if 2 * count > n {
                format!("       most lie near {face} ({count} of {n})")
            } else {
                format!("       the face most of them lie near: {face} ({count} of {n})")
            });
        }
        out.push(format!(
            "saturation: the controller is at >= {:.0} % of u_bar at {} of {n} points",
            100.0 * SATURATION,
            self.saturating
        ));
        match (self.model_error_at_points, self.model_error_typical) {
            (Some(at), Some(typ)) => out.push(format!(
                "model error in dW/dt: median {at:.3e} at the points, {typ:.3e} over the states of X \
                 with W at most the points' largest ({:.2}x)",
                if typ > 0.0 { at / typ } else { f64::INFINITY }
            )),
            _ => out.push(
                "model error in dW/dt: not available (f and g unknown)".into(),
            ),
        }
        for (k, c) in Cause::ALL.iter().enumerate() {
            if self.causes[k] > 0 {
                out.push(format!(
                    "cause: {} of {n} points: {}",
                    self.causes[k],
                    c.describe()
                ));
            }
        }
        if self.main_cause() == Some(Cause::ModelMismatch) {
            let predicted = median(
                self.points
                    .iter()
                    .filter(|p| p.cause == Cause::ModelMismatch)
                    .map(|p| -p.wdot_model)
                    .collect(),
            );
            if let (Some(pred), Some(at), Some(typ)) = (
                predicted,
                self.model_error_at_points,
                self.model_error_typical,
            ) {
                if at >= 2.0 * typ {
                    out.push(format!(
                        "note: the model is locally worse there ({:.2}x its usual error in dW/dt): \
                         data or model capacity where the points lie is what is missing",
                        at / typ
                    ));
                } else {
                    let size = if at <= 0.5 * typ {
                        format!("below its usual one ({:.2}x)", at / typ)
                    } else {
                        format!("about its usual one ({:.2}x)", at / typ)
                    };
                    if at < pred {
                        out.push(format!(
                            "note: the model's error in dW/dt there is {size}; in median it \
                             ({at:.3e}) is below the decrease the model predicts ({pred:.3e}), so \
                             the failures are the points where it is not: a larger decrease margin \
                             (`[loss] eta`) or a more accurate model helps"
                        ));
                    } else {
                        out.push(format!(
                        "note: the model's error in dW/dt there is {size}, yet larger than the \
                         decrease it predicts (median {pred:.3e} against an error of {at:.3e}): a \
                         larger decrease margin (`[loss] eta`) or a more accurate model helps"
                    ));
                    }
                }
            }
        }
        if let Some(main) = self.main_cause() {
            for a in main.advice() {
                out.push(format!("try: {a}"));
            }
        }
        out
    }

    /// The diagnosis as a markdown section body (report.md).
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        for l in self.lines() {
            s.push_str("- ");
            s.push_str(&l);
            s.push('\n');
        }
        if !self.points.is_empty() {
            s.push_str(
                "\n| x | failed | W | ‖k‖/ū | Ẇ model | Ẇ true | min Ẇ true (‖u‖≤ū) | cause |\n",
            );
            s.push_str("|---|---|---|---|---|---|---|---|\n");
            let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3e}"));
            for p in self.points.iter().take(20) {
                let x: Vec<String> = p.point.x.iter().map(|v| format!("{v:.4}")).collect();
                s.push_str(&format!(
                    "| {} | {:?} | {:.3e} | {:.2} | {:.3e} | {} | {} | {:?} |\n",
                    x.join(", "),
                    p.point.failure,
                    p.w,
                    p.saturation,
                    p.wdot_model,
                    f(p.wdot_true),
                    f(p.best_true),
                    p.cause
                ));
            }
            if self.points.len() > 20 {
                s.push_str(&format!(
                    "\n({} more points not listed)\n",
                    self.points.len() - 20
                ));
            }
        }
        s
    }
}
