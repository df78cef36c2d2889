//! Solver orchestration for the CLI's `check --solver`, `verify --solver`
//! and `smt`: which conditions, leaves and solver a re-check uses, as one
//! call returning a typed report. The CLI parses arguments, calls these and
//! prints the reports; it runs no solver itself.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use symbolic::model::Model;

use super::certify::{
    leaves_from_proof, recheck_leaves, recheck_per_box, write_queries, CertifyError,
    RecheckOptions, RecheckSummary, Written, MAX_REFINE_CAP, RECHECK_BATCH,
};
use super::lemmas::LemmaFormat;
use super::queries::Falsification;
use super::run::{Solver, SolverError, SolverKind};
use crate::certificate::Certificate;
use crate::prover::{prove, ProverConfig, Verdict, VerdictKind};
use crate::{Conditions, Region};

/// Why a re-check or a query family could not be run (a solver answering
/// anything but `unsat` is not an error: see [`RecheckSummary`]).
#[derive(Debug, thiserror::Error)]
pub enum RecheckError {
    /// Only a proved certificate has leaves to re-check.
    #[error("verdict '{0}': only a proved certificate can be re-checked box by box")]
    NotProved(VerdictKind),
    /// dReal re-checks the whole-region query, not the per-box lemmas.
    #[error("dreal does not re-check per-box lemmas (z3, cvc5, yices)")]
    NotPerBox,
    /// The certificate's leaves are not a proof (a leaf is neither proved
    /// nor excluded).
    #[error("the certificate's leaves do not form a proof")]
    NotAProof,
    /// Writing a query file.
    #[error(transparent)]
    File(#[from] koopcert_io::IoError),
    /// Finding the solver.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// Writing lemmas or query files.
    #[error(transparent)]
    Certify(#[from] CertifyError),
    /// Printing a query.
    #[error(transparent)]
    Smt(#[from] symbolic::smt::SmtError),
}

/// How a proved certificate is re-checked box by box.
#[derive(Clone, Debug, PartialEq)]
pub struct RecheckRequest {
    /// The solver (z3, cvc5 or yices).
    pub solver: SolverKind,
    /// Per-box time limit.
    pub timeout: Duration,
    /// Bisection levels allowed to refine a leaf the lemmas cannot prove.
    pub max_refine: usize,
    /// Lemma format.
    pub format: LemmaFormat,
    /// Keep the lemma files (and a manifest) in `DIR/smt/per_box/`.
    pub keep_smt: bool,
    /// Leaf boxes per solver process.
    pub batch: usize,
}

impl RecheckRequest {
    /// The defaults for `solver` with a per-box `timeout`: ground lemmas,
    /// [`MAX_REFINE_CAP`] levels, [`RECHECK_BATCH`] boxes per process, no files.
    pub fn new(solver: SolverKind, timeout: Duration) -> Self {
        RecheckRequest {
            solver,
            timeout,
            max_refine: MAX_REFINE_CAP,
            format: LemmaFormat::Ground,
            keep_smt: false,
            batch: RECHECK_BATCH,
        }
    }
}

/// The outcome of re-checking a certificate's leaves with a solver.
#[derive(Clone, Debug, PartialEq)]
pub struct CertificateRecheck {
    /// The solver.
    pub kind: SolverKind,
    /// The solver and its version, as [`Solver::describe`] names it.
    pub solver: String,
    /// Leaves of the certificate.
    pub leaves: usize,
    /// Answers, tiling, time and bytes.
    pub summary: RecheckSummary,
}

impl CertificateRecheck {
    /// True if every per-box check was answered `unsat` and the boxes tile X.
    pub fn confirmed(&self) -> bool {
        self.summary.all_rechecked()
    }
}

/// Re-check the proved certificate `cert` of `model` (the model it names)
/// box by box with an external solver; the lemma files go to `keep` if given.
pub fn recheck_proof(
    cert: &Certificate,
    model: &Model,
    keep: Option<PathBuf>,
    req: &RecheckRequest,
) -> Result<CertificateRecheck, RecheckError> {
    if cert.verdict != VerdictKind::Proved {
        return Err(RecheckError::NotProved(cert.verdict));
    }
    if req.solver == SolverKind::DReal {
        return Err(RecheckError::NotPerBox);
    }
    let solver = Solver::detect(req.solver)?;
    // the lemmas re-prove the graph the prover proved (egg-simplified when the
    // certificate records egg runs; `koopcert audit` validates that step)
    let c = Conditions::build(model, !cert.simplify.is_empty());
    let region = Region::from_model(model);
    let leaves = leaves_from_proof(&cert.leaves).ok_or(RecheckError::NotAProof)?;
    let opts = RecheckOptions {
        timeout: req.timeout,
        format: req.format,
        max_depth: req.max_refine,
        batch: req.batch,
        keep,
    };
    let summary = recheck_leaves(
        &c.graph,
        &c.roots,
        &region.x_lb,
        &region.x_ub,
        region.r,
        &leaves,
        &solver,
        &opts,
    )?;
    Ok(CertificateRecheck {
        kind: req.solver,
        solver: solver.describe(),
        leaves: leaves.len(),
        summary,
    })
}

/// What `koopcert smt` writes.
#[derive(Clone, Debug, PartialEq)]
pub struct SmtRequest {
    /// Run the built-in prover and write per-box lemmas from its proof.
    pub per_box: bool,
    /// Bisection levels allowed to refine a leaf the lemmas cannot prove.
    pub max_refine: usize,
    /// egg-simplify the conditions.
    pub simplify: bool,
    /// Lemma format of the per-box files.
    pub format: LemmaFormat,
    /// Time limit of the built-in prover.
    pub prover_time_limit: Duration,
}

/// The built-in prover's run behind the per-box lemmas.
#[derive(Clone, Debug, PartialEq)]
pub struct ProverRun {
    /// Its verdict (lemmas are written only from `proved`).
    pub verdict: VerdictKind,
    /// Leaves of its proof tree.
    pub leaves: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// The query families written by [`write_smt_families`].
#[derive(Clone, Debug, PartialEq)]
pub struct SmtFamilies {
    /// The prover run (`None` without per-box lemmas).
    pub prover: Option<ProverRun>,
    /// The falsification queries and the per-box manifest (if any).
    pub written: Written,
    /// `smt/falsify_polynomial.smt2`.
    pub polynomial: PathBuf,
    /// Seconds spent writing the query files.
    pub write_seconds: f64,
}

/// Write the SMT-LIB query families of `model` into `out/smt/`: the
/// whole-region falsification queries (dReal with δ, cvc5, polynomial
/// relaxation) and, from a built-in proof, one lemma file per leaf box.
pub fn write_smt_families(
    model: &Model,
    out: &Path,
    req: &SmtRequest,
) -> Result<SmtFamilies, RecheckError> {
    let c = Conditions::build(model, req.simplify);
    let region = Region::from_model(model);
    let (prover, leaves, margins) = if req.per_box {
        let t0 = Instant::now();
        let cfg = ProverConfig {
            time_limit: Some(req.prover_time_limit),
            ..ProverConfig::default()
        };
        let res = prove(&c, &region, &cfg, None);
        let run = ProverRun {
            verdict: res.verdict.kind(),
            leaves: res.leaves.len(),
            seconds: t0.elapsed().as_secs_f64(),
        };
        match (&res.verdict, leaves_from_proof(&res.leaves)) {
            (Verdict::Proved, Some(l)) => (Some(run), Some(l), Some(res.margins)),
            _ => (Some(run), None, None),
        }
    } else {
        (None, None, None)
    };
    let t1 = Instant::now();
    let written = write_queries(
        out,
        &c,
        &region,
        leaves.as_deref(),
        req.max_refine,
        margins.as_ref(),
        req.format,
    )?;
    let f = Falsification {
        graph: &c.graph,
        roots: [c.roots[0], c.roots[1], c.roots[2]],
        x_lb: &region.x_lb,
        x_ub: &region.x_ub,
        r: region.r,
    };
    let polynomial = out.join("smt/falsify_polynomial.smt2");
    koopcert_io::write_atomic(&polynomial, f.polynomial()?.as_bytes())?;
    Ok(SmtFamilies {
        prover,
        written,
        polynomial,
        write_seconds: t1.elapsed().as_secs_f64(),
    })
}

/// Re-run the per-box lemma files that [`write_smt_families`] wrote into
/// `out/smt/per_box/` with `solver` (z3, cvc5, yices).
pub fn recheck_smt_files(
    out: &Path,
    solver: SolverKind,
    timeout: Duration,
) -> Result<RecheckSummary, RecheckError> {
    if solver == SolverKind::DReal {
        return Err(RecheckError::NotPerBox);
    }
    let solver = Solver::detect(solver)?;
    Ok(recheck_per_box(&out.join("smt/per_box"), &solver, timeout)?)
}

/// One translation-validation query's answers (see [`validate_translation`]).
#[derive(Clone, Debug)]
pub struct ValidationReport {
    /// The query's name (`phi`, `v`, `a`, ...: the `validate_<name>.smt2` file).
    pub name: String,
    /// One outcome per `(check-sat)` answered, in order (after a failure, the
    /// failure is the last).
    pub outcomes: Vec<super::SolverOutcome>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl ValidationReport {
    /// True if the solver answered, and answered `unsat` to every check.
    pub fn validated(&self) -> bool {
        !self.outcomes.is_empty() && self.outcomes.iter().all(super::SolverOutcome::is_unsat)
    }

    /// The name of the first answer that is not `unsat` (or of the first answer).
    pub fn answer(&self) -> &'static str {
        self.outcomes
            .iter()
            .find(|o| !o.is_unsat())
            .or(self.outcomes.first())
            .map_or("no answer", super::SolverOutcome::name)
    }
}

/// Run the translation-validation queries (`(name, script)`, as
/// `emit::audit::Audit::validation_queries` gives them) in memory through
/// the interactive session ([`super::session::run_script`]: smtlib-lowlevel's
/// `Driver` over the watched backend, `timeout` per command), one solver
/// process per query; no file is written. A query is validated only if every
/// `(check-sat)` is answered `unsat` ([`ValidationReport::validated`]).
pub fn validate_translation(
    solver: &Solver,
    queries: &[(String, String)],
    timeout: Duration,
) -> Vec<ValidationReport> {
    queries
        .iter()
        .map(|(name, script)| {
            let t0 = Instant::now();
            let outcomes = super::session::run_script(solver.kind, &solver.path, script, timeout);
            ValidationReport {
                name: name.clone(),
                outcomes,
                seconds: t0.elapsed().as_secs_f64(),
            }
        })
        .collect()
}
