//! Budgets and interruption (issue 12, item 3): a `koopcert run` ended by
//! `--time-limit` or by SIGINT (Ctrl-C) still writes a readable model, a
//! certificate whose verdict is `unknown` and says why (cause, round, step),
//! the controller crate and the report, and exits with its own status (4 for
//! the limit, 130 for SIGINT). Both stop the built-in pendulum during its
//! first training (200 epochs, about 25 s in debug), so they take seconds.
#![cfg(unix)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// `koopcert run pendulum --out OUT` with a small report study.
fn run_cmd(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_koopcert"));
    c.args(["run", "pendulum", "--out"])
        .arg(out)
        .args(["--samples", "5", "--threads", "2"]);
    c
}

fn show(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every output of a stopped run is there and readable, and the certificate
/// says why it is `unknown`. Returns the certificate.
fn assert_stopped_outputs(out: &Path, cause: &str, why: &str) -> serde_json::Value {
    let read = |p: &str| std::fs::read(out.join(p)).unwrap_or_else(|e| panic!("{p} missing: {e}"));
    // the model: valid JSON that the tool reads back (the report and crate came from it)
    let model: serde_json::Value = serde_json::from_slice(&read("model.json")).unwrap();
    assert_eq!(model["format"], "koopcert-model/1", "{model:?}");
    let epochs = model["history"].as_array().unwrap().len();
    assert!(epochs < 200, "the first training was cut ({epochs} epochs)");
    // the certificate folder: certificate + byte-exact model copy
    let cert: serde_json::Value = serde_json::from_slice(&read("cert/certificate.json")).unwrap();
    assert_eq!(read("cert/model.json"), read("model.json"));
    assert_eq!(cert["verdict"], "unknown");
    let cl = &cert["closed_loop"];
    assert_eq!(cl["verdict"], "unknown", "{cl:?}");
    for reason in [
        cert["reason"].as_str().unwrap(),
        cl["reason"].as_str().unwrap(),
    ] {
        assert!(
            reason.starts_with(&format!("{why} during round 0: the first training (epoch ")),
            "{reason}"
        );
        assert!(reason.contains("was not run"), "{reason}");
    }
    let st = &cert["stopped"];
    assert_eq!(st["cause"], cause, "{st:?}");
    assert_eq!(st["round"], 0);
    assert_eq!(st["rounds_finished"], 0);
    assert_eq!(st["shipped_round"], 0);
    assert_eq!(
        st["step"].as_str().unwrap(),
        format!("the first training (epoch {epochs} of 200)")
    );
    // the controller crate parses
    let lib = String::from_utf8(read("controller/src/lib.rs")).unwrap();
    syn::parse_file(&lib).expect("the crate's lib.rs parses");
    toml::from_str::<toml::Table>(&String::from_utf8(read("controller/Cargo.toml")).unwrap())
        .expect("the crate's Cargo.toml parses");
    // the report says the run was stopped, and why
    let report = String::from_utf8(read("report.md")).unwrap();
    assert!(report.contains("## Run stopped early"), "{report}");
    assert!(report.contains(why), "{report}");
    assert!(report.ends_with('\n'));
    // no half-written file is left behind (hidden temp files of the atomic writer)
    for e in walk(out) {
        let name = e.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "leftover {}", e.display());
    }
    cert
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            v.extend(walk(&p));
        } else {
            v.push(p);
        }
    }
    v
}

#[test]
fn a_time_limit_ends_the_run_with_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let t0 = Instant::now();
    let o = run_cmd(&out).args(["--time-limit", "2s"]).output().unwrap();
    let took = t0.elapsed();
    assert_eq!(o.status.code(), Some(4), "{}", show(&o));
    eprintln!(
        "--time-limit 2s: exit 4 after {took:?} ({:?} after the limit)",
        took.saturating_sub(Duration::from_secs(2))
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("time limit of 2s reached"), "{}", show(&o));
    assert_stopped_outputs(&out, "time-limit", "time limit of 2s reached");
    let cert: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("cert/certificate.json")).unwrap()).unwrap();
    assert_eq!(cert["stopped"]["time_limit_seconds"], 2.0);
    // the outputs follow the limit within seconds, not the 25 s training
    assert!(took < Duration::from_secs(20), "took {took:?}");
}

