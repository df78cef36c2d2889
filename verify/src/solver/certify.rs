//! Writing the query families into a certificate folder and re-running them.
//!
//! Layout under `<cert>/smt/`:
//! * `falsify_dreal.smt2`, `falsify_cvc5.smt2`: whole-region queries;
//! * `per_box/box_<leaf>[_<k>].smt2`: one lemma file per (refined) leaf box;
//! * `per_box/manifest.json`: which file proves which box, the number of
//!   `(check-sat)` commands in each, and the leaves that could not be written.
//!
//! `koopcert check --solver` does not need the files: [`recheck_leaves`]
//! writes each box's lemmas in memory and streams them to a few solver
//! processes (the files only with `--keep-smt`).

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use symbolic::{Graph, Id, Interval};

use super::lemmas::{excluded_box_lemmas, BoxLemmas, LemmaError, LemmaFormat};
use super::run::{Solver, SolverOutcome};
use crate::prover::bisect;

/// Errors writing query files.
#[derive(Debug, thiserror::Error)]
pub enum CertifyError {
    /// Writing a file failed (the error names it).
    #[error(transparent)]
    File(#[from] koopcert_io::IoError),
    /// SMT-LIB writer.
    #[error("SMT-LIB writer: {0}")]
    Smt(#[from] symbolic::smt::SmtError),
    /// The manifest does not parse.
    #[error("{path}: {detail}")]
    Manifest {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
}

/// One leaf box handed to the lemma writer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeafBox {
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// True if the prover excluded it (inside the ball); it is re-checked as such.
    pub excluded: bool,
}

impl LeafBox {
    /// The box as intervals.
    pub fn intervals(&self) -> Vec<Interval> {
        self.lo
            .iter()
            .zip(&self.hi)
            .map(|(&l, &h)| Interval { lo: l, hi: h })
            .collect()
    }
}

/// One lemma file in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LemmaFileEntry {
    /// File name inside `per_box/`.
    pub file: String,
    /// Index of the prover's leaf it belongs to.
    pub leaf: usize,
    /// The (sub-)box the file proves.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// Number of `(check-sat)` commands; all must be `unsat`.
    pub checks: usize,
    /// End-point facts among them.
    pub facts: usize,
    /// What it proves.
    pub claim: String,
}

/// `per_box/manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format tag.
    pub format: String,
    /// How the lemma files are written (absent in `koopcert-per-box/1`: quantified).
    #[serde(default = "quantified")]
    pub lemmas: LemmaFormat,
    /// All files, in leaf order.
    pub files: Vec<LemmaFileEntry>,
    /// Leaves with no complete lemma family (index, reason).
    pub not_written: Vec<(usize, String)>,
    /// Lower corner of X.
    pub x_lb: Vec<f64>,
    /// Upper corner of X.
    pub x_ub: Vec<f64>,
    /// Excluded ball radius.
    pub r: f64,
}

/// Manifest format tag.
pub const MANIFEST_FORMAT: &str = "koopcert-per-box/2";

/// The tag of manifests written before the ground lemma format (still read).
pub const MANIFEST_FORMAT_V1: &str = "koopcert-per-box/1";

fn quantified() -> LemmaFormat {
    LemmaFormat::Quantified
}

/// Sound test that a box lies inside the open ball (same as the prover's).
fn inside_ball(b: &[Interval], r: f64) -> bool {
    let mut sup = Interval::point(0.0);
    for &bi in b {
        let a = bi.abs();
        sup = sup + a * a;
    }
    let rr = Interval::point(r);
    sup.hi < (rr * rr).lo
}

/// Lemma files of one leaf: its (sub-)boxes with their files, or why not.
pub type BoxResult = Result<Vec<(Vec<Interval>, BoxLemmas)>, LemmaError>;

/// Most bisection levels the lemma writer ever refines a leaf by,
/// whatever the caller asks (deeper refinement blows up: each level doubles the files).
pub const MAX_REFINE_CAP: usize = 8;

