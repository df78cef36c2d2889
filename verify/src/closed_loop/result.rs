//! The closed-loop search's data: the arguments and statuses of leaves,
//! counterexamples, the search's configuration, its verdict and result.

use super::*;

/// Which algebraic form of the controller proved the decrease on a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClForm {
    /// `s/((r − a)d)`.
    #[serde(rename = "stable")]
    Stable,
    /// `(a + r)/(s d)`.
    #[serde(rename = "direct")]
    Direct,
    /// No form: under a plant law the decrease disjunct that holds on the
    /// box implies `Ẇ < 0` (Sontag's and Lin–Sontag's property on the
    /// plant's own `a, b`; docs/closed-loop.md, "The plant laws").
    #[serde(rename = "implied")]
    Implied,
}

impl ClForm {
    /// The root index of `Ẇ` in this form (`None` for [`ClForm::Implied`],
    /// whose argument is the disjunct's).
    pub fn root(self) -> Option<usize> {
        match self {
            ClForm::Stable => Some(CL_WDOT_STABLE),
            ClForm::Direct => Some(CL_WDOT_DIRECT),
            ClForm::Implied => None,
        }
    }
}

/// The lifted-decrease disjunct that holds on a box (Lin–Sontag only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LiftedDisjunct {
    /// `a < 0`.
    #[serde(rename = "a<0")]
    A,
    /// `a − ū‖b‖ < 0`.
    #[serde(rename = "a-ubar*|b|<0")]
    Norm,
    /// `a² − ū² s < 0`.
    #[serde(rename = "a^2-ubar^2*s<0")]
    Sq,
}

impl LiftedDisjunct {
    pub(super) fn of_root(k: usize) -> Self {
        if k == CL_LIFT_A {
            LiftedDisjunct::A
        } else if k == CL_LIFT_NORM {
            LiftedDisjunct::Norm
        } else {
            LiftedDisjunct::Sq
        }
    }

    /// The root index.
    pub fn root(self) -> usize {
        match self {
            LiftedDisjunct::A => CL_LIFT_A,
            LiftedDisjunct::Norm => CL_LIFT_NORM,
            LiftedDisjunct::Sq => CL_LIFT_SQ,
        }
    }
}

/// How the obligations were proved on a leaf.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClProof {
    /// Argument for `W > 0`.
    pub pos: Argument,
    /// The controller form of the decrease proof.
    pub form: ClForm,
    /// Argument for `Ẇ < 0`.
    pub dec_arg: Argument,
    /// Proved upper bound of `Ẇ` on the leaf: < 0 for the forms; for
    /// [`ClForm::Implied`] the forms' interval bound of `Ẇ` itself, which may
    /// be ≥ 0 or infinite (the disjunct, not this bound, proves `Ẇ < 0`).
    /// JSON has no infinity: +∞ is written as `null` and read back as +∞.
    #[serde(with = "upper_bound_or_null")]
    pub dec_upper: f64,
    /// The lifted-decrease disjunct and its argument (Lin–Sontag only).
    pub lifted: Option<(LiftedDisjunct, Argument)>,
    /// `Some(L)`: the decrease was proved only on the part of the leaf where
    /// `W ≤ L` ([`ClosedLoopConditions::tighten_to_band`]), which holds all
    /// of the leaf's part of Ω_c because the certified level is at most L
    /// (the search keeps `c < L`; the checker re-proves the leaf with
    /// `W ≤ c` and refuses `c > L`). `None` (not written): on the whole leaf.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level: Option<f64>,
    /// `Some(F)`: the decrease was proved only on the part of the leaf where
    /// `W ≥ F`, which holds all of the leaf's part outside Ω_{c_r} because
    /// `c_r ≥ F` (F is the bound of W on the ball found before the search,
    /// and c_r is at least it; the checker re-proves the leaf with `W ≥ c_r`
    /// and refuses `c_r < F`). `None` (not written): no such restriction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor: Option<f64>,
}

/// Serde of an upper bound that may be +∞ (no finite bound): a number, or
/// `null` for +∞ (serde_json would write `null` for it anyway, and then fail
/// to read its own output). NaN, which no bound here is, also reads back as
/// +∞: the weakest upper bound, never a stronger claim.
mod upper_bound_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

/// Why a leaf was not proved (it then bounds the level `c` by its lower bound of W).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoundReason {
    /// A re-checked counterexample lies at its centre.
    #[serde(rename = "counterexample")]
    Counterexample,
    /// Its lower bound of W is high enough that proving it cannot raise `c` much.
    #[serde(rename = "above-level")]
    AboveLevel,
    /// Below the minimum width, neither proved nor refuted.
    #[serde(rename = "unresolved")]
    Unresolved,
    /// The budget ended before it was processed.
    #[serde(rename = "budget")]
    Budget,
}

