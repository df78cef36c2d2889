//! Foundation tests of the frontend: specs, RK4 against analytic references,
//! data generation and the CSV format.

use frontend::data::{generate, DataError, Dataset, Trajectory};
use frontend::sim::Plant;
use frontend::spec::{
    builtin, builtin_names, load, ClfKind, ClfOrigin, Preset, SpecError, SystemSpec,
};
use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn spec(name: &str) -> SystemSpec {
    builtin(name).unwrap_or_else(|| panic!("no builtin {name}"))
}

// ---------------------------------------------------------------- specs

#[test]
fn builtins_parse_with_expected_shapes() {
    assert_eq!(
        builtin_names(),
        &["pendulum", "vanderpol", "cartpole", "cartpole_paper", "hcw"]
    );
    let dims = [
        ("pendulum", 2, 1, 0.005),
        ("vanderpol", 2, 1, 0.01),
        ("cartpole", 4, 1, 0.005),
        ("cartpole_paper", 4, 1, 0.005),
        ("hcw", 4, 2, 0.005),
    ];
    for (name, n, m, t) in dims {
        let s = spec(name);
        assert_eq!((s.name.as_str(), s.n(), s.m(), s.t), (name, n, m, t));
        let p = s.plant.as_ref().expect("built-ins give f and g");
        assert_eq!(p.f.len(), n);
        assert_eq!(p.g.len(), m);
        assert!(p.g.iter().all(|c| c.len() == n));
        assert_eq!(s.origin, format!("builtin:{name}"));
        let sum = s.summary();
        assert_eq!(sum.states, s.states);
        assert_eq!(sum.spec_toml, s.source);
        // the summary's spec text parses back to the same system
        let again = SystemSpec::from_toml_str(&sum.spec_toml, "model.json").unwrap();
        assert_eq!(again.f_infix(), s.f_infix());
        // load() finds built-ins by name
        assert_eq!(load(name).unwrap().name, name);
    }
    let p = spec("pendulum");
    assert_eq!(p.network.encoder_hidden, vec![6]);
    assert_eq!(p.network.lifted_dim, 6); // learner: N = 6 for the closed loop (pendulum.toml)
    assert_eq!(p.network.clf_kind, ClfKind::Quadratic);
    assert_eq!(p.loss.dynamics, 2.0);
    let c = spec("cartpole");
    assert_eq!(c.network.encoder_hidden, vec![16]);
    assert_eq!(c.network.lifted_dim, 6);
    assert_eq!(c.loss.recons, 1.0);
    let h = spec("hcw");
    let n = (3.986e14f64 / 6793137f64.powi(3)).sqrt();
    assert!(
        (h.params["n"] - n).abs() <= 1e-15 * n,
        "{} vs {n}",
        h.params["n"]
    );
}

const MINI: &str = r#"name = "mini"
states = ["p", "q"]
inputs = ["u"]
T = 0.01
f = ["q", "-k * sin(p)"]
g = [["0", "1"]]
x_lb = [-1, -1]
x_ub = [1, 1]
u_lb = [-3]
u_ub = [2]

[params]
k = 2.5
"#;

