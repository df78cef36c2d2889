//! dReal 4 on the whole-region falsification query (`smt/falsify_dreal.smt2`):
//! the choice of δ, and dReal's answer judged as data ([`DRealVerdict`]).
//!
//! dReal decides the δ-weakening of a formula: every atom `t ≥ 0` becomes
//! `t ≥ −δ`. `unsat` of the weakened formula implies `unsat` of the written
//! one, and the written query over-approximates the counterexamples in R
//! (`‖x‖² ≥ r²`, `−V ≥ 0` or `a ≥ 0 ∧ a² − ū² s ≥ 0`, non-strict), so `unsat`
//! proves the conditions on R. `delta-sat` proves nothing: it comes with a
//! box, and a point of that box counts as a counterexample only after it is
//! re-checked here in f64 and by interval arithmetic at the point, in R (the
//! same test as the built-in prover's counterexamples). Otherwise the answer
//! is `unknown`, never a proof and never a counterexample.
//!
//! δ must lie below the proved margins, or the weakened formula is
//! satisfiable even though the conditions hold ([`choose_delta`]).

use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use symbolic::Interval;

use super::run::{Model, Solver, SolverOutcome};
use crate::conditions::{
    failing, Conditions, Region, DEC_A, DEC_NORM, DEC_SQ, NUM_CONDITIONS, POS,
};
use crate::prover::{Counterexample, Margins};

/// δ when no proved margins are known (the query then is a plain search).
pub const DELTA_WITHOUT_MARGINS: f64 = 1e-3;
/// Smallest δ written: below it dReal's double-precision contractors could not
/// tell the weakening apart anyway.
pub const DELTA_FLOOR: f64 = 1e-12;
/// δ is at most the smallest proved margin divided by this.
pub const MARGIN_FACTOR: f64 = 10.0;
/// Largest dimension for which the corners of a δ-box are also re-checked.
const MAX_CORNER_DIM: usize = 8;

/// The δ of a dReal query and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeltaChoice {
    /// δ (`:precision`).
    pub delta: f64,
    /// The smallest proved margin of an atom of the query, if known.
    pub margin: Option<f64>,
    /// True if δ lies below that margin (so a finished dReal run can say `unsat`).
    pub below_margin: bool,
    /// One line: how δ was chosen.
    pub note: String,
}

/// The largest power of ten `≤ v` (for readable δs such as `1e-5`).
fn floor_pow10(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    // powf can land a hair above v
    if p > v {
        p / 10.0
    } else {
        p
    }
}

/// The smallest margin by which the proved bounds keep each atom of the
/// query away from its weakening: `V ≥ v_lower_min`; `a ≤ a_upper_max`;
/// `a² − ū² s ≤ sq_upper_max`; and on leaves proved by `a − ū‖b‖ ≤ η < 0`,
/// `a ≥ −δ` forces `a + ū‖b‖ ≥ |η| − 2δ`, hence `a² − ū² s ≤ −|η|(|η| − 2δ)`,
/// which is `< −δ` for `δ < η²/(1 + 2|η|)`. `None` if no margin is known.
pub fn smallest_margin(m: &Margins) -> Option<f64> {
    let norm = m.norm_upper_max.map(|e| e * e / (1.0 + 2.0 * e.abs()));
    [
        m.v_lower_min,
        m.a_upper_max.map(|v| -v),
        m.sq_upper_max.map(|v| -v),
        norm,
    ]
    .into_iter()
    .flatten()
    .filter(|v| v.is_finite())
    .reduce(f64::min)
}

/// δ for the falsification query: the smallest proved margin divided by
/// [`MARGIN_FACTOR`], rounded down to a power of ten, at least [`DELTA_FLOOR`];
/// [`DELTA_WITHOUT_MARGINS`] without margins (no proof to re-check).
pub fn choose_delta(margins: Option<&Margins>) -> DeltaChoice {
    match margins.and_then(smallest_margin) {
        Some(m) if m > 0.0 => {
            let d = floor_pow10(m / MARGIN_FACTOR);
            let delta = d.max(DELTA_FLOOR);
            let below_margin = delta < m;
            let note = if d >= DELTA_FLOOR {
                format!("delta = {delta:e} <= smallest proved margin {m:.3e} / {MARGIN_FACTOR}")
            } else {
                format!(
                    "delta = {delta:e} (floor); the smallest proved margin {m:.3e} is below it{}",
                    if below_margin { "" } else { ": dReal can only answer delta-sat" }
                )
            };
            DeltaChoice {
                delta,
                margin: Some(m),
                below_margin,
                note,
            }
        }
        Some(m) => DeltaChoice {
            delta: DELTA_WITHOUT_MARGINS,
            margin: Some(m),
            below_margin: false,
            note: format!(
                "delta = {DELTA_WITHOUT_MARGINS:e}: the proved margin {m:.3e} is not positive"
            ),
        },
        None => DeltaChoice {
            delta: DELTA_WITHOUT_MARGINS,
            margin: None,
            below_margin: false,
            note: format!(
                "delta = {DELTA_WITHOUT_MARGINS:e}: no proved margins (no proof), so delta-sat answers are expected near the boundary of the conditions"
            ),
        },
    }
}