/// The status of a leaf.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum ClLeafStatus {
    /// The obligations hold on the whole leaf.
    Proved(ClProof),
    /// The leaf lies inside the open ball `B_r`.
    Excluded,
    /// `W < c_r` on the whole leaf: it lies inside `Ω_{c_r}`, the set the
    /// claim ends in, so nothing is claimed about `Ẇ` there.
    Sublevel,
    /// Not proved: `W > c` must hold on it.
    Bounding {
        /// Why.
        reason: BoundReason,
    },
}

/// A leaf box of the closed-loop search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClLeaf {
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// Proved lower bound of W on the leaf.
    pub w_lo: f64,
    /// Proved upper bound of W on the leaf.
    pub w_hi: f64,
    /// Proved lower bound of W on the faces of the leaf that lie on ∂X, if any.
    pub face_lo: Option<f64>,
    /// Status and proof.
    #[serde(flatten)]
    pub status: ClLeafStatus,
    /// W's affine form on the leaf from the search's enclosure
    /// ([`ClosedLoopConditions::w_form`]: over the leaf's noise symbols, of
    /// first or second order), kept for the
    /// volume bound on proved and excluded leaves while the search finishes;
    /// empty otherwise, in a finished search's result and in a certificate
    /// read back (not written: the checker does not use it).
    #[serde(skip)]
    pub w_form: Vec<f64>,
}

impl ClLeaf {
    /// The leaf's box as intervals.
    pub fn intervals(&self) -> Vec<Interval> {
        self.lo
            .iter()
            .zip(&self.hi)
            .map(|(&lo, &hi)| Interval { lo, hi })
            .collect()
    }
}

/// A re-checked closed-loop counterexample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClCounterexample {
    /// The point (outside B_r, in X).
    pub x: Vec<f64>,
    /// `W(x)` in f64.
    pub w: f64,
    /// `Ẇ(x)` in f64 under the deployed law.
    pub wdot: f64,
    /// `W ≤ 0` here (positivity fails) rather than `Ẇ ≥ 0`.
    pub positivity_fails: bool,
}

/// Budgets and settings of the closed-loop search.
#[derive(Clone, Debug, PartialEq)]
pub struct RoaConfig {
    /// Wall-clock limit.
    pub time_limit: Option<Duration>,
    /// Maximum boxes processed.
    pub max_boxes: usize,
    /// Boxes whose widest side is below this are not split.
    pub min_width: f64,
    /// Boxes meeting the closed ball `B_r` are split until their widest side is below this.
    pub ball_width: f64,
    /// An unproved box is refined while its lower bound of W is below `c_hi − rel_tol·|c_hi|`.
    pub rel_tol: f64,
    /// Worker threads (0 = rayon's default).
    pub threads: usize,
    /// Boxes per parallel chunk.
    pub chunk: usize,
    /// At most this many counterexamples are kept.
    pub max_counterexamples: usize,
    /// Uniform samples of X for the sampled volume of Ω_c.
    pub samples: usize,
    /// Seed of those samples.
    pub seed: u64,
    /// The run's shared budget (time limit, Ctrl-C), checked before every box.
    pub budget: Budget,
    /// Which side of a box is split when it is refined (boxes that meet the
    /// ball `B_r` are always split on their widest side).
    pub split: SplitRule,
    /// The order boxes are processed in.
    pub order: SearchOrder,
    /// Leave unrefined every box on which `W` is proved below the bound
    /// `c_r` of W over the ball (found first, on a cover of `B_r`): such a
    /// box lies inside `Ω_{c_r}`, where the claim asks nothing. Off, every
    /// box outside `B_r` must be proved decreasing (the benchmark's baseline).
    pub exclude_sublevel: bool,
    /// Shrink the ball when W's bound on it exceeds half the level W allows
    /// ([`BallFit`]; needs `exclude_sublevel`, which computes that bound).
    pub fit_ball: bool,
}

/// The order of the closed-loop search.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SearchOrder {
    /// Lowest lower bound of W first; boxes that cannot lower the level are
    /// not refined.
    #[default]
    LowestW,
    /// Level by level (breadth first), refining every box below the
    /// optimistic estimate of the level (the previous search; a baseline).
    LevelByLevel,
}

impl RoaConfig {
    /// Defaults for a region: `min_width = 1e-4·widest side`, `ball_width = r/8`
    /// (`r/4` from 4 states on, where the ball's surface holds many more boxes).
    pub fn for_region(region: &Region) -> Self {
        let widest = region
            .x_lb
            .iter()
            .zip(&region.x_ub)
            .map(|(l, h)| h - l)
            .fold(0.0, f64::max);
        let n = region.x_lb.len();
        RoaConfig {
            time_limit: Some(Duration::from_secs(300)),
            max_boxes: 2_000_000,
            min_width: 1e-4 * widest,
            ball_width: if n >= 4 {
                region.r / 4.0
            } else {
                region.r / 8.0
            },
            rel_tol: 0.01,
            threads: 0,
            chunk: 4096,
            max_counterexamples: 256,
            samples: 100_000,
            seed: 0,
            budget: Budget::unlimited(),
            // unit-free: the widest side relative to X's side (measured
            // in docs/closed-loop.md; the lifted prover keeps the widest)
            split: SplitRule::Scaled,
            order: SearchOrder::default(),
            exclude_sublevel: true,
            fit_ball: true,
        }
    }
}

