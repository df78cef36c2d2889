//! The certificate folder: `certificate.json` plus a byte-exact copy of the
//! model (`model.json`) whose SHA-256 the certificate records, so that
//! `koopcert check` can re-check the folder on its own.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use symbolic::model::Model;
use symbolic::names;

use crate::closed_loop::ClosedLoopCertificate;
use crate::conditions::{Conditions, Region, CONDITION_NAMES};
use crate::error::VerifyError;
use crate::hash::sha256_hex;
use crate::prover::{
    Counterexample, Leaf, Margins, ProofResult, ProofStats, ProverConfig, Verdict, VerdictKind,
};

/// Format tag of `certificate.json`.
pub const CERT_FORMAT: &str = "koopcert-certificate/1";
/// File name of the certificate inside the folder.
pub const CERT_FILE: &str = "certificate.json";
/// File name of the model copy inside the folder.
pub const MODEL_COPY: &str = "model.json";

/// The solver that produced the verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverInfo {
    /// `builtin`.
    pub name: String,
    /// The verify crate's version.
    pub version: String,
    /// The method in words.
    pub method: String,
}

/// The prover settings used. Wall-clock times and the thread count are not
/// recorded: the same model and settings give the same bytes however long
/// the run took and however many threads it had (the times are printed and
/// go into `report.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Time limit in seconds, if any.
    pub time_limit_seconds: Option<f64>,
    /// Box budget.
    pub max_boxes: usize,
    /// Minimum box width.
    pub min_width: f64,
}

/// One egg run, as recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimplifyRecord {
    /// egg's stop reason.
    pub stop_reason: String,
    /// Nodes before.
    pub nodes_before: usize,
    /// Nodes after.
    pub nodes_after: usize,
}

/// Contents of `certificate.json` (docs/method.md "Files").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    /// `koopcert-certificate/1`.
    pub format: String,
    /// `proved`, `counterexample` or `unknown`.
    pub verdict: VerdictKind,
    /// Why the verdict is `unknown` (empty otherwise).
    pub reason: String,
    /// System name.
    pub system: String,
    /// State names.
    pub states: Vec<String>,
    /// The region R = X \ {‖x‖ < r}.
    pub region: Region,
    /// The certified input bound ū.
    pub u_bar: f64,
    /// The claim in words.
    pub claim: String,
    /// Condition roots (each proved `< 0`).
    pub conditions: Vec<String>,
    /// Margins (extreme proved bounds).
    pub margins: Margins,
    /// Argument counts.
    pub stats: ProofStats,
    /// Boxes processed.
    pub boxes: usize,
    /// The solver.
    pub solver: SolverInfo,
    /// Prover settings.
    pub settings: Settings,
    /// egg runs on the conditions.
    pub simplify: Vec<SimplifyRecord>,
    /// Model file name inside the folder.
    pub model_file: String,
    /// SHA-256 of the model file's bytes.
    pub model_sha256: String,
    /// Re-checked counterexamples (verdict `counterexample`).
    pub counterexamples: Vec<Counterexample>,
    /// Every leaf box of the bisection tree with its status and argument.
    pub leaves: Vec<Leaf>,
    /// The closed-loop certificate on the true plant (absent for data-only
    /// systems and for certificates written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<ClosedLoopCertificate>,
    /// Why there is no closed-loop section, when a run knows (data-only
    /// systems: no plant); set by [`Certificate::lifted_only`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_closed_loop: Option<String>,
    /// Present when the run's budget (`--time-limit`, Ctrl-C) ended the run
    /// before its loop finished: why, and where it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<StopRecord>,
    /// SHA-256 of the compiled artifact (`symbolic::artifact`) whose
    /// conditions were proved and whose controller the crate prints; set by
    /// [`Certificate::with_artifact`]. `koopcert check` rebuilds the artifact
    /// from the model copy (and the plant of its spec) and compares.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub artifact_sha256: Option<String>,
}

/// Why and where a run was stopped early (`certificate.json` field `stopped`).
///
/// A search that the stop cut short, or that was not run, is `unknown` with a
/// reason that says so; the verdicts of searches that finished before the
/// stop (on the shipped round's model) stand as they are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StopRecord {
    /// `time-limit` or `interrupted`.
    pub cause: String,
    /// The run's time limit in seconds (`time-limit` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_seconds: Option<f64>,
    /// The whole story in words, e.g. `time limit of 90s reached during
    /// round 2: the closed-loop search`.
    pub reason: String,
    /// The CEGIS round in progress (0-based).
    pub round: usize,
    /// The step in progress: `the first training (epoch 37 of 900)`,
    /// `training (epoch 12 of 100)`, `the lifted-model proof`, `the closed-loop search`.
    pub step: String,
    /// Rounds whose searches all finished before the stop.
    pub rounds_finished: usize,
    /// The round whose model the folder holds.
    pub shipped_round: usize,
}