/// Which condition sets prove a (non-excluded) box, tried in order:
/// positivity with `a < 0`, with `a − ū‖b‖ < 0`, with `a² − ū² s < 0`.
const NEEDS: [[usize; 2]; 3] = [
    [crate::conditions::POS, crate::conditions::DEC_A],
    [crate::conditions::POS, crate::conditions::DEC_NORM],
    [crate::conditions::POS, crate::conditions::DEC_SQ],
];

/// Lemmas for one box (natural-interval lemmas per root where intervals
/// prove it, affine-form lemmas otherwise), refining by bisection up to
/// `min(max_depth, MAX_REFINE_CAP)` levels where neither proves it. `roots`
/// are the condition roots by index ([`crate::conditions::NUM_CONDITIONS`]).
/// Returns the sub-boxes with their lemma files, or the reason for failure.
pub fn lemmas_for_box(
    g: &Graph,
    roots: &[Id],
    bx: &[Interval],
    r: f64,
    max_depth: usize,
    comments: &[String],
    format: LemmaFormat,
) -> Result<Vec<(Vec<Interval>, BoxLemmas)>, LemmaError> {
    let max_depth = max_depth.min(MAX_REFINE_CAP);
    let mut out = Vec::new();
    let mut stack = vec![(bx.to_vec(), 0usize)];
    while let Some((b, depth)) = stack.pop() {
        if inside_ball(&b, r) {
            let l = match format {
                LemmaFormat::Quantified => excluded_box_lemmas(g, &b, r, comments),
                LemmaFormat::Ground => super::ground::excluded_box(&b, r, comments),
            };
            out.push((b.clone(), l));
            continue;
        }
        let mut res = Err(LemmaError::NotProved {
            root: 0,
            upper: f64::NAN,
        });
        for need in NEEDS
            .iter()
            .filter(|nd| nd.iter().all(|&k| k < roots.len()))
        {
            res = super::lemmas::box_lemmas_mixed(g, roots, need, &b, comments, format)
                .map(|(l, _)| l);
            match &res {
                Ok(_) => break,
                Err(LemmaError::NotProved { .. }) => continue,
                // an unsupported op on one disjunct may still leave another
                Err(_) => continue,
            }
        }
        match res {
            Ok(l) => out.push((b, l)),
            Err(LemmaError::NotProved { .. } | LemmaError::AffineFallback { .. })
                if depth < max_depth =>
            {
                let (l, rr) = bisect(&b);
                stack.push((rr, depth + 1));
                stack.push((l, depth + 1));
            }
            Err(e) => return Err(e),
        }
    }
    out.sort_by(|a, b| {
        let ka: Vec<f64> = a.0.iter().map(|i| i.lo).collect();
        let kb: Vec<f64> = b.0.iter().map(|i| i.lo).collect();
        ka.partial_cmp(&kb).unwrap_or(std::cmp::Ordering::Equal)
    });
    Ok(out)
}

/// Leaves processed (in parallel) per batch before their files are written
/// and their text dropped, so memory stays bounded by one batch.
const BATCH: usize = 64;

/// File name of sub-box `k` of leaf `i` (`single`: the leaf was not refined).
fn box_file_name(i: usize, k: usize, single: bool) -> String {
    if single {
        format!("box_{i:05}.smt2")
    } else {
        format!("box_{i:05}_{k:03}.smt2")
    }
}

fn leaf_comments(i: usize, leaf: &LeafBox) -> Vec<String> {
    vec![
        format!(
            "koopcert per-box lemmas for leaf {i}: x in {:?} .. {:?}",
            leaf.lo, leaf.hi
        ),
        "every (check-sat) below must answer unsat; see verify::solver docs for the argument"
            .into(),
    ]
}

/// The (sub-)box lemma texts of one leaf with their manifest entries.
fn leaf_lemmas(
    i: usize,
    leaf: &LeafBox,
    g: &Graph,
    roots: &[Id],
    r: f64,
    max_depth: usize,
    format: LemmaFormat,
) -> Result<Vec<(LemmaFileEntry, String)>, LemmaError> {
    let parts = lemmas_for_box(
        g,
        roots,
        &leaf.intervals(),
        r,
        max_depth,
        &leaf_comments(i, leaf),
        format,
    )?;
    let single = parts.len() == 1;
    Ok(parts
        .into_iter()
        .enumerate()
        .map(|(k, (b, l))| {
            (
                LemmaFileEntry {
                    file: box_file_name(i, k, single),
                    leaf: i,
                    lo: b.iter().map(|v| v.lo).collect(),
                    hi: b.iter().map(|v| v.hi).collect(),
                    checks: l.checks,
                    facts: l.facts,
                    claim: l.claim,
                },
                l.text,
            )
        })
        .collect())
}

