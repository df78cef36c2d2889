//! `koopcert train`: learn the lifted bilinear model and the neural CLF from
//! data (`--data`, else the spec's `data` key, else generated from the
//! spec's plant), print progress and
//! a summary table, and write `model.json`. The training time is printed,
//! not written: model.json is the same bytes for the same inputs and seed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use frontend::data::Dataset;
use frontend::learn::{self, TrainOptions, Trainer};
use frontend::spec::{ClfOrigin, SystemSpec};
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// A built-in system name or a spec file (not needed with `--bench-suite`).
    #[arg(required_unless_present = "bench_suite")]
    pub system: Option<String>,
    /// Training data CSV (`traj,x1..xn,u1..um`); default: the spec's `data`
    /// key, else generated from the spec's plant (a data-only spec needs one of them).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Epoch budget (default: the spec's `[training] epochs`).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Training seed (default: the spec's `train_seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output model file.
    #[arg(long, required_unless_present_any = ["bench", "bench_suite"])]
    pub out: Option<PathBuf>,
    /// Fraction of trajectories held out for the prediction metrics.
    #[arg(long, default_value_t = 0.2)]
    pub held_out: f64,
    /// Random points of R for the sampled CLF check.
    #[arg(long, default_value_t = 10_000)]
    pub check_points: usize,
    /// Measure the time per epoch (a few epochs at the spec's batch size) instead of training.
    #[arg(long)]
    pub bench: bool,
    /// Measure the time per epoch of the built-in pendulum, vanderpol and
    /// cartpole and of cart-pole at the paper's network sizes (encoder and
    /// CLF 2 x 32, decoder 2 x 16, N = 8), instead of training.
    #[arg(long)]
    pub bench_suite: bool,
    /// Replace the spec's network sizes by the paper's cart-pole sizes
    /// (encoder and CLF 2 x 32, decoder 2 x 16, N = 8), e.g. to time them with `--bench`.
    #[arg(long)]
    pub paper_sizes: bool,
    /// Timed epochs per system of `--bench`/`--bench-suite` (after one warm-up epoch).
    #[arg(long, default_value_t = 5)]
    pub bench_epochs: usize,
    /// Worker threads (default: one per core). The trained model is the same
    /// bytes for every thread count.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t.max(1))
            .build_global()
            .context("setting the number of threads")?;
    }
    if args.bench_suite {
        return bench_suite(&args);
    }
    let system = args.system.as_deref().expect("clap requires SYSTEM");
    let (spec, all, _) = super::spec_and_data(system, args.data.as_deref())?;
    let spec = if args.paper_sizes {
        paper_sizes(spec)
    } else {
        spec
    };
    let mut opts = TrainOptions::from_spec(&spec);
    if let Some(e) = args.epochs {
        opts.epochs = e;
    }
    if let Some(s) = args.seed {
        opts.seed = s;
    }
    let (train, test) = all.split(args.held_out, opts.seed);
    if args.bench {
        let b = bench(&spec, &train, opts, args.bench_epochs)?;
        b.print_long(&spec);
        return Ok(());
    }
    let out = args.out.clone().expect("clap requires --out");
    let epochs = opts.epochs;
    let start = Instant::now();
    let mut trainer = Trainer::new(&spec, &train, opts.clone())?;
    eprintln!(
        "training '{}': {} pairs, {} Lyapunov points, N = {}, batch {}, up to {epochs} epochs",
        spec.name,
        trainer.pairs(),
        trainer.lyapunov_points(),
        spec.network.lifted_dim,
        opts.batch_size
    );
    if let Some(line) = riccati_weights_line(&trainer) {
        eprintln!("{line}");
    }
    let bar = ProgressBar::new(epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} ETA {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let report = trainer.train(epochs, &mut |rec| {
        let g = |k: &str| rec.losses.get(k).copied().unwrap_or(f64::NAN);
        bar.set_message(format!(
            "L {:.3e} rec {:.2e} dyn {:.2e} lyap {:.2e} roa {:.2e} edmd {:.2e} viol {:.3}",
            g("total"),
            g("recons"),
            g("dyn"),
            g("lyap"),
            g("roa"),
            g("edmd_residual"),
            g("lyap_violation")
        ));
        bar.inc(1);
    })?;
    bar.finish();
    let train_secs = start.elapsed().as_secs_f64();
    let mut model = trainer.model_file();
    learn::evaluate(
        &mut model,
        &test,
        args.check_points,
        opts.seed.wrapping_add(0x9e37_79b9),
    );
    koopcert_io::save_model(&out, &model)?;
    let fit = &report.edmd;
    println!("{:<34} {}", "system", spec.name);
    println!("{:<34} {}", "epochs run", report.epochs);
    println!("{:<34} {}", "stopped by rule", report.converged);
    println!("{:<34} {:.1}", "time (s)", train_secs);
    for (k, v) in [
        ("loss total", report.last.total),
        ("L_recons", report.last.recons),
        ("L_dyn", report.last.dyn_),
        ("L_lyap", report.last.lyap),
        ("L_ROA", report.last.roa),
        ("EDMD residual", fit.residual),
        ("EDMD relative residual", fit.relative_residual),
        ("EDMD condition number", fit.condition),
    ] {
        println!("{k:<34} {v:.4e}");
    }
    println!(
        "{:<34} {} of {}{}",
        "EDMD rank",
        fit.rank,
        fit.rows,
        if fit.full_rank() {
            ""
        } else {
            "  (RANK DEFICIENT)"
        }
    );
    for k in [
        "nrmse_1step",
        "nrmse_50step",
        "clf_violation",
        "clf_decrease_violation",
        "clf_positivity_violation",
        "clf_worst_decrease_ratio",
    ] {
        if let Some(v) = model.metrics.get(k) {
            println!("{k:<34} {v:.4e}");
        }
    }
    println!("{:<34} {}", "CLF check points (R)", args.check_points);
    println!("{:<34} {}", "model", out.display());
    Ok(())
}