#[test]
fn minimal_spec_gets_defaults() {
    let s = SystemSpec::from_toml_str(MINI, "mini.toml").unwrap();
    assert_eq!(s.u_bar, 2.0, "u_bar defaults to min |U bound|");
    assert_eq!(s.r, 0.1);
    // the koopcert preset (docs/defaults.md)
    assert_eq!(s.preset, Preset::Koopcert);
    assert_eq!(s.network.encoder_hidden, vec![6]);
    assert_eq!(s.network.lifted_dim, 6);
    assert_eq!(s.network.decoder_hidden, vec![16, 16]);
    assert_eq!(s.network.clf_origin, ClfOrigin::Riccati);
    assert!(s.network.input_affine);
    assert_eq!(
        [s.loss.recons, s.loss.dynamics, s.loss.lyap, s.loss.roa],
        [1.0, 2.0, 0.01, 0.0]
    );
    assert_eq!(s.loss.level, 0.01);
    // more than 2 states: no level term (the 4-state built-ins give no alpha_level)
    for name in ["cartpole", "hcw"] {
        let b = frontend::spec::builtin(name).unwrap();
        let src = frontend::spec::builtin_source(name).unwrap();
        assert!(b.n() > 2 && !src.contains("alpha_level"), "{name}");
        assert_eq!(b.loss.level, 0.0, "{name}");
    }
    assert_eq!(s.training.epochs, 200);
    assert_eq!(s.training.learning_rate, 1e-3);
    // the paper preset, and a spec key wins over either preset
    let paper = MINI.replace("x_lb", "preset = \"paper\"\nx_lb");
    let p = SystemSpec::from_toml_str(&paper, "mini.toml").unwrap();
    assert_eq!(p.preset, Preset::Paper);
    assert_eq!(p.network.lifted_dim, 4);
    assert_eq!(p.network.clf_origin, ClfOrigin::Free);
    assert!(!p.network.input_affine);
    assert_eq!(p.loss.recons, 0.001);
    assert_eq!(p.loss.level, 0.0);
    assert_eq!(p.training.epochs, 900);
    let keyed = format!("{paper}\n[training]\nepochs = 7\n");
    assert_eq!(
        SystemSpec::from_toml_str(&keyed, "mini.toml")
            .unwrap()
            .training
            .epochs,
        7
    );
    // the preset's Riccati origin term falls back to free for the mlp CLF;
    // asked for explicitly, it is an error naming the field
    let mlp = format!("{MINI}\n[network]\nclf = \"mlp\"\n");
    let m = SystemSpec::from_toml_str(&mlp, "mini.toml").unwrap();
    assert_eq!(m.network.clf_origin, ClfOrigin::Free);
    let bad = format!("{MINI}\n[network]\nclf = \"mlp\"\nclf_origin = \"riccati\"\n");
    let e = SystemSpec::from_toml_str(&bad, "mini.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("network.clf_origin") && e.contains("quadratic"),
        "{e}"
    );
    let e = SystemSpec::from_toml_str(&MINI.replace("x_lb", "preset = \"fast\"\nx_lb"), "m.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("preset") && e.contains("\"fast\""), "{e}");
    assert_eq!(
        s.f_infix(),
        Some(vec!["q".to_string(), "-2.5 * sin(p)".to_string()])
    );
}

fn err_of(src: &str) -> String {
    SystemSpec::from_toml_str(src, "examples/x.toml")
        .unwrap_err()
        .to_string()
}

/// 1-based (line, column) of the first occurrence of `needle` in `src`.
fn pos_of(src: &str, needle: &str) -> (usize, usize) {
    let off = src.find(needle).expect("needle present");
    let before = &src[..off];
    let line = before.matches('\n').count() + 1;
    let col = off - before.rfind('\n').map_or(0, |p| p + 1) + 1;
    (line, col)
}

#[test]
fn unknown_symbol_names_field_line_and_column() {
    let src = MINI.replace("\"-k * sin(p)\"", "\"-k * sin(zeta)\"");
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "zeta");
    assert_eq!(line, 5);
    let want =
        format!("examples/x.toml: line {line}, column {col}: field `f[1]`: unknown symbol 'zeta'");
    assert!(msg.starts_with(&want), "{msg}\nwanted prefix: {want}");
    assert!(!msg.contains('\n'));

    // the same in a multi-line array and inside g
    let src = MINI.replace(
        "g = [[\"0\", \"1\"]]",
        "g = [\n  [\"0\",\n   \"1 + 2*omega\"],\n]",
    );
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "omega");
    assert!(
        msg.starts_with(&format!(
            "examples/x.toml: line {line}, column {col}: field `g[0][1]`: unknown symbol 'omega'"
        )),
        "{msg}"
    );
}

