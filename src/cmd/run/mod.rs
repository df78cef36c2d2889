//! `koopcert run SYSTEM|FILE --out DIR`: the whole pipeline, as a sequence of
//! steps (each a function below, so later steps slot in):
//!
//! 1. data: read `--data` or the spec's `data` key, else generate random-input
//!    trajectories from the spec's plant; write `DIR/data.csv`;
//! 2. train + CEGIS: train the Koopman model and CLF, then prove → add
//!    counterexamples (jittered) → train … until proved or the budget ends;
//! 3. model: evaluate the metrics, write `DIR/model.json`;
//! 4. certificate: write `DIR/cert/` (certificate.json + model copy), the
//!    audit print-out (`cert/audit.txt`, `cert/validate_*.smt2`) and the
//!    whole-region SMT-LIB falsification queries (`cert/smt/`);
//! 5. controller: the standalone Rust crate in `DIR/controller/`;
//! 6. closed loop on the true plant, what the held-out data show
//!    (`frontend::evidence`), figures and `DIR/report.md`.
//!
//! A data-only spec (no f and g) has no plant: the loop targets the
//! lifted-model certificate, the certificate has no closed-loop section and
//! says why, and the report has no closed-loop runs (it says so).
//!
//! Wall-clock times of the steps go to `DIR/timings.json` and the report
//! only, so the hashed outputs are the same bytes for the same inputs and
//! seed whatever the run time and thread count.
//!
//! Per-box SMT-LIB lemma files are large (hundreds of KB per leaf), so `run`
//! does not write them; `koopcert check DIR/cert --solver z3` writes and
//! re-runs them.
//!
//! Budget: `--time-limit DURATION` bounds the whole run, and Ctrl-C (SIGINT)
//! stops it too. Both set one shared [`Budget`] that the trainer checks
//! between epochs, the CEGIS loop between steps and both searches before
//! every box; the run then writes the best model so far (the weights after
//! the last full epoch when the first training was cut), a certificate whose
//! cut or skipped searches are `unknown` with the reason and a `stopped`
//! record (cause, round, step), the crate and the report. The output steps
//! themselves are not cut; a second Ctrl-C aborts at once (each file is
//! written atomically, so what exists is whole).
//!
//! Exit status: 0 when `proved`, 2 for `counterexample`, 3 for `unknown` (the
//! closed-loop verdict when the plant is known, else the lifted model's);
//! a stopped run exits [`EXIT_TIME_LIMIT`] (4) or [`EXIT_INTERRUPTED`] (130)
//! whatever the verdict, after writing every output.

use std::cell::{Cell, RefCell};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use frontend::data::Dataset;
use frontend::learn::{self, TrainOptions, Trainer};
use frontend::spec::{DataSource, SystemSpec};
use symbolic::artifact::CompiledArtifact;
use symbolic::budget::{format_duration, parse_duration, Budget, StopCause};
use symbolic::model::Model;
use symbolic::plant::ControlLaw;
use verify::cegis::{self, CegisConfig};
use verify::certificate::{write_certificate_dir, StopRecord};
use verify::closed_loop::{
    certify_roa, ClosedLoopCertificate, ClosedLoopConditions, RoaConfig, RoaResult,
};
use verify::{prove, Certificate, Conditions, ProofResult, ProverConfig, Region, VerdictKind};

mod artifact_cache;
mod learner;

use artifact_cache::ArtifactCache;
use learner::TrainerLearner;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// A built-in system name or a spec file.
    pub system: String,
    /// Output folder (default: `runs/<system name>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Training seed (default: the spec's `train_seed`); also seeds the CEGIS jitter.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Training data CSV instead of the spec's `data` key or data generated
    /// from the spec's plant (a data-only spec needs this or the key).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Epochs before the first proof attempt (default: the spec's `[training] epochs`).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Epochs after each failed proof attempt.
    #[arg(long, default_value_t = 100)]
    pub round_epochs: usize,
    /// Maximum CEGIS rounds (proof attempts).
    #[arg(long, default_value_t = 10)]
    pub max_rounds: usize,
    /// Stopping rule of the closed-loop loop: stop after this many rounds in
    /// a row whose certified ROA did not grow by more than `--roa-min-growth`
    /// of the best so far (counted once a level is certified).
    #[arg(long, default_value_t = cegis::ROA_PATIENCE)]
    pub roa_patience: usize,
    /// The growth a round must exceed to count as growing the certified ROA,
    /// as a fraction of the best ROA so far.
    #[arg(long, default_value_t = cegis::ROA_MIN_GROWTH)]
    pub roa_min_growth: f64,
    /// Wall-clock limit of the whole run: `90s`, `15m`, `1h30m`, `500ms`
    /// (a plain number is seconds; default: none). When it passes, or on
    /// Ctrl-C, the run stops at the next epoch or box and writes the best
    /// model so far, a certificate whose cut or skipped searches are
    /// `unknown` and say why, the crate and the report; exit status 4
    /// (130 after Ctrl-C).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    pub time_limit: Option<Duration>,
    /// Box budget of the CEGIS loop, in closed-loop search boxes over the
    /// whole run (a soft limit that gives the same result on any machine,
    /// unlike `--time-limit`): no round starts once the boxes so far plus the
    /// most one round took would pass it, and no learned-term search once
    /// its trained round's boxes would; the best round so far is shipped
    /// with a full certificate.
    #[arg(long, default_value_t = CEGIS_BOXES)]
    pub cegis_boxes: u64,
    /// Wall-clock limit of one proof attempt, seconds.
    #[arg(long, default_value_t = 300.0)]
    pub prove_time_limit: f64,
    /// Box budget of one proof attempt.
    #[arg(long, default_value_t = 1_000_000)]
    pub max_boxes: usize,
    /// Prover threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// The deployed feedback law that is certified and shipped:
    /// `plant-lin-sontag` (Lin–Sontag's bounded formula, ‖u‖ < ū, on the
    /// plant's ∇W·f, ∇W·G), `lin-sontag` (the same on the lifted model's a, b:
    /// the paper's controller), `plant-sontag` or `sontag` (unbounded).
    /// Default: `plant-lin-sontag` when the spec gives f and g, else `lin-sontag`.
    #[arg(long)]
    pub law: Option<String>,
    /// Random initial states over X in the report's closed-loop study.
    #[arg(long, default_value_t = crate::report::DEFAULT_REPORT_SAMPLES)]
    pub samples: usize,
}

/// Exit status of a run stopped by `--time-limit` (every output written).
pub const EXIT_TIME_LIMIT: i32 = 4;
/// Exit status of a run stopped by Ctrl-C / SIGINT (every output written;
/// 128 + SIGINT, as shells report an interrupted command).
pub const EXIT_INTERRUPTED: i32 = 130;