/// What dReal's answer on the falsification query shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "verdict", rename_all = "kebab-case")]
pub enum DRealVerdict {
    /// `unsat` on the over-approximating falsification query: the CLF
    /// conditions hold on R.
    Proved,
    /// A point of the δ-box that violates the conditions in f64 and by
    /// interval arithmetic at the point, in R.
    Counterexample(Counterexample),
    /// Anything else (a δ-sat box without a violating point, a timeout, a
    /// crash, unreadable output): neither a proof nor a counterexample.
    Unknown {
        /// Why.
        reason: String,
    },
}

impl DRealVerdict {
    /// `proved`, `counterexample` or `unknown`.
    pub fn name(&self) -> &'static str {
        match self {
            DRealVerdict::Proved => "proved",
            DRealVerdict::Counterexample(_) => "counterexample",
            DRealVerdict::Unknown { .. } => "unknown",
        }
    }
}

/// The points of a δ-box worth re-checking: its midpoint, then (up to
/// dimension 8) its corners. Empty if a variable is missing from the box.
pub fn box_candidates(model: &Model, names: &[String]) -> Vec<Vec<f64>> {
    let Some(mid) = model.point(names) else {
        return Vec::new();
    };
    let mut out = vec![mid];
    let ivs: Option<Vec<(f64, f64)>> = names
        .iter()
        .map(|n| model.values.get(n).and_then(|v| v.interval))
        .collect();
    if let Some(ivs) = ivs.filter(|v| v.len() <= MAX_CORNER_DIM) {
        for mask in 0u32..(1 << ivs.len()) {
            let c: Vec<f64> = ivs
                .iter()
                .enumerate()
                .map(|(i, &(lo, hi))| if mask >> i & 1 == 1 { hi } else { lo })
                .collect();
            if c.iter().all(|v| v.is_finite()) && !out.contains(&c) {
                out.push(c);
            }
        }
    }
    out
}

/// Judge a dReal outcome: `unsat` is a proof; a `delta-sat` (or `sat`) box
/// is a counterexample only if `recheck` confirms one of its
/// [`box_candidates`]; everything else is unknown.
pub fn judge(
    outcome: &SolverOutcome,
    names: &[String],
    recheck: impl Fn(&[f64]) -> Option<Counterexample>,
) -> DRealVerdict {
    match outcome {
        SolverOutcome::Unsat => DRealVerdict::Proved,
        SolverOutcome::Sat { model } | SolverOutcome::DeltaSat { model, .. } => {
            let cands = box_candidates(model, names);
            if cands.is_empty() {
                return DRealVerdict::Unknown {
                    reason: format!(
                        "{} without a box for every variable ({}): nothing to re-check",
                        outcome.name(),
                        names.join(", ")
                    ),
                };
            }
            match cands.iter().find_map(|x| recheck(x)) {
                Some(c) => DRealVerdict::Counterexample(c),
                None => DRealVerdict::Unknown {
                    reason: format!(
                        "{}: no point of the box (midpoint {:?}, corners) violates the conditions in f64 and intervals; not a counterexample, not a proof",
                        outcome.name(),
                        cands[0]
                    ),
                },
            }
        }
        SolverOutcome::Unknown { reason } => DRealVerdict::Unknown {
            reason: format!("unknown: {reason}"),
        },
        SolverOutcome::Timeout => DRealVerdict::Unknown {
            reason: "timeout".into(),
        },
        SolverOutcome::Crashed { detail } => DRealVerdict::Unknown {
            reason: format!("crashed: {detail}"),
        },
        SolverOutcome::Garbage { detail } => DRealVerdict::Unknown {
            reason: format!("garbage: {detail}"),
        },
    }
}

