//! `koopcert new`: the skeleton is refused by `check-spec` until f and g are
//! filled in, and passes once they are; bad names and existing files are refused.

use std::process::Command;

fn koopcert() -> Command {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
}

#[test]
fn skeleton_passes_check_spec_once_f_and_g_are_filled_in() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("cart.toml");
    let out = koopcert()
        .args([
            "new", "cart", "--states", "p,v", "--inputs", "force", "--out",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // the zero placeholders are refused, naming the field
    let out = koopcert().arg("check-spec").arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("g[0]") && err.contains("cart.toml"), "{err}");
    // filled in as a user would
    let text = std::fs::read_to_string(&path).unwrap();
    let filled = text
        .replace("f = [\"0\", \"0\"]", "f = [\"v\", \"-k * p - c * v\"]")
        .replace("g = [[\"0\", \"0\"]]", "g = [[\"0\", \"1 / mass\"]]")
        .replace(
            "[params]                    # constants used in f and g, e.g.  m = 0.5",
            "[params]\nk = 2.0\nc = 0.3\nmass = 1.5",
        );
    assert_ne!(filled, text);
    std::fs::write(&path, filled).unwrap();
    let out = koopcert().arg("check-spec").arg(&path).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("ok"));
    // an existing file is kept
    let out = koopcert()
        .args([
            "new", "cart", "--states", "p,v", "--inputs", "force", "--out",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists"));
}

#[test]
fn bad_names_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, states, field) in [
        ("bad\"name", "p", "NAME"),
        ("ok", "p,p", "states[1]"),
        ("ok", "1p", "states[0]"),
    ] {
        let path = tmp.path().join("x.toml");
        let out = koopcert()
            .args(["new", name, "--states", states, "--inputs", "u", "--out"])
            .arg(&path)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{name} {states}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(field),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!path.exists());
    }
}