#[test]
fn sigint_ends_the_run_with_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut child = run_cmd(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // wait until training has begun (the handler is installed before step 1)
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        if err.read_line(&mut line).unwrap() == 0 {
            panic!("the run ended before training:\n{seen}");
        }
        seen.push_str(&line);
        if line.starts_with("[2/6]") {
            break;
        }
    }
    std::thread::sleep(Duration::from_millis(800));
    let sent = Instant::now();
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let rest = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).unwrap();
        s
    });
    let o = child.wait_with_output().unwrap();
    let lag = sent.elapsed();
    seen.push_str(&rest.join().unwrap());
    let o = Output {
        stderr: seen.into_bytes(),
        ..o
    };
    eprintln!("SIGINT: exit after {lag:?}");
    assert_eq!(o.status.code(), Some(130), "{}", show(&o));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("interrupted: stopping"), "{}", show(&o));
    assert!(stderr.contains("[6/6]"), "{}", show(&o));
    let cert = assert_stopped_outputs(&out, "interrupted", "interrupted (Ctrl-C)");
    assert!(cert["stopped"].get("time_limit_seconds").is_none());
    assert!(lag < Duration::from_secs(20), "took {lag:?} after SIGINT");
}

#[test]
fn a_bad_time_limit_is_refused_clearly() {
    for (bad, why) in [
        ("15x", "unknown unit 'x'"),
        ("0s", "must be greater than zero"),
        ("-3m", "expected a number"),
        ("1h30", "needs a unit"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let o = run_cmd(dir.path())
            .arg(format!("--time-limit={bad}"))
            .output()
            .unwrap();
        assert!(!o.status.success());
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(
            stderr.contains(&format!("invalid duration '{bad}'")) && stderr.contains(why),
            "{bad}: {stderr}"
        );
        assert!(stderr.contains("e.g. 90s, 15m"), "{stderr}");
        // nothing was started
        assert!(!dir.path().join("data.csv").exists());
    }
}

/// `--cegis-boxes` ends the loop after the round that would take the
/// closed-loop searches past it, without cutting anything: with a budget of
/// one box, round 0 runs to the end (its searches count their boxes), round
/// 1 is not started, and the run writes a full certificate (no `stopped`
/// record, not the time limit's exit status).
#[test]
fn the_box_budget_starts_no_round_past_it_and_cuts_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = run_cmd(&out)
        .args(["--epochs", "20", "--round-epochs", "5", "--max-rounds", "4"])
        .args(["--cegis-boxes", "1"])
        .output()
        .unwrap();
    let text = show(&o);
    assert!(
        matches!(o.status.code(), Some(0) | Some(2) | Some(3)),
        "{text}"
    );
    assert!(
        text.contains("round 1 not started: the closed-loop searches'"),
        "{text}"
    );
    assert!(text.contains("would pass 1 (`--cegis-boxes`)"), "{text}");
    let rounds = text
        .lines()
        .find(|l| l.starts_with("CEGIS rounds"))
        .unwrap_or_else(|| panic!("{text}"));
    assert_eq!(rounds.split_whitespace().last(), Some("1"), "{rounds}");
    let cert: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("cert/certificate.json")).unwrap()).unwrap();
    assert!(cert["stopped"].is_null(), "{:?}", cert["stopped"]);
    let cl = &cert["closed_loop"];
    assert!(cl["boxes"].as_u64().unwrap() > 1, "{cl:?}");
    assert!(
        !cl["reason"].as_str().unwrap_or("").contains("stopped"),
        "{cl:?}"
    );
}