/// Verdict of the closed-loop search.
#[derive(Clone, Debug, PartialEq)]
pub enum RoaVerdict {
    /// A level `c > c_r` was certified.
    Proved,
    /// No level above `c_r`, and re-checked counterexamples exist.
    Counterexample,
    /// No level above `c_r`; the reason.
    Unknown(String),
}

impl RoaVerdict {
    /// `proved`, `counterexample` or `unknown`.
    pub fn name(&self) -> &'static str {
        match self {
            RoaVerdict::Proved => "proved",
            RoaVerdict::Counterexample => "counterexample",
            RoaVerdict::Unknown(_) => "unknown",
        }
    }
}

/// Everything the closed-loop search found.
#[derive(Clone, Debug)]
pub struct RoaResult {
    /// The verdict.
    pub verdict: RoaVerdict,
    /// The certified level c (strictly below every bound; `None` if no bound is finite).
    pub c: Option<f64>,
    /// Proved upper bound of W over the closed ball `B_r`.
    pub c_r: f64,
    /// Upper estimate of the achievable level (W at counterexamples and face centres).
    pub c_hi: f64,
    /// What limits c, in words.
    pub limited_by: String,
    /// Leaves in a deterministic order.
    pub leaves: Vec<ClLeaf>,
    /// Re-checked counterexamples (lowest W first).
    pub counterexamples: Vec<ClCounterexample>,
    /// Points where an obligation fails in f64 (counterexamples first), for the learner.
    pub candidates: Vec<Vec<f64>>,
    /// Certified volume of Ω_c (leaves with `W ≤ c` proved), fraction of X.
    pub certified_fraction: f64,
    /// Sampled volume of Ω_c, fraction of X.
    pub sampled_fraction: f64,
    /// Boxes processed.
    pub boxes: usize,
    /// Why the search stopped early, if it did.
    pub stop_reason: Option<String>,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Radius of the ball `B_r` the search excluded: the spec's, or a
    /// smaller one fitted to W ([`BallFit`]).
    pub r: f64,
    /// How the ball was fitted, when it was shrunk.
    pub ball_fit: Option<BallFit>,
}

/// The excluded ball shrunk to fit W (docs/closed-loop.md, "Fitting the
/// ball"): the claim needs `c > c_r = max W on B_r`, and a ball too large
/// for W's level sets makes that impossible whatever the decrease. A smaller
/// ball only strengthens the claim (trajectories end in a smaller Ω_{c_r}).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BallFit {
    /// The spec's radius.
    pub spec_r: f64,
    /// The proved bound of W over the spec's ball.
    pub spec_c_r: f64,
    /// The sampled estimate of the level W allows (least W on ∂X and at
    /// sampled points where no admissible input decreases W), which the
    /// spec's `c_r` exceeded half of.
    pub level_estimate: f64,
}

impl BallFit {
    /// One line for the CLI and the report.
    pub fn describe(&self, r: f64) -> String {
        format!(
            "r = {r:.4e}, the spec's r = {} shrunk: W reaches {:.4e} on B_{}, more than half \
             the level {:.4e} that W allows (sampled), and the claim needs c > c_r",
            self.spec_r, self.spec_c_r, self.spec_r, self.level_estimate
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A leaf proved through a decrease disjunct may have no finite bound of
    /// Ẇ itself; its certificate must still read back (it once failed with
    /// "invalid type: null, expected f64" on an HCW run).
    #[test]
    fn an_infinite_wdot_bound_round_trips_through_json() {
        for dec_upper in [f64::INFINITY, -0.25, 3.5e-7] {
            let p = ClProof {
                pos: Argument::Affine,
                form: ClForm::Implied,
                dec_arg: Argument::Affine,
                dec_upper,
                lifted: Some((LiftedDisjunct::Norm, Argument::Affine)),
                level: None,
                floor: None,
            };
            let json = serde_json::to_string(&p).expect("serialises");
            let back: ClProof = serde_json::from_str(&json).expect("reads back");
            assert_eq!(back, p, "{json}");
        }
        let nan = ClProof {
            pos: Argument::Interval,
            form: ClForm::Implied,
            dec_arg: Argument::Interval,
            dec_upper: f64::NAN,
            lifted: None,
            level: None,
            floor: None,
        };
        let back: ClProof =
            serde_json::from_str(&serde_json::to_string(&nan).unwrap()).expect("reads back");
        assert_eq!(back.dec_upper, f64::INFINITY, "NaN reads back as no bound");
    }
}
