//! `koopcert check-spec FILE`: parse and validate a system spec (with the
//! load-time checks; warnings go to stderr), print what was understood.

use anyhow::Context as _;
use frontend::spec::{load, SystemSpec};

use super::systems::format_box;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Spec file (TOML, see docs/spec-format.md) or a built-in system name.
    pub file: String,
}

/// A human-readable summary of a parsed spec (f and g in infix, with parameters substituted).
pub fn summary(s: &SystemSpec) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let _ = writeln!(o, "name      {}", s.name);
    let _ = writeln!(o, "states    {}  (n = {})", s.states.join(", "), s.n());
    let _ = writeln!(o, "inputs    {}  (m = {})", s.inputs.join(", "), s.m());
    let params: Vec<String> = s
        .params
        .iter()
        .map(|(k, v)| format!("{k} = {v:?}"))
        .collect();
    let _ = writeln!(
        o,
        "params    {}",
        if params.is_empty() {
            "(none)".into()
        } else {
            params.join(", ")
        }
    );
    let _ = writeln!(o, "T         {}", s.t);
    if let Some(line) = s.operating_point_line() {
        let _ = writeln!(o, "{line}");
    }
    if s.x_from_data {
        let _ = writeln!(o, "X         from the data's range (x_lb, x_ub not given)");
    } else {
        let _ = writeln!(o, "X         {}", format_box(&s.x_lb, &s.x_ub));
    }
    let _ = writeln!(
        o,
        "U         {}  (data excitation)",
        format_box(&s.u_lb, &s.u_ub)
    );
    let _ = writeln!(o, "u_bar     {}  (certified bound on ‖u‖₂)", s.u_bar);
    let _ = writeln!(o, "r         {}  (excluded ball around the origin)", s.r);
    match (s.f_infix(), s.g_infix()) {
        (Some(f), Some(g)) => {
            let _ = writeln!(o, "dynamics  dx/dt = f(x) + Σ_i g_i(x) u_i");
            for (i, e) in f.iter().enumerate() {
                let _ = writeln!(o, "  f[{i}]  d{}/dt = {e}", s.states[i]);
            }
            for (i, col) in g.iter().enumerate() {
                let _ = writeln!(
                    o,
                    "  g[{i}]  (multiplies {}) = [{}]",
                    s.inputs[i],
                    col.join(", ")
                );
            }
        }
        _ => {
            let _ = writeln!(
                o,
                "dynamics  not given: a data-only system (no closed-loop certificate or simulation)"
            );
        }
    }
    match &s.data {
        Some(k) => {
            let _ = writeln!(o, "data      {}  (the `data` key)", k.path.display());
        }
        None if !s.has_plant() => {
            let _ = writeln!(
                o,
                "data      none in the spec: run and train need --data FILE"
            );
        }
        None => {}
    }
    let _ = writeln!(o, "{}", s.settings_report());
    o
}

/// Parse the spec and print the summary; a bad spec is a one-line error.
pub fn run(args: Args) -> anyhow::Result<()> {
    let s = load(&args.file).context("invalid spec")?;
    for w in &s.warnings {
        eprintln!("{w}");
    }
    match s.warnings.len() {
        0 => println!("{}: ok", s.origin),
        k => println!(
            "{}: ok, {k} warning{} (above)",
            s.origin,
            if k == 1 { "" } else { "s" }
        ),
    }
    print!("{}", summary(&s));
    Ok(())
}
