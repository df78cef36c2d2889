//! `koopcert train`: learn the lifted bilinear model and the neural CLF from
//! data (`--data`, else the spec's `data` key, else generated from the
//! spec's plant), print progress and
//! a summary table, and write `model.json`. The training time is printed,
//! not written: model.json is the same bytes for the same inputs and seed.

use std::path::PathBuf;
use std::time::Instant;

use frontend::data::Dataset;
use frontend::learn::{self, TrainOptions, Trainer};
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// A built-in system name or a spec file.
    pub system: String,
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
    #[arg(long, required_unless_present = "bench")]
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
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (spec, all, _) = super::spec_and_data(&args.system, args.data.as_deref())?;
    let mut opts = TrainOptions::from_spec(&spec);
    if let Some(e) = args.epochs {
        opts.epochs = e;
    }
    if let Some(s) = args.seed {
        opts.seed = s;
    }
    let (train, test) = all.split(args.held_out, opts.seed);
    if args.bench {
        return bench(&spec, &train, opts);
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

fn bench(
    spec: &frontend::spec::SystemSpec,
    train: &Dataset,
    mut opts: TrainOptions,
) -> anyhow::Result<()> {
    let epochs = 3;
    opts.patience = 0;
    let mut trainer = Trainer::new(spec, train, opts.clone())?;
    let steps = trainer.pairs().div_ceil(opts.batch_size);
    trainer.train(1, &mut |_| {})?; // warm-up
    let t0 = Instant::now();
    trainer.train(epochs, &mut |_| {})?;
    let per_epoch = t0.elapsed().as_secs_f64() / epochs as f64;
    println!("system          {}", spec.name);
    println!(
        "network         encoder {:?}, decoder {:?}, CLF {} {:?}, N = {}",
        spec.network.encoder_hidden,
        spec.network.decoder_hidden,
        spec.network.clf_kind.name(),
        spec.network.clf_hidden,
        spec.network.lifted_dim
    );
    println!("pairs           {}", trainer.pairs());
    println!("batch size      {}", opts.batch_size);
    println!("steps / epoch   {steps}");
    println!(
        "time / epoch    {:.4} s (mean of {epochs}, incl. EDMD and the violation check)",
        per_epoch
    );
    println!("time / step     {:.3} ms", 1e3 * per_epoch / steps as f64);
    Ok(())
}