/// Step 1: the data set's CSV copy in `out` (the data were read or
/// generated by [`super::spec_and_data`]).
fn step_data(ds: &Dataset, source: &DataSource, horizon: usize, out: &Path) -> anyhow::Result<()> {
    ds.write_csv(&out.join("data.csv"))?;
    eprintln!(
        "[1/6] data: {} trajectories, {} pairs, {} -> {}",
        ds.trajectories.len(),
        ds.num_pairs(),
        source.describe(),
        out.join("data.csv").display()
    );
    let cut = ds
        .trajectories
        .iter()
        .filter(|t| t.inputs.len() < horizon)
        .count();
    if matches!(source, DataSource::Generate) && cut > 0 {
        eprintln!(
            "      note: {cut} trajectories were cut where they left {}·X or became non-finite \
             (the lifted model is fitted and claimed on X)",
            frontend::data::ESCAPE_FACTOR
        );
    }
    Ok(())
}

/// The prover settings of one CEGIS round.
fn prover_config(args: &Args, model: &Model) -> ProverConfig {
    let widest = model
        .system
        .x_lb
        .iter()
        .zip(&model.system.x_ub)
        .map(|(l, h)| h - l)
        .fold(0.0, f64::max);
    ProverConfig {
        time_limit: Some(Duration::from_secs_f64(args.prove_time_limit.max(0.0))),
        max_boxes: args.max_boxes,
        min_width: 1e-4 * widest,
        threads: args.threads,
        ..ProverConfig::default()
    }
}

/// The model metric that marks a shipped model whose CLF has its learned
/// term switched off (`Clf::origin_term_only`); its value is the round.
pub const CLF_LEARNED_TERM_OFF: &str = "clf_learned_term_off_round";

/// The model metric that marks a shipped model whose CLF has its learned
/// term scaled (`Clf::with_learned_term_scaled`); its value is the scale.
pub const CLF_LEARNED_TERM_SCALE: &str = "clf_learned_term_scale";

/// The round whose trained CLF was scaled ([`CLF_LEARNED_TERM_SCALE`]).
pub const CLF_LEARNED_TERM_SCALE_ROUND: &str = "clf_learned_term_scale_round";

/// The model metrics (one per state, `clf_origin_log10_q_0`, …) that record
/// the Riccati weights `log10 Q_ii` of a shipped raised-weight quadratic
/// ([`frontend::learn::raised_weights_candidate`]); with
/// [`CLF_LEARNED_TERM_OFF`] naming the round whose Φ it uses.
pub const CLF_ORIGIN_LOG10_Q: &str = "clf_origin_log10_q";

/// Which model a closed-loop run shipped, in words, from the metrics that
/// mark the post-loop candidates (`best_round`: the round shipped when none
/// is marked): the raised-weight quadratic, the learned term off or scaled,
/// or a trained round as it is.
pub fn shipped_description(model: &Model, best_round: usize) -> String {
    let metric = |k: &str| model.metrics.get(k).copied();
    let round = |v: Option<f64>| v.map_or(best_round, |r| r as usize);
    let q: Vec<f64> = (0..model.system.states.len())
        .map_while(|i| metric(&format!("{CLF_ORIGIN_LOG10_Q}_{i}")))
        .collect();
    if let Some(k) = metric(CLF_LEARNED_TERM_OFF) {
        let k = round(Some(k));
        if !q.is_empty() && q.len() == model.system.states.len() {
            let q: Vec<String> = q.iter().map(|v| format!("{v}")).collect();
            return format!(
                "round {k}'s Φ with the raised-weight quadratic (the CLF's learned term off, \
                 Riccati weights log10 Q = [{}])",
                q.join(", ")
            );
        }
        return format!("round {k}'s CLF with its learned term off");
    }
    if let Some(s) = metric(CLF_LEARNED_TERM_SCALE) {
        let k = round(metric(CLF_LEARNED_TERM_SCALE_ROUND));
        return format!("round {k}'s CLF with its learned term scaled by s = {s:.4}");
    }
    format!("round {best_round}'s model as trained")
}

/// Default of `--cegis-boxes`: about 8 minutes of 4-state closed-loop
/// searches on 2 cores (the cart-pole's run 2,500 boxes/s), so that a run
/// ends within about 10 minutes; 2-state runs take a few thousand boxes a
/// round and never reach it. Measured before it existed: cart-pole seed 0
/// ran 5 rounds of 280–360 s (2,105 s) while its certified ROA grew.
pub const CEGIS_BOXES: u64 = 1_200_000;

/// The share of the boxes the run's closed-loop searches took before the
/// learned-term sweep that the sweep may add (or [`SWEEP_FREE_BOXES`] when
/// that is more). In 4 states a search takes as long as the training, and
/// there the scaled CLFs measured no better (HCW 0.97–0.98 % against the
/// trained 0.99 %, 157 s of a 245 s run); until session 21 the share was of
/// the run's wall time, which made the files depend on the machine.
pub const SWEEP_SHARE: f64 = 0.5;

/// Boxes the learned-term sweep may always spend: its four searches take
/// 1–5 thousand boxes each in 2 states and about 20 thousand in hcw's 4
/// (seconds each, against a minute or more of training, which the time
/// share counted), so there they all run, as under the time share.
pub const SWEEP_FREE_BOXES: u64 = 100_000;

/// The scales of the learned term tried on the best trained round's CLF
/// after the loop: 2^(−1/4), 2^(−1/2), 1/2 and 1/4. Measured on 18 round-0
/// models (200 epochs) of pendulum, Van der Pol and the example plants
/// (session 17, docs/closed-loop.md "The learned term scaled"): the best of
/// s ∈ {1, these, 0} was 1 on 4, 2^(−1/4) on 7, 2^(−1/2) on 2, 1/2 on 1, 1/4
/// on 2 and 0 on none that the others missed; s > 1 lost on all 8 tried;
/// neighbouring scales differ by up to 66 points, so a grid rather than one value.
pub const LEARNED_TERM_SCALES: [f64; 4] = [
    0.840_896_415_253_714_5,
    std::f64::consts::FRAC_1_SQRT_2,
    0.5,
    0.25,
];

/// One closed-loop search in a line: `closed loop proved c=… ROA=…% boxes=… (… s)`.
fn search_summary(r: &RoaResult) -> String {
    format!(
        "closed loop {} c={} ROA={:.2}% boxes={} ({:.1} s)",
        r.verdict.name(),
        r.c.map_or("-".into(), |c| format!("{c:.3e}")),
        100.0 * r.certified_fraction.max(0.0),
        r.boxes,
        r.seconds
    )
}

/// What the loop produced.
struct LoopOutcome {
    model: Model,
    proof: ProofResult,
    /// The closed-loop search of the best round (`None`: no plant).
    roa: Option<RoaResult>,
    rounds: usize,
    best_round: usize,
    stopped: Option<cegis::Stop>,
    /// The compiled artifact of `model` built during the loop (with the
    /// plant), so the outputs need not build it again.
    artifact: Option<Rc<CompiledArtifact>>,
    /// Wall-clock seconds of the loop's parts (training, searches, artifact
    /// builds), summed over the rounds.
    parts: Vec<(String, f64)>,
    /// The closed-loop loop's rounds and why it ended, for the report
    /// (empty and `None` without a plant).
    history: Vec<cegis::ClosedLoopRound>,
    ended: Option<cegis::LoopEnd>,
}

/// Why a data-only run has no closed-loop certificate (in the certificate,
/// the printout and the report).
pub const NO_PLANT_REASON: &str = "the spec gives no plant (f and g): the system is known only \
     through logged data, so the closed loop can be neither certified nor simulated";