/// One system's epoch timings.
struct BenchResult {
    pairs: usize,
    batch: usize,
    steps: usize,
    lyap: usize,
    /// Seconds of each timed epoch.
    epochs: Vec<f64>,
}

impl BenchResult {
    fn median(&self) -> f64 {
        let mut v = self.epochs.clone();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    }
    fn min(&self) -> f64 {
        self.epochs.iter().copied().fold(f64::INFINITY, f64::min)
    }

    fn print_long(&self, spec: &SystemSpec) {
        let med = self.median();
        println!("system          {}", spec.name);
        println!("network         {}", network_line(spec));
        println!("pairs           {}", self.pairs);
        println!("Lyapunov set    {}", self.lyap);
        println!("batch size      {}", self.batch);
        let l = &spec.loss;
        println!(
            "loss            alpha = ({}, {}, {}, {}), alpha_level {}, alpha_pred {}, dyn_steps {}, dyn_weight {}",
            l.recons,
            l.dynamics,
            l.lyap,
            l.roa,
            l.level,
            l.pred,
            l.dyn_steps,
            if l.dyn_relative { "relative" } else { "uniform" }
        );
        println!("steps / epoch   {}", self.steps);
        println!("threads         {}", rayon::current_num_threads());
        println!(
            "time / epoch    {med:.4} s (median of {}, min {:.4}; incl. EDMD and the violation check)",
            self.epochs.len(),
            self.min()
        );
        println!("time / step     {:.3} ms", 1e3 * med / self.steps as f64);
    }
}

