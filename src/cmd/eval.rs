//! `koopcert eval MODEL --x a,b,…`: every quantity of the certificate and of
//! the deployed controller at one state, for auditing a closed form by hand.
//!
//! Φ(x), V, a, b and u come from the in-tool controller
//! (`symbolic::controller::ControllerTapes`: the simplified IR the controller crate is
//! written from, with the runtime's elementary functions and Sontag formula,
//! so u is what the generated crate computes). ∇V and ∇ₓ(V∘Φ) are reverse-mode
//! derivatives of the model's raw IR, evaluated on tapes. When `model.json`
//! stores the spec (f and g), the true `Ẇ = ∇ₓ(V∘Φ)·(f(x) + g(x)u)` is
//! printed beside the lifted model's prediction `a + b·u`.

use std::path::PathBuf;

use anyhow::Context as _;
use emit::rust::ControllerTapes;
use symbolic::{Graph, Tape};

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The trained model (`model.json`).
    pub model: PathBuf,
    /// The state, comma-separated (n values), e.g. `--x 0.5,-0.2` or `--x=-1,0`; for a spec
    /// with an operating point, the deviation from `x_eq` (the model's coordinates).
    #[arg(long, allow_hyphen_values = true)]
    pub x: String,
    /// Evaluate the Lin–Sontag bounded law (‖u‖₂ ≤ ū) instead of Sontag's.
    #[arg(long)]
    pub saturate: bool,
    /// The law: `plant-lin-sontag`, `lin-sontag`, `plant-sontag` or `sontag`
    /// (the plant laws apply the formula to ∇W·f, ∇W·G of the plant in the
    /// model's spec; `koopcert run` ships `plant-lin-sontag` when f and g are
    /// known). Without it: the law `koopcert run` deploys for this model
    /// (`plant-lin-sontag` when its spec gives f and g, else `lin-sontag`);
    /// `lin-sontag` with --saturate.
    #[arg(long)]
    pub law: Option<String>,
    /// σ of the law, applied to (σa, σb): the law of the CLF σW. Without it:
    /// the σ `koopcert run` chose for the hold at T (the certificate's
    /// `law_scale`, the crate's `LAW_SCALE`), read from
    /// `DIR/cert/certificate.json` beside `DIR/model.json` when that
    /// certificate is of this model and law; else 1.
    #[arg(long)]
    pub law_scale: Option<f64>,
}

/// Parse `--x` against the model's state names.
fn parse_state(text: &str, states: &[String]) -> anyhow::Result<Vec<f64>> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let mut x = Vec::with_capacity(parts.len());
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p.parse().map_err(|_| {
            anyhow::anyhow!("--x: entry {} '{p}' of '{text}' is not a number", i + 1)
        })?;
        anyhow::ensure!(
            v.is_finite(),
            "--x: entry {} '{p}' of '{text}' is not finite",
            i + 1
        );
        x.push(v);
    }
    anyhow::ensure!(
        x.len() == states.len(),
        "--x: {} value{} given, the model has n = {} states ({})",
        x.len(),
        if x.len() == 1 { "" } else { "s" },
        states.len(),
        states.join(", ")
    );
    Ok(x)
}

fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:e}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (model, model_bytes) = koopcert_io::load_model(&args.model)
        .with_context(|| format!("loading {}", args.model.display()))?;
    let states = &model.system.states;
    let x = parse_state(&args.x, states)?;
    let n = states.len();

    // the model's spec and plant, read once: the default law, the operating
    // point and the true Wdot all come from it
    let with_plant = frontend::closed_loop::plant_of_model_for(&model, "the true Wdot");
    // the deployed law unless one is asked for (--saturate: the lifted Lin–Sontag)
    let law_kind = super::law_of_args(args.law.as_deref(), args.saturate, with_plant.is_ok())?;
    let ir = frontend::closed_loop::controller_ir_for(&model, law_kind)
        .context("cannot build the controller IR")?;
    let (law_scale, from) =
        super::law_scale_for_model(args.law_scale, (&args.model, &model_bytes), law_kind)?;
    if let Some(from) = from {
        eprintln!("note: {from}");
    }
    let e = ControllerTapes::new(&ir, law_kind.bounded())
        .with_law_scale(law_scale)
        .eval(&x);

    // ∇V over z, on a graph whose variables are z (so paths through other
    // components of Φ are not mixed in)
    let nz = e.z.len();
    let z_names: Vec<String> = (0..nz).map(|i| format!("z{i}")).collect();
    let mut gz = Graph::with_vars(&z_names);
    let zv = gz.vars();
    let v = model.clf.build(&mut gz, &zv);
    let grad_z_ids = gz.grad(v, &zv);
    let grad_z = Tape::new(&gz, &grad_z_ids).eval(&e.z);

    // ∇ₓ(V∘Φ) through the encoder
    let mut gx = Graph::with_vars(states);
    let xv = gx.vars();
    let phi = model.encoder.build(&mut gx, &xv);
    let w = model.clf.build(&mut gx, &phi);
    let grad_x_ids = gx.grad(w, &xv);
    let grad_x = Tape::new(&gx, &grad_x_ids).eval(&x);

    let law = match law_kind {
        symbolic::plant::ControlLaw::Sontag => "Sontag",
        symbolic::plant::ControlLaw::LinSontag => "Lin-Sontag",
        symbolic::plant::ControlLaw::PlantSontag => "plant Sontag",
        symbolic::plant::ControlLaw::PlantLinSontag => "plant Lin-Sontag",
    };
    let law = if law_scale == 1.0 {
        law.to_string()
    } else {
        format!("{law} of sigma W, sigma = {law_scale}")
    };
    let row = |label: &str, value: String| println!("{label:<28} {value}");
    row("x", list(&x));
    row("z = Phi(x)", list(&e.z));
    row("V", format!("{:e}", e.v));
    row("grad_z V", list(&grad_z));
    row("grad_x W (W = V o Phi)", list(&grad_x));
    row("a = grad V . A z", format!("{:e}", e.a));
    row("b = grad V . (Q z + q)", list(&e.b));
    if let Some((pa, pb)) = &e.plant {
        row("a_plant = grad W . f", format!("{pa:e}"));
        row("b_plant = grad W . G", list(pb));
    }
    row(&format!("u ({law})"), list(&e.u));
    if let Some(op) = with_plant
        .as_ref()
        .ok()
        .and_then(|(spec, _)| spec.operating_point.as_ref())
    {
        // the model's x and u are deviations from the spec's operating point
        let plant_x: Vec<f64> = x.iter().zip(&op.x_eq).map(|(d, e)| d + e).collect();
        let plant_u: Vec<f64> = e.u.iter().zip(&op.u_eq).map(|(d, q)| d + q).collect();
        row("x_eq + x (plant coords)", list(&plant_x));
        row("u_eq + u (plant coords)", list(&plant_u));
    }
    row(
        "Wdot lifted (a + b . u)",
        format!("{:e}", e.a + dot(&e.b, &e.u)),
    );
    match with_plant {
        Ok((_, plant)) if plant.n() == n && plant.m() == e.u.len() => {
            let xdot = plant.deriv(&x, &e.u);
            row("xdot = f(x) + g(x) u", list(&xdot));
            row("Wdot true", format!("{:e}", dot(&grad_x, &xdot)));
        }
        Ok((spec, _)) => row(
            "Wdot true",
            format!(
                "not computed: the stored spec '{}' has n = {}, m = {}, the model n = {n}, m = {}",
                spec.name,
                spec.n(),
                spec.m(),
                e.u.len()
            ),
        ),
        Err(_) if model.system.spec_toml.trim().is_empty() => row(
            "Wdot true",
            "not computed: model.json stores no spec (f and g unknown)".into(),
        ),
        Err(err) => row("Wdot true", format!("not computed: {err}")),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_states_are_clear_errors() {
        let s = vec!["theta".to_string(), "omega".to_string()];
        assert_eq!(parse_state("0.5, -1", &s).unwrap(), vec![0.5, -1.0]);
        let e = parse_state("0.5", &s).unwrap_err().to_string();
        assert!(
            e.contains("1 value given") && e.contains("theta, omega"),
            "{e}"
        );
        let e = parse_state("0.5,abc", &s).unwrap_err().to_string();
        assert!(e.contains("entry 2 'abc'"), "{e}");
        let e = parse_state("0.5,inf", &s).unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
    }
}
