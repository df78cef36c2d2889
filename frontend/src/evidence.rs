//! What logged data can show about a learned model, measured on held-out
//! trajectories: the only evidence about the true system when the plant is
//! known only through its data (data-only specs), and a useful check for
//! every run.
//!
//! * **Prediction error by region** ([`prediction_by_region`]): the state
//!   box X is split into shells of the normalised distance from the origin
//!   `ρ(x) = max_i |x_i| / h_i`, `h_i = max(|x_lb,i|, |x_ub,i|)` ([`box_radius`]:
//!   0 at the origin, 1 on the farthest face of X in each direction; the
//!   trainer's state scaling). A transition belongs to the shell of its start
//!   state `x_k`; shell j holds `e_{j−1} < ρ ≤ e_j` (`e_{−1} = 0`, the first
//!   shell includes ρ = 0), and one last shell holds `ρ > e_last` (outside X
//!   when `e_last = 1`). Per shell, the one-step and the H-step NRMSE of the
//!   predictions `x̂_{k+1}`, `x̂_{k+H}` from `x_k` under the logged inputs:
//!   `NRMSE = sqrt((1/n) Σ_i MSE_i / Var_i)`, with `Var_i` the variance of
//!   state i over all states of the held-out data (one normalisation for every
//!   shell, so shells compare; the same definition as
//!   [`crate::learn::eval::prediction_nrmse`]).
//! * **Decrease of W = V∘Φ along logged transitions** ([`w_decrease`]): over
//!   the held-out transitions `(x_k, u_k, x_{k+1})` with `x_k` in the
//!   certified region R (in X, `‖x_k‖₂ ≥ r`), the measured
//!   `ΔW = W(x_{k+1}) − W(x_k)` against the model's prediction
//!   `V(ẑ_{k+1}) − V(Φ(x_k))`, `ẑ_{k+1}` one lifted step from `Φ(x_k)` under
//!   `u_k`: the fraction of transitions with `W(x_{k+1}) < W(x_k)` (measured
//!   and predicted), the sign agreement, the Pearson correlation and the mean
//!   absolute error. The logged inputs are not the controller's (for random
//!   excitation W need not decrease); the comparison measures how well the
//!   model predicts W's change, which is what the lifted-model certificate
//!   relies on.
//!
//! [`model_evidence`] computes both for a [`Model`]; the functions
//! underneath take the predictor as closures, so they are tested against
//! hand-computed cases.

use symbolic::model::Model;

use crate::data::Dataset;

/// Default shell edges of [`prediction_by_region`]: quarters of ρ, then outside X.
pub const DEFAULT_SHELL_EDGES: [f64; 4] = [0.25, 0.5, 0.75, 1.0];

/// Default H of the multi-step error (capped at the longest held-out trajectory).
pub const DEFAULT_MULTI_STEP: usize = 50;