fn write_manifest(dir: &Path, m: &Manifest) -> Result<(), CertifyError> {
    let text = serde_json::to_string_pretty(m).map_err(|e| CertifyError::Manifest {
        path: dir.join("manifest.json"),
        detail: e.to_string(),
    })?;
    Ok(koopcert_io::write_atomic(
        &dir.join("manifest.json"),
        text.as_bytes(),
    )?)
}

/// Write one lemma file per (refined) leaf into `dir` (usually `<cert>/smt/per_box`)
/// and the manifest. Leaves are processed in parallel batches, each written
/// out before the next starts; output is deterministic.
#[allow(clippy::too_many_arguments)]
pub fn write_per_box(
    dir: &Path,
    g: &Graph,
    roots: &[Id],
    x_lb: &[f64],
    x_ub: &[f64],
    r: f64,
    leaves: &[LeafBox],
    max_depth: usize,
    format: LemmaFormat,
) -> Result<Manifest, CertifyError> {
    let mut files = Vec::new();
    let mut not_written = Vec::new();
    for (c, chunk) in leaves.chunks(BATCH).enumerate() {
        let results: Vec<_> = chunk
            .par_iter()
            .enumerate()
            .map(|(j, leaf)| leaf_lemmas(c * BATCH + j, leaf, g, roots, r, max_depth, format))
            .collect();
        for (j, res) in results.into_iter().enumerate() {
            match res {
                Ok(parts) => {
                    for (entry, text) in parts {
                        koopcert_io::write_atomic(&dir.join(&entry.file), text.as_bytes())?;
                        files.push(entry);
                    }
                }
                Err(e) => not_written.push((c * BATCH + j, e.to_string())),
            }
        }
    }
    let m = Manifest {
        format: MANIFEST_FORMAT.into(),
        lemmas: format,
        files,
        not_written,
        x_lb: x_lb.to_vec(),
        x_ub: x_ub.to_vec(),
        r,
    };
    write_manifest(dir, &m)?;
    Ok(m)
}

/// Read `per_box/manifest.json`.
pub fn read_manifest(dir: &Path) -> Result<Manifest, CertifyError> {
    let path = dir.join("manifest.json");
    let text = koopcert_io::read_to_string(&path)?;
    let m: Manifest = serde_json::from_str(&text).map_err(|e| CertifyError::Manifest {
        path: path.clone(),
        detail: format!("line {} column {}: {e}", e.line(), e.column()),
    })?;
    if m.format != MANIFEST_FORMAT && m.format != MANIFEST_FORMAT_V1 {
        return Err(CertifyError::Manifest {
            path,
            detail: format!("format '{}', expected '{MANIFEST_FORMAT}'", m.format),
        });
    }
    // The recheck runs `dir.join(file)`: an absolute path or `..` would make
    // it run (and report on) a file outside the folder.
    if let Some(f) = m.files.iter().find(|f| {
        Path::new(&f.file)
            .file_name()
            .is_none_or(|n| n != f.file.as_str())
    }) {
        return Err(CertifyError::Manifest {
            path,
            detail: format!("file {:?} is not a file name inside the folder", f.file),
        });
    }
    Ok(m)
}

/// Exact check that `boxes` tile `[lo, hi]` as a guillotine partition
/// (every bisection tree is one): recursively, either one box equals the
/// region, or some axis-parallel cut at a box edge separates all boxes.
/// No tolerance: end points are compared as f64 values, which are exact.
pub fn check_tiling(lo: &[f64], hi: &[f64], boxes: &[(Vec<f64>, Vec<f64>)]) -> Result<(), String> {
    let idx: Vec<usize> = (0..boxes.len()).collect();
    tile_rec(lo.to_vec(), hi.to_vec(), &idx, boxes, 0)
}