/// The closed-loop search of one round.
fn roa_config(args: &Args, model: &Model) -> RoaConfig {
    let region = Region::from_model(model);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.threads = args.threads;
    cfg.seed = model.seed;
    cfg.max_boxes = args.max_boxes;
    cfg.time_limit = Some(Duration::from_secs_f64(args.prove_time_limit.max(0.0)));
    cfg
}

/// Ctrl-C sets the run's budget to interrupted (the run stops at the next
/// epoch or box and writes its outputs); a second Ctrl-C exits at once with
/// [`EXIT_INTERRUPTED`].
fn catch_interrupt(budget: &Budget) {
    let b = budget.clone();
    let presses = AtomicUsize::new(0);
    let set = ctrlc::set_handler(move || {
        if presses.fetch_add(1, Ordering::SeqCst) == 0 {
            let first = b.interrupt();
            eprintln!(
                "\n{}: stopping at the next epoch or box, then writing the best model so far, \
                 the certificate, the controller crate and the report (Ctrl-C again aborts at once)",
                if first { "interrupted" } else { "interrupted (already stopping)" }
            );
        } else {
            eprintln!("\naborted: the files written so far are complete, the others are missing");
            std::process::exit(EXIT_INTERRUPTED);
        }
    });
    if let Err(e) = set {
        eprintln!("warning: cannot catch Ctrl-C ({e}); it will end the run without outputs");
    }
}

