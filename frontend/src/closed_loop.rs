//! Closed loop on the true plant: RK4 at the sample time T with zero-order
//! hold, the controller evaluated in-tool.
//!
//! The in-tool controller is [`symbolic::controller::ControllerTapes`] over the
//! compiled artifact's controller: the same simplified IR the writer prints
//! (Φ over x; V, a, b over z; simplified under iteration/node limits only, so
//! the result is deterministic), run on compiled tapes with the runtime
//! crate's elementary functions and its Sontag / Lin–Sontag formulas, so it
//! agrees bit for bit with a generated controller crate (checked by the emit
//! tests against the compiled crate).
//!
//! Convergence: a run *settles* at step k if `‖x_j‖₂ < r_goal` for every
//! `j ≥ k` up to the horizon; it *converges* if it settles. The default
//! `r_goal` is the certificate's excluded radius r.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::artifact::CompiledArtifact;
use symbolic::controller::{deterministic_limits, ControllerIr, ControllerTapes, TapeScratch};
use symbolic::model::Model;
use symbolic::plant::ControlLaw;

use crate::sim::Plant;
use crate::spec::{SpecError, SystemSpec};

/// Errors of the closed loop.
#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopError {
    /// The model's shapes are inconsistent, so its controller IR could not be built.
    #[error("model: {0}")]
    Controller(#[from] symbolic::nn::ShapeError),
    /// The spec text stored in the model does not parse.
    #[error("model's system.spec_toml: {0}")]
    Spec(#[from] SpecError),
    /// The model and the plant do not fit together.
    #[error("{0}")]
    Mismatch(String),
    /// The model's compiled artifact (needed for a plant law) could not be built.
    #[error("{0}")]
    Artifact(#[from] symbolic::artifact::ArtifactError),
}

/// Sontag / Lin–Sontag for a runtime-sized `b`, as the in-tool controller
/// applies it (the runtime crate's slice helpers, `symbolic::controller::sontag_into`).
pub use symbolic::controller::sontag_into;

/// Reusable buffers of a [`Controller`].
pub type ControllerScratch = TapeScratch;

/// The in-tool controller of a trained model: the controller evaluator
/// ([`ControllerTapes`] over [`ControllerIr`], runtime math), so
/// the closed loop runs exactly what the generated crate computes.
#[derive(Clone, Debug)]
pub struct Controller {
    tapes: ControllerTapes,
}

impl Controller {
    /// Build the controller of a validated model (Sontag, or Lin–Sontag
    /// bounded by ū with `saturate`).
    pub fn from_model(model: &Model, saturate: bool) -> Result<Self, ClosedLoopError> {
        let ir = ControllerIr::build(model, &deterministic_limits())?;
        Ok(Self::from_ir(&ir, saturate))
    }

    /// The controller of a validated model under `law`: for a plant law the
    /// compiled artifact's controller, built with the plant of the model's
    /// spec (`system.spec_toml`), which must give f and g.
    pub fn for_law(model: &Model, law: ControlLaw) -> Result<Self, ClosedLoopError> {
        Ok(Self::from_ir(
            &controller_ir_for(model, law)?,
            law.bounded(),
        ))
    }

    /// The controller of an already built IR (a compiled artifact's
    /// `controller`: no further egg run).
    pub fn from_ir(ir: &ControllerIr, saturate: bool) -> Self {
        Controller {
            tapes: ControllerTapes::new(ir, saturate),
        }
    }

    /// The same controller with its law applied to `(σa, σb)` (`scale` = σ):
    /// the law of the CLF `σW` ([`ControllerTapes::with_law_scale`]).
    pub fn with_law_scale(self, scale: f64) -> Self {
        Controller {
            tapes: self.tapes.with_law_scale(scale),
        }
    }

    /// σ of the law (1 unless [`Controller::with_law_scale`]).
    pub fn law_scale(&self) -> f64 {
        self.tapes.law_scale()
    }

    /// n.
    pub fn n(&self) -> usize {
        self.tapes.n_state()
    }

    /// m.
    pub fn m(&self) -> usize {
        self.tapes.n_input()
    }

    /// Buffers for [`Controller::eval_into`].
    pub fn scratch(&self) -> ControllerScratch {
        self.tapes.scratch()
    }

    /// Write u(x) into `u` and return V(Φ(x)), without allocation.
    pub fn eval_into(&self, x: &[f64], s: &mut ControllerScratch, u: &mut [f64]) -> f64 {
        self.tapes.control_with(x, s, u)
    }

    /// `(u(x), V(Φ(x)))` (allocates).
    pub fn eval(&self, x: &[f64]) -> (Vec<f64>, f64) {
        let mut s = self.scratch();
        let mut u = vec![0.0; self.m()];
        let v = self.eval_into(x, &mut s, &mut u);
        (u, v)
    }
}

/// The spec a model was trained for, rebuilt from `system.spec_toml`. For a
/// spec that took X from its data, X is the model's (`system.x_lb`, `x_ub`).
pub fn spec_of_model(model: &Model) -> Result<SystemSpec, ClosedLoopError> {
    let mut spec = SystemSpec::from_toml_str(
        &model.system.spec_toml,
        &format!("model of {}", model.system.name),
    )?;
    if spec.x_from_data {
        spec.x_lb = model.system.x_lb.clone();
        spec.x_ub = model.system.x_ub.clone();
    }
    Ok(spec)
}

/// The plant a model was trained for, rebuilt from `system.spec_toml`; a
/// data-only spec gives [`SpecError::NoPlant`] naming `what` needed it.
pub fn plant_of_model_for(
    model: &Model,
    what: &str,
) -> Result<(SystemSpec, Plant), ClosedLoopError> {
    let spec = spec_of_model(model)?;
    let plant = Plant::new(spec.require_plant(what)?);
    Ok((spec, plant))
}

/// The controller IR that `law` deploys for a validated model: the
/// controller IR alone for a lifted-model law, the compiled artifact's (with
/// the plant's `∇W·f`, `∇W·G`) for a plant law.
pub fn controller_ir_for(model: &Model, law: ControlLaw) -> Result<ControllerIr, ClosedLoopError> {
    if !law.on_plant() {
        return Ok(ControllerIr::build(model, &deterministic_limits())?);
    }
    let spec = spec_of_model(model)?;
    let plant = spec.require_plant(&format!("the law '{}'", law.name()))?;
    Ok(CompiledArtifact::build(model, Some(plant), law)?.controller)
}

/// [`plant_of_model_for`] the closed loop.
pub fn plant_of_model(model: &Model) -> Result<(SystemSpec, Plant), ClosedLoopError> {
    plant_of_model_for(model, "the closed loop on the true plant")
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

/// What a run's W = V∘Φ values did with respect to a certified level set
/// (tracked while the run is simulated, without keeping the values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelTrack {
    /// The level c of Ω_c.
    pub c: f64,
    /// The goal level c_r.
    pub c_r: f64,
    /// W at the start (the first value).
    pub first: Option<f64>,
    /// Some value was NaN or above `c·(1 + 1e-9)`.
    pub left: bool,
    /// First sample with W ≤ c_r.
    pub first_in_goal: Option<usize>,
    /// Last sample with W not ≤ `c_r·(1 + 1e-9)` (NaN included).
    pub last_out_of_goal: Option<usize>,
}

impl LevelTrack {
    /// Nothing seen yet.
    pub fn new(c: f64, c_r: f64) -> Self {
        LevelTrack {
            c,
            c_r,
            first: None,
            left: false,
            first_in_goal: None,
            last_out_of_goal: None,
        }
    }

    /// The `k`-th value of W along the run.
    pub fn push(&mut self, k: usize, w: f64) {
        if self.first.is_none() {
            self.first = Some(w);
        }
        if w.is_nan() || w > self.c * (1.0 + 1e-9) {
            self.left = true;
        }
        if self.first_in_goal.is_none() && w <= self.c_r {
            self.first_in_goal = Some(k);
        }
        if w.partial_cmp(&(self.c_r * (1.0 + 1e-9)))
            .is_none_or(|o| o.is_gt())
        {
            self.last_out_of_goal = Some(k);
        }
    }

    /// The run started inside Ω_c (`W(x_0) ≤ c`).
    pub fn started_inside(&self) -> bool {
        self.first.is_some_and(|w| w <= self.c)
    }

    /// The run reached W ≤ c_r and stayed there (up to `c_r·(1 + 1e-9)`).
    pub fn reached_goal(&self) -> bool {
        self.first_in_goal
            .is_some_and(|f| self.last_out_of_goal.is_none_or(|b| b < f))
    }
}

/// A closed-loop run without its trajectory: what the summaries and the
/// report's Ω_c study need ([`simulate_summaries`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// First step from which `‖x‖ < r_goal` holds to the horizon.
    pub settled_at: Option<usize>,
    /// The state or the input became non-finite (the run stopped there).
    pub diverged: bool,
    /// `max_k ‖u_k‖_∞` over the steps taken.
    pub max_abs_u: f64,
    /// W along the run against a level set, when one was given.
    pub level: Option<LevelTrack>,
}

impl RunSummary {
    /// The summary of a simulated run (with `level`: W's values tracked against it).
    pub fn of_run(run: &Run, level: Option<(f64, f64)>) -> Self {
        let level = level.map(|(c, c_r)| {
            let mut t = LevelTrack::new(c, c_r);
            for (k, &w) in run.v.iter().enumerate() {
                t.push(k, w);
            }
            t
        });
        RunSummary {
            settled_at: run.settled_at,
            diverged: run.diverged,
            max_abs_u: run.max_abs_u(),
            level,
        }
    }

    /// True if the run settled in the goal ball.
    pub fn converged(&self) -> bool {
        self.settled_at.is_some()
    }

    /// True if the run behaved as the claim says, under its hold: W was
    /// tracked, it entered and stayed in Ω_(c_r), it never left Ω_c, and
    /// the run did not diverge. What [`choose_law_scale`] counts, and what
    /// the report's sampled-data check re-runs when it fails.
    pub fn arrived(&self) -> bool {
        !self.diverged && self.level.is_some_and(|l| l.reached_goal() && !l.left)
    }
}

/// Points per batch of [`simulate_summaries`] (lanes of the batched tapes):
/// small enough that a tape's slots stay in cache.
pub const SUMMARY_LANES: usize = 32;

/// [`simulate`] from every start in `x0s`, keeping only each run's
/// [`RunSummary`] (with `level = Some((c, c_r))`: W tracked against Ω_c).
/// The runs advance in lock step, [`SUMMARY_LANES`] at a time, through the
/// batched tapes ([`ControllerTapes::control_lanes`], [`Plant::step_lanes`]):
/// the same f64 operations per run as [`simulate`], so the summaries are
/// exactly those of the simulated runs (tested), without storing or
/// allocating per step. The batches run in parallel and are collected in
/// order, so the summaries do not depend on the thread count.
pub fn simulate_summaries(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    dt: f64,
    r_goal: f64,
    level: Option<(f64, f64)>,
) -> Vec<RunSummary> {
    use rayon::prelude::*;
    x0s.par_chunks(SUMMARY_LANES)
        .flat_map_iter(|c| simulate_lanes(plant, ctrl, c, steps, dt, r_goal, level))
        .collect()
}

/// One lock-step batch of [`simulate_summaries`].
fn simulate_lanes(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    dt: f64,
    r_goal: f64,
    level: Option<(f64, f64)>,
) -> Vec<RunSummary> {
    let (n, m) = (plant.n(), plant.m());
    let lanes = x0s.len();
    let mut out: Vec<RunSummary> = (0..lanes)
        .map(|_| RunSummary {
            settled_at: None,
            diverged: false,
            max_abs_u: 0.0,
            level: level.map(|(c, c_r)| LevelTrack::new(c, c_r)),
        })
        .collect();
    // last state index with ‖x‖ ≥ r_goal, per run
    let mut last_outside: Vec<Option<usize>> = vec![None; lanes];
    let mut active: Vec<usize> = (0..lanes).collect();
    let mut xs: Vec<f64> = x0s.iter().flat_map(|x| x.iter().copied()).collect();
    for (j, x) in x0s.iter().enumerate() {
        if norm(x).partial_cmp(&r_goal).is_none_or(|o| o.is_ge()) {
            last_outside[j] = Some(0);
        }
    }
    let mut cs = ctrl.tapes.lane_scratch(lanes);
    let mut ps = plant.lane_scratch(lanes);
    let mut u = vec![0.0; lanes * m];
    let mut v = vec![0.0; lanes];
    let mut next = vec![0.0; lanes * n];
    let mut keep = vec![true; lanes];
    for k in 0..steps {
        let a = active.len();
        if a == 0 {
            break;
        }
        ctrl.tapes.control_lanes(&xs, a, &mut cs, &mut u, &mut v);
        let mut any_out = false;
        for (j, &r) in active.iter().enumerate() {
            if let Some(t) = &mut out[r].level {
                t.push(k, v[j]);
            }
            keep[j] = u[j * m..(j + 1) * m].iter().all(|v| v.is_finite());
            any_out |= !keep[j];
        }
        if any_out {
            compact(&mut active, &mut xs, &mut u, &keep, n, m, &mut out);
        }
        let a = active.len();
        if a == 0 {
            break;
        }
        plant.step_lanes(&xs, &u, dt, a, &mut ps, &mut next);
        let mut any_out = false;
        for (j, &r) in active.iter().enumerate() {
            let x = &next[j * n..(j + 1) * n];
            keep[j] = x.iter().all(|v| v.is_finite());
            if !keep[j] {
                any_out = true;
                continue;
            }
            let s = &mut out[r];
            s.max_abs_u = u[j * m..(j + 1) * m]
                .iter()
                .fold(s.max_abs_u, |mx, v| mx.max(v.abs()));
            if norm(x).partial_cmp(&r_goal).is_none_or(|o| o.is_ge()) {
                last_outside[r] = Some(k + 1);
            }
        }
        std::mem::swap(&mut xs, &mut next);
        if any_out {
            compact(&mut active, &mut xs, &mut u, &keep, n, m, &mut out);
        }
    }
    let a = active.len();
    if a > 0 {
        // W at the last state of every run that did not diverge
        ctrl.tapes.control_lanes(&xs, a, &mut cs, &mut u, &mut v);
        for (j, &r) in active.iter().enumerate() {
            if let Some(t) = &mut out[r].level {
                t.push(steps, v[j]);
            }
        }
    }
    for &r in &active {
        out[r].settled_at = match last_outside[r] {
            Some(k) if k == steps => None,
            Some(k) => Some(k + 1),
            None => Some(0),
        };
    }
    out
}

/// Drop the lanes whose `keep` is false (they diverged) from the lock step.
fn compact(
    active: &mut Vec<usize>,
    xs: &mut [f64],
    u: &mut [f64],
    keep: &[bool],
    n: usize,
    m: usize,
    out: &mut [RunSummary],
) {
    let mut w = 0;
    for j in 0..active.len() {
        if keep[j] {
            xs.copy_within(j * n..(j + 1) * n, w * n);
            u.copy_within(j * m..(j + 1) * m, w * m);
            active[w] = active[j];
            w += 1;
        } else {
            out[active[j]].diverged = true;
        }
    }
    active.truncate(w);
}

/// The law scales σ [`choose_law_scale`] tries, in its order of preference:
/// 1 (the formula itself), then by distance from 1 in decades, the lower
/// gain first: 10^(−1/2), 10^(1/2), 10^(−1), 10, 10^(−3/2), 10^(−2),
/// 10^(−5/2), 10^(−3). Why a grid: the best σ is the plant's and T's
/// (measured, session 23: an averaged boost converter at T = 10 µs wants
/// 0.01, `inverted_pendulum_friction` at 5 ms 0.1, where 0.01 makes most
/// starts too slow for the horizon).
pub const LAW_SCALES: [f64; 9] = [
    1.0,
    0.316_227_766_016_837_94,
    3.162_277_660_168_379_5,
    0.1,
    10.0,
    0.031_622_776_601_683_79,
    0.01,
    0.003_162_277_660_168_379_4,
    0.001,
];

/// Starts inside Ω_c that [`choose_law_scale`] runs from (at most).
pub const LAW_SCALE_STARTS: usize = 200;

/// What [`choose_law_scale`] measured and chose.
#[derive(Clone, Debug, PartialEq)]
pub struct LawScaleChoice {
    /// The chosen σ (the first of [`LAW_SCALES`] with the most arrivals).
    pub scale: f64,
    /// The seeded starts inside Ω_c run for each σ.
    pub starts: usize,
    /// Per σ tried, in order: how many of the starts entered and stayed in
    /// Ω_(c_r) within the horizon, never leaving Ω_c, under the hold at T.
    pub arrived: Vec<(f64, usize)>,
}

/// Choose the scale σ of the deployed law for the loop under the zero-order
/// hold at `dt`: from up to [`LAW_SCALE_STARTS`] seeded starts inside
/// `Ω_c = {W ≤ c}` (uniform in X, kept when W ≤ c), run the closed loop for
/// `steps` steps under the law of `σW` for each σ of [`LAW_SCALES`] in turn,
/// count the runs that enter and stay in `Ω_(c_r)` without leaving `Ω_c`,
/// and keep the first σ with the most (stopping at the first that brings
/// every start). The certificate does not depend on σ under a plant law
/// (`σa < ū‖σb‖` exactly where `a < ū‖b‖`): only the sampled-data loop,
/// which it does not claim, does. `None` when no start lies in Ω_c. Once
/// `budget` stops (the run's time limit, Ctrl-C) no further σ is tried: the
/// best so far is returned.
#[allow(clippy::too_many_arguments)]
pub fn choose_law_scale(
    plant: &Plant,
    ctrl: &Controller,
    (lb, ub): (&[f64], &[f64]),
    (c, c_r): (f64, f64),
    steps: usize,
    dt: f64,
    r_goal: f64,
    seed: u64,
    budget: &symbolic::budget::Budget,
) -> Option<LawScaleChoice> {
    // candidates in batches, so a large Ω_c draws few; at most 50 batches
    let mut starts: Vec<Vec<f64>> = Vec::new();
    for batch in 0..50u64 {
        if starts.len() >= LAW_SCALE_STARTS {
            break;
        }
        let xs = sample_states(lb, ub, 4 * LAW_SCALE_STARTS, seed.wrapping_add(batch));
        starts.extend(
            xs.into_iter()
                .filter(|x| ctrl.eval(x).1 <= c)
                .take(LAW_SCALE_STARTS - starts.len()),
        );
    }
    if starts.is_empty() {
        return None;
    }
    let mut arrived = Vec::new();
    let mut best = (1.0, 0usize);
    for (k, &sigma) in LAW_SCALES.iter().enumerate() {
        if k > 0 && budget.is_stopped() {
            break;
        }
        let scaled = ctrl.clone().with_law_scale(sigma);
        let runs = simulate_summaries(plant, &scaled, &starts, steps, dt, r_goal, Some((c, c_r)));
        let good = runs.iter().filter(|r| r.arrived()).count();
        arrived.push((sigma, good));
        if k == 0 || good > best.1 {
            best = (sigma, good);
        }
        if good == starts.len() {
            break;
        }
    }
    Some(LawScaleChoice {
        scale: best.0,
        starts: starts.len(),
        arrived,
    })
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
        let parts = runs
            .iter()
            .map(|r| (r.settled_at, r.diverged, r.max_abs_u()));
        Summary::of_parts(parts, dt, steps, r_goal)
    }

    /// Summarise run summaries ([`simulate_summaries`]): the same summary
    /// as [`Summary::of`] over the runs they summarise.
    pub fn of_summaries(runs: &[RunSummary], dt: f64, steps: usize, r_goal: f64) -> Summary {
        let parts = runs.iter().map(|r| (r.settled_at, r.diverged, r.max_abs_u));
        Summary::of_parts(parts, dt, steps, r_goal)
    }

    /// The one summary rule over `(settled_at, diverged, max |u|)` per run.
    fn of_parts(
        parts: impl Iterator<Item = (Option<usize>, bool, f64)>,
        dt: f64,
        steps: usize,
        r_goal: f64,
    ) -> Summary {
        let (mut runs, mut converged, mut diverged, mut max_abs_u) = (0, 0, 0, 0.0f64);
        let mut settling_times = Vec::new();
        for (settled_at, div, u) in parts {
            runs += 1;
            if let Some(k) = settled_at {
                converged += 1;
                settling_times.push(k as f64 * dt);
            }
            diverged += usize::from(div);
            max_abs_u = max_abs_u.max(u);
        }
        settling_times.sort_by(f64::total_cmp);
        Summary {
            runs,
            converged,
            diverged,
            max_abs_u,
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
pub fn check_fit(model: &Model, plant: &Plant) -> Result<(), ClosedLoopError> {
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