fn tile_rec(
    lo: Vec<f64>,
    hi: Vec<f64>,
    idx: &[usize],
    boxes: &[(Vec<f64>, Vec<f64>)],
    depth: usize,
) -> Result<(), String> {
    if idx.is_empty() {
        return Err(format!("region {lo:?}..{hi:?} is not covered by any box"));
    }
    if depth > 4000 {
        return Err("tiling recursion too deep".into());
    }
    if idx.len() == 1 {
        let (bl, bh) = &boxes[idx[0]];
        return if *bl == lo && *bh == hi {
            Ok(())
        } else {
            Err(format!(
                "box {bl:?}..{bh:?} does not fill region {lo:?}..{hi:?}"
            ))
        };
    }
    // candidate cuts: the region's midpoints first (bisection trees), then every box edge
    let mut cands: Vec<(usize, f64)> = (0..lo.len())
        .map(|k| {
            (
                k,
                Interval {
                    lo: lo[k],
                    hi: hi[k],
                }
                .mid(),
            )
        })
        .collect();
    for k in 0..lo.len() {
        let mut edges: Vec<f64> = idx
            .iter()
            .map(|&i| boxes[i].1[k])
            .filter(|&c| c > lo[k] && c < hi[k])
            .collect();
        edges.sort_by(f64::total_cmp);
        edges.dedup();
        cands.extend(edges.into_iter().map(|c| (k, c)));
    }
    for (k, cut) in cands {
        if !(cut > lo[k] && cut < hi[k]) {
            continue;
        }
        let (mut left, mut right) = (Vec::new(), Vec::new());
        let mut ok = true;
        for &i in idx {
            if boxes[i].1[k] <= cut {
                left.push(i);
            } else if boxes[i].0[k] >= cut {
                right.push(i);
            } else {
                ok = false;
                break;
            }
        }
        if ok && !left.is_empty() && !right.is_empty() {
            let mut lh = hi.clone();
            lh[k] = cut;
            let mut rl = lo.clone();
            rl[k] = cut;
            tile_rec(lo.clone(), lh, &left, boxes, depth + 1)?;
            return tile_rec(rl, hi, &right, boxes, depth + 1);
        }
    }
    Err(format!(
        "{} boxes in region {lo:?}..{hi:?} admit no separating cut (overlap or gap)",
        idx.len()
    ))
}

/// Counts from re-checking the per-box lemmas (streamed or from files).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecheckSummary {
    /// Solver and version.
    pub solver: String,
    /// Lemma format (`ground` or `quantified`).
    pub lemmas: String,
    /// Boxes (files) whose every answer was `unsat`.
    pub files_unsat: usize,
    /// Boxes (files) with at least one other answer.
    pub files_other: usize,
    /// `(check-sat)` answers that were `unsat`.
    pub checks_unsat: usize,
    /// Other answers, by outcome name.
    pub checks_other: std::collections::BTreeMap<String, usize>,
    /// Leaves with no lemma file (counted as not re-checked).
    pub leaves_not_written: usize,
    /// The leaves tile X exactly (guillotine check).
    pub tiling_ok: bool,
    /// Tiling problem, if any.
    pub tiling_error: Option<String>,
    /// Wall-clock seconds for the whole re-check (lemma writing included when streamed).
    pub seconds: f64,
    /// Sum of per-box solver seconds.
    pub solver_seconds: f64,
    /// Sum of lemma-writing seconds (all threads; 0 when re-running files).
    pub lemma_seconds: f64,
    /// Slowest box (seconds, name).
    pub slowest: Option<(f64, String)>,
    /// Boxes that were not all-unsat, with the first non-unsat outcome.
    pub failures: Vec<(String, String)>,
    /// Bytes sent to the solver processes (stdin).
    pub bytes_sent: u64,
    /// Bytes of lemma files written (0 when streamed without keeping files).
    pub bytes_written: u64,
    /// Solver processes started.
    pub processes: usize,
    /// `(check-sat)` commands sent.
    pub check_sats: usize,
    /// Boxes run again on their own because their batch was not trusted.
    pub rerun: usize,
}

