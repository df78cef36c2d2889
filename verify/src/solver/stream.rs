//! Many ground box texts through one solver process, streamed on stdin:
//! [`super::ground::PRELUDE`] once, then per box `(push 1)`, its body,
//! `(pop 1)` and `(echo "<nonce> <k>")`, whose echo marks the end of box
//! `k`'s answers. No file is written.
//!
//! Strict, like [`super::run::interpret`] for a file: the batch's answers
//! are used only if the process exited normally (code 0, no signal, no
//! timeout), every marker arrived in order, nothing but answers came between
//! them, and every box got exactly its number of answers with no `(error …)`
//! anywhere (an error could mean a failed `pop`, which would leak one box's
//! assertions into the next). Otherwise every box of the batch is run again
//! on its own (its whole text, one process each, the file rules). A watchdog
//! kills the process when no marker arrives within the per-box timeout.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::ground::{body_of, PRELUDE};
use super::run::{
    interpret, kill_group, run_watched_input, RunReport, Solver, SolverOutcome, Watched,
};

/// One box text and its number of `(check-sat)` commands.
#[derive(Clone, Copy, Debug)]
pub struct Job<'a> {
    /// The whole text (a ground file is batched, any other text runs on its own).
    pub text: &'a str,
    /// `(check-sat)` commands in it; all must be answered `unsat`.
    pub checks: usize,
}

/// Answers of a batch, per job, and what it cost.
#[derive(Clone, Debug, Default)]
pub struct BatchReport {
    /// One outcome per expected `(check-sat)` of each job, in job order.
    pub outcomes: Vec<Vec<SolverOutcome>>,
    /// Wall-clock seconds per job (in a batch: from the previous marker to its own).
    pub seconds: Vec<f64>,
    /// Bytes sent to solvers (stdin), including re-runs.
    pub bytes_sent: u64,
    /// Solver processes started.
    pub processes: usize,
    /// `(check-sat)` commands sent.
    pub check_sats: usize,
    /// Jobs that were re-run on their own because the batch was not trusted.
    pub rerun: usize,
    /// Why the batch was not trusted, if it was not.
    pub batch_problem: Option<String>,
}

static NONCE: AtomicU64 = AtomicU64::new(0);

/// What one batch process printed: its standard output, the seconds from
/// one marker to the next, and why the process itself cannot be trusted
/// (a kill, a crash, an error exit), if so.
struct Streamed {
    stdout: String,
    seconds: Vec<f64>,
    problem: Option<String>,
}

/// `line` is the marker of box `k` (as z3 and yices print an echo, or in
/// quotes as cvc5 does).
fn is_marker(line: &str, nonce: &str, k: usize) -> bool {
    let t = line.trim();
    let t = t
        .strip_prefix('"')
        .and_then(|r| r.strip_suffix('"'))
        .unwrap_or(t);
    t.strip_prefix(nonce)
        .and_then(|r| r.strip_prefix(' '))
        .is_some_and(|r| r == k.to_string())
}

/// Judge the standard output of a batch that exited cleanly: the answers
/// of box `k` are the lines between the markers `k − 1` and `k`, read with
/// [`interpret`]; `checks[k]` answers each. Strict: a missing or misplaced
/// marker, output after the last one, or any answer that is garbage (an
/// `(error …)`, an unknown token, too few or too many answers) in any box
/// rejects the whole batch (`Err`, with the reason).
pub fn judge_batch(
    kind: super::run::SolverKind,
    stdout: &str,
    nonce: &str,
    checks: &[usize],
) -> Result<Vec<Vec<SolverOutcome>>, String> {
    let mut segments: Vec<String> = Vec::with_capacity(checks.len());
    let mut current = String::new();
    for line in stdout.lines() {
        if segments.len() < checks.len() && is_marker(line, nonce, segments.len()) {
            segments.push(std::mem::take(&mut current));
        } else {
            current.push_str(line);
            current.push('\n');
        }
    }
    if segments.len() != checks.len() {
        return Err(format!(
            "{} of {} box markers arrived",
            segments.len(),
            checks.len()
        ));
    }
    if !current.trim().is_empty() {
        return Err(format!(
            "output after the last box: {}",
            current.trim().chars().take(200).collect::<String>()
        ));
    }
    let mut out = Vec::with_capacity(checks.len());
    for (k, (seg, &n)) in segments.into_iter().zip(checks).enumerate() {
        let w = Watched {
            stdout: seg,
            stderr: String::new(),
            code: Some(0),
            signal: None,
            timed_out: false,
            spawn_error: None,
            seconds: 0.0,
        };
        let o = interpret(kind, &w, n);
        if let Some(bad) = o.iter().find(|o| {
            matches!(
                o,
                SolverOutcome::Garbage { .. }
                    | SolverOutcome::Crashed { .. }
                    | SolverOutcome::Timeout
            )
        }) {
            return Err(format!("box {k} of the batch: {bad:?}"));
        }
        out.push(o);
    }
    Ok(out)
}

