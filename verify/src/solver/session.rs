//! The interactive path through smtlib-lowlevel 0.4: a [`Driver`] over our
//! own [`WatchedBackend`] (the crate's `Z3Binary`/`Cvc5Binary` have no
//! timeout, never kill the process, and spin at 100% CPU on a dead solver).
//!
//! Options are built in code (`Command::SetOption(Option::ProduceModels(true))`),
//! never parsed from text (that panics in 0.4). Responses the crate cannot
//! parse (`delta-sat`, `timeout`, `(error …)` after `get-model`) are read
//! from the raw text kept by the backend. Scripts are parsed with
//! `ast::Script::parse`, which also serves as a syntax check of emitted files.
//!
//! Production caller: the translation validation of `koopcert audit`
//! ([`super::recheck::validate_translation`]) sends its in-memory queries
//! through [`run_script`]. The per-box re-checks stream through
//! [`super::stream`] and whole files go through [`super::run`].

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use smtlib_lowlevel::ast::{self, CheckSatResponse, GeneralResponse, SpecificSuccessResponse};
use smtlib_lowlevel::backend::Backend;
use smtlib_lowlevel::{Driver, Storage};

use super::run::{Model, ModelValue, SolverKind, SolverOutcome};
use super::sexpr::{numeric_value, parse_all};

/// A solver process speaking SMT-LIB on stdin/stdout, with a deadline per
/// command; on a timeout or EOF the process group is killed and `exec` fails.
pub struct WatchedBackend {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    deadline: Arc<Mutex<Instant>>,
    raw: Arc<Mutex<String>>,
    dead: bool,
}

impl WatchedBackend {
    /// Start `program` in interactive mode for `kind`.
    pub fn spawn(kind: SolverKind, program: &Path) -> std::io::Result<Self> {
        let mut cmd = Command::new(program);
        match kind {
            SolverKind::Z3 => {
                cmd.args(["-smt2", "-in"]);
            }
            SolverKind::Cvc5 => {
                cmd.args(["--lang", "smt2", "--incremental"]);
            }
            SolverKind::Yices => {
                cmd.args(["--incremental", "--smt2-model-format"]);
            }
            SolverKind::DReal => {
                cmd.args(["--in"]);
            }
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()?;
        let stdin = child
            .stdin
            .take()
            .ok_or_else(|| std::io::Error::other("no stdin"))?;
        let stdout = child
            .stdout
            .take()
            .ok_or_else(|| std::io::Error::other("no stdout"))?;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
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
        Ok(WatchedBackend {
            child,
            stdin,
            lines: rx,
            deadline: Arc::new(Mutex::new(Instant::now() + Duration::from_secs(3600))),
            raw: Arc::new(Mutex::new(String::new())),
            dead: false,
        })
    }

    fn kill(&mut self) {
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.child.id())])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.dead = true;
    }
}

impl Drop for WatchedBackend {
    fn drop(&mut self) {
        if !self.dead {
            self.kill();
        }
    }
}

fn balance(s: &str) -> i64 {
    let (items, err) = parse_all(s);
    match err {
        None if !items.is_empty() => 0,
        None => 1,
        Some(_) => 1,
    }
}

impl Backend for WatchedBackend {
    fn exec(&mut self, cmd: ast::Command) -> Result<String, smtlib_lowlevel::Error> {
        if self.dead {
            return Err(
                std::io::Error::new(std::io::ErrorKind::BrokenPipe, "solver is dead").into(),
            );
        }
        writeln!(self.stdin, "{cmd}")?;
        self.stdin.flush()?;
        let deadline = *self
            .deadline
            .lock()
            .map_err(|_| std::io::Error::other("poisoned"))?;
        let mut buf = String::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    if !buf.is_empty() {
                        buf.push('\n');
                    }
                    buf.push_str(&l);
                    if !buf.trim().is_empty() && balance(&buf) == 0 {
                        break;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    self.kill();
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::TimedOut,
                        "solver timed out",
                    )
                    .into());
                }
                Err(RecvTimeoutError::Disconnected) => {
                    self.kill();
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "solver exited",
                    )
                    .into());
                }
            }
        }
        if let Ok(mut r) = self.raw.lock() {
            r.clone_from(&buf);
        }
        Ok(buf)
    }
}