/// Step 2: train, then the counterexample-guided loop (closed-loop target
/// when the plant is known).
fn step_cegis(
    spec: &SystemSpec,
    train: &Dataset,
    args: &Args,
    law: ControlLaw,
    budget: &Budget,
) -> anyhow::Result<LoopOutcome> {
    let mut opts = TrainOptions::from_spec(spec);
    if spec.loss.clf_on_plant.is_none() {
        // L_lyap trains the decrease the deployed law uses
        opts.loss.lyap_on_plant = law.on_plant();
    }
    if spec.loss.lyap_in_level.is_none() {
        // and, for the closed-loop target, where its level set can reach
        opts.loss.lyap_in_level = opts.loss.lyap_on_plant;
    }
    if let Some(s) = args.seed {
        opts.seed = s;
    }
    if let Some(e) = args.epochs {
        opts.epochs = e;
    }
    let trainer = Trainer::new(spec, train, opts.clone())?;
    let limit = match budget.limit() {
        Some(l) => format!(
            "; time limit {} ({} left)",
            format_duration(l),
            format_duration(budget.remaining().unwrap_or_default())
        ),
        None => String::new(),
    };
    let target = match &spec.plant {
        Some(_) => format!(
            "closed-loop certificate ({}; L_lyap on the {} decrease terms, {})",
            law.name(),
            if opts.loss.lyap_on_plant {
                "plant's"
            } else {
                "lifted model's"
            },
            if opts.loss.lyap_in_level {
                "inside W's level on ∂X"
            } else {
                "at every Lyapunov point"
            }
        ),
        None => "the lifted-model certificate only (data-only spec: no plant for the closed loop)"
            .to_string(),
    };
    eprintln!(
        "[2/6] train + CEGIS: {} pairs, N = {}, {} epochs, then up to {} rounds of {} epochs; target: {target}{limit}",
        trainer.pairs(),
        spec.network.lifted_dim,
        opts.epochs,
        args.max_rounds,
        args.round_epochs,
    );
    if let Some(line) = crate::cmd::train::riccati_weights_line(&trainer) {
        eprintln!("      {line}");
    }
    let progress = crate::progress::RunProgress::new(args.max_rounds.max(1), budget);
    let mut learner = TrainerLearner {
        trainer,
        calls: 0,
        plant: spec
            .plant
            .as_ref()
            .map(|p| (frontend::sim::Plant::new(p), spec.clone())),
        seed: opts.seed ^ 0x0c1a_55e5,
        law,
        budget: budget.clone(),
        progress: progress.clone(),
        seconds: (0.0, 0.0),
    };
    let cfg = CegisConfig {
        max_rounds: args.max_rounds.max(1),
        epochs_first: opts.epochs,
        epochs_per_round: args.round_epochs,
        // the whole run's limit is the budget below, checked inside the steps
        time_limit: None,
        seed: opts.seed,
        budget: budget.clone(),
        roa_patience: args.roa_patience.max(1),
        roa_min_growth: args.roa_min_growth.max(0.0),
        round_budget: Some(args.cegis_boxes),
        ..CegisConfig::default()
    };
    if spec.plant.is_some() {
        eprintln!(
            "      stopping rule: stop after {} round{} in a row whose certified ROA grew by at most {} % of the best so far (counted once a level is certified), when the ROA reaches the boundary of X, after {} round{}, when the next round would take the closed-loop searches past {} boxes (`--cegis-boxes`, judged by the round that took most) or when the budget ends; the best round is shipped",
            cfg.roa_patience,
            if cfg.roa_patience == 1 { "" } else { "s" },
            100.0 * cfg.roa_min_growth,
            cfg.max_rounds,
            if cfg.max_rounds == 1 { "" } else { "s" },
            args.cegis_boxes,
        );
    }
    let prove_limit = Duration::from_secs_f64(args.prove_time_limit.max(0.0));
    // under --time-limit a search gets at most a third of the time left, so
    // that it ends by its own limit (the lifted prover then says `unknown`,
    // the closed-loop search certifies the level it reached) and the loop
    // keeps time for training and the outputs, rather than being cut by the
    // run's budget (which leaves no level at all)
    let search_limit = || match budget.remaining() {
        Some(left) => prove_limit.min(left / 3),
        None => prove_limit,
    };
    // until a closed-loop level is certified, the closed-loop search gets
    // half the time left instead: without a level the run ships nothing,
    // and the search now ends within its limit rather than beyond it
    let certified_once = Cell::new(false);
    let closed_limit = || match budget.remaining() {
        Some(left) if !certified_once.get() => prove_limit.min(left / 2),
        _ => search_limit(),
    };
    // each round proves the conditions of the round's compiled artifact
    // (deterministic: rebuilding it for the shipped round gives the same
    // bytes); with the plant, the one artifact of the round (cached) serves
    // the lifted proof, the closed-loop search and the outputs
    let cache = ArtifactCache::default();
    let (lifted_seconds, closed_seconds) = (Cell::new(0.0), Cell::new(0.0));
    let lifted_proof = |m: &Model| {
        let c = match &spec.plant {
            Some(p) => Conditions::from_artifact(m, &cache.get(m, p, law)),
            None => {
                let t = Instant::now();
                let c = Conditions::build(m, true);
                cache
                    .seconds
                    .set(cache.seconds.get() + t.elapsed().as_secs_f64());
                c
            }
        };
        let t = Instant::now();
        let limit = search_limit();
        let bar = progress.search("lifted proof", limit);
        let show = |p: &verify::prover::Progress| bar.update(p.boxes_done, p.queue, p.elapsed);
        let cfg = ProverConfig {
            budget: budget.clone(),
            time_limit: Some(limit),
            ..prover_config(args, m)
        };
        let r = prove(&c, &Region::from_model(m), &cfg, Some(&show));
        lifted_seconds.set(lifted_seconds.get() + t.elapsed().as_secs_f64());
        r
    };
    let parts = |l: &TrainerLearner| {
        vec![
            ("CEGIS: training".to_string(), l.seconds.0),
            (
                "CEGIS: plant runs from counterexamples".to_string(),
                l.seconds.1,
            ),
            ("CEGIS: artifact builds".to_string(), cache.seconds.get()),
            ("CEGIS: lifted proofs".to_string(), lifted_seconds.get()),
            (
                "CEGIS: closed-loop searches".to_string(),
                closed_seconds.get(),
            ),
        ]
    };
    let Some(plant_ir) = &spec.plant else {
        let outcome = cegis::run(&mut learner, lifted_proof, &cfg, |r| {
            progress.round_done(&r.line(), r.round + 1)
        });
        progress.finish();
        let outcome = outcome.map_err(|e| anyhow::anyhow!("training failed: {e}"))?;
        eprintln!(
            "      last round {} of {}: lifted model {}",
            outcome.rounds.len().saturating_sub(1),
            outcome.rounds.len(),
            outcome.proof.verdict.name()
        );
        let last = outcome.rounds.len().saturating_sub(1);
        return Ok(LoopOutcome {
            model: outcome.model,
            proof: outcome.proof,
            roa: None,
            rounds: outcome.rounds.len(),
            best_round: last,
            stopped: outcome.stopped,
            artifact: None,
            parts: parts(&learner),
            history: Vec::new(),
            ended: None,
        });
    };
    let closed_search = |m: &Model, what: &str| {
        let art = cache.get(m, plant_ir, law);
        let t = Instant::now();
        let cond = ClosedLoopConditions::from_artifact(&art).expect("built with the plant");
        let limit = closed_limit();
        let bar = progress.search(what, limit);
        let show = |boxes: usize, queue: usize, elapsed: f64| bar.update(boxes, queue, elapsed);
        let cfg = RoaConfig {
            budget: budget.clone(),
            time_limit: Some(limit),
            ..roa_config(args, m)
        };
        let r = certify_roa(&cond, &Region::from_model(m), &cfg, Some(&show));
        closed_seconds.set(closed_seconds.get() + t.elapsed().as_secs_f64());
        // the work the CEGIS box budget counts
        budget.add_work(r.boxes as u64);
        if r.verdict == verify::closed_loop::RoaVerdict::Proved {
            certified_once.set(true);
        }
        r
    };
    // round 0 also tries its CLF with the learned term off (the Riccati
    // quadratic through Φ, a CLF near the origin by construction); shipped
    // only if it certifies more of X than every trained round. Neither
    // always wins: pendulum 87.7 % trained against 64.8 %, Van der Pol
    // 9.2 % against 73.9 % (session 16, with the sampled Riccati weights),
    // and the quadratic's search is cheap (0.1 s in 2 states, 3–120 s in 3
    // and 4)
    let origin_only: RefCell<Option<(usize, Model, RoaResult, ProofResult)>> = RefCell::new(None);
    let round = Cell::new(0usize);
    let outcome = cegis::run_closed_loop(
        &mut learner,
        lifted_proof,
        |m: &Model| {
            let k = round.get();
            round.set(k + 1);
            let r = closed_search(m, "closed loop");
            if k == 0 {
                if let Some(clf) = m.clf.origin_term_only() {
                    let mut m0 = Model { clf, ..m.clone() };
                    m0.metrics
                        .insert(CLF_LEARNED_TERM_OFF.to_string(), k as f64);
                    let r0 = closed_search(&m0, "closed loop, CLF's learned term off");
                    progress.note(&format!(
                        "      round {k}, the same model with the CLF's learned term off: {}{}",
                        search_summary(&r0),
                        if r0.verdict == verify::closed_loop::RoaVerdict::Proved {
                            "; shipped if it certifies more of X than every trained round"
                        } else {
                            ""
                        }
                    ));
                    if r0.verdict == verify::closed_loop::RoaVerdict::Proved {
                        // its lifted-model certificate now, while the round has time
                        let p0 = lifted_proof(&m0);
                        *origin_only.borrow_mut() = Some((k, m0, r0, p0));
                    }
                }
            }
            r
        },
        &cfg,
        |r| progress.round_done(&r.line(), r.lifted.round + 1),
    );
    progress.finish();
    let mut outcome = outcome.map_err(|e| anyhow::anyhow!("training failed: {e}"))?;
    // the best trained round's CLF with its learned term scaled down: the
    // trained term often bends W where the certificate needs it least, and a
    // point between the Riccati quadratic and the trained V certifies more
    // (measured, session 17: Van der Pol seed 2's round 0 9.15 % trained,
    // 87.53 % at s = 2^(−1/4), 73.85 % with the term off; pendulum seed 4
    // 63.02 % → 83.25 % at 1/√2); one sweep after the loop, so it costs at
    // most four searches per run whatever the number of rounds
    if let Some(most) = outcome.round_budget_ended {
        eprintln!(
            "      round {} not started: the closed-loop searches' {} boxes so far and the {most} of the round that took most would pass {} (`--cegis-boxes`)",
            outcome.rounds.len(),
            budget.work(),
            args.cegis_boxes,
        );
    } else {
        eprintln!(
            "      the loop ended after round {}: {}",
            outcome.rounds.len().saturating_sub(1),
            outcome.ended.describe()
        );
    }
    let trained_best = outcome.best_round;
    let mut scaled: Option<(f64, Model, RoaResult)> = None;
    // the sweep may add at most SWEEP_SHARE of the boxes the run's searches
    // took so far, or SWEEP_FREE_BOXES when that is more, each search
    // estimated at the trained round's boxes; boxes, not seconds, so that
    // the same seed gives the same files on any machine
    let allowance = ((SWEEP_SHARE * budget.work() as f64) as u64).max(SWEEP_FREE_BOXES);
    let estimate = outcome.roa.boxes as u64;
    let mut spent: u64 = 0;
    for &s in &LEARNED_TERM_SCALES {
        if budget.is_stopped() {
            break;
        }
        if budget.work().saturating_add(estimate) > args.cegis_boxes {
            eprintln!(
                "      learned-term sweep stopped before s = {s:.4}: one more search (about {estimate} boxes, \
                 the trained round's) would take the closed-loop searches' {} boxes past {} (`--cegis-boxes`)",
                budget.work(),
                args.cegis_boxes,
            );
            break;
        }
        if spent + estimate > allowance {
            eprintln!(
                "      learned-term sweep stopped before s = {s:.4}: one more search (about {estimate} boxes, \
                 the trained round's) would take it past its {allowance} boxes (the larger of {:.0} % of the \
                 run's closed-loop boxes and {SWEEP_FREE_BOXES})",
                100.0 * SWEEP_SHARE
            );
            break;
        }
        let Some(clf) = outcome.model.clf.with_learned_term_scaled(s) else {
            break;
        };
        let mut ms = Model {
            clf,
            ..outcome.model.clone()
        };
        ms.metrics.insert(CLF_LEARNED_TERM_SCALE.to_string(), s);
        ms.metrics.insert(
            CLF_LEARNED_TERM_SCALE_ROUND.to_string(),
            trained_best as f64,
        );
        let what = format!("closed loop, learned term × {s:.3}");
        let rs = closed_search(&ms, &what);
        spent += rs.boxes as u64;
        progress.note(&format!(
            "      round {trained_best}'s CLF with its learned term scaled by s = {s:.4}: {}",
            search_summary(&rs)
        ));
        if rs.verdict == verify::closed_loop::RoaVerdict::Proved
            && scaled
                .as_ref()
                .is_none_or(|(_, _, best)| rs.certified_fraction > best.certified_fraction)
        {
            scaled = Some((s, ms, rs));
        }
    }
    if let Some((s, ms, rs)) = scaled {
        let trained = (outcome.roa.verdict == verify::closed_loop::RoaVerdict::Proved)
            .then_some(outcome.roa.certified_fraction);
        if trained.is_none_or(|t| rs.certified_fraction > t) {
            eprintln!(
                "      round {trained_best}'s CLF with its learned term scaled by s = {s:.4} certifies {:.2} % of X, {}: it replaces the trained round \
                 (metrics {CLF_LEARNED_TERM_SCALE} = {s}, {CLF_LEARNED_TERM_SCALE_ROUND} = {trained_best})",
                100.0 * rs.certified_fraction,
                match trained {
                    None => "and the trained round certified no closed-loop level".to_string(),
                    Some(t) => format!("more than the trained round's {:.2} %", 100.0 * t),
                }
            );
            outcome.proof = lifted_proof(&ms);
            outcome.model = ms;
            outcome.roa = rs;
        }
    }
    // a second quadratic beside the round-0 one: the best round's Φ with the
    // learned term off and Riccati weights from a wider search, above
    // Bryson's too (hcw: the quadratic's sampled region 1.6 → 4.7 % of X);
    // as the trained origin term those weights cost other plants their
    // trained region, so here the certificate alone decides (docs/closed-loop.md
    // "A quadratic with raised weights")
    let raised = step_raised_weights(
        spec,
        (&outcome.model, trained_best),
        &learner.trainer,
        (outcome.roa.boxes as u64, args.cegis_boxes),
        budget,
        &closed_search,
    );
    if let Some((ma, ra)) = raised {
        let trained = (outcome.roa.verdict == verify::closed_loop::RoaVerdict::Proved)
            .then_some(outcome.roa.certified_fraction);
        if trained.is_none_or(|t| ra.certified_fraction > t) {
            eprintln!(
                "      round {trained_best}'s Φ with the raised-weight quadratic certifies {:.2} % of X, {}: shipping that model \
                 (metrics {CLF_LEARNED_TERM_OFF} = {trained_best}, {CLF_ORIGIN_LOG10_Q}_i)",
                100.0 * ra.certified_fraction,
                match trained {
                    None => "and no trained round certified a closed-loop level".to_string(),
                    Some(t) => format!("more than the best so far ({:.2} %)", 100.0 * t),
                }
            );
            outcome.proof = lifted_proof(&ma);
            outcome.model = ma;
            outcome.roa = ra;
        }
    }
    let fallback = origin_only.into_inner();
    if let Some((k, m0, r0, p0)) = fallback {
        let trained = (outcome.roa.verdict == verify::closed_loop::RoaVerdict::Proved)
            .then_some(outcome.roa.certified_fraction);
        if trained.is_none_or(|t| r0.certified_fraction > t) {
            eprintln!(
                "      round {k}'s CLF with its learned term off (V = γ‖z‖² + ‖Mz‖², the Riccati \
                 origin term through its Φ) certifies {:.2} % of X, {}: shipping that model \
                 (metric {CLF_LEARNED_TERM_OFF} = {k})",
                100.0 * r0.certified_fraction,
                match trained {
                    None => "and no trained round certified a closed-loop level".to_string(),
                    Some(t) => format!("more than the best round so far ({:.2} %)", 100.0 * t),
                }
            );
            outcome.proof = p0;
            outcome.model = m0;
            outcome.roa = r0;
            outcome.best_round = k;
        }
    }
    if let Some(stop) = &outcome.stopped {
        eprintln!(
            "      stopped: {}; writing the best model so far (round {}), its certificate, the crate and the report",
            stop.describe(),
            outcome.best_round
        );
    }
    eprintln!(
        "      best round {} of {}: closed loop {}, certified ROA {:.2} % of X",
        outcome.best_round,
        outcome.rounds.len(),
        outcome.roa.verdict.name(),
        100.0 * outcome.roa.certified_fraction.max(0.0)
    );
    let artifact = cache.find(&outcome.model);
    let parts = parts(&learner);
    Ok(LoopOutcome {
        model: outcome.model,
        proof: outcome.proof,
        roa: Some(outcome.roa),
        rounds: outcome.rounds.len(),
        best_round: outcome.best_round,
        stopped: outcome.stopped,
        artifact,
        parts,
        ended: Some(outcome.ended),
        history: outcome.rounds,
    })
}

