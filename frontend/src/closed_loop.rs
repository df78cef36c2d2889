//! Closed loop on the true plant: RK4 at the sample time T with zero-order
//! hold, the controller evaluated in-tool.
//!
//! The in-tool controller is the same simplified IR the Rust writer prints
//! (Φ over x; V, a, b over z; simplified under iteration/node limits only, so
//! the result is deterministic), run on compiled tapes with the runtime
//! crate's elementary functions and its Sontag / Lin–Sontag formulas, so it
//! agrees bit for bit with a generated controller crate (checked by the CLI
//! tests against `emit::rust`).
//!
//! Convergence: a run *settles* at step k if `‖x_j‖₂ < r_goal` for every
//! `j ≥ k` up to the horizon; it *converges* if it settles. The default
//! `r_goal` is the certificate's excluded radius r.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::nn::{ClfTerms, ModelFile};
use symbolic::simplify::{simplify, Limits};
use symbolic::{Graph, Id, Op, Tape};

use crate::sim::Plant;
use crate::spec::{SpecError, SystemSpec};

/// Errors of the closed loop.
#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopError {
    /// The model's shapes are inconsistent.
    #[error("model: {0}")]
    Shape(#[from] symbolic::nn::ShapeError),
    /// The spec text stored in the model does not parse.
    #[error("model's system.spec_toml: {0}")]
    Spec(#[from] SpecError),
    /// The model and the plant do not fit together.
    #[error("{0}")]
    Mismatch(String),
}

/// A tape and the slots of its outputs.
#[derive(Clone, Debug)]
struct SlotTape {
    tape: Tape,
    outputs: Vec<u32>,
}

impl SlotTape {
    fn new(g: &Graph, roots: &[Id]) -> Self {
        let order = g.reachable(roots);
        let outputs = roots
            .iter()
            .map(|r| order.binary_search(r).expect("root is reachable") as u32)
            .collect();
        SlotTape {
            tape: Tape::new(g, roots),
            outputs,
        }
    }

    fn eval(&self, x: &[f64], scratch: &mut [f64], out: &mut [f64]) {
        for (k, ins) in self.tape.instrs().iter().enumerate() {
            let (a, b) = (scratch[ins.a as usize], scratch[ins.b as usize]);
            scratch[k] = match ins.op {
                Op::Var(i) => x[i as usize],
                Op::Powi(p) => runtime::powi(a, p),
                Op::Sqrt => runtime::sqrt(a),
                Op::Abs => runtime::abs(a),
                Op::Tanh => runtime::tanh(a),
                Op::Sin => runtime::sin(a),
                Op::Cos => runtime::cos(a),
                Op::Exp => runtime::exp(a),
                op @ (Op::Const(_) | Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Neg) => {
                    op.eval(a, b)
                }
            };
        }
        for (o, &s) in out.iter_mut().zip(&self.outputs) {
            *o = scratch[s as usize];
        }
    }
}

/// Simplifier limits without a wall-clock limit (deterministic results);
/// the same as `emit::rust::deterministic_limits`.
pub fn deterministic_limits() -> Limits {
    Limits {
        iterations: 8,
        nodes: 50_000,
        seconds: 1.0e6,
    }
}

/// The in-tool controller of a trained model.
#[derive(Clone, Debug)]
pub struct Controller {
    phi: SlotTape,
    terms: SlotTape,
    n: usize,
    m: usize,
    n_lifted: usize,
    u_bar: f64,
    saturate: bool,
}

/// Reusable buffers of a [`Controller`].
#[derive(Clone, Debug)]
pub struct ControllerScratch {
    phi: Vec<f64>,
    z: Vec<f64>,
    terms: Vec<f64>,
    out: Vec<f64>,
}

impl Controller {
    /// Build the controller of a validated model (Sontag, or Lin–Sontag
    /// bounded by ū with `saturate`).
    pub fn from_model(model: &ModelFile, saturate: bool) -> Result<Self, ClosedLoopError> {
        model.validate()?;
        let limits = deterministic_limits();
        let n = model.system.states.len();
        let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let mut g = Graph::with_vars(&names);
        let x = g.vars();
        let phi = model.encoder.build(&mut g, &x);
        let phi_s = simplify(&g, &phi, &limits);
        let terms = ClfTerms::build(&model.clf, &model.lifted);
        let mut roots = vec![terms.v, terms.a];
        roots.extend(&terms.b);
        let terms_s = simplify(&terms.graph, &roots, &limits);
        Ok(Controller {
            phi: SlotTape::new(&phi_s.graph, &phi_s.roots),
            terms: SlotTape::new(&terms_s.graph, &terms_s.roots),
            n,
            m: model.system.inputs.len(),
            n_lifted: phi.len(),
            u_bar: model.system.u_bar,
            saturate,
        })
    }

    /// n.
    pub fn n(&self) -> usize {
        self.n
    }

    /// m.
    pub fn m(&self) -> usize {
        self.m
    }

    /// Buffers for [`Controller::eval_into`].
    pub fn scratch(&self) -> ControllerScratch {
        ControllerScratch {
            phi: self.phi.tape.scratch(),
            z: vec![0.0; self.n_lifted],
            terms: self.terms.tape.scratch(),
            out: vec![0.0; self.m + 2],
        }
    }

    /// Write u(x) into `u` and return V(Φ(x)), without allocation.
    pub fn eval_into(&self, x: &[f64], s: &mut ControllerScratch, u: &mut [f64]) -> f64 {
        self.phi.eval(x, &mut s.phi, &mut s.z);
        self.terms.eval(&s.z, &mut s.terms, &mut s.out);
        sontag_into(s.out[1], &s.out[2..], self.u_bar, self.saturate, u);
        s.out[0]
    }

    /// `(u(x), V(Φ(x)))` (allocates).
    pub fn eval(&self, x: &[f64]) -> (Vec<f64>, f64) {
        let mut s = self.scratch();
        let mut u = vec![0.0; self.m];
        let v = self.eval_into(x, &mut s, &mut u);
        (u, v)
    }
}

/// Sontag's formula (stable form) or Lin–Sontag's bounded formula for a
/// runtime-sized `b`: the operations of `runtime::sontag` /
/// `runtime::lin_sontag`, in the same order, so results are identical.
pub fn sontag_into(a: f64, b: &[f64], u_bar: f64, saturate: bool, u: &mut [f64]) {
    let sq = |v: &[f64]| v.iter().fold(0.0, |s, x| s + x * x);
    u.iter_mut().for_each(|v| *v = 0.0);
    if !saturate {
        let s = sq(b);
        if s == 0.0 {
            return;
        }
        let r = runtime::sqrt(a * a + s * s);
        let k = if a <= 0.0 { s / (r - a) } else { (a + r) / s };
        for (ui, bi) in u.iter_mut().zip(b) {
            *ui = -bi * k;
        }
        return;
    }
    let mut s = 0.0;
    for bi in b {
        let beta = u_bar * bi;
        s += beta * beta;
    }
    if s == 0.0 {
        return;
    }
    let r = runtime::sqrt(a * a + s * s);
    let d = 1.0 + runtime::sqrt(1.0 + s);
    let k = if a <= 0.0 {
        s / ((r - a) * d)
    } else {
        (a + r) / (s * d)
    };
    for (ui, bi) in u.iter_mut().zip(b) {
        *ui = -u_bar * (u_bar * bi) * k;
    }
    let norm = runtime::sqrt(sq(u));
    if norm > u_bar {
        let f = u_bar / norm;
        u.iter_mut().for_each(|v| *v *= f);
    }
}

/// The plant a model was trained for, rebuilt from `system.spec_toml`.
pub fn plant_of_model(model: &ModelFile) -> Result<(SystemSpec, Plant), ClosedLoopError> {
    let spec = SystemSpec::from_toml_str(
        &model.system.spec_toml,
        &format!("model of {}", model.system.name),
    )?;
    let plant = Plant::new(&spec);
    Ok((spec, plant))
}

/// One closed-loop run.
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// Times `k T`.
    pub t: Vec<f64>,
    /// States `x_0..x_K`.
    pub x: Vec<Vec<f64>>,
    /// Inputs `u_0..u_{K-1}` (held over each step).
    pub u: Vec<Vec<f64>>,
    /// `V(Φ(x_k))` for every state.
    pub v: Vec<f64>,
    /// First step from which `‖x‖ < r_goal` holds to the horizon.
    pub settled_at: Option<usize>,
    /// True if the state became non-finite (run stopped there).
    pub diverged: bool,
}

