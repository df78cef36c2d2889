//! Reproducible bytes (issue 15, item 4): the same inputs and seed give the
//! same model.json, certificate.json, SMT files and controller crate,
//! whatever the thread count and however long the run took. Run through the
//! built binary on a small spec (few trajectories and epochs, a box budget
//! instead of a time limit) so it takes seconds in debug.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The pendulum with a small budget: 12 trajectories × 20 steps, 3 epochs.
const SPEC: &str = r#"name = "pendulum_small"
states = ["theta", "omega"]
inputs = ["u"]
T = 0.005
f = ["omega", "-(m * g / l) * sin(theta)"]
g = [["0", "1"]]
x_lb = [-1.0, -1.0]
x_ub = [1.0, 1.0]
u_lb = [-2.0]
u_ub = [2.0]
u_bar = 2.0
r = 0.1

[params]
m = 0.15
l = 2.0
g = 9.81

[network]
lifted_dim = 4
encoder_hidden = [4]
decoder_hidden = [4]
clf_hidden = [4]

[training]
epochs = 3
batch_size = 64
trajectories = 12
horizon = 20
data_seed = 5
train_seed = 11
"#;

fn koopcert(args: &[&str], threads: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(args)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("binary runs")
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// Run and require success, or one of the verdict exit codes (2, 3) when
/// `verdict` is set: the bytes must repeat whatever the verdict.
fn ok(o: Output, verdict: bool) -> Output {
    let code = o.status.code();
    let fine = code == Some(0) || (verdict && matches!(code, Some(2 | 3)));
    assert!(
        fine,
        "exit {code:?}\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Every file under `dir` (relative path → bytes).
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(d).expect("readable dir") {
            let path = e.expect("entry").path();
            if path.is_dir() {
                walk(root, &path, out);
            } else {
                let rel = path.strip_prefix(root).expect("under root").to_path_buf();
                out.insert(rel, std::fs::read(&path).expect("readable file"));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

fn assert_same_tree(a: &Path, b: &Path) {
    let (ta, tb) = (tree(a), tree(b));
    assert_eq!(
        ta.keys().collect::<Vec<_>>(),
        tb.keys().collect::<Vec<_>>(),
        "{} and {} hold different files",
        a.display(),
        b.display()
    );
    assert!(!ta.is_empty(), "{} is empty", a.display());
    for (k, v) in &ta {
        assert!(
            v == &tb[k],
            "{} differs between {} and {}",
            k.display(),
            a.display(),
            b.display()
        );
    }
}

#[test]
fn same_seed_gives_the_same_bytes_whatever_the_threads_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let spec = d.join("spec.toml");
    std::fs::write(&spec, SPEC).unwrap();

    // train: twice with one thread, once with two
    let mut models = Vec::new();
    for (i, threads) in ["1", "1", "2"].iter().enumerate() {
        let m = d.join(format!("model{i}.json"));
        ok(
            koopcert(
                &["train", p(&spec), "--check-points", "200", "--out", p(&m)],
                threads,
            ),
            false,
        );
        models.push(std::fs::read(&m).unwrap());
    }
    let text = String::from_utf8(models[0].clone()).unwrap();
    assert!(
        !text.contains("seconds"),
        "a wall-clock value in model.json"
    );
    assert!(
        models[0] == models[1],
        "model.json differs between two runs"
    );
    assert!(
        models[0] == models[2],
        "model.json differs between 1 and 2 threads"
    );

    // verify: a box budget (not the clock) ends the search, so the verdict
    // and every leaf repeat; prover threads through --threads and rayon
    let model = d.join("model0.json");
    let runs = [("1", "0"), ("1", "1"), ("2", "2"), ("2", "0")];
    for (i, (rayon, threads)) in runs.iter().enumerate() {
        let out = d.join(format!("cert{i}"));
        ok(
            koopcert(
                &[
                    "verify",
                    p(&model),
                    "--out",
                    p(&out),
                    "--max-boxes",
                    "3000",
                    "--threads",
                    threads,
                ],
                rayon,
            ),
            true,
        );
    }
    let cert0 = std::fs::read_to_string(d.join("cert0/certificate.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&cert0).unwrap();
    assert!(v.get("times").is_none(), "certificate.json records times");
    assert!(
        v["settings"].get("threads").is_none(),
        "certificate.json records the thread count"
    );
    for i in 1..runs.len() {
        assert_same_tree(&d.join("cert0"), &d.join(format!("cert{i}")));
    }

    // the whole-region SMT files and the controller crate
    for (i, threads) in ["1", "2"].iter().enumerate() {
        ok(
            koopcert(
                &[
                    "smt",
                    p(&model),
                    "--out",
                    p(&d.join(format!("smt{i}"))),
                    "--no-per-box",
                ],
                threads,
            ),
            false,
        );
        ok(
            koopcert(
                &[
                    "emit",
                    p(&model),
                    "--out",
                    p(&d.join(format!("crate{i}"))),
                    "--certificate",
                    p(&d.join("cert0/certificate.json")),
                ],
                threads,
            ),
            false,
        );
    }
    assert_same_tree(&d.join("smt0"), &d.join("smt1"));
    assert_same_tree(&d.join("crate0"), &d.join("crate1"));
}