/// The raised-weight quadratic candidate of a closed-loop run: `model`'s Φ
/// (`model`: the best trained round `round`, or its learned-term-scaled copy,
/// which has the same Φ) with the CLF's learned term off and its Riccati
/// origin term re-solved with [`frontend::learn::riccati::raised_weights`],
/// searched once if those weights gain on the trainer's and one search of
/// about `estimate` boxes (`(estimate, cap)`: the best round's boxes,
/// `--cegis-boxes`) stays within the cap. Returns the model and its search
/// when the search proved a level. Prints one line either way.
fn step_raised_weights(
    spec: &SystemSpec,
    (model, round): (&Model, usize),
    trainer: &Trainer,
    (estimate, cap): (u64, u64),
    budget: &Budget,
    closed_search: &dyn Fn(&Model, &str) -> RoaResult,
) -> Option<(Model, RoaResult)> {
    let chosen = trainer.origin_weights()?;
    if budget.is_stopped() {
        return None;
    }
    let u_bar = spec.u_bar;
    let (choice, clf) = match frontend::learn::raised_weights_candidate(spec, model, u_bar, chosen)
    {
        Ok(Some(c)) => c,
        Ok(None) => {
            eprintln!(
                    "      raised-weight quadratic: a wider weight search (above Bryson's too) found none whose quadratic covers more of the sampled states than the trainer's; not searched"
                );
            return None;
        }
        Err(e) => {
            eprintln!("      raised-weight quadratic: not built ({e})");
            return None;
        }
    };
    if budget.work().saturating_add(estimate) > cap {
        eprintln!(
            "      raised-weight quadratic not searched: one more search (about {estimate} boxes) would take the closed-loop searches' {} boxes past {cap} (`--cegis-boxes`)",
            budget.work()
        );
        return None;
    }
    let mut m = Model {
        clf,
        ..model.clone()
    };
    m.metrics.remove(CLF_LEARNED_TERM_SCALE);
    m.metrics.remove(CLF_LEARNED_TERM_SCALE_ROUND);
    m.metrics
        .insert(CLF_LEARNED_TERM_OFF.to_string(), round as f64);
    for (i, l) in choice.log10_q.iter().enumerate() {
        m.metrics.insert(format!("{CLF_ORIGIN_LOG10_Q}_{i}"), *l);
    }
    let q = choice
        .log10_q
        .iter()
        .map(|l| format!("{:.1e}", 10f64.powf(*l)))
        .collect::<Vec<_>>()
        .join(", ");
    let r = closed_search(&m, "closed loop, raised-weight quadratic");
    eprintln!(
        "      the best round's Φ with its learned term off and Riccati weights Q = diag({q}) (its quadratic covers {:.2} % of {} states sampled in X on the plant, against {:.2} % for the trainer's weights): {}",
        100.0 * choice.fraction,
        choice.samples,
        100.0 * chosen.fraction,
        search_summary(&r)
    );
    (r.verdict == verify::closed_loop::RoaVerdict::Proved).then_some((m, r))
}