impl Run {
    /// `max_k ‖u_k‖_∞`.
    pub fn max_abs_u(&self) -> f64 {
        self.u.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// True if the run settled in the goal ball.
    pub fn converged(&self) -> bool {
        self.settled_at.is_some()
    }
}

fn norm(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Simulate `steps` steps of length `dt` from `x0` under the controller
/// (u computed at each sample, held constant over the step).
pub fn simulate(
    plant: &Plant,
    ctrl: &Controller,
    x0: &[f64],
    steps: usize,
    dt: f64,
    r_goal: f64,
) -> Run {
    let mut ps = plant.scratch();
    let mut cs = ctrl.scratch();
    let mut run = Run {
        t: vec![0.0],
        x: vec![x0.to_vec()],
        u: Vec::with_capacity(steps),
        v: Vec::with_capacity(steps + 1),
        settled_at: None,
        diverged: false,
    };
    let mut u = vec![0.0; ctrl.m()];
    let mut next = vec![0.0; plant.n()];
    for k in 0..steps {
        let x = &run.x[k];
        let v = ctrl.eval_into(x, &mut cs, &mut u);
        run.v.push(v);
        if u.iter().any(|v| !v.is_finite()) {
            run.diverged = true;
            break;
        }
        plant.step_into(x, &u, dt, &mut ps, &mut next);
        if next.iter().any(|v| !v.is_finite()) {
            run.diverged = true;
            break;
        }
        run.u.push(u.clone());
        run.x.push(next.clone());
        run.t.push((k + 1) as f64 * dt);
    }
    if !run.diverged {
        let (_, v) = ctrl.eval(run.x.last().expect("non-empty"));
        run.v.push(v);
        // settle: the last step from which the trajectory stays in the ball
        let mut settled = None;
        for k in (0..run.x.len()).rev() {
            if norm(&run.x[k]) < r_goal {
                settled = Some(k);
            } else {
                break;
            }
        }
        run.settled_at = settled;
    }
    run
}

/// `count` states uniform in the box `[lb, ub]` (seeded, ChaCha8).
pub fn sample_states(lb: &[f64], ub: &[f64], count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            lb.iter()
                .zip(ub)
                .map(|(&l, &h)| rng.random_range(l..=h))
                .collect()
        })
        .collect()
}

