//! End-to-end tests of the foundation commands: `systems`, `check-spec`,
//! `data`, `simulate`, run through the built binary.

use std::path::Path;
use std::process::{Command, Output};

use frontend::data::Dataset;
use frontend::sim::Plant;
use frontend::spec::builtin;

fn koopcert(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

#[test]
fn every_foundation_command_has_help() {
    for cmd in ["systems", "check-spec", "simulate", "data"] {
        let o = koopcert(&[cmd, "--help"]);
        assert!(o.status.success(), "{cmd} --help: {}", stderr(&o));
        assert!(
            stdout(&o).contains("Usage: koopcert"),
            "{cmd}: {}",
            stdout(&o)
        );
    }
}

#[test]
fn systems_lists_the_builtins() {
    let o = koopcert(&["systems"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 6, "{out}");
    let cols = |l: &str| l.split_whitespace().map(str::to_string).collect::<Vec<_>>();
    assert_eq!(cols(lines[0])[..5], ["name", "n", "m", "T", "X"]);
    assert_eq!(cols(lines[1])[..5], ["pendulum", "2", "1", "0.005", "[-1,"]);
    assert_eq!(cols(lines[2])[..4], ["vanderpol", "2", "1", "0.01"]);
    assert_eq!(cols(lines[3])[..4], ["cartpole", "4", "1", "0.005"]);
    assert_eq!(cols(lines[4])[..4], ["cartpole_paper", "4", "1", "0.005"]);
    assert_eq!(cols(lines[5])[..4], ["hcw", "4", "2", "0.005"]);
    assert!(lines[5].contains("[-10, 10]^4"), "{out}");
}

#[test]
fn check_spec_prints_summary_and_rejects_bad_files_in_one_line() {
    let o = koopcert(&[
        "check-spec",
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/systems/pendulum.toml"
        ),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("states    theta, omega  (n = 2)"), "{out}");
    assert!(
        out.contains("f[1]  domega/dt = -(0.15 * 9.81 / 2.0) * sin(theta)"),
        "{out}"
    );

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let src = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/systems/pendulum.toml"
    ))
    .unwrap()
    .replace("sin(theta)", "sin(thta)");
    std::fs::write(&bad, &src).unwrap();
    let o = koopcert(&["check-spec", p(&bad)]);
    assert!(!o.status.success());
    assert!(stdout(&o).is_empty());
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    let line = src.lines().position(|l| l.contains("thta")).unwrap() + 1;
    let col = src.lines().nth(line - 1).unwrap().find("thta").unwrap() + 1;
    assert!(
        err.contains(&format!(
            "bad.toml: line {line}, column {col}: field `f[1]`: unknown symbol 'thta'"
        )),
        "{err}"
    );

    let o = koopcert(&["check-spec", p(&dir.path().join("missing.toml"))]);
    assert!(!o.status.success());
    assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
}

#[test]
fn data_writes_a_readable_seeded_csv() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.csv");
    let b = dir.path().join("b.csv");
    for out in [&a, &b] {
        let o = koopcert(&[
            "data",
            "hcw",
            "--trajectories",
            "6",
            "--horizon",
            "12",
            "--seed",
            "9",
            "--out",
            p(out),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            stdout(&o).contains("6 trajectories × 12 steps (72 pairs)"),
            "{}",
            stdout(&o)
        );
    }
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "same seed, same bytes"
    );
    let d = Dataset::read_csv(&a, 4, 2).unwrap();
    assert_eq!((d.trajectories.len(), d.num_pairs()), (6, 72));
    // the file holds the plant's own steps
    let spec = builtin("hcw").unwrap();
    let plant = Plant::new(spec.plant.as_ref().unwrap());
    for (x, u, y) in d.pairs() {
        assert_eq!(plant.step(x, u, spec.t), y);
    }
    // defaults from the spec's [training] when flags are omitted
    let c = dir.path().join("c.csv");
    let o = koopcert(&["data", "pendulum", "--out", p(&c)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = Dataset::read_csv(&c, 2, 1).unwrap();
    let s = builtin("pendulum").unwrap();
    assert_eq!(d.trajectories.len(), s.training.trajectories);
    assert_eq!(d.num_pairs(), s.training.trajectories * s.training.horizon);
    // a bad system name is a one-line error
    let o = koopcert(&["data", "nosuchsystem", "--out", p(&c)]);
    assert!(!o.status.success());
    assert_eq!(stderr(&o).lines().count(), 1);
    assert!(
        stderr(&o).contains("neither a built-in system"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn simulate_open_loop_zero_and_random() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("traj.csv");
    let o = koopcert(&[
        "simulate",
        "pendulum",
        "--x0",
        "-1,0.5",
        "--steps",
        "200",
        "--out",
        p(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = Dataset::read_csv(&out, 2, 1).unwrap();
    assert_eq!(d.trajectories.len(), 1);
    let t = &d.trajectories[0];
    assert_eq!(t.states.len(), 201);
    assert_eq!(t.states[0], vec![-1.0, 0.5]);
    assert!(t.inputs.iter().all(|u| u == &vec![0.0]));
    // the unforced pendulum conserves energy: check the written file against it
    let s = builtin("pendulum").unwrap();
    let k = s.params["m"] * s.params["g"] / s.params["l"];
    let e = |x: &[f64]| 0.5 * x[1] * x[1] + k * (1.0 - x[0].cos());
    let e0 = e(&t.states[0]);
    assert!(t.states.iter().all(|x| (e(x) - e0).abs() < 1e-9 * e0));

    let o = koopcert(&[
        "simulate",
        "hcw",
        "--x0=1,-2,0,0.1",
        "--steps",
        "50",
        "--input",
        "random",
        "--seed",
        "4",
        "--out",
        p(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = Dataset::read_csv(&out, 4, 2).unwrap();
    let t = &d.trajectories[0];
    assert_eq!(t.inputs.len(), 50);
    assert!(t.inputs.iter().flatten().all(|u| (-1.0..=1.0).contains(u)));
    assert!(
        t.inputs.windows(2).all(|w| w[0] != w[1]),
        "random inputs vary"
    );
    let plant = Plant::new(builtin("hcw").unwrap().plant.as_ref().unwrap());
    assert_eq!(plant.simulate(&t.states[0], &t.inputs, 0.005), t.states);

    // wrong x0 length: one-line error, non-zero exit
    let o = koopcert(&[
        "simulate",
        "hcw",
        "--x0",
        "1,2",
        "--steps",
        "3",
        "--out",
        p(&out),
    ]);
    assert!(!o.status.success());
    assert_eq!(stderr(&o).lines().count(), 1);
    assert!(stderr(&o).contains("--x0 has 2 values"), "{}", stderr(&o));
}

/// A reader that stops reading (`koopcert … | head -1`) ends the command
/// quietly with the SIGPIPE status, not with a panic and a backtrace.
#[test]
fn a_closed_stdout_ends_quietly() {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(["check-spec", "cartpole"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn koopcert");
    // close the read end before the command writes
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    // a write raced ahead of the close may have succeeded: then it exits 0
    assert!(
        matches!(out.status.code(), Some(141) | Some(0)),
        "{:?}\n{stderr}",
        out.status
    );
}