#[test]
fn input_in_f_is_rejected_with_reason() {
    let src = MINI.replace("\"-k * sin(p)\"", "\"-k * sin(p) + u\"");
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "+ u\"");
    assert!(
        msg.contains(&format!(
            "line {line}, column {}: field `f[1]`: input 'u' may not appear",
            col + 2
        )),
        "{msg}"
    );
}

#[test]
fn malformed_toml_names_position() {
    let src = MINI.replace("T = 0.01", "T = = 0.01");
    let msg = err_of(&src);
    assert!(msg.starts_with("examples/x.toml: line 4, column "), "{msg}");
    assert!(msg.contains("malformed TOML"), "{msg}");
    assert!(!msg.contains('\n'), "one line: {msg}");

    let src = MINI.replace("x_ub = [1, 1]", "x_ub = [1, 1");
    let msg = err_of(&src);
    assert!(
        msg.contains("malformed TOML") && msg.contains("line "),
        "{msg}"
    );

    // a bad expression (not a TOML error) names the field and the column inside the file
    let src = MINI.replace("\"-k * sin(p)\"", "\"-k * (sin(p)\"");
    let msg = err_of(&src);
    let (line, _) = pos_of(&src, "-k * (");
    assert!(
        msg.contains(&format!("line {line}, column "))
            && msg.contains("field `f[1]`: expected ')'"),
        "{msg}"
    );
}

#[test]
fn wrong_dimensions_name_the_field() {
    let src = MINI.replace(
        "f = [\"q\", \"-k * sin(p)\"]",
        "f = [\"q\", \"-k * sin(p)\", \"p\"]",
    );
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "[\"q\"");
    assert_eq!(
        msg,
        format!("examples/x.toml: line {line}, column {col}: field `f`: expected 2 entries (one per state), found 3")
    );

    let src = MINI.replace("x_lb = [-1, -1]", "x_lb = [-1, -1, -1]");
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "[-1, -1, -1]");
    assert_eq!(
        msg,
        format!("examples/x.toml: line {line}, column {col}: field `x_lb`: expected 2 entries (one per state), found 3")
    );

    let src = MINI.replace("g = [[\"0\", \"1\"]]", "g = [[\"1\"]]");
    let msg = err_of(&src);
    assert!(
        msg.contains("field `g[0]`: expected 2 entries (one per state), found 1"),
        "{msg}"
    );

    let src = MINI.replace("u_ub = [2]", "u_ub = [2, 2]");
    assert!(err_of(&src).contains("field `u_ub`: expected 1 entry (one per input), found 2"));
}