/// `ρ(x) = max_i |x_i| / max(|x_lb,i|, |x_ub,i|)`: 0 at the origin, ≤ 1 in X.
pub fn box_radius(x: &[f64], x_lb: &[f64], x_ub: &[f64]) -> f64 {
    x.iter()
        .zip(x_lb.iter().zip(x_ub))
        .map(|(v, (l, u))| v.abs() / l.abs().max(u.abs()).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

/// The shell of `rho` for ascending `edges` (see the module docs): index
/// `edges.len()` is the shell beyond the last edge.
pub fn shell_of(rho: f64, edges: &[f64]) -> usize {
    edges.iter().position(|&e| rho <= e).unwrap_or(edges.len())
}

/// The prediction error of one set of starts.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorStat {
    /// Predictions compared.
    pub starts: usize,
    /// Their NRMSE (`None` without starts).
    pub nrmse: Option<f64>,
}

/// One shell of [`PredictionByRegion`].
#[derive(Clone, Debug, PartialEq)]
pub struct RegionError {
    /// Lower end of ρ (exclusive, except 0).
    pub rho_lo: f64,
    /// Upper end of ρ (inclusive); `None` for the shell beyond the last edge.
    pub rho_hi: Option<f64>,
    /// One-step error of the starts in this shell.
    pub one_step: ErrorStat,
    /// H-step error of the starts in this shell.
    pub multi_step: ErrorStat,
}

impl RegionError {
    /// The shell in words, e.g. `0.25 < ρ ≤ 0.5`.
    pub fn label(&self) -> String {
        match self.rho_hi {
            Some(hi) if self.rho_lo == 0.0 => format!("0 ≤ ρ ≤ {hi}"),
            Some(hi) => format!("{} < ρ ≤ {hi}", self.rho_lo),
            None if self.rho_lo == 1.0 => "ρ > 1 (outside X)".into(),
            None => format!("ρ > {}", self.rho_lo),
        }
    }
}

/// Held-out prediction error by shell of ρ ([`prediction_by_region`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PredictionByRegion {
    /// H of the multi-step error (after capping at the longest trajectory).
    pub horizon: usize,
    /// One entry per shell, the last one beyond the last edge.
    pub regions: Vec<RegionError>,
    /// One-step error over all starts.
    pub one_step: ErrorStat,
    /// H-step error over all starts.
    pub multi_step: ErrorStat,
}

/// Squared errors per state, accumulated over starts.
#[derive(Clone)]
struct Acc {
    sq: Vec<f64>,
    count: usize,
}

impl Acc {
    fn new(n: usize) -> Self {
        Acc {
            sq: vec![0.0; n],
            count: 0,
        }
    }

    fn add(&mut self, pred: &[f64], truth: &[f64]) {
        for (s, (p, t)) in self.sq.iter_mut().zip(pred.iter().zip(truth)) {
            *s += (p - t) * (p - t);
        }
        self.count += 1;
    }

    fn stat(&self, var: &[f64]) -> ErrorStat {
        let nrmse = (self.count > 0).then(|| {
            let n = self.sq.len().max(1) as f64;
            let s: f64 = self
                .sq
                .iter()
                .zip(var)
                .map(|(e, v)| e / self.count as f64 / v)
                .sum();
            (s / n).sqrt()
        });
        ErrorStat {
            starts: self.count,
            nrmse,
        }
    }
}

/// Per-state variance over every state of `data` (floored at 1e-300 so a
/// constant state does not divide by 0).
fn state_variance(data: &Dataset) -> Vec<f64> {
    let n = data.n;
    let states: Vec<&Vec<f64>> = data.trajectories.iter().flat_map(|t| &t.states).collect();
    let cnt = states.len().max(1) as f64;
    let mut mean = vec![0.0; n];
    for x in &states {
        mean.iter_mut().zip(x.iter()).for_each(|(m, v)| *m += v);
    }
    mean.iter_mut().for_each(|m| *m /= cnt);
    let mut var = vec![0.0; n];
    for x in &states {
        var.iter_mut()
            .zip(x.iter().zip(&mean))
            .for_each(|(s, (v, m))| *s += (v - m) * (v - m));
    }
    var.iter().map(|s| (s / cnt).max(1e-300)).collect()
}

