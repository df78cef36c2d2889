//! The closed-loop section of `certificate.json`, its claim text and the
//! whole-region dReal query.

use super::*;

/// The closed-loop section of `certificate.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopCertificate {
    /// `proved` (a level `c > c_r` is certified), `counterexample` or `unknown`.
    pub verdict: crate::prover::VerdictKind,
    /// Why the verdict is not `proved` (empty otherwise).
    pub reason: String,
    /// The claim in words.
    pub claim: String,
    /// The deployed law (the controller crate's `control`).
    pub law: ControlLaw,
    /// σ of the deployed law when it is not 1: the formula is applied to
    /// `(σa, σb)`, the law of the CLF `σW`, whose decrease set is W's, so
    /// the same proof covers it (only under a plant law, where the proof does
    /// not read the formula's value: [`ClosedLoopCertificate::law_scale_error`]).
    /// Chosen after the search for the loop under the hold at T; absent = 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law_scale: Option<f64>,
    /// The certified level c of `Ω_c = {x ∈ X : W(x) ≤ c}`.
    pub c: Option<f64>,
    /// Proved upper bound of W over the closed ball `‖x‖ ≤ r`.
    pub c_r: f64,
    /// Radius of the ball: the spec's, or smaller when the search fitted it
    /// to W (then `ball_fit` says why).
    pub r: f64,
    /// How the ball was shrunk from the spec's (absent when it was not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball_fit: Option<BallFit>,
    /// The input bound ū.
    pub u_bar: f64,
    /// What limits c.
    pub limited_by: String,
    /// Certified volume of Ω_c (leaves proved inside it) in % of X, a lower bound.
    pub certified_roa_percent: f64,
    /// Sampled volume of Ω_c in % of X.
    pub sampled_roa_percent: f64,
    /// Number of uniform samples behind `sampled_roa_percent`.
    pub samples: usize,
    /// Largest proved upper bound of Ẇ over proved leaves with `W ≤ c`: < 0
    /// when every such leaf was proved by a form of Ẇ. Under a plant law, leaves
    /// proved through a decrease disjunct (`implied`) contribute the interval
    /// bound of Ẇ itself, so the value may be ≥ 0 (a loose bound, not a
    /// failure); `None` when some such leaf has no finite bound of Ẇ. A leaf
    /// that records a band ([`ClProof::level`], [`ClProof::floor`]) bounds Ẇ
    /// on its part inside the band, which holds its part of `Ω_c \ Ω_{c_r}`.
    pub wdot_upper_max: Option<f64>,
    /// Boxes processed.
    pub boxes: usize,
    /// Re-checked counterexamples (points outside B_r where W ≤ 0 or Ẇ ≥ 0).
    pub counterexamples: Vec<ClCounterexample>,
    /// Every leaf with its status and argument.
    pub leaves: Vec<ClLeaf>,
}

impl ClosedLoopCertificate {
    /// Whether the proof covers the law of `σW` for every σ > 0: a proved
    /// verdict under a plant law whose every proved leaf rests on a
    /// decrease disjunct of the plant's a, b ([`ClForm::Implied`]), which is
    /// the same for `(σa, σb)`, not on a bound of Ẇ through the formula.
    pub fn covers_every_law_scale(&self) -> bool {
        self.verdict == crate::prover::VerdictKind::Proved
            && self.law.on_plant()
            && self.leaves.iter().all(|l| match &l.status {
                ClLeafStatus::Proved(p) => p.form == ClForm::Implied,
                _ => true,
            })
    }

    /// Why the recorded `law_scale` cannot be taken (`None` when it can):
    /// it must be finite and positive, and only a plant law may have one
    /// (under a lifted-model law the proof reads the formula's value).
    pub fn law_scale_error(&self) -> Option<String> {
        let s = self.law_scale?;
        if !(s.is_finite() && s > 0.0) {
            return Some(format!("law_scale = {s} is not a finite positive number"));
        }
        (!self.law.on_plant()).then(|| {
            format!(
                "law_scale = {s} under the lifted-model law `{}`: only a plant law may be scaled",
                self.law.name()
            )
        })
    }

    /// A copy with `leaves` empty (see
    /// [`crate::certificate::Certificate::without_leaves`]).
    pub fn without_leaves(&self) -> ClosedLoopCertificate {
        let ClosedLoopCertificate {
            verdict,
            reason,
            claim,
            law,
            law_scale,
            c,
            c_r,
            r,
            ball_fit,
            u_bar,
            limited_by,
            certified_roa_percent,
            sampled_roa_percent,
            samples,
            wdot_upper_max,
            boxes,
            counterexamples,
            leaves: _,
        } = self;
        ClosedLoopCertificate {
            verdict: *verdict,
            reason: reason.clone(),
            claim: claim.clone(),
            law: *law,
            law_scale: *law_scale,
            c: *c,
            c_r: *c_r,
            r: *r,
            ball_fit: ball_fit.clone(),
            u_bar: *u_bar,
            limited_by: limited_by.clone(),
            certified_roa_percent: *certified_roa_percent,
            sampled_roa_percent: *sampled_roa_percent,
            samples: *samples,
            wdot_upper_max: *wdot_upper_max,
            boxes: *boxes,
            counterexamples: counterexamples.clone(),
            leaves: Vec::new(),
        }
    }

