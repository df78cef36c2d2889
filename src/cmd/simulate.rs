//! `koopcert simulate SYSTEM|FILE`: simulate the plant (RK4, zero-order hold)
//! from one initial state and write the trajectory as CSV (the data format).
//!
//! The loop is written against an input *policy* `FnMut(step, &x) -> u`, so
//! a closed-loop controller (e.g. `--controller model.json`) is one more
//! policy; open loop uses `zero` or `random` inputs.

use std::path::PathBuf;

use anyhow::Context as _;
use frontend::data::{random_inputs, Dataset, Trajectory};
use frontend::sim::Plant;
use frontend::spec::{load, SystemSpec};

/// Open-loop input signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum InputKind {
    /// u = 0 at every step.
    Zero,
    /// u ~ Uniform(U) i.i.d. per step (seeded).
    Random,
}

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Built-in system name (see `koopcert systems`) or spec file.
    pub system: String,
    /// Initial state, comma-separated (n values), e.g. `--x0 0.5,-0.2` or `--x0=-1,0`.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required_unless_present = "controller"
    )]
    pub x0: Vec<f64>,
    /// Number of steps (of the spec's sample time T).
    #[arg(long)]
    pub steps: usize,
    /// Open-loop input.
    #[arg(long, value_enum, default_value_t = InputKind::Zero)]
    pub input: InputKind,
    /// Seed for `--input random` (default: the spec's `training.data_seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output CSV (header `traj,x1..xn,u1..um`, one trajectory with id 0;
    /// with --controller every run's trajectory). Required for the open
    /// loop; with --controller optional: without it only the summary is
    /// printed (the runs go through the batched tapes and are not kept).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Closed loop: the Sontag controller of this trained model (a model
    /// file, e.g. `runs/pendulum/model.json`) drives the plant; without --x0
    /// it runs the paper's 10 random initial states (or --samples K) over X
    /// and reports convergence, max |u| and settling times.
    #[arg(long)]
    pub controller: Option<PathBuf>,
    /// With --controller: this many random initial states over X.
    #[arg(long, requires = "controller")]
    pub samples: Option<usize>,
    /// With --controller: the Lin–Sontag bounded law (‖u‖ ≤ ū) on the lifted
    /// model's a, b.
    #[arg(long, requires = "controller")]
    pub saturate: bool,
    /// With --controller: the law: `plant-lin-sontag`, `lin-sontag`,
    /// `plant-sontag` or `sontag` (the plant laws apply the formula to ∇W·f,
    /// ∇W·G of the plant; `koopcert run` ships `plant-lin-sontag` when f and g
    /// are known). Without it: `plant-lin-sontag`, the law `koopcert run`
    /// ships; `lin-sontag` with --saturate.
    #[arg(long, requires = "controller")]
    pub law: Option<String>,
    /// With --controller: σ of the law, applied to (σa, σb): the law of the
    /// CLF σW. Without it: the σ `koopcert run` chose for the hold at T (the
    /// certificate's `law_scale`, the crate's `LAW_SCALE`), read from
    /// `DIR/cert/certificate.json` beside `DIR/model.json` when that
    /// certificate is of this model and law; else 1.
    #[arg(long, requires = "controller")]
    pub law_scale: Option<f64>,
    /// With --controller: write figures (PNG and SVG) into this folder.
    #[arg(long, requires = "controller")]
    pub plots: Option<PathBuf>,
}

/// Run `steps` RK4 steps from `x0`, asking `policy(k, x_k)` for each input.
/// Stops early (returning what was simulated) if the state becomes non-finite.
pub fn rollout(
    plant: &Plant,
    x0: &[f64],
    steps: usize,
    dt: f64,
    mut policy: impl FnMut(usize, &[f64]) -> anyhow::Result<Vec<f64>>,
) -> anyhow::Result<(Trajectory, bool)> {
    let mut scratch = plant.scratch();
    let mut states = vec![x0.to_vec()];
    let mut inputs = Vec::with_capacity(steps);
    for k in 0..steps {
        let x = states.last().expect("non-empty");
        let u = policy(k, x)?;
        anyhow::ensure!(
            u.len() == plant.m(),
            "policy gave {} inputs, expected {}",
            u.len(),
            plant.m()
        );
        let mut next = vec![0.0; plant.n()];
        plant.step_into(x, &u, dt, &mut scratch, &mut next);
        if next.iter().any(|v| !v.is_finite()) {
            return Ok((Trajectory { states, inputs }, false));
        }
        inputs.push(u);
        states.push(next);
    }
    Ok((Trajectory { states, inputs }, true))
}

fn open_loop_policy(
    spec: &SystemSpec,
    args: &Args,
) -> impl FnMut(usize, &[f64]) -> anyhow::Result<Vec<f64>> {
    let m = spec.m();
    let signal = match args.input {
        InputKind::Zero => vec![vec![0.0; m]; args.steps],
        InputKind::Random => random_inputs(
            &spec.u_lb,
            &spec.u_ub,
            args.steps,
            args.seed.unwrap_or(spec.training.data_seed),
        ),
    };
    move |k, _x| Ok(signal[k].clone())
}

/// Simulate and write the trajectory.
pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = load(&args.system)?;
    let plant_ir = spec.require_plant("`koopcert simulate` (RK4 on f and g)")?;
    if let Some(model) = &args.controller {
        // simulate needs the plant, so the default is the plant law
        let law = super::law_of_args(args.law.as_deref(), args.saturate, true)?;
        return crate::report::simulate_closed_loop(
            &spec,
            model,
            &args.x0,
            args.samples,
            args.steps,
            args.seed,
            law,
            args.law_scale,
            args.out.as_deref(),
            args.plots.as_deref(),
        );
    }
    let Some(out) = &args.out else {
        anyhow::bail!("--out FILE is required for an open-loop simulation (the trajectory's CSV)");
    };
    anyhow::ensure!(
        args.x0.len() == spec.n(),
        "--x0 has {} values, but {} has n = {} states ({})",
        args.x0.len(),
        spec.name,
        spec.n(),
        spec.states.join(", ")
    );
    anyhow::ensure!(args.x0.iter().all(|v| v.is_finite()), "--x0 must be finite");
    anyhow::ensure!(args.steps > 0, "--steps must be at least 1");
    let plant = Plant::new(plant_ir);
    let (traj, complete) = rollout(
        &plant,
        &args.x0,
        args.steps,
        spec.t,
        open_loop_policy(&spec, &args),
    )?;
    let final_state = traj.states.last().cloned().unwrap_or_default();
    let simulated = traj.inputs.len();
    anyhow::ensure!(
        simulated > 0,
        "the state became non-finite in the first step"
    );
    let data = Dataset {
        n: spec.n(),
        m: spec.m(),
        trajectories: vec![traj],
    };
    data.write_csv(out).context("cannot write the trajectory")?;
    if !complete {
        eprintln!(
            "warning: the state became non-finite after {simulated} of {} steps; stopped there",
            args.steps
        );
    }
    let fs: Vec<String> = final_state.iter().map(|v| format!("{v:.6}")).collect();
    println!(
        "simulated {} for {simulated} steps of T = {} ({} input): final state [{}]; wrote {}",
        spec.name,
        spec.t,
        match args.input {
            InputKind::Zero => "zero",
            InputKind::Random => "random",
        },
        fs.join(", "),
        out.display()
    );
    Ok(())
}