impl RecheckSummary {
    /// True if every leaf has files, every file is all-unsat and the leaves tile X.
    pub fn all_rechecked(&self) -> bool {
        self.files_other == 0
            && self.leaves_not_written == 0
            && self.tiling_ok
            && self.files_unsat > 0
    }

    /// Count one box's answers.
    fn add_box(&mut self, entry: &LemmaFileEntry, outcomes: &[SolverOutcome], seconds: f64) {
        self.solver_seconds += seconds;
        if self.slowest.as_ref().is_none_or(|(t, _)| seconds > *t) {
            self.slowest = Some((seconds, entry.file.clone()));
        }
        let mut first_bad: Option<&SolverOutcome> = None;
        for o in outcomes {
            if o.is_unsat() {
                self.checks_unsat += 1;
            } else {
                *self.checks_other.entry(o.name().to_string()).or_default() += 1;
                first_bad.get_or_insert(o);
            }
        }
        if !outcomes.is_empty()
            && outcomes.iter().all(SolverOutcome::is_unsat)
            && outcomes.len() == entry.checks
        {
            self.files_unsat += 1;
        } else {
            self.files_other += 1;
            self.failures.push((
                entry.file.clone(),
                first_bad.map_or("no answers".into(), |o| format!("{o:?}")),
            ));
        }
    }

    fn add_batch(&mut self, b: &super::stream::BatchReport) {
        self.bytes_sent += b.bytes_sent;
        self.processes += b.processes;
        self.check_sats += b.check_sats;
        self.rerun += b.rerun;
    }

    fn tiling(&mut self, x_lb: &[f64], x_ub: &[f64], files: &[LemmaFileEntry]) {
        let boxes: Vec<(Vec<f64>, Vec<f64>)> =
            files.iter().map(|f| (f.lo.clone(), f.hi.clone())).collect();
        match check_tiling(x_lb, x_ub, &boxes) {
            Ok(()) => self.tiling_ok = true,
            Err(e) => self.tiling_error = Some(e),
        }
    }
}

/// Boxes sent to one solver process by the re-checks (leaves for
/// [`recheck_leaves`], files for [`recheck_per_box`]).
pub const RECHECK_BATCH: usize = 16;

/// Re-run every file of a per-box folder with `solver`: ground files
/// [`RECHECK_BATCH`] to a process, any other file on its own (parallel,
/// `timeout` per box).
pub fn recheck_per_box(
    dir: &Path,
    solver: &Solver,
    timeout: Duration,
) -> Result<RecheckSummary, CertifyError> {
    let m = read_manifest(dir)?;
    let start = Instant::now();
    let chunks: Vec<&[LemmaFileEntry]> = m.files.chunks(RECHECK_BATCH).collect();
    let results = chunks
        .par_iter()
        .map(|chunk| {
            let texts = chunk
                .iter()
                .map(|f| Ok(koopcert_io::read_to_string(&dir.join(&f.file))?))
                .collect::<Result<Vec<String>, CertifyError>>()?;
            let jobs: Vec<super::stream::Job> = texts
                .iter()
                .zip(chunk.iter())
                .map(|(t, f)| super::stream::Job {
                    text: t,
                    checks: f.checks,
                })
                .collect();
            Ok(solver.run_batch(&jobs, timeout))
        })
        .collect::<Result<Vec<_>, CertifyError>>()?;
    let mut s = RecheckSummary {
        solver: solver.describe(),
        lemmas: m.lemmas.name().into(),
        leaves_not_written: m.not_written.len(),
        ..Default::default()
    };
    for (chunk, b) in chunks.iter().zip(&results) {
        s.add_batch(b);
        for ((entry, o), secs) in chunk.iter().zip(&b.outcomes).zip(&b.seconds) {
            s.add_box(entry, o, *secs);
        }
    }
    s.tiling(&m.x_lb, &m.x_ub, &m.files);
    s.seconds = start.elapsed().as_secs_f64();
    Ok(s)
}