/// Step 3: metrics and `model.json`. Returns the file's bytes, after checking
/// that parsing them back gives exactly the proved model (the bytes in
/// memory, not a re-read of the file just written).
fn step_model(model: &mut Model, test: &Dataset, seed: u64, out: &Path) -> anyhow::Result<Vec<u8>> {
    learn::evaluate(model, test, 10_000, seed.wrapping_add(0x9e37_79b9));
    let path = out.join("model.json");
    let bytes = koopcert_io::save_model(&path, model)?;
    let back = koopcert_io::parse_model(&path, &bytes)?;
    anyhow::ensure!(
        back.encoder == model.encoder
            && back.clf == model.clf
            && back.lifted == model.lifted
            && back.system == model.system,
        "{} does not read back to the proved model",
        path.display()
    );
    eprintln!("[3/6] model -> {}", path.display());
    Ok(bytes)
}

/// Step 4: the certificate folder (lifted-model section, and the closed-loop
/// section when the plant is known).
#[allow(clippy::too_many_arguments)]
fn step_certificate(
    model: &Model,
    art: &CompiledArtifact,
    bytes: &[u8],
    proof: &ProofResult,
    closed: Option<&ClosedLoopCertificate>,
    stopped: Option<StopRecord>,
    args: &Args,
    out: &Path,
) -> anyhow::Result<(PathBuf, Certificate)> {
    let c = Conditions::from_artifact(model, art);
    let mut cert =
        Certificate::new(model, bytes, &c, proof, &prover_config(args, model)).with_artifact(art);
    cert = match closed {
        Some(cl) => cert.with_closed_loop(cl.clone()),
        None => cert.lifted_only(NO_PLANT_REASON),
    };
    if let Some(s) = stopped {
        cert = cert.with_stopped(s);
    }
    let dir = out.join("cert");
    let path = write_certificate_dir(&dir, &cert, bytes)?;
    eprintln!("[4/6] certificate ({}) -> {}", cert.verdict, path.display());
    Ok((dir, cert))
}

/// The scale σ of the deployed law for the loop under the hold at T
/// ([`frontend::closed_loop::choose_law_scale`]): when the certificate covers
/// the law of `σW` for every σ (a plant law, every leaf proved through a
/// decrease disjunct), σ = 1 is kept if every seeded start inside Ω_c
/// arrives under the hold, else the first σ of the grid that brings the
/// most. A σ ≠ 1 goes into the certificate (`law_scale`), the crate
/// (`LAW_SCALE`) and the report's closed loop; the certificate's bound of Ẇ
/// is of the unscaled formula, so it is dropped then.
fn step_law_scale(
    model: &Model,
    art: &CompiledArtifact,
    cl: &mut ClosedLoopCertificate,
    plant_ir: &symbolic::plant::PlantIr,
    spec: &SystemSpec,
    budget: &Budget,
) {
    let Some(c) = cl.c.filter(|_| cl.covers_every_law_scale()) else {
        return;
    };
    let plant = frontend::sim::Plant::new(plant_ir);
    let ctrl = frontend::closed_loop::Controller::from_ir(&art.controller, cl.law.bounded());
    let steps = (spec.closed_loop_horizon / spec.t).ceil() as usize;
    let sys = &model.system;
    let Some(choice) = frontend::closed_loop::choose_law_scale(
        &plant,
        &ctrl,
        (&sys.x_lb, &sys.x_ub),
        (c, cl.c_r),
        steps,
        spec.t,
        sys.r,
        model.seed ^ 0x1a_5ca1e,
        budget,
    ) else {
        return;
    };
    let tried = choice
        .arrived
        .iter()
        .map(|(s, k)| format!("σ = {s:.3}: {k}"))
        .collect::<Vec<_>>()
        .join(", ");
    if choice.scale == 1.0 {
        eprintln!(
            "      law scale σ = 1: {} of {} seeded starts inside Ω_c enter and stay in Ω_(c_r) under the hold at T = {} s ({tried})",
            choice.arrived[0].1, choice.starts, spec.t
        );
        return;
    }
    eprintln!(
        "      law scale σ = {:.4}: the law of σW (the same certificate) brings the most of {} seeded starts inside Ω_c into Ω_(c_r) under the hold at T = {} s ({tried}); recorded as law_scale, the crate's LAW_SCALE",
        choice.scale, choice.starts, spec.t
    );
    cl.law_scale = Some(choice.scale);
    // the recorded bound of Ẇ came from the unscaled formula's forms
    cl.wdot_upper_max = None;
}

/// The closed-loop certificate section of the loop's result.
fn step_closed_loop(model: &Model, res: &RoaResult, law: ControlLaw) -> ClosedLoopCertificate {
    let region = Region::from_model(model);
    let cert = ClosedLoopCertificate::new(
        res,
        law,
        &region,
        model.system.u_bar,
        RoaConfig::for_region(&region).samples,
    );
    eprintln!(
        "[4/6] closed loop ({}): {} boxes in {:.1} s, {}",
        law.name(),
        res.boxes,
        res.seconds,
        super::verify::roa_line(&cert)
    );
    cert
}

/// Step 4b: the audit print-out with its translation-validation queries, and
/// the whole-region falsification queries (dReal, cvc5, polynomial), in `cert/`.
fn step_audit_and_queries(
    model: &Model,
    art: &CompiledArtifact,
    proof: &ProofResult,
    closed: Option<&ClosedLoopCertificate>,
    spec: &SystemSpec,
    cert_dir: &Path,
) -> anyhow::Result<()> {
    let audit = emit::audit::audit_controller(model, &art.controller);
    let text = audit.render()?;
    koopcert_io::write_atomic(&cert_dir.join("audit.txt"), text.as_bytes())?;
    for (name, q) in audit.validation_queries()? {
        koopcert_io::write_atomic(
            &cert_dir.join(format!("validate_{name}.smt2")),
            q.as_bytes(),
        )?;
    }
    let c = Conditions::from_artifact(model, art);
    let region = Region::from_model(model);
    // dReal's δ below the proved margins when there is a proof
    let margins = matches!(proof.verdict, verify::Verdict::Proved).then_some(&proof.margins);
    let w = verify::solver::certify::write_queries(
        cert_dir,
        &c,
        &region,
        None,
        0,
        margins,
        verify::solver::lemmas::LemmaFormat::Ground,
    )?;
    // the closed-loop claim as a dReal query, when a level is certified on a known plant
    if let Some(sigma) = closed.and_then(|c| c.law_scale) {
        eprintln!(
            "[4/6] closed-loop dReal query: not written; it states Ẇ through the unscaled formula, and the law is scaled (σ = {sigma})"
        );
    } else if let (Some(closed), Some(_)) = (closed, &spec.plant) {
        let cond = ClosedLoopConditions::from_artifact(art)
            .context("the artifact was built without the plant")?;
        if let Some(q) = verify::closed_loop::closed_loop_dreal_query(&cond, &region, closed) {
            let (text, delta) = q?;
            let path = cert_dir.join("smt").join("falsify_closed_loop_dreal.smt2");
            koopcert_io::write_atomic(&path, text.as_bytes())?;
            eprintln!(
                "[4/6] closed-loop dReal query (δ = {delta:e}) -> {}",
                path.display()
            );
        }
    }
    eprintln!(
        "[4/6] audit -> {}, queries -> {}, {}",
        cert_dir.join("audit.txt").display(),
        w.dreal.display(),
        w.cvc5.display()
    );
    Ok(())
}