/// Summary of many runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Runs.
    pub runs: usize,
    /// Runs that settled in the goal ball.
    pub converged: usize,
    /// Runs that became non-finite.
    pub diverged: usize,
    /// `max ‖u‖_∞` over all runs.
    pub max_abs_u: f64,
    /// Settling times (seconds) of the converged runs, ascending.
    pub settling_times: Vec<f64>,
    /// Goal radius used.
    pub r_goal: f64,
    /// Horizon (seconds).
    pub horizon: f64,
}

impl Summary {
    /// Summarise runs.
    pub fn of(runs: &[Run], dt: f64, steps: usize, r_goal: f64) -> Summary {
        let mut settling_times: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.settled_at)
            .map(|k| k as f64 * dt)
            .collect();
        settling_times.sort_by(f64::total_cmp);
        Summary {
            runs: runs.len(),
            converged: runs.iter().filter(|r| r.converged()).count(),
            diverged: runs.iter().filter(|r| r.diverged).count(),
            max_abs_u: runs.iter().map(Run::max_abs_u).fold(0.0, f64::max),
            settling_times,
            r_goal,
            horizon: steps as f64 * dt,
        }
    }

    /// Fraction of runs that converged.
    pub fn fraction(&self) -> f64 {
        if self.runs == 0 {
            0.0
        } else {
            self.converged as f64 / self.runs as f64
        }
    }

    /// Settling-time quantile `q ∈ [0, 1]` over the converged runs.
    pub fn settling_quantile(&self, q: f64) -> Option<f64> {
        if self.settling_times.is_empty() {
            return None;
        }
        let i = ((self.settling_times.len() - 1) as f64 * q).round() as usize;
        Some(self.settling_times[i])
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{} runs converged ({:.1}%) to ‖x‖ < {} within {} s; {} diverged; max |u| = {:.4}",
            self.converged,
            self.runs,
            100.0 * self.fraction(),
            self.r_goal,
            self.horizon,
            self.diverged,
            self.max_abs_u
        )?;
        if let (Some(a), Some(b), Some(c)) = (
            self.settling_quantile(0.0),
            self.settling_quantile(0.5),
            self.settling_quantile(1.0),
        ) {
            write!(f, "; settling time min/median/max = {a:.3}/{b:.3}/{c:.3} s")?;
        }
        Ok(())
    }
}

/// Check that a model's system fits a plant (n, m).
pub fn check_fit(model: &ModelFile, plant: &Plant) -> Result<(), ClosedLoopError> {
    let (n, m) = (model.system.states.len(), model.system.inputs.len());
    if n != plant.n() || m != plant.m() {
        return Err(ClosedLoopError::Mismatch(format!(
            "the model is for n = {n}, m = {m} ({}), the plant has n = {}, m = {}",
            model.system.name,
            plant.n(),
            plant.m()
        )));
    }
    Ok(())
}
