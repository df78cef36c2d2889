//! `koopcert systems`: list the built-in benchmark systems.

use frontend::spec::{builtin, builtin_names, SystemSpec};

/// Arguments (none).
#[derive(clap::Args)]
pub struct Args {}

/// The box `[lb_1, ub_1] × … × [lb_n, ub_n]`, written `[lb, ub]^n` when all sides agree.
pub fn format_box(lb: &[f64], ub: &[f64]) -> String {
    if lb.is_empty() {
        return "∅".into();
    }
    if lb.iter().all(|&v| v == lb[0]) && ub.iter().all(|&v| v == ub[0]) {
        if lb.len() == 1 {
            format!("[{}, {}]", lb[0], ub[0])
        } else {
            format!("[{}, {}]^{}", lb[0], ub[0], lb.len())
        }
    } else {
        lb.iter()
            .zip(ub)
            .map(|(a, b)| format!("[{a}, {b}]"))
            .collect::<Vec<_>>()
            .join(" × ")
    }
}

fn row(s: &SystemSpec) -> [String; 6] {
    [
        s.name.clone(),
        s.n().to_string(),
        s.m().to_string(),
        s.t.to_string(),
        format_box(&s.x_lb, &s.x_ub),
        format_box(&s.u_lb, &s.u_ub),
    ]
}

/// Print the table: name, n, m, T, X, U.
pub fn run(_args: Args) -> anyhow::Result<()> {
    let mut rows = vec![["name", "n", "m", "T", "X", "U"].map(String::from)];
    for name in builtin_names() {
        let s =
            builtin(name).ok_or_else(|| anyhow::anyhow!("built-in system '{name}' is missing"))?;
        rows.push(row(&s));
    }
    let widths: Vec<usize> = (0..6)
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    for r in &rows {
        let cells: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c}{}", " ".repeat(w - c.chars().count())))
            .collect();
        println!("{}", cells.join("  ").trim_end());
    }
    Ok(())
}