/// The one-step and H-step prediction error of `predict` on `data`, per
/// shell of ρ over X = [x_lb, x_ub] (module docs). `predict(x_k, inputs)`
/// returns the predicted state after `inputs.len()` steps from `x_k` under
/// those inputs (1 or H of them). Every start `x_k` with a successor is a
/// one-step start; every start with H successors in its trajectory an H-step
/// start. `horizon` is capped at the longest trajectory (at least 1).
pub fn prediction_by_region(
    data: &Dataset,
    x_lb: &[f64],
    x_ub: &[f64],
    edges: &[f64],
    horizon: usize,
    mut predict: impl FnMut(&[f64], &[Vec<f64>]) -> Vec<f64>,
) -> PredictionByRegion {
    let n = data.n;
    let longest = data
        .trajectories
        .iter()
        .map(|t| t.inputs.len())
        .max()
        .unwrap_or(0);
    let h = horizon.min(longest).max(1);
    let var = state_variance(data);
    let shells = edges.len() + 1;
    let mut one = vec![Acc::new(n); shells];
    let mut multi = vec![Acc::new(n); shells];
    let mut one_all = Acc::new(n);
    let mut multi_all = Acc::new(n);
    for tr in &data.trajectories {
        let len = tr.inputs.len().min(tr.states.len().saturating_sub(1));
        for k in 0..len {
            let x = &tr.states[k];
            let s = shell_of(box_radius(x, x_lb, x_ub), edges);
            let p = predict(x, &tr.inputs[k..k + 1]);
            one[s].add(&p, &tr.states[k + 1]);
            one_all.add(&p, &tr.states[k + 1]);
            if k + h <= len {
                let p = predict(x, &tr.inputs[k..k + h]);
                multi[s].add(&p, &tr.states[k + h]);
                multi_all.add(&p, &tr.states[k + h]);
            }
        }
    }
    let regions = (0..shells)
        .map(|j| RegionError {
            rho_lo: if j == 0 { 0.0 } else { edges[j - 1] },
            rho_hi: edges.get(j).copied(),
            one_step: one[j].stat(&var),
            multi_step: multi[j].stat(&var),
        })
        .collect();
    PredictionByRegion {
        horizon: h,
        regions,
        one_step: one_all.stat(&var),
        multi_step: multi_all.stat(&var),
    }
}

/// The decrease of W along logged transitions ([`w_decrease`]). The
/// fractions and errors are `None` without transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct WDecrease {
    /// Transitions compared (start in the region).
    pub transitions: usize,
    /// Transitions left out (start outside the region: in the ball or outside X).
    pub excluded: usize,
    /// Fraction with `W(x_{k+1}) < W(x_k)` (measured).
    pub measured_decrease: Option<f64>,
    /// Fraction whose predicted ΔW is < 0.
    pub predicted_decrease: Option<f64>,
    /// Fraction where the predicted ΔW < 0 exactly when the measured ΔW < 0.
    pub sign_agreement: Option<f64>,
    /// Pearson correlation of predicted and measured ΔW (`None` for fewer
    /// than 2 transitions or a constant series).
    pub correlation: Option<f64>,
    /// Mean |predicted ΔW − measured ΔW|.
    pub mean_abs_error: Option<f64>,
    /// Mean |measured ΔW| (the scale of the error).
    pub mean_abs_measured: Option<f64>,
}

/// Pearson correlation of two equally long series (`None` for fewer than 2
/// values or zero variance).
pub fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let k = a.len().min(b.len());
    if k < 2 {
        return None;
    }
    let ma = a[..k].iter().sum::<f64>() / k as f64;
    let mb = b[..k].iter().sum::<f64>() / k as f64;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a[..k].iter().zip(&b[..k]) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    let d = (saa * sbb).sqrt();
    (d > 0.0 && d.is_finite()).then(|| sab / d)
}

/// W's measured and predicted change over the transitions of `data` whose
/// start satisfies `in_region`: `w(x)` is W, `predicted_dw(x_k, u_k)` the
/// model's predicted `W(x_{k+1}) − W(x_k)`.
pub fn w_decrease(
    data: &Dataset,
    in_region: impl Fn(&[f64]) -> bool,
    w: impl Fn(&[f64]) -> f64,
    predicted_dw: impl Fn(&[f64], &[f64]) -> f64,
) -> WDecrease {
    let (mut measured, mut predicted) = (Vec::new(), Vec::new());
    let mut excluded = 0;
    for (x, u, xn) in data.pairs() {
        if !in_region(x) {
            excluded += 1;
            continue;
        }
        measured.push(w(xn) - w(x));
        predicted.push(predicted_dw(x, u));
    }
    let k = measured.len();
    let frac = |c: usize| (k > 0).then(|| c as f64 / k as f64);
    let mean = |s: f64| (k > 0).then(|| s / k as f64);
    WDecrease {
        transitions: k,
        excluded,
        measured_decrease: frac(measured.iter().filter(|&&d| d < 0.0).count()),
        predicted_decrease: frac(predicted.iter().filter(|&&d| d < 0.0).count()),
        sign_agreement: frac(
            measured
                .iter()
                .zip(&predicted)
                .filter(|(m, p)| (**m < 0.0) == (**p < 0.0))
                .count(),
        ),
        correlation: pearson(&measured, &predicted),
        mean_abs_error: mean(
            measured
                .iter()
                .zip(&predicted)
                .map(|(m, p)| (p - m).abs())
                .sum(),
        ),
        mean_abs_measured: mean(measured.iter().map(|m| m.abs()).sum()),
    }
}