#[test]
fn other_field_errors() {
    let src = format!("{MINI}\n[network]\nlifted_dimm = 4\n");
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "lifted_dimm");
    assert!(
        msg.starts_with(&format!(
            "examples/x.toml: line {line}, column {col}: field `network.lifted_dimm`: unknown key `lifted_dimm` in [network]"
        )),
        "{msg}"
    );
    let msg = err_of(&format!("colour = 3\n{MINI}"));
    assert!(
        msg.contains("line 1, column 1: field `colour`: unknown key"),
        "{msg}"
    );
    let msg = err_of(&MINI.replace("T = 0.01\n", ""));
    assert!(msg.contains("field `T`: missing"), "{msg}");
    let msg = err_of(&MINI.replace("T = 0.01", "T = \"fast\""));
    assert!(
        msg.contains("line 4, column 5: field `T`: expected a number, found string"),
        "{msg}"
    );
    let msg = err_of(&MINI.replace("x_ub = [1, 1]", "x_ub = [1, -2]"));
    assert!(msg.contains("field `x_ub[1]`"), "{msg}");
    let src = format!("{MINI}\n[loss]\ndyn_weight = \"inverse\"\n");
    let msg = err_of(&src);
    let (line, col) = pos_of(&src, "\"inverse\"");
    assert!(
        msg.contains(&format!(
            "line {line}, column {col}: field `loss.dyn_weight`: expected \"uniform\" or \"relative\", found \"inverse\""
        )),
        "{msg}"
    );
    let msg = err_of(&format!("closed_loop_horizon = -4\n{MINI}"));
    assert!(
        msg.contains("line 1, column 23: field `closed_loop_horizon`: must be a positive number of seconds, found -4"),
        "{msg}"
    );
    let msg = err_of(&format!("{MINI}\n[loss]\ndyn_steps = 0\n"));
    assert!(msg.contains("field `loss.dyn_steps`"), "{msg}");
    let msg = err_of(&format!("{MINI}\n[network]\ninput_affine = 1\n"));
    assert!(msg.contains("field `network.input_affine`"), "{msg}");
    let ok = SystemSpec::from_toml_str(
        &format!("{MINI}\n[network]\ninput_affine = true\n[loss]\ndyn_steps = 5\ndyn_weight = \"relative\"\n"),
        "examples/x.toml",
    )
    .expect("valid");
    assert!(ok.network.input_affine && ok.loss.dyn_relative);
    assert_eq!(ok.closed_loop_horizon, 4000.0 * ok.t);
    assert_eq!(ok.loss.dyn_steps, 5);
    let msg = err_of(&format!("{MINI}\n[network]\nclf = \"cubic\"\n"));
    assert!(
        msg.contains("field `network.clf`: expected \"quadratic\" or \"mlp\""),
        "{msg}"
    );
    let msg = err_of(&MINI.replace("k = 2.5", "k = \"2 * j\"\nj = \"k + 1\""));
    assert!(msg.contains("circular definition"), "{msg}");
    let msg = err_of(&MINI.replace("states = [\"p\", \"q\"]", "states = [\"p\", \"p\"]"));
    assert!(
        msg.contains("field `states[1]`: name 'p' is used twice"),
        "{msg}"
    );
    // a file that does not exist, through load()
    let e = load("no/such/file.toml").unwrap_err();
    assert!(matches!(e, SpecError::NotFound { .. }));
    assert!(e.to_string().contains("no/such/file.toml"), "{e}");
}

#[test]
fn params_may_be_expressions_over_params() {
    let s =
        SystemSpec::from_toml_str(&MINI.replace("k = 2.5", "k = \"c^2 / 4\"\nc = 3"), "t").unwrap();
    assert_eq!(s.params["k"], 2.25);
}

// ---------------------------------------------------------------- plant derivatives vs hand-written formulas

#[test]
fn derivatives_match_hand_written_dynamics() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let cp = Plant::new(spec("cartpole_paper").plant.as_ref().unwrap());
    let up = Plant::new(spec("cartpole").plant.as_ref().unwrap());
    let pend = Plant::new(spec("pendulum").plant.as_ref().unwrap());
    let vdp = Plant::new(spec("vanderpol").plant.as_ref().unwrap());
    for _ in 0..200 {
        let x: Vec<f64> = (0..4).map(|_| rng.random_range(-2.0..2.0)).collect();
        let u: f64 = rng.random_range(-5.0..5.0);
        let (mc, mp, l, g) = (4.0, 1.0, 1.0, 9.81);
        let (th, td) = (x[1], x[3]);
        let den = mc + mp * th.sin().powi(2);
        let xdd = (u + mp * th.sin() * (l * td * td - g * th.cos())) / den;
        let tdd = (u * th.cos() + mp * l * td * td * th.cos() * th.sin()
            - (mc + mp) * g * th.sin())
            / (l * den);
        // upright, theta from upright (consistent conventions)
        let xdd_up = (u + mp * th.sin() * (l * td * td - g * th.cos())) / den;
        let tdd_up = (-u * th.cos() - mp * l * td * td * th.sin() * th.cos()
            + (mc + mp) * g * th.sin())
            / (l * den);
        let d = up.deriv(&x, &[u]);
        let want = [x[2], x[3], xdd_up, tdd_up];
        for j in 0..4 {
            assert!(
                (d[j] - want[j]).abs() <= 1e-12 * (1.0 + want[j].abs()),
                "cartpole (upright) {j}: {} vs {}",
                d[j],
                want[j]
            );
        }
        let d = cp.deriv(&x, &[u]);
        let want = [x[2], x[3], xdd, tdd];
        for j in 0..4 {
            assert!(
                (d[j] - want[j]).abs() <= 1e-12 * (1.0 + want[j].abs()),
                "cartpole_paper {j}: {} vs {}",
                d[j],
                want[j]
            );
        }
        let d = pend.deriv(&x[..2], &[u]);
        let want = [x[1], -(0.15 * 9.81 / 2.0) * x[0].sin() + u];
        assert!((d[0] - want[0]).abs() < 1e-14 && (d[1] - want[1]).abs() < 1e-12);
        let d = vdp.deriv(&x[..2], &[u]);
        let want = [x[1], (1.0 - x[0] * x[0]) * x[1] - x[0] + u];
        assert!((d[0] - want[0]).abs() < 1e-14 && (d[1] - want[1]).abs() < 1e-12);
    }
}