/// What the run prints about the Riccati origin term's weights, if it has one.
pub(crate) fn riccati_weights_line(trainer: &Trainer) -> Option<String> {
    let w = trainer.origin_weights()?;
    let q: Vec<String> = w
        .log10_q
        .iter()
        .map(|l| format!("{:.1e}", 10f64.powf(*l)))
        .collect();
    Some(if w.samples == 0 {
        "CLF origin term: Riccati weights Q = I (Bryson's, riccati_weights = \"bryson\")"
            .to_string()
    } else if w.log10_q.iter().all(|l| *l == 0.0) {
        format!(
            "CLF origin term: Riccati weights Q = I (Bryson's); its quadratic covers {:.2} % of \
             {} states sampled in X on the plant, and no lower weight covered more",
            100.0 * w.fraction,
            w.samples
        )
    } else {
        format!(
            "CLF origin term: Riccati weights Q = diag({}), chosen because its quadratic covers \
             {:.2} % of {} states sampled in X on the plant against {:.2} % for Bryson's Q = I \
             (riccati_weights = \"bryson\" keeps Q = I)",
            q.join(", "),
            100.0 * w.fraction,
            w.samples,
            100.0 * w.bryson_fraction
        )
    })
}

fn network_line(spec: &SystemSpec) -> String {
    let n = &spec.network;
    format!(
        "encoder {:?}, decoder {:?}, CLF {} {:?} x {} rows, N = {}{}{}",
        n.encoder_hidden,
        n.decoder_hidden,
        n.clf_kind.name(),
        n.clf_hidden,
        n.clf_rows,
        n.lifted_dim,
        if n.input_affine { ", input-affine" } else { "" },
        if n.clf_origin == ClfOrigin::Riccati {
            ", Riccati origin term"
        } else {
            ""
        },
    )
}

/// Cart-pole at the paper's network sizes (Sec. "Cart pole"): encoder and
/// CLF 2 x 32, decoder 2 x 16, N = 8; everything else as the built-in.
fn paper_sizes(mut spec: SystemSpec) -> SystemSpec {
    spec.name = format!("{}_paper_sizes", spec.name);
    spec.network.encoder_hidden = vec![32, 32];
    spec.network.decoder_hidden = vec![16, 16];
    spec.network.clf_hidden = vec![32, 32];
    spec.network.lifted_dim = 8;
    spec
}

fn bench_suite(args: &Args) -> anyhow::Result<()> {
    println!(
        "s/epoch of the learner ({} threads, {} timed epochs after one warm-up, batch and data as each spec)",
        rayon::current_num_threads(),
        args.bench_epochs
    );
    println!(
        "{:<24} {:>6} {:>6} {:>9} {:>9}  network",
        "system", "pairs", "steps", "median s", "min s"
    );
    for (name, paper) in [
        ("pendulum", false),
        ("vanderpol", false),
        ("cartpole", false),
        ("cartpole", true),
    ] {
        let (spec, all, _) = super::spec_and_data(name, None)?;
        let spec = if paper { paper_sizes(spec) } else { spec };
        let opts = TrainOptions::from_spec(&spec);
        let (train, _) = all.split(args.held_out, opts.seed);
        let b = bench(&spec, &train, opts, args.bench_epochs)?;
        println!(
            "{:<24} {:>6} {:>6} {:>9.4} {:>9.4}  {}",
            spec.name,
            b.pairs,
            b.steps,
            b.median(),
            b.min(),
            network_line(&spec)
        );
    }
    Ok(())
}

fn bench(
    spec: &SystemSpec,
    train: &Dataset,
    mut opts: TrainOptions,
    epochs: usize,
) -> anyhow::Result<BenchResult> {
    opts.patience = 0;
    let mut trainer = Trainer::new(spec, train, opts.clone())?;
    let steps = trainer.pairs().div_ceil(opts.batch_size);
    trainer.train(1, &mut |_| {})?; // warm-up
                                    // one train() call (its learning-rate schedule, one EDMD refit per
                                    // epoch): an epoch is the time between two progress calls
    let mut times = Vec::with_capacity(epochs);
    let mut t0 = Instant::now();
    trainer.train(epochs.max(1), &mut |_| {
        times.push(t0.elapsed().as_secs_f64());
        t0 = Instant::now();
    })?;
    Ok(BenchResult {
        pairs: trainer.pairs(),
        batch: opts.batch_size,
        steps,
        lyap: trainer.lyapunov_points(),
        epochs: times,
    })
}