/// What the held-out data show about a model ([`model_evidence`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DataEvidence {
    /// Held-out trajectories used.
    pub held_out_trajectories: usize,
    /// The fraction of trajectories held out by the split.
    pub held_out_fraction: f64,
    /// The seed of the split ([`Dataset::split`]).
    pub split_seed: u64,
    /// Prediction error by shell of ρ.
    pub prediction: PredictionByRegion,
    /// W along the held-out transitions.
    pub w: WDecrease,
}

/// [`prediction_by_region`] (default shells and H, the decoded lifted model:
/// `x̂ = Φ⁻¹(ẑ)`, `ẑ` rolled from `Φ(x_k)` under the logged inputs) and
/// [`w_decrease`] (region R of the model: in X, `‖x‖₂ ≥ r`) for `model` on
/// the held-out part `held_out` of a split with `held_out_fraction` and
/// `split_seed` (recorded, not used).
pub fn model_evidence(
    model: &Model,
    held_out: &Dataset,
    held_out_fraction: f64,
    split_seed: u64,
) -> DataEvidence {
    let sys = &model.system;
    let prediction = prediction_by_region(
        held_out,
        &sys.x_lb,
        &sys.x_ub,
        &DEFAULT_SHELL_EDGES,
        DEFAULT_MULTI_STEP,
        |x, inputs| {
            let mut z = model.encoder.eval(x);
            for u in inputs {
                z = model.lifted.step(&z, u);
            }
            model.decoder.eval(&z)
        },
    );
    let in_region = |x: &[f64]| {
        let inside = x
            .iter()
            .zip(sys.x_lb.iter().zip(&sys.x_ub))
            .all(|(v, (l, u))| l <= v && v <= u);
        inside && x.iter().map(|v| v * v).sum::<f64>().sqrt() >= sys.r
    };
    let w = |x: &[f64]| model.clf.eval(&model.encoder.eval(x));
    let predicted_dw = |x: &[f64], u: &[f64]| {
        let z = model.encoder.eval(x);
        model.clf.eval(&model.lifted.step(&z, u)) - model.clf.eval(&z)
    };
    DataEvidence {
        held_out_trajectories: held_out.trajectories.len(),
        held_out_fraction,
        split_seed,
        prediction,
        w: w_decrease(held_out, in_region, w, predicted_dw),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Trajectory;

    fn one_d(states: &[f64], inputs: &[f64]) -> Dataset {
        Dataset {
            n: 1,
            m: 1,
            trajectories: vec![Trajectory {
                states: states.iter().map(|&v| vec![v]).collect(),
                inputs: inputs.iter().map(|&v| vec![v]).collect(),
            }],
        }
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
    }

    #[test]
    fn box_radius_and_shells_by_hand() {
        // h = (max(1, 2), max(2, 1)) = (2, 2): ρ = max(0.5/2, 1/2) = 0.5
        close(box_radius(&[0.5, -1.0], &[-1.0, -2.0], &[2.0, 1.0]), 0.5);
        close(box_radius(&[0.0, 0.0], &[-1.0, -2.0], &[2.0, 1.0]), 0.0);
        let e = [0.5, 1.0];
        assert_eq!(shell_of(0.0, &e), 0);
        assert_eq!(shell_of(0.5, &e), 0, "upper edge inclusive");
        assert_eq!(shell_of(0.6, &e), 1);
        assert_eq!(shell_of(1.0, &e), 1, "the face of X is in X");
        assert_eq!(shell_of(1.2, &e), 2, "beyond the last edge");
    }

    /// States 1, 0.4, 0.2, 0 on X = [−1, 1], predictor x̂_{k+j} = 0.5^j x_k.
    /// Mean 0.4, Var = (0.36 + 0 + 0.04 + 0.16)/4 = 0.14.
    /// One step: from 1 (ρ = 1, shell 1): 0.5 vs 0.4, e = 0.1; from 0.4
    /// (shell 0): 0.2 vs 0.2, e = 0; from 0.2 (shell 0): 0.1 vs 0, e = 0.1.
    /// Shell 0: MSE 0.005, NRMSE sqrt(0.005/0.14); shell 1: sqrt(0.01/0.14);
    /// all: sqrt((0.02/3)/0.14).
    /// Two steps: from 1 (shell 1): 0.25 vs 0.2, e = 0.05; from 0.4 (shell 0):
    /// 0.1 vs 0, e = 0.1.
    #[test]
    fn prediction_error_by_region_by_hand() {
        let d = one_d(&[1.0, 0.4, 0.2, 0.0], &[0.0, 0.0, 0.0]);
        let pred = |x: &[f64], us: &[Vec<f64>]| vec![x[0] * 0.5f64.powi(us.len() as i32)];
        let r = prediction_by_region(&d, &[-1.0], &[1.0], &[0.5, 1.0], 2, pred);
        assert_eq!(r.horizon, 2);
        assert_eq!(r.regions.len(), 3);
        let s0 = &r.regions[0];
        assert_eq!((s0.one_step.starts, s0.multi_step.starts), (2, 1));
        close(s0.one_step.nrmse.unwrap(), (0.005f64 / 0.14).sqrt());
        close(s0.multi_step.nrmse.unwrap(), (0.01f64 / 0.14).sqrt());
        let s1 = &r.regions[1];
        assert_eq!((s1.one_step.starts, s1.multi_step.starts), (1, 1));
        close(s1.one_step.nrmse.unwrap(), (0.01f64 / 0.14).sqrt());
        close(s1.multi_step.nrmse.unwrap(), (0.0025f64 / 0.14).sqrt());
        let s2 = &r.regions[2];
        assert_eq!((s2.one_step.starts, s2.one_step.nrmse), (0, None));
        assert_eq!(s2.label(), "ρ > 1 (outside X)");
        assert_eq!(s0.label(), "0 ≤ ρ ≤ 0.5");
        assert_eq!(s1.label(), "0.5 < ρ ≤ 1");
        assert_eq!(r.one_step.starts, 3);
        close(r.one_step.nrmse.unwrap(), (0.02f64 / 3.0 / 0.14).sqrt());
        close(
            r.multi_step.nrmse.unwrap(),
            ((0.0025f64 + 0.01) / 2.0 / 0.14).sqrt(),
        );
        // H is capped at the longest trajectory (3 inputs): one H-step start
        let r = prediction_by_region(&d, &[-1.0], &[1.0], &[0.5, 1.0], 50, pred);
        assert_eq!((r.horizon, r.multi_step.starts), (3, 1));
        // from 1: 0.125 vs 0
        close(
            r.multi_step.nrmse.unwrap(),
            (0.125f64 * 0.125 / 0.14).sqrt(),
        );
    }

    /// Two states, the second predicted exactly: NRMSE = sqrt((MSE_0/Var_0 + 0)/2).
    #[test]
    fn nrmse_averages_the_states() {
        let d = Dataset {
            n: 2,
            m: 1,
            trajectories: vec![Trajectory {
                states: vec![vec![1.0, 2.0], vec![0.0, 0.0]],
                inputs: vec![vec![0.0]],
            }],
        };
        // Var_0 = 0.25, Var_1 = 1; error in state 0 only: 0.5
        let r = prediction_by_region(&d, &[-1.0, -2.0], &[1.0, 2.0], &[1.0], 1, |_, _| {
            vec![0.5, 0.0]
        });
        close(
            r.one_step.nrmse.unwrap(),
            ((0.25f64 / 0.25 + 0.0) / 2.0).sqrt(),
        );
        // ρ(1, 2) = max(1/1, 2/2) = 1: the shell up to 1
        assert_eq!(r.regions[0].one_step.starts, 1);
    }

    /// Data of `x⁺ = 0.5 x + u` except the last step; W = x², predicted
    /// ΔW = (0.5 x + u)² − x².
    /// Transitions: 1 → 0.4 (u = −0.1), 0.4 → 0.5 (u = 0.3), 0.5 → 0.1 (u = −0.2).
    /// Measured ΔW: 0.16 − 1 = −0.84, 0.25 − 0.16 = 0.09, 0.01 − 0.25 = −0.24.
    /// Predicted ΔW: −0.84, 0.09, 0.05² − 0.25 = −0.2475.
    #[test]
    fn w_decrease_by_hand() {
        let d = one_d(&[1.0, 0.4, 0.5, 0.1], &[-0.1, 0.3, -0.2]);
        let w = |x: &[f64]| x[0] * x[0];
        let dw = |x: &[f64], u: &[f64]| (0.5 * x[0] + u[0]).powi(2) - x[0] * x[0];
        let r = w_decrease(&d, |_| true, w, dw);
        assert_eq!((r.transitions, r.excluded), (3, 0));
        close(r.measured_decrease.unwrap(), 2.0 / 3.0);
        close(r.predicted_decrease.unwrap(), 2.0 / 3.0);
        close(r.sign_agreement.unwrap(), 1.0);
        // |−0.2475 + 0.24| = 0.0075 on one transition
        close(r.mean_abs_error.unwrap(), 0.0075 / 3.0);
        close(r.mean_abs_measured.unwrap(), (0.84 + 0.09 + 0.24) / 3.0);
        // deviations from the means −0.33 and −0.3325:
        // a = (−0.51, 0.42, 0.09), b = (−0.5075, 0.4225, 0.085);
        // Σab = 0.443925, Σa² = 0.4446, Σb² = 0.4432875
        close(
            r.correlation.unwrap(),
            0.443925 / (0.4446f64 * 0.4432875).sqrt(),
        );
        // the region test leaves out the start 0.4 (e.g. inside the ball r = 0.45)
        let r = w_decrease(&d, |x| x[0].abs() >= 0.45, w, dw);
        assert_eq!((r.transitions, r.excluded), (2, 1));
        close(r.measured_decrease.unwrap(), 1.0);
        close(r.sign_agreement.unwrap(), 1.0);
        // a predictor with the wrong sign everywhere
        let r = w_decrease(&d, |_| true, w, |x, u| -dw(x, u));
        close(r.sign_agreement.unwrap(), 0.0);
        close(r.predicted_decrease.unwrap(), 1.0 / 3.0);
        close(
            r.correlation.unwrap(),
            -0.443925 / (0.4446f64 * 0.4432875).sqrt(),
        );
        // nothing in the region
        let r = w_decrease(&d, |_| false, w, dw);
        assert_eq!((r.transitions, r.excluded, r.correlation), (0, 3, None));
        assert_eq!(r.measured_decrease, None);
    }

    #[test]
    fn pearson_edge_cases() {
        assert_eq!(pearson(&[1.0], &[2.0]), None);
        assert_eq!(pearson(&[1.0, 1.0], &[2.0, 3.0]), None, "constant series");
        close(pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]).unwrap(), 1.0);
        close(pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]).unwrap(), -1.0);
    }
}