/// Run a script through smtlib-lowlevel's `Driver` and return one outcome per
/// `(check-sat)`; after `sat` the model is fetched with `(get-model)`.
/// `timeout` bounds each command. Commands in the text that set
/// `:produce-models` are dropped (we set it in code).
pub fn run_script(
    kind: SolverKind,
    program: &Path,
    script: &str,
    timeout: Duration,
) -> Vec<SolverOutcome> {
    let st = Storage::new();
    let parsed = match ast::Script::parse(&st, script) {
        Ok(s) => s,
        Err(e) => {
            return vec![SolverOutcome::Garbage {
                detail: format!("script does not parse in smtlib-lowlevel: {e}"),
            }]
        }
    };
    let backend = match WatchedBackend::spawn(kind, program) {
        Ok(b) => b,
        Err(e) => {
            return vec![SolverOutcome::Crashed {
                detail: format!("{}: {e}", program.display()),
            }]
        }
    };
    let deadline = backend.deadline.clone();
    let raw = backend.raw.clone();
    let set_deadline = || {
        if let Ok(mut d) = deadline.lock() {
            *d = Instant::now() + timeout;
        }
    };
    set_deadline();
    let io_outcome = |e: &smtlib_lowlevel::Error| -> SolverOutcome {
        match e {
            smtlib_lowlevel::Error::IO(io) if io.kind() == std::io::ErrorKind::TimedOut => {
                SolverOutcome::Timeout
            }
            smtlib_lowlevel::Error::IO(io) => SolverOutcome::Crashed {
                detail: io.to_string(),
            },
            smtlib_lowlevel::Error::Parse(p) => SolverOutcome::Garbage {
                detail: p.to_string(),
            },
        }
    };
    let mut driver = match Driver::new(&st, backend) {
        Ok(d) => d,
        Err(e) => return vec![io_outcome(&e)],
    };
    let mut out = Vec::new();
    if kind != SolverKind::DReal {
        set_deadline();
        if let Err(e) = driver.exec(ast::Command::SetOption(ast::Option::ProduceModels(true))) {
            return vec![io_outcome(&e)];
        }
    }
    for &cmd in parsed.0 {
        if let ast::Command::SetOption(ast::Option::ProduceModels(_)) = cmd {
            continue;
        }
        if matches!(cmd, ast::Command::GetModel) {
            continue; // fetched below after sat
        }
        set_deadline();
        let res = driver.exec(cmd);
        let is_check = matches!(cmd, ast::Command::CheckSat);
        match res {
            Ok(GeneralResponse::SpecificSuccessResponse(
                SpecificSuccessResponse::CheckSatResponse(r),
            )) if is_check => {
                let o = match r {
                    CheckSatResponse::Unsat => SolverOutcome::Unsat,
                    CheckSatResponse::Unknown => SolverOutcome::Unknown {
                        reason: "unknown".into(),
                    },
                    CheckSatResponse::Sat => {
                        set_deadline();
                        let model = match driver.exec(ast::Command::GetModel) {
                            Ok(_) | Err(smtlib_lowlevel::Error::Parse(_)) => {
                                let text = raw.lock().map(|r| r.clone()).unwrap_or_default();
                                model_from_text(&text)
                            }
                            Err(_) => Model::default(),
                        };
                        SolverOutcome::Sat { model }
                    }
                };
                out.push(o);
            }
            Ok(GeneralResponse::Error(msg)) => {
                // any error invalidates the whole script (see run::interpret)
                let detail = format!("solver error: {msg}");
                let n = out.len().max(1);
                return vec![SolverOutcome::Garbage { detail }; n];
            }
            Ok(_) if !is_check => {}
            Ok(other) => out.push(SolverOutcome::Garbage {
                detail: format!("unexpected answer to check-sat: {other}"),
            }),
            Err(smtlib_lowlevel::Error::Parse(_)) => {
                let text = raw.lock().map(|r| r.clone()).unwrap_or_default();
                let t = text.trim();
                if is_check && t.starts_with("delta-sat") {
                    out.push(SolverOutcome::DeltaSat {
                        model: Model::default(),
                        delta: None,
                    });
                } else if is_check && t == "timeout" {
                    out.push(SolverOutcome::Timeout);
                } else {
                    out.push(SolverOutcome::Garbage {
                        detail: format!(
                            "unparsable response: {}",
                            t.chars().take(200).collect::<String>()
                        ),
                    });
                    break;
                }
            }
            Err(e) => {
                out.push(io_outcome(&e));
                break;
            }
        }
    }
    out
}

fn model_from_text(text: &str) -> Model {
    let (items, _) = parse_all(text);
    let mut m = Model::default();
    let Some(top) = items.first().and_then(|s| s.list()) else {
        return m;
    };
    for it in top {
        let Some(l) = it.list() else { continue };
        if l.len() == 5
            && l[0].atom() == Some("define-fun")
            && l[2].list().is_some_and(<[_]>::is_empty)
        {
            if let Some(name) = l[1].atom() {
                m.values.insert(
                    name.to_string(),
                    ModelValue {
                        text: l[4].to_text(),
                        approx: numeric_value(&l[4]),
                        interval: None,
                    },
                );
            }
        }
    }
    m
}

/// Syntax check of an SMT-LIB script with smtlib-lowlevel's parser.
pub fn parses(script: &str) -> Result<usize, String> {
    let st = Storage::new();
    ast::Script::parse(&st, script)
        .map(|s| s.0.len())
        .map_err(|e| e.to_string())
}