    /// The certificate section of a search result.
    pub fn new(
        res: &RoaResult,
        law: ControlLaw,
        region: &Region,
        u_bar: f64,
        samples: usize,
    ) -> Self {
        let reason = match &res.verdict {
            RoaVerdict::Proved => String::new(),
            RoaVerdict::Counterexample => format!(
                "no level above c_r = {:.4e}: {} re-checked counterexamples (lowest W = {:.4e})",
                res.c_r,
                res.counterexamples.len(),
                res.counterexamples.first().map_or(f64::NAN, |c| c.w)
            ),
            RoaVerdict::Unknown(r) => r.clone(),
        };
        // the ball the search excluded (the spec's unless it was fitted to W)
        let ball_r = if res.r.is_finite() { res.r } else { region.r };
        let wdot_upper_max = res.c.and_then(|c| {
            res.leaves
                .iter()
                .filter(|l| l.w_lo <= c)
                .filter_map(|l| match l.status {
                    ClLeafStatus::Proved(p) => Some(p.dec_upper),
                    ClLeafStatus::Excluded
                    | ClLeafStatus::Sublevel
                    | ClLeafStatus::Bounding { .. } => None,
                })
                .reduce(f64::max)
                .filter(|w| w.is_finite())
        });
        ClosedLoopCertificate {
            verdict: (&res.verdict).into(),
            reason,
            claim: closed_loop_claim(law, res.c, res.c_r, ball_r, u_bar),
            law,
            law_scale: None,
            c: res.c,
            c_r: res.c_r,
            r: ball_r,
            ball_fit: res.ball_fit.clone(),
            u_bar,
            limited_by: res.limited_by.clone(),
            certified_roa_percent: 100.0 * res.certified_fraction,
            sampled_roa_percent: 100.0 * res.sampled_fraction,
            samples,
            wdot_upper_max,
            boxes: res.boxes,
            counterexamples: res.counterexamples.clone(),
            leaves: res.leaves.clone(),
        }
    }
}

/// The closed-loop claim in words.
pub fn closed_loop_claim(law: ControlLaw, c: Option<f64>, c_r: f64, r: f64, u_bar: f64) -> String {
    let mut bound = if law.bounded() {
        format!(", |u|_2 < ubar = {u_bar} on Omega_c \\ B_r")
    } else {
        String::new()
    };
    if law.on_plant() {
        bound.push_str(
            "; k applies the formula to the plant's own a = grad W . f and b = grad W . G, so \
             dW/dt < 0 is proved through a < ubar |b|_2 (or a < 0), which implies it exactly",
        );
    }
    match c {
        Some(c) => format!(
            "for the true plant xdot = f(x) + G(x) k(x) in continuous time, with W = V(Phi(x)) \
             and k the deployed controller ({law}){bound}: W > {c:e} on the boundary of X, \
             W > 0 and dW/dt < 0 on {{x in Omega_c \\ B_r : W(x) >= {c_r:e}}} where \
             Omega_c = {{x in X : W(x) <= {c:e}}} and B_r = {{|x|_2 <= {r}}}, and \
             W <= {c_r:e} < c on B_r. Hence every trajectory \
             starting in Omega_c stays in Omega_c, enters Omega_{{c_r}} in finite time and \
             stays there. Not claimed: the sampled-data (zero-order hold) loop; behaviour inside Omega_{{c_r}} beyond staying there.",
            law = law.name()
        ),
        None => "no level certified".into(),
    }
}

/// The closed-loop dReal query of a proved section (`None` without a level).
pub fn closed_loop_dreal_query(
    cond: &ClosedLoopConditions,
    region: &Region,
    cl: &ClosedLoopCertificate,
) -> Option<Result<(String, f64), symbolic::smt::SmtError>> {
    let c = cl.c?;
    let r = &cond.ir.roots;
    // δ a tenth of the smallest margin (decrease, level above c_r), as for the lifted query
    let margin = cl
        .wdot_upper_max
        .filter(|w| *w < 0.0)
        .map_or(f64::INFINITY, f64::abs)
        .min(c - cl.c_r)
        .min(c);
    let delta = if margin.is_finite() && margin > 0.0 {
        let d = margin / 10.0;
        10f64.powf(d.log10().floor()).max(1e-12)
    } else {
        1e-3
    };
    let q = crate::solver::queries::ClosedLoopFalsification {
        graph: &cond.ir.graph,
        roots: [
            r[CL_W],
            r[CL_WDOT_STABLE],
            r[CL_WDOT_DIRECT],
            r[CL_LIFT_A],
            r[CL_LIFT_NORM],
        ],
        domain: &cond.ir.domain,
        needs_lifted: cond.law.needs_lifted_decrease(),
        x_lb: &region.x_lb,
        x_ub: &region.x_ub,
        r: cl.r,
        c,
        c_r: cl.c_r,
    };
    Some(q.dreal(delta).map(|s| (s, delta)))
}