/// The deployed law: `--law` when given (a plant law needs f and g), else
/// Lin–Sontag on the plant when it is known and on the lifted model otherwise.
pub fn choose_law(name: Option<&str>, plant_known: bool) -> anyhow::Result<ControlLaw> {
    let law = match name {
        None => ControlLaw::LinSontag.with_plant(plant_known),
        Some(n) => super::parse_law(n)?,
    };
    if law.on_plant() && !plant_known {
        anyhow::bail!(
            "--law {}: this law applies Sontag's formula to the plant's f and g, which the spec does not give (data-only spec); use --law lin-sontag or sontag",
            law.name()
        );
    }
    Ok(law)
}

/// Step 5: the controller crate (Sontag's formula) with the certificate summary.
fn step_controller(
    model: &Model,
    art: &CompiledArtifact,
    (law, law_scale): (ControlLaw, Option<f64>),
    cert_dir: &Path,
    (cert_head, closed_cert): (
        &serde_json::Value,
        Option<&verify::closed_loop::ClosedLoopCertificate>,
    ),
    out: &Path,
    operating_point: Option<&symbolic::plant::OperatingPoint>,
) -> anyhow::Result<()> {
    let opts = emit::rust::EmitOptions {
        saturate: law.bounded(),
        certificate_summary: Some(crate::report::crate_certificate_summary(
            &cert_dir.join(verify::certificate::CERT_FILE),
            cert_head,
            closed_cert,
        )?),
        source_name: "model.json".into(),
        operating_point: operating_point.cloned(),
        law_scale,
    };
    let krate = emit::rust::generate_from_artifact(model, art, &opts)
        .context("cannot generate the controller crate")?;
    let dir = out.join("controller");
    krate
        .write_to(&dir)
        .with_context(|| format!("cannot write the crate to {}", dir.display()))?;
    eprintln!("[5/6] controller crate -> {}", dir.display());
    Ok(())
}

/// Step 6: closed loop on the true plant (when known), what the held-out
/// data show, figures and `report.md`. `cert` is the certificate folder, the
/// certificate written into it and its [`crate::report::certificate_head`].
#[allow(clippy::too_many_arguments)]
fn step_report(
    model: &Model,
    art: &CompiledArtifact,
    (cert_dir, cert, cert_head): (&Path, &Certificate, &serde_json::Value),
    out: &Path,
    samples: usize,
    timings: &[(String, f64)],
    evidence: &frontend::evidence::DataEvidence,
    has_plant: bool,
    rounds: Option<crate::report::CegisRounds<'_>>,
    time_left: Option<Duration>,
) -> anyhow::Result<crate::report::ReportOutcome> {
    let (diagnosis, parts, study) = crate::report::write_run_artifacts(
        out,
        model,
        Some(&art.controller),
        Some(crate::report::ReportCertificate {
            path: &cert_dir.join(verify::certificate::CERT_FILE),
            head: cert_head,
            closed_loop: cert.closed_loop.as_ref(),
        }),
        samples,
        timings,
        Some(evidence),
        rounds,
        time_left,
    )?;
    eprintln!(
        "[6/6] {}held-out data, figures, report -> {}",
        if has_plant { "closed loop, " } else { "" },
        out.join("report.md").display()
    );
    Ok((diagnosis, parts, study))
}

/// `DIR/timings.json`: the wall-clock seconds of the run's steps, in order
/// (an object; the keys are the step names).
fn write_timings(out: &Path, timings: &[(String, f64)]) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(&serde_json::Value::Object(
        timings
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::json!(v)))
            .collect(),
    ))?;
    koopcert_io::write_atomic(&out.join("timings.json"), json.as_bytes())?;
    Ok(())
}