// ---------------------------------------------------------------- RK4 vs matrix exponential (HCW)

/// Exact ZOH discretisation of the HCW model: exp([A B; 0 0] T).
fn hcw_exact(nn: f64, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut m = DMatrix::<f64>::zeros(6, 6);
    m[(0, 2)] = 1.0;
    m[(1, 3)] = 1.0;
    m[(2, 0)] = 3.0 * nn * nn;
    m[(2, 3)] = 2.0 * nn;
    m[(3, 2)] = -2.0 * nn;
    m[(2, 4)] = 1.0;
    m[(3, 5)] = 1.0;
    let e = (m * t).exp();
    (
        e.view((0, 0), (4, 4)).into_owned(),
        e.view((0, 4), (4, 2)).into_owned(),
    )
}

/// Max over the coarse grid of the relative error of RK4 (each coarse
/// interval split into `sub` steps, input held) against the exact solution.
fn hcw_error(
    plant: &Plant,
    nn: f64,
    coarse: f64,
    intervals: usize,
    sub: usize,
    x0: &[f64],
    us: &[Vec<f64>],
) -> f64 {
    let (phi, gam) = hcw_exact(nn, coarse);
    let mut exact = nalgebra::DVector::from_column_slice(x0);
    let mut x = x0.to_vec();
    let dt = coarse / sub as f64;
    let mut worst = 0.0f64;
    let mut scale = 0.0f64;
    for u in us.iter().take(intervals) {
        for _ in 0..sub {
            x = plant.step(&x, u, dt);
        }
        exact = &phi * &exact + &gam * nalgebra::DVector::from_column_slice(u);
        scale = scale.max(exact.amax());
        let diff = (0..4).map(|j| (x[j] - exact[j]).abs()).fold(0.0, f64::max);
        worst = worst.max(diff);
    }
    worst / scale
}