impl StopRecord {
    /// The record of a loop's stop; `shipped_round` is the round whose model is written.
    pub fn from_stop(stop: &crate::cegis::Stop, shipped_round: usize) -> Self {
        StopRecord {
            cause: stop.cause.name().into(),
            time_limit_seconds: match stop.cause {
                symbolic::budget::StopCause::TimeLimit(d) => Some(d.as_secs_f64()),
                symbolic::budget::StopCause::Interrupted => None,
            },
            reason: stop.describe(),
            round: stop.round,
            step: stop.step.clone(),
            rounds_finished: stop.rounds_finished,
            shipped_round,
        }
    }
}

impl Certificate {
    /// A copy with the leaf lists empty (the lifted proof's and the closed
    /// loop's; everything else as it is): what a summary of the certificate
    /// reads, without copying every leaf. Why: the run's report and the
    /// controller's README print the top-level fields, and a JSON tree of
    /// all leaves was the run's peak memory (HCW: 269,051 leaves, 0.9 GB).
    pub fn without_leaves(&self) -> Certificate {
        // destructured field by field, so that a new field is not forgotten
        let Certificate {
            format,
            verdict,
            reason,
            system,
            states,
            region,
            u_bar,
            claim,
            conditions,
            margins,
            stats,
            boxes,
            solver,
            settings,
            simplify,
            model_file,
            model_sha256,
            counterexamples,
            leaves: _,
            closed_loop,
            no_closed_loop,
            stopped,
            artifact_sha256,
        } = self;
        Certificate {
            format: format.clone(),
            verdict: *verdict,
            reason: reason.clone(),
            system: system.clone(),
            states: states.clone(),
            region: region.clone(),
            u_bar: *u_bar,
            claim: claim.clone(),
            conditions: conditions.clone(),
            margins: margins.clone(),
            stats: stats.clone(),
            boxes: *boxes,
            solver: solver.clone(),
            settings: settings.clone(),
            simplify: simplify.clone(),
            model_file: model_file.clone(),
            model_sha256: model_sha256.clone(),
            counterexamples: counterexamples.clone(),
            leaves: Vec::new(),
            closed_loop: closed_loop
                .as_ref()
                .map(ClosedLoopCertificate::without_leaves),
            no_closed_loop: no_closed_loop.clone(),
            stopped: stopped.clone(),
            artifact_sha256: artifact_sha256.clone(),
        }
    }

    /// Assemble a certificate from a proof attempt.
    pub fn new(
        model: &Model,
        model_bytes: &[u8],
        conditions: &Conditions,
        result: &ProofResult,
        cfg: &ProverConfig,
    ) -> Self {
        let (reason, cexs) = match &result.verdict {
            Verdict::Proved => (String::new(), Vec::new()),
            Verdict::Counterexample(c) => (String::new(), c.clone()),
            Verdict::Unknown(r) => (r.clone(), Vec::new()),
        };
        let region = Region::from_model(model);
        Certificate {
            format: CERT_FORMAT.into(),
            verdict: result.verdict.kind(),
            reason,
            system: model.system.name.clone(),
            states: model.system.states.clone(),
            claim: format!(
                "for every x in X = [x_lb, x_ub] with |x|_2 >= r = {}: V(Phi(x)) > 0 and \
                 a(Phi(x)) - ubar*|b(Phi(x))|_2 < 0 with ubar = {}",
                region.r, model.system.u_bar
            ),
            region,
            u_bar: model.system.u_bar,
            conditions: CONDITION_NAMES.iter().map(|s| format!("{s} < 0")).collect(),
            margins: result.margins.clone(),
            stats: result.stats.clone(),
            boxes: result.boxes,
            solver: SolverInfo {
                name: "builtin".into(),
                version: env!("CARGO_PKG_VERSION").into(),
                method: "branch-and-bound over x: natural interval evaluation, first-order affine \
                         arithmetic and the mean-value form with the symbolic gradient, all with \
                         outward rounding"
                    .into(),
            },
            settings: Settings {
                time_limit_seconds: cfg.time_limit.map(|t| t.as_secs_f64()),
                max_boxes: cfg.max_boxes,
                min_width: cfg.min_width,
            },
            simplify: conditions
                .simplify_reports
                .iter()
                .map(|r| SimplifyRecord {
                    stop_reason: r.stop_reason.clone(),
                    nodes_before: r.nodes_before,
                    nodes_after: r.nodes_after,
                })
                .collect(),
            model_file: MODEL_COPY.into(),
            model_sha256: sha256_hex(model_bytes),
            counterexamples: cexs,
            leaves: result.leaves.clone(),
            closed_loop: None,
            stopped: None,
            no_closed_loop: None,
            artifact_sha256: None,
        }
    }