/// Fraction of trajectories held out for the model metrics and the report's
/// held-out evidence (split seeded by the run's seed).
const HELD_OUT_FRACTION: f64 = 0.2;

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    // the whole run's budget: --time-limit and Ctrl-C
    let budget = Budget::new(args.time_limit);
    catch_interrupt(&budget);
    let (spec, all, source) = super::spec_and_data(&args.system, args.data.as_deref())?;
    if let Some(line) = spec.operating_point_line() {
        eprintln!("{line}");
    }
    eprintln!("{}", spec.settings_report());
    for w in &spec.warnings {
        eprintln!("{w}");
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&spec.name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    // wall-clock times go to report.md and timings.json only, never into
    // the hashed files (model.json, certificate.json, SMT files, the crate)
    let mut timings: Vec<(String, f64)> = Vec::new();
    let mut lap = Instant::now();
    let mut record = |name: &str, timings: &mut Vec<(String, f64)>| {
        timings.push((name.to_string(), lap.elapsed().as_secs_f64()));
        lap = Instant::now();
    };
    step_data(&all, &source, spec.training.horizon, &out)?;
    record("data", &mut timings);
    let seed = args.seed.unwrap_or(spec.training.train_seed);
    let (train, test) = all.split(HELD_OUT_FRACTION, seed);
    let law = choose_law(args.law.as_deref(), spec.plant.is_some())?;
    let outcome = step_cegis(&spec, &train, &args, law, &budget)?;
    record("train + CEGIS", &mut timings);
    timings.extend(outcome.parts.iter().cloned());
    timings.push(("last proof attempt (search)".into(), outcome.proof.seconds));
    let cached = outcome.artifact.clone();
    let mut model = outcome.model;
    let bytes = step_model(&mut model, &test, seed, &out)?;
    record("model metrics", &mut timings);
    // the one compiled artifact after CEGIS (one egg run): the certificate,
    // the audit and queries, the crate and the report's closed loop all read it
    // (the loop's, when it built the shipped round's: the same bytes)
    let built;
    let art: &CompiledArtifact = match &cached {
        Some(a) => a,
        None => {
            built = CompiledArtifact::build(&model, spec.plant.as_ref(), law)
                .context("cannot compile the model's artifact")?;
            &built
        }
    };
    record("compiled artifact", &mut timings);
    let mut closed = outcome.roa.as_ref().map(|roa| {
        timings.push(("last closed-loop search".into(), roa.seconds));
        step_closed_loop(&model, roa, law)
    });
    if let (Some(cl), Some(plant_ir)) = (closed.as_mut(), spec.plant.as_ref()) {
        if outcome.stopped.is_none() && !budget.is_stopped() {
            step_law_scale(&model, art, cl, plant_ir, &spec, &budget);
            record("law scale (the hold at T)", &mut timings);
        }
    }
    if closed.is_none() {
        eprintln!("[4/6] closed loop: not available: {NO_PLANT_REASON}");
    }
    let stopped = outcome
        .stopped
        .as_ref()
        .map(|s| StopRecord::from_stop(s, outcome.best_round));
    let (cert_dir, cert) = step_certificate(
        &model,
        art,
        &bytes,
        &outcome.proof,
        closed.as_ref(),
        stopped,
        &args,
        &out,
    )?;
    record("certificate", &mut timings);
    step_audit_and_queries(
        &model,
        art,
        &outcome.proof,
        closed.as_ref(),
        &spec,
        &cert_dir,
    )?;
    record("audit + SMT queries", &mut timings);
    let cert_head = crate::report::certificate_head(&cert)?;
    step_controller(
        &model,
        art,
        (law, closed.as_ref().and_then(|c| c.law_scale)),
        &cert_dir,
        (&cert_head, cert.closed_loop.as_ref()),
        &out,
        spec.operating_point.as_ref(),
    )?;
    record("controller crate", &mut timings);
    timings.push((
        "total before the report".into(),
        start.elapsed().as_secs_f64(),
    ));
    write_timings(&out, &timings)?;
    let t = Instant::now();
    let evidence = frontend::evidence::model_evidence(&model, &test, HELD_OUT_FRACTION, seed);
    let evidence_seconds = t.elapsed().as_secs_f64();
    let (diagnosis, report_parts, study) = step_report(
        &model,
        art,
        (&cert_dir, &cert, &cert_head),
        &out,
        args.samples,
        &timings,
        &evidence,
        spec.has_plant(),
        outcome.ended.map(|ended| crate::report::CegisRounds {
            rounds: &outcome.history,
            ended,
            shipped: shipped_description(&model, outcome.best_round),
        }),
        budget.remaining(),
    )?;
    // timings.json again with the report's parts (report.md holds the ones before it)
    timings.push(("held-out evidence".into(), evidence_seconds));
    timings.extend(report_parts);
    timings.push(("total".into(), start.elapsed().as_secs_f64()));
    write_timings(&out, &timings)?;
    println!("{:<28} {}", "system", spec.name);
    println!("{:<28} {}", "seed", seed);
    println!("{:<28} {}", "CEGIS rounds", outcome.rounds);
    let headline = match &closed {
        Some(closed) => {
            println!("lifted-model certificate (the paper's claim, a step):");
            super::verify::print_summary(&outcome.proof);
            println!("closed-loop certificate on the true plant (the headline):");
            super::verify::print_closed_loop(closed);
            for (k, line) in study.iter().enumerate() {
                println!(
                    "{:<28} {line}",
                    if k == 0 {
                        "closed loop at T (sampled)"
                    } else {
                        ""
                    }
                );
            }
            closed.verdict
        }
        None => {
            println!(
                "lifted-model certificate (the headline: a claim about the lifted model only):"
            );
            super::verify::print_summary(&outcome.proof);
            println!(
                "{:<28} not available: {NO_PLANT_REASON}",
                "closed-loop certificate"
            );
            let p = &evidence.prediction;
            let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3e}"));
            println!(
                "{:<28} 1-step NRMSE {}, {}-step NRMSE {} ({} held-out trajectories; by region in report.md)",
                "held-out prediction",
                f(p.one_step.nrmse),
                p.horizon,
                f(p.multi_step.nrmse),
                evidence.held_out_trajectories
            );
            let w = &evidence.w;
            println!(
                "{:<28} W decreases on {} of {} held-out transitions, predicted on {}; corr(predicted, measured ΔW) {}",
                "W along logged data",
                w.measured_decrease.map_or("-".into(), |v| format!("{:.1} %", 100.0 * v)),
                w.transitions,
                w.predicted_decrease.map_or("-".into(), |v| format!("{:.1} %", 100.0 * v)),
                w.correlation.map_or("-".into(), |v| format!("{v:.3}"))
            );
            outcome.proof.verdict.kind()
        }
    };
    if let Some(d) = &diagnosis {
        // the last lines say why, in the user's terms (also in report.md)
        println!(
            "{}",
            if headline == VerdictKind::Proved {
                "what limits the certified region (docs/diagnosis.md):"
            } else {
                "why this run is not proved (docs/diagnosis.md):"
            }
        );
        for line in d.lines() {
            println!("  {line}");
        }
    }
    println!(
        "{:<28} {:.1}",
        "total time (s)",
        start.elapsed().as_secs_f64()
    );
    if let Some(stop) = &outcome.stopped {
        println!("{:<28} {}", "stopped", stop.describe());
        println!(
            "{:<28} round {} (the best so far), outputs in {}",
            "shipped",
            outcome.best_round,
            out.display()
        );
        std::process::exit(match stop.cause {
            StopCause::TimeLimit(_) => EXIT_TIME_LIMIT,
            StopCause::Interrupted => EXIT_INTERRUPTED,
        });
    }
    match headline {
        VerdictKind::Proved => Ok(()),
        VerdictKind::Counterexample => std::process::exit(2),
        VerdictKind::Unknown => std::process::exit(3),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each post-loop candidate is named from the metrics that mark it.
    #[test]
    fn the_shipped_model_is_named_from_its_metrics() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pendulum_run/model.json");
        let mut m = koopcert_io::load_model(&path).unwrap().0;
        for k in [
            CLF_LEARNED_TERM_OFF,
            CLF_LEARNED_TERM_SCALE,
            CLF_LEARNED_TERM_SCALE_ROUND,
        ] {
            m.metrics.remove(k);
        }
        m.metrics.retain(|k, _| !k.starts_with(CLF_ORIGIN_LOG10_Q));
        assert_eq!(shipped_description(&m, 2), "round 2's model as trained");
        m.metrics.insert(CLF_LEARNED_TERM_SCALE.into(), 0.5);
        m.metrics.insert(CLF_LEARNED_TERM_SCALE_ROUND.into(), 1.0);
        assert_eq!(
            shipped_description(&m, 2),
            "round 1's CLF with its learned term scaled by s = 0.5000"
        );
        m.metrics.remove(CLF_LEARNED_TERM_SCALE);
        m.metrics.insert(CLF_LEARNED_TERM_OFF.into(), 3.0);
        assert_eq!(
            shipped_description(&m, 2),
            "round 3's CLF with its learned term off"
        );
        m.metrics.insert(format!("{CLF_ORIGIN_LOG10_Q}_0"), -1.0);
        m.metrics.insert(format!("{CLF_ORIGIN_LOG10_Q}_1"), 0.5);
        assert_eq!(
            shipped_description(&m, 2),
            "round 3's Φ with the raised-weight quadratic (the CLF's learned term off, \
             Riccati weights log10 Q = [-1, 0.5])"
        );
    }
}