/// How [`recheck_leaves`] runs.
#[derive(Clone, Debug)]
pub struct RecheckOptions {
    /// Per-box time limit of the solver.
    pub timeout: Duration,
    /// Lemma format.
    pub format: LemmaFormat,
    /// Bisection levels allowed to refine a leaf (capped at [`MAX_REFINE_CAP`]).
    pub max_depth: usize,
    /// Leaves per solver process.
    pub batch: usize,
    /// Also write the lemma files and the manifest into this folder.
    pub keep: Option<PathBuf>,
}

impl Default for RecheckOptions {
    fn default() -> Self {
        RecheckOptions {
            timeout: Duration::from_secs(30),
            format: LemmaFormat::Ground,
            max_depth: MAX_REFINE_CAP,
            batch: RECHECK_BATCH,
            keep: None,
        }
    }
}

/// What one batch of leaves gave.
struct LeafBatch {
    entries: Vec<LemmaFileEntry>,
    not_written: Vec<(usize, String)>,
    report: super::stream::BatchReport,
    lemma_seconds: f64,
    bytes_written: u64,
}

/// Write the per-box lemmas of `leaves` in memory and stream them to
/// `solver` (`opts.batch` leaves per process, batches in parallel): no file
/// is written unless `opts.keep` names a folder. The summary counts boxes,
/// answers, bytes sent and written, processes and time.
#[allow(clippy::too_many_arguments)]
pub fn recheck_leaves(
    g: &Graph,
    roots: &[Id],
    x_lb: &[f64],
    x_ub: &[f64],
    r: f64,
    leaves: &[LeafBox],
    solver: &Solver,
    opts: &RecheckOptions,
) -> Result<RecheckSummary, CertifyError> {
    let start = Instant::now();
    let batch = opts.batch.max(1);
    let results = leaves
        .par_chunks(batch)
        .enumerate()
        .map(|(c, chunk)| -> Result<LeafBatch, CertifyError> {
            let t0 = Instant::now();
            let mut entries = Vec::new();
            let mut texts = Vec::new();
            let mut not_written = Vec::new();
            for (j, leaf) in chunk.iter().enumerate() {
                let i = c * batch + j;
                match leaf_lemmas(i, leaf, g, roots, r, opts.max_depth, opts.format) {
                    Ok(parts) => {
                        for (e, t) in parts {
                            entries.push(e);
                            texts.push(t);
                        }
                    }
                    Err(e) => not_written.push((i, e.to_string())),
                }
            }
            let lemma_seconds = t0.elapsed().as_secs_f64();
            let mut bytes_written = 0;
            if let Some(dir) = &opts.keep {
                for (e, t) in entries.iter().zip(&texts) {
                    koopcert_io::write_atomic(&dir.join(&e.file), t.as_bytes())?;
                    bytes_written += t.len() as u64;
                }
            }
            let jobs: Vec<super::stream::Job> = texts
                .iter()
                .zip(&entries)
                .map(|(t, e)| super::stream::Job {
                    text: t,
                    checks: e.checks,
                })
                .collect();
            let report = solver.run_batch(&jobs, opts.timeout);
            Ok(LeafBatch {
                entries,
                not_written,
                report,
                lemma_seconds,
                bytes_written,
            })
        })
        .collect::<Result<Vec<_>, CertifyError>>()?;
    let mut s = RecheckSummary {
        solver: solver.describe(),
        lemmas: opts.format.name().into(),
        ..Default::default()
    };
    let mut files = Vec::new();
    let mut not_written = Vec::new();
    for b in results {
        s.add_batch(&b.report);
        s.lemma_seconds += b.lemma_seconds;
        s.bytes_written += b.bytes_written;
        for ((entry, o), secs) in b
            .entries
            .iter()
            .zip(&b.report.outcomes)
            .zip(&b.report.seconds)
        {
            s.add_box(entry, o, *secs);
        }
        files.extend(b.entries);
        not_written.extend(b.not_written);
    }
    s.leaves_not_written = not_written.len();
    s.tiling(x_lb, x_ub, &files);
    if let Some(dir) = &opts.keep {
        let m = Manifest {
            format: MANIFEST_FORMAT.into(),
            lemmas: opts.format,
            files,
            not_written,
            x_lb: x_lb.to_vec(),
            x_ub: x_ub.to_vec(),
            r,
        };
        write_manifest(dir, &m)?;
        s.bytes_written += fs::metadata(dir.join("manifest.json")).map_or(0, |m| m.len());
    }
    s.seconds = start.elapsed().as_secs_f64();
    Ok(s)
}