/// Re-check a point as the built-in prover re-checks its counterexamples:
/// in R, some condition fails in f64, and interval arithmetic at the point
/// (outward rounded) confirms that failure.
pub fn recheck_point(c: &Conditions, region: &Region, x: &[f64]) -> Option<Counterexample> {
    if x.len() != c.n || !region.point_in_region(x) {
        return None;
    }
    let values = c.values(x);
    let (pf, df) = failing(&values);
    let point: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
    let fc = c.value_tape.eval_interval(&point);
    let lo = |k: usize| fc[k].lo;
    let pos_sure = pf && lo(POS) >= 0.0;
    let dec_sure = df && (lo(DEC_NORM) >= 0.0 || (lo(DEC_A) >= 0.0 && lo(DEC_SQ) >= 0.0));
    (pos_sure || dec_sure).then(|| Counterexample {
        x: x.to_vec(),
        positivity_fails: pos_sure,
        decrease_fails: dec_sure,
        values: {
            let mut v = [0.0; NUM_CONDITIONS];
            v.copy_from_slice(&values);
            v
        },
    })
}

/// The record of the dReal route, `smt/falsify_dreal.json`: δ and, after a
/// run, the solver, its outcome and the verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DRealRecord {
    /// The query file (name inside `smt/`).
    pub query: String,
    /// δ and how it was chosen.
    pub delta: DeltaChoice,
    /// `dReal v4.21.06.2 (Release Build)` or the like, after a run.
    #[serde(default)]
    pub solver: Option<String>,
    /// dReal's answer, after a run.
    #[serde(default)]
    pub outcome: Option<SolverOutcome>,
    /// What the answer shows, after a run.
    #[serde(default)]
    pub verdict: Option<DRealVerdict>,
    /// Wall-clock seconds of the run.
    #[serde(default)]
    pub seconds: Option<f64>,
}

/// The record's file name next to the query.
pub const RECORD_FILE: &str = "falsify_dreal.json";

/// Run dReal on `query` (one `(check-sat)`) and judge its answer with
/// [`recheck_point`] against `c` and `region`.
pub fn run_falsification(
    solver: &Solver,
    query: &Path,
    delta: &DeltaChoice,
    c: &Conditions,
    region: &Region,
    names: &[String],
    timeout: Duration,
) -> DRealRecord {
    let rep = solver.run_file(query, 1, timeout);
    let outcome = rep
        .outcomes
        .into_iter()
        .next()
        .unwrap_or(SolverOutcome::Garbage {
            detail: "no outcome".into(),
        });
    let verdict = judge(&outcome, names, |x| recheck_point(c, region, x));
    DRealRecord {
        query: query
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default(),
        delta: delta.clone(),
        solver: Some(solver.version.clone()),
        outcome: Some(outcome),
        verdict: Some(verdict),
        seconds: Some(rep.seconds),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn margins(v: f64, a: Option<f64>) -> Margins {
        Margins {
            v_lower_min: Some(v),
            a_upper_max: a,
            sq_upper_max: None,
            norm_upper_max: None,
        }
    }

    #[test]
    fn delta_lies_below_the_proved_margins() {
        // the figures: min V >= 1.9e-4 (pendulum), 1.7e-6 (Van der Pol)
        let p = choose_delta(Some(&margins(1.9e-4, Some(-0.3))));
        assert_eq!(p.delta, 1e-5);
        assert!(p.below_margin && p.delta <= 1.9e-4 / MARGIN_FACTOR);
        let v = choose_delta(Some(&margins(1.7e-6, Some(-0.3))));
        assert_eq!(v.delta, 1e-7);
        assert!(v.below_margin);
        // the decrease margin can be the smaller one
        let d = choose_delta(Some(&margins(0.5, Some(-2.0e-3))));
        assert_eq!(d.delta, 1e-4);
        let floor = choose_delta(Some(&margins(1e-14, None)));
        assert_eq!(floor.delta, DELTA_FLOOR);
        assert!(!floor.below_margin);
        let none = choose_delta(None);
        assert_eq!(none.delta, DELTA_WITHOUT_MARGINS);
        assert!(!none.below_margin);
    }

    #[test]
    fn norm_margin_accounts_for_the_squared_form() {
        let m = Margins {
            v_lower_min: Some(1.0),
            a_upper_max: None,
            sq_upper_max: None,
            norm_upper_max: Some(-0.01),
        };
        let s = smallest_margin(&m).unwrap();
        assert!((s - 1e-4 / 1.02).abs() < 1e-12);
    }
}
