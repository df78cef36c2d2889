//! `koopcert new NAME --states a,b --inputs u [--out FILE] [--force]`: a
//! commented spec skeleton with physics-only keys. It passes `check-spec`
//! once `f` and `g` are filled in (the zero placeholders are refused on
//! purpose: a state that never moves and an input that acts on nothing).

use std::path::PathBuf;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// System name (letters, digits, `_`, `-`).
    pub name: String,
    /// State names, comma separated (identifiers).
    #[arg(long, value_delimiter = ',', required = true)]
    pub states: Vec<String>,
    /// Input names, comma separated (identifiers).
    #[arg(long, value_delimiter = ',', required = true)]
    pub inputs: Vec<String>,
    /// Output file (default `NAME.toml`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite an existing file.
    #[arg(long)]
    pub force: bool,
}

/// A TOML array of strings (names are validated identifiers, so no escaping is needed).
fn list(items: &[String]) -> String {
    let q: Vec<String> = items.iter().map(|s| format!("\"{s}\"")).collect();
    format!("[{}]", q.join(", "))
}

/// The skeleton's text.
pub fn skeleton(name: &str, states: &[String], inputs: &[String]) -> String {
    let n = states.len();
    let m = inputs.len();
    let zeros_n = list(&vec!["0".to_string(); n]);
    let g_cols: Vec<String> = (0..m).map(|_| zeros_n.clone()).collect();
    let ones = |k: usize, v: f64| {
        let parts: Vec<String> = (0..k).map(|_| format!("{v:.1}")).collect();
        format!("[{}]", parts.join(", "))
    };
    format!(
        r#"# {name}: a koopcert system spec (docs/spec-format.md has every key).
# The plant is  x' = f(x) + sum_i g_i(x) u_i.  Fill in f and g, then run
#   koopcert check-spec {name}.toml
#   koopcert run {name}.toml
name = "{name}"
states = {states}
inputs = {inputs}
T = 0.01                    # sample time of the data and of the controller (s)

# f[j] is the drift of state j: an expression over the states, [params] and
# [defs] (named expressions over the states, below, such as a mass matrix entry),
# with + - * / ^ (or **), pi, and sin cos tan tanh exp log sqrt abs atan asin
# acos sinh cosh min max hypot; real powers such as h^2.5 need h >= 0 on X.
# f and g must be continuous (smooth sign(v) as tanh(v / eps)). The origin must
# be an equilibrium: f(0) = 0.
f = {f}
# g[i] is the column multiplying input i (one expression per state).
g = [{g}]
# Equations written around another equilibrium (an upright pendulum at theta =
# pi, a ball held at gap h0 by current i0)? Give it and the input that holds it;
# X and U below then stay in the plant's own coordinates, and the tool works in
# the deviations from it (numbers or expressions over [params]):
# x_eq = {x_eq}
# u_eq = {u_eq}
# Known only through logged data? Delete f and g and name the CSV instead
# (columns traj,x1..xn,u1..um; X may then be left out and taken from it):
# data = "logs.csv"

# X, U and u_bar take numbers or constant expressions over [params] ("h0 - 0.003").
x_lb = {x_lb}           # the state box X (must contain 0, or x_eq): the region to certify
x_ub = {x_ub}
u_lb = {u_lb}             # the input box U used to excite the plant for the data
u_ub = {u_ub}
u_bar = 1.0                 # the certified input bound ||u||_2 <= u_bar (at most what U reaches)
r = 0.1                     # radius of the ball around the origin excluded from the claim, in the
                            # states' units: keep it well inside X (check-spec warns otherwise)

[params]                    # constants used in f and g, e.g.  m = 0.5

# [defs]                    # named expressions of the states used in f and g, e.g.
# D = "m + M * sin(theta)^2"  (tables take every key below them: keep them last)
"#,
        states = list(states),
        inputs = list(inputs),
        f = zeros_n,
        g = g_cols.join(", "),
        x_lb = ones(n, -1.0),
        x_ub = ones(n, 1.0),
        u_lb = ones(m, -1.0),
        u_ub = ones(m, 1.0),
        x_eq = ones(n, 0.0),
        u_eq = ones(m, 0.0),
    )
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    symbolic::names::check_system_name(&args.name).map_err(|e| anyhow::anyhow!("NAME: {e}"))?;
    symbolic::names::check_state_input_names(&args.states, &args.inputs)
        .map_err(|(field, e)| anyhow::anyhow!("--{field}: {e}"))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}.toml", args.name)));
    anyhow::ensure!(
        args.force || !out.exists(),
        "{} exists (use --force to overwrite)",
        out.display()
    );
    let text = skeleton(&args.name, &args.states, &args.inputs);
    koopcert_io::write_atomic(&out, text.as_bytes())?;
    println!(
        "wrote {}: fill in f and g (and X, U, u_bar, r), then `koopcert check-spec {}`",
        out.display(),
        out.display()
    );
    Ok(())
}