    /// Record the compiled artifact the proofs ran on and the crate prints.
    pub fn with_artifact(mut self, art: &symbolic::artifact::CompiledArtifact) -> Self {
        self.artifact_sha256 = Some(art.sha256().to_string());
        self
    }

    /// Record that the run was stopped early.
    pub fn with_stopped(mut self, stop: StopRecord) -> Self {
        self.stopped = Some(stop);
        self
    }

    /// Mark the certificate as the lifted-model one only: no closed-loop
    /// section, `why` recorded in `no_closed_loop`, and the claim says that it
    /// is about the learned lifted model only, not the true plant.
    pub fn lifted_only(mut self, why: &str) -> Self {
        self.closed_loop = None;
        self.no_closed_loop = Some(format!("no closed-loop certificate: {why}"));
        self.claim = format!(
            "about the learned lifted model only (z = Phi(x), dz/dt = A z + sum_i (Q_i z + q_i) u_i \
             from the fitted K_d, B_i, c_i), not about the true plant: {}. Nothing is claimed \
             about the true closed loop",
            self.claim
        );
        self
    }

    /// Attach the closed-loop section.
    pub fn with_closed_loop(mut self, cl: ClosedLoopCertificate) -> Self {
        self.closed_loop = Some(cl);
        self
    }

    /// The headline verdict: the closed-loop one when the plant is known, else the lifted model's.
    pub fn headline_verdict(&self) -> VerdictKind {
        match &self.closed_loop {
            Some(cl) => cl.verdict,
            None => self.verdict,
        }
    }
}

/// Write the certificate folder: `model.json` (the given bytes) and `certificate.json`.
pub fn write_certificate_dir(
    dir: &Path,
    cert: &Certificate,
    model_bytes: &[u8],
) -> Result<PathBuf, VerifyError> {
    koopcert_io::write_atomic(&dir.join(MODEL_COPY), model_bytes)?;
    let json = serde_json::to_vec(cert).map_err(|e| VerifyError::json(dir.join(CERT_FILE), &e))?;
    let path = dir.join(CERT_FILE);
    koopcert_io::write_atomic(&path, &json)?;
    Ok(path)
}

/// Read `certificate.json` from a folder.
pub fn read_certificate(dir: &Path) -> Result<Certificate, VerifyError> {
    let path = dir.join(CERT_FILE);
    let bytes = koopcert_io::read(&path)?;
    let cert: Certificate =
        serde_json::from_slice(&bytes).map_err(|e| VerifyError::json(&path, &e))?;
    if cert.format != CERT_FORMAT {
        return Err(VerifyError::field(
            &path,
            "format",
            format!("{}, expected '{CERT_FORMAT}'", names::shown(&cert.format)),
        ));
    }
    check_certificate_names(&cert).map_err(|(field, e)| VerifyError::field(&path, &field, e))?;
    Ok(cert)
}

/// The names of a certificate under the spec parser's rules
/// ([`symbolic::names`]), and `model_file` a plain file name inside the
/// folder (never a path that leaves it). Returns the field and the reason.
fn check_certificate_names(cert: &Certificate) -> Result<(), (String, String)> {
    names::check_system_name(&cert.system).map_err(|e| ("system".to_string(), e.to_string()))?;
    names::check_state_input_names(&cert.states, &[])
        .map_err(|(field, e)| (field, e.to_string()))?;
    let plain = Path::new(&cert.model_file)
        .file_name()
        .is_some_and(|f| f == cert.model_file.as_str());
    if !plain {
        return Err((
            "model_file".into(),
            format!(
                "{} is not a file name inside the certificate folder",
                names::shown(&cert.model_file)
            ),
        ));
    }
    Ok(())
}