/// The prover's leaves as lemma-writer input: proved and excluded leaves;
/// `None` if some leaf is neither (then there is no proof to re-check).
pub fn leaves_from_proof(leaves: &[crate::prover::Leaf]) -> Option<Vec<LeafBox>> {
    use crate::prover::LeafStatus;
    leaves
        .iter()
        .map(|l| match l.status {
            LeafStatus::Proved(_) => Some(LeafBox {
                lo: l.lo.clone(),
                hi: l.hi.clone(),
                excluded: false,
            }),
            LeafStatus::Excluded => Some(LeafBox {
                lo: l.lo.clone(),
                hi: l.hi.clone(),
                excluded: true,
            }),
            LeafStatus::Counterexample | LeafStatus::Unresolved => None,
        })
        .collect()
}

/// What [`write_queries`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Written {
    /// `smt/falsify_dreal.smt2`.
    pub dreal: PathBuf,
    /// The δ written into it (also in `smt/falsify_dreal.json`).
    pub delta: super::dreal::DeltaChoice,
    /// `smt/falsify_cvc5.smt2`.
    pub cvc5: PathBuf,
    /// Per-box manifest (if leaves were given).
    pub per_box: Option<Manifest>,
}

/// Write the query families into `<cert>/smt/`: the two falsification queries
/// (dReal's δ chosen below `margins`, see [`super::dreal::choose_delta`], and
/// recorded in `smt/falsify_dreal.json`) and, given leaves, the per-box lemma
/// files in `format` (refining up to `max_depth`).
pub fn write_queries(
    cert_dir: &Path,
    c: &crate::conditions::Conditions,
    region: &crate::conditions::Region,
    leaves: Option<&[LeafBox]>,
    max_depth: usize,
    margins: Option<&crate::prover::Margins>,
    format: LemmaFormat,
) -> Result<Written, CertifyError> {
    let smt = cert_dir.join("smt");
    let roots = [c.roots[0], c.roots[1], c.roots[2]];
    let f = super::queries::Falsification {
        graph: &c.graph,
        roots,
        x_lb: &region.x_lb,
        x_ub: &region.x_ub,
        r: region.r,
    };
    let delta = super::dreal::choose_delta(margins);
    let dreal = smt.join("falsify_dreal.smt2");
    koopcert_io::write_atomic(&dreal, f.dreal(&delta)?.as_bytes())?;
    write_dreal_record(
        &smt,
        &super::dreal::DRealRecord {
            query: "falsify_dreal.smt2".into(),
            delta: delta.clone(),
            solver: None,
            outcome: None,
            verdict: None,
            seconds: None,
        },
    )?;
    let cvc5 = smt.join("falsify_cvc5.smt2");
    koopcert_io::write_atomic(&cvc5, f.cvc5()?.as_bytes())?;
    let per_box = match leaves {
        Some(l) => Some(write_per_box(
            &smt.join("per_box"),
            &c.graph,
            &c.roots,
            &region.x_lb,
            &region.x_ub,
            region.r,
            l,
            max_depth,
            format,
        )?),
        None => None,
    };
    Ok(Written {
        dreal,
        delta,
        cvc5,
        per_box,
    })
}

/// Write `record` as `<smt>/falsify_dreal.json`.
pub fn write_dreal_record(
    smt_dir: &Path,
    record: &super::dreal::DRealRecord,
) -> Result<(), CertifyError> {
    let path = smt_dir.join(super::dreal::RECORD_FILE);
    // plain data: serialising cannot fail in practice; reported like a manifest problem if it does
    let text = serde_json::to_string_pretty(record).map_err(|e| CertifyError::Manifest {
        path: path.clone(),
        detail: e.to_string(),
    })?;
    Ok(koopcert_io::write_atomic(&path, text.as_bytes())?)
}