impl Solver {
    /// Run one whole script given as text on stdin (no file), under the same
    /// limits and rules as [`Solver::run_file`].
    pub fn run_text(&self, text: &str, expected: usize, timeout: Duration) -> RunReport {
        let secs = timeout.as_secs_f64().ceil().max(1.0) as u64;
        let out = run_watched_input(
            &self.path,
            &self.kind.stdin_args(Some(secs)),
            Some(text.as_bytes()),
            timeout + Duration::from_secs(1),
        );
        let outcomes = interpret(self.kind, &out, expected);
        RunReport {
            file: "<stdin>".into(),
            outcomes,
            seconds: out.seconds,
            stdout: out.stdout,
            stderr: out.stderr,
        }
    }

    /// Run the jobs: the ground ones in one solver process (see the module
    /// docs), any other on its own. `timeout` bounds each job: the batch is
    /// killed when one box takes longer, and each re-run gets `timeout`.
    pub fn run_batch(&self, jobs: &[Job<'_>], timeout: Duration) -> BatchReport {
        let mut rep = BatchReport {
            outcomes: vec![Vec::new(); jobs.len()],
            seconds: vec![0.0; jobs.len()],
            ..Default::default()
        };
        let ground: Vec<(usize, &str)> = jobs
            .iter()
            .enumerate()
            .filter_map(|(i, j)| body_of(j.text).map(|b| (i, b)))
            .collect();
        let mut single: Vec<usize> = (0..jobs.len())
            .filter(|i| body_of(jobs[*i].text).is_none())
            .collect();
        if ground.len() == 1 {
            single.push(ground[0].0);
        } else if !ground.is_empty() {
            let nonce = format!(
                "kc{}x{}",
                std::process::id(),
                NONCE.fetch_add(1, Ordering::Relaxed)
            );
            let mut input =
                String::with_capacity(ground.iter().map(|(_, b)| b.len() + 64).sum::<usize>());
            input.push_str(PRELUDE);
            for (k, (_, body)) in ground.iter().enumerate() {
                input.push_str("(push 1)\n");
                input.push_str(body);
                input.push_str("(pop 1)\n");
                input.push_str(&format!("(echo \"{nonce} {k}\")\n"));
            }
            input.push_str("(exit)\n");
            rep.bytes_sent += input.len() as u64;
            rep.processes += 1;
            rep.check_sats += ground.iter().map(|(i, _)| jobs[*i].checks).sum::<usize>();
            let s = self.stream(&input, &nonce, ground.len(), timeout);
            let checks: Vec<usize> = ground.iter().map(|(i, _)| jobs[*i].checks).collect();
            let judged = match s.problem {
                Some(p) => Err(p),
                None => judge_batch(self.kind, &s.stdout, &nonce, &checks),
            };
            match judged {
                Ok(outcomes) => {
                    for (((i, _), o), secs) in ground.iter().zip(outcomes).zip(&s.seconds) {
                        rep.outcomes[*i] = o;
                        rep.seconds[*i] = *secs;
                    }
                }
                Err(p) => {
                    rep.batch_problem = Some(p);
                    rep.rerun += ground.len();
                    single.extend(ground.iter().map(|(i, _)| *i));
                }
            }
        }
        single.sort_unstable();
        for i in single {
            let r = self.run_text(jobs[i].text, jobs[i].checks, timeout);
            rep.bytes_sent += jobs[i].text.len() as u64;
            rep.processes += 1;
            rep.check_sats += jobs[i].checks;
            rep.outcomes[i] = r.outcomes;
            rep.seconds[i] = r.seconds;
        }
        rep
    }

    /// One batch process: answers between markers, killed when no marker
    /// arrives within `timeout` of the previous one.
    fn stream(&self, input: &str, nonce: &str, boxes: usize, timeout: Duration) -> Streamed {
        let spawned = Command::new(&self.path)
            .args(self.kind.stdin_args(None))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn();
        let mut child = match spawned {
            Ok(c) => c,
            Err(e) => {
                return Streamed {
                    stdout: String::new(),
                    seconds: Vec::new(),
                    problem: Some(format!("could not start {}: {e}", self.path.display())),
                }
            }
        };
        let pid = child.id();
        let writer = child.stdin.take().map(|mut si| {
            let data = input.as_bytes().to_vec();
            std::thread::spawn(move || {
                let _ = si.write_all(&data);
            })
        });
        let (tx, rx) = mpsc::channel::<String>();
        if let Some(so) = child.stdout.take() {
            std::thread::spawn(move || {
                for line in BufReader::new(so).lines() {
                    match line {
                        Ok(l) => {
                            if tx.send(l).is_err() {
                                break;
                            }
                        }
                        Err(_) => break,
                    }
                }
            });
        }
        let stderr = child.stderr.take().map(|mut se| {
            std::thread::spawn(move || {
                let mut b = Vec::new();
                let _ = se.read_to_end(&mut b);
                String::from_utf8_lossy(&b).into_owned()
            })
        });
        let mut stdout = String::new();
        let mut seconds = Vec::with_capacity(boxes);
        let mut last = Instant::now();
        let mut problem = None;
        loop {
            let left = (last + timeout).saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) => {
                    // the watchdog restarts at each box's marker
                    if is_marker(&line, nonce, seconds.len()) {
                        let now = Instant::now();
                        seconds.push((now - last).as_secs_f64());
                        last = now;
                    }
                    stdout.push_str(&line);
                    stdout.push('\n');
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    problem = Some(format!(
                        "no answer for box {} within {:.0} s: killed",
                        seconds.len(),
                        timeout.as_secs_f64()
                    ));
                    kill_group(pid);
                    break;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        // stdout is closed (or we killed it): the process ends now
        let mut status = None;
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            match child.try_wait() {
                Ok(Some(st)) => {
                    status = Some(st);
                    break;
                }
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(2))
                }
                _ => {
                    kill_group(pid);
                    let _ = child.kill();
                    let _ = child.wait();
                    problem.get_or_insert_with(|| "did not exit after its output ended".into());
                    break;
                }
            }
        }
        kill_group(pid);
        if let Some(w) = writer {
            let _ = w.join();
        }
        let err = stderr.and_then(|h| h.join().ok()).unwrap_or_default();
        if problem.is_none() {
            problem = match status {
                Some(st) if st.code() == Some(0) => None,
                Some(st) => Some(match st.signal() {
                    Some(sig) => format!("killed by signal {sig}; stderr: {}", err.trim()),
                    None => format!("exit code {:?}; stderr: {}", st.code(), err.trim()),
                }),
                None => Some("no exit status".into()),
            };
        }
        Streamed {
            stdout,
            seconds,
            problem,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::run::SolverKind;

    #[test]
    fn a_batch_is_split_at_its_markers_and_judged_strictly() {
        let k = SolverKind::Z3;
        let ok = "unsat\nunsat\nkc1 0\nunsat\nsat\nkc1 1\n";
        let o = judge_batch(k, ok, "kc1", &[2, 2]).unwrap();
        assert!(o[0].iter().all(SolverOutcome::is_unsat));
        assert!(matches!(o[1][1], SolverOutcome::Sat { .. }));
        // cvc5 prints echo strings in quotes
        let q = "unsat\n\"kc1 0\"\nunsat\n\"kc1 1\"\n";
        assert!(judge_batch(SolverKind::Cvc5, q, "kc1", &[1, 1]).is_ok());
        for bad in [
            // an error anywhere (a failed pop would leak assertions into the next box)
            "unsat\nkc1 0\n(error \"invalid pop\")\nunsat\nkc1 1\n",
            // a missing marker, markers out of order, another nonce
            "unsat\nkc1 0\nunsat\n",
            "unsat\nkc1 1\nunsat\nkc1 0\n",
            "unsat\nkc2 0\nunsat\nkc2 1\n",
            // too few or too many answers for a box
            "kc1 0\nunsat\nkc1 1\n",
            "unsat\nunsat\nkc1 0\nunsat\nkc1 1\n",
            // output after the last marker
            "unsat\nkc1 0\nunsat\nkc1 1\nunsat\n",
        ] {
            assert!(judge_batch(k, bad, "kc1", &[1, 1]).is_err(), "{bad:?}");
        }
        assert!(!is_marker("kc1 10", "kc1", 1));
        assert!(is_marker("  kc1 10 ", "kc1", 10));
    }
}