#[test]
fn rk4_matches_hcw_matrix_exponential_with_fourth_order_convergence() {
    let s = spec("hcw");
    let nn = s.params["n"];
    let plant = Plant::new(s.plant.as_ref().unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x0 = [5.0, -3.0, 0.4, -0.2];
    let us: Vec<Vec<f64>> = (0..20)
        .map(|_| vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
        .collect();
    // T = 100 s, 50 s, 25 s over 2000 s (n·T up to 0.11): large enough that
    // the RK4 error is far above rounding, so the order is visible.
    let e: Vec<f64> = [1, 2, 4]
        .iter()
        .map(|&sub| hcw_error(&plant, nn, 100.0, 20, sub, &x0, &us))
        .collect();
    let (r1, r2) = (e[0] / e[1], e[1] / e[2]);
    eprintln!("HCW RK4 relative errors at T = 100, 50, 25 s: {e:?}; ratios {r1:.2}, {r2:.2}");
    assert!(e[0] < 1e-4, "{e:?}");
    assert!(r1 > 10.0 && r1 < 22.0, "ratio {r1} not ≈ 16");
    assert!(r2 > 10.0 && r2 < 22.0, "ratio {r2} not ≈ 16");
    // at the benchmark's T = 0.005 s, 2000 steps (10 s): error at rounding level
    let e_bench = hcw_error(
        &plant,
        nn,
        0.005,
        2000,
        1,
        &x0,
        &vec![vec![0.3, -0.7]; 2000],
    );
    eprintln!("HCW RK4 relative error at T = 0.005 s over 2000 steps: {e_bench:e}");
    assert!(e_bench < 1e-12, "{e_bench}");
}

// ---------------------------------------------------------------- pendulum energy

#[test]
fn unforced_pendulum_energy_drift_is_bounded() {
    let s = spec("pendulum");
    let plant = Plant::new(s.plant.as_ref().unwrap());
    let k = s.params["m"] * s.params["g"] / s.params["l"];
    let energy = |x: &[f64]| 0.5 * x[1] * x[1] + k * (1.0 - x[0].cos());
    // start at the corner of X; 20 000 steps of T = 0.005 s = 100 s ≈ 14 periods
    let x0 = [1.0, 1.0];
    let e0 = energy(&x0);
    let traj = plant.simulate(&x0, &vec![vec![0.0]; 20_000], s.t);
    let drift = traj
        .iter()
        .map(|x| (energy(x) - e0).abs() / e0)
        .fold(0.0, f64::max);
    eprintln!("pendulum: max relative energy drift over 100 s at T = 0.005: {drift:e}");
    // stated bound: relative drift below 1e-10 over 100 s
    assert!(drift < 1e-10, "{drift}");
    assert!(
        drift > 0.0,
        "RK4 is not exactly conservative; a zero drift means nothing was simulated"
    );
    // and it moved: the angle changed sign (a swing happened)
    assert!(traj.iter().any(|x| x[0] < -0.5));
}

#[test]
fn simulate_equals_repeated_steps() {
    let s = spec("vanderpol");
    let plant = Plant::new(s.plant.as_ref().unwrap());
    let us: Vec<Vec<f64>> = (0..50)
        .map(|k| vec![(k as f64 * 0.3).sin() * 5.0])
        .collect();
    let traj = plant.simulate(&[1.0, -2.0], &us, s.t);
    assert_eq!(traj.len(), 51);
    let mut x = vec![1.0, -2.0];
    for (k, u) in us.iter().enumerate() {
        x = plant.step(&x, u, s.t);
        assert_eq!(x, traj[k + 1]);
    }
}

// ---------------------------------------------------------------- data

#[test]
fn generated_data_is_in_the_boxes_and_follows_the_plant() {
    let s = spec("hcw");
    let d = generate(&s, 5, 30, 99).unwrap();
    assert_eq!(
        (d.n, d.m, d.trajectories.len(), d.num_pairs()),
        (4, 2, 5, 150)
    );
    assert_eq!(d.pairs().count(), 150);
    let plant = Plant::new(s.plant.as_ref().unwrap());
    for t in &d.trajectories {
        assert_eq!(t.states.len(), 31);
        for j in 0..4 {
            assert!(t.states[0][j] >= s.x_lb[j] && t.states[0][j] <= s.x_ub[j]);
        }
        for u in &t.inputs {
            for (i, ui) in u.iter().enumerate() {
                assert!(*ui >= s.u_lb[i] && *ui <= s.u_ub[i]);
            }
        }
    }
    for (x, u, y) in d.pairs() {
        assert_eq!(plant.step(x, u, s.t), y);
    }
    // x0 are spread over X, not constant
    let first: Vec<f64> = d.trajectories.iter().map(|t| t.states[0][0]).collect();
    assert!(first.windows(2).all(|w| w[0] != w[1]));
}

#[test]
fn generated_trajectories_end_where_they_leave_ten_times_x() {
    // x' = x^2 + u blows up in finite time from x0 > 0 (at t = 1/x0 without
    // input): every state kept stays within 10·X, and the cut comes right
    // before the state that would have left it
    let src = "name = \"blowup\"\nstates = [\"x\"]\ninputs = [\"u\"]\nT = 0.05\n\
               f = [\"x^2\"]\ng = [[\"1\"]]\nx_lb = [-1]\nx_ub = [1]\nu_lb = [-1e-9]\nu_ub = [1e-9]\n";
    let s = SystemSpec::from_toml_str(src, "blowup.toml").unwrap();
    let d = generate(&s, 40, 100, 3).unwrap();
    let plant = Plant::new(s.plant.as_ref().unwrap());
    let mut cut = 0;
    for t in &d.trajectories {
        assert!(
            t.states.iter().all(|x| x[0].abs() <= 10.0),
            "{:?}",
            t.states
        );
        if t.states.len() < 101 {
            cut += 1;
            let last = t.states.last().unwrap();
            for u in [-1e-9, 1e-9] {
                let next = plant.step(last, &[u], s.t);
                assert!(
                    next[0].is_nan() || next[0].abs() > 10.0,
                    "cut early at {last:?} -> {next:?}"
                );
            }
        }
    }
    // starts above 1/5 blow up within the 5 s horizon; those below 0 decay
    assert!((10..40).contains(&cut), "{cut} of 40 cut");
}

#[test]
fn csv_round_trip_is_bit_exact_and_seeded_bytes_repeat() {
    let dir = tempfile::tempdir().unwrap();
    let s = spec("cartpole");
    let mut d = generate(&s, 4, 25, 5).unwrap();
    // awkward values survive too
    d.trajectories[0].states[0][0] = -0.0;
    d.trajectories[0].states[1][1] = 1e-310;
    d.trajectories[0].inputs[0][0] = 0.1 + 0.2;
    let p = dir.path().join("data.csv");
    d.write_csv(&p).unwrap();
    let back = Dataset::read_csv(&p, 4, 1).unwrap();
    assert_eq!(format!("{back:?}"), format!("{d:?}"));
    assert_eq!(back, d);
    assert!(back.trajectories[0].states[0][0].is_sign_negative());
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.starts_with("traj,x1,x2,x3,x4,u1\n"), "{}", &text[..40]);
    assert_eq!(text.lines().count(), 1 + 4 * 26);

    // same seed -> same bytes; another seed -> other bytes
    let (a, b, c) = (
        dir.path().join("a.csv"),
        dir.path().join("b.csv"),
        dir.path().join("c.csv"),
    );
    generate(&s, 3, 10, 42).unwrap().write_csv(&a).unwrap();
    generate(&s, 3, 10, 42).unwrap().write_csv(&b).unwrap();
    generate(&s, 3, 10, 43).unwrap().write_csv(&c).unwrap();
    let (a, b, c) = (
        std::fs::read(a).unwrap(),
        std::fs::read(b).unwrap(),
        std::fs::read(c).unwrap(),
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
    // no temp files left behind
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

const GOOD_CSV: &str =
    "traj,x1,x2,u1\n0,1,2,0.5\n0,1.1,2.1,0.25\n0,1.2,2.2,0\n7,0,0,1\n7,0.5,0.5,0\n";

fn csv_err(text: &str) -> String {
    match Dataset::from_csv_str(text, "d.csv", 2, 1) {
        Ok(d) => panic!("accepted: {d:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn csv_reader_semantics() {
    let d = Dataset::from_csv_str(GOOD_CSV, "d.csv", 2, 1).unwrap();
    assert_eq!(d.trajectories.len(), 2);
    assert_eq!(
        d.trajectories[0],
        Trajectory {
            states: vec![vec![1.0, 2.0], vec![1.1, 2.1], vec![1.2, 2.2]],
            inputs: vec![vec![0.5], vec![0.25]]
        }
    );
    assert_eq!(d.num_pairs(), 3);
    // CRLF line endings and a trailing blank line are fine
    let crlf = GOOD_CSV.replace('\n', "\r\n") + "\r\n";
    assert_eq!(Dataset::from_csv_str(&crlf, "d.csv", 2, 1).unwrap(), d);
}

#[test]
fn csv_nan_rejected_with_row_number() {
    // the NaN is on the 4th line: row 4 (header = row 1)
    let text = GOOD_CSV.replace("0,1.2,2.2,0", "0,1.2,NaN,0");
    let msg = csv_err(&text);
    assert_eq!(
        msg,
        "d.csv: row 4, column 3 (`x2`): value NaN is not finite"
    );
    let msg = csv_err(&GOOD_CSV.replace("7,0,0,1", "7,0,inf,1"));
    assert!(
        msg.starts_with("d.csv: row 5, column 3 (`x2`): value inf is not finite"),
        "{msg}"
    );
    let msg = csv_err(&GOOD_CSV.replace("7,0,0,1", "7,0,0,abc"));
    assert!(
        msg.starts_with("d.csv: row 5, column 4 (`u1`): cannot read 'abc'"),
        "{msg}"
    );
    // and through a file
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.csv");
    std::fs::write(&p, &text).unwrap();
    let e = Dataset::read_csv(&p, 2, 1).unwrap_err();
    assert!(
        matches!(
            e,
            DataError::Csv {
                row: 4,
                column: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("bad.csv: row 4"), "{e}");
}

#[test]
fn csv_structure_errors() {
    let msg = csv_err(&format!("{GOOD_CSV}0,3,3,0\n0,4,4,0\n"));
    assert!(
        msg.starts_with(
            "d.csv: row 7, column 1 (`traj`): trajectory '0' (first seen at row 2) reappears"
        ),
        "{msg}"
    );
    let msg = csv_err(&format!("{GOOD_CSV}9,1,1,1\n"));
    assert!(
        msg.contains("row 7: trajectory '9' has only 1 row(s)"),
        "{msg}"
    );
    let msg = csv_err(&GOOD_CSV.replace("traj,x1,x2,u1", "traj,x1,u1"));
    assert!(
        msg.contains("row 1: header has 3 columns, expected 4 (`traj,x1,x2,u1`"),
        "{msg}"
    );
    let msg = csv_err(&GOOD_CSV.replace("traj,x1,x2,u1", "traj,x1,theta,u1"));
    assert_eq!(
        msg,
        "d.csv: row 1, column 3 (`x2`): header is `theta`, expected `x2`"
    );
    let msg = csv_err(&GOOD_CSV.replace("0,1.1,2.1,0.25", "0,1.1,2.1"));
    assert!(msg.contains("row 3: 3 columns, expected 4"), "{msg}");
    assert!(csv_err("traj,x1,x2,u1\n").contains("no data rows"));
    assert!(csv_err("").contains("empty file"));
}

#[test]
fn split_is_by_trajectory_seeded_and_disjoint() {
    let s = spec("pendulum");
    let d = generate(&s, 20, 5, 1).unwrap();
    let (tr, ho) = d.split(0.25, 3);
    assert_eq!((tr.trajectories.len(), ho.trajectories.len()), (15, 5));
    let (tr2, ho2) = d.split(0.25, 3);
    assert_eq!((tr, ho.clone()), (tr2, ho2));
    let (_, ho3) = d.split(0.25, 4);
    assert_ne!(ho, ho3, "another seed holds out other trajectories");
    let (tr, ho) = d.split(0.25, 3);
    for t in &ho.trajectories {
        assert!(!tr.trajectories.contains(t));
        assert!(d.trajectories.contains(t));
    }
    assert_eq!(d.split(0.0, 1).1.trajectories.len(), 0);
}

#[test]
fn write_refuses_non_finite_data() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = generate(&spec("pendulum"), 2, 3, 1).unwrap();
    d.trajectories[1].states[2][0] = f64::NAN;
    let e = d.write_csv(&dir.path().join("x.csv")).unwrap_err();
    assert!(e.to_string().contains("trajectory 1, state 2"), "{e}");
}
