//! Standalone Rust controller crates from the simplified IR.
//!
//! The writer prints the controller of a compiled artifact
//! ([`symbolic::artifact::CompiledArtifact`], [`generate_from_artifact`]):
//! `z = Φ(x)` over the states and `[V, a, b_1..b_m]` over the lifted
//! variables ([`symbolic::controller::ControllerIr`], one egg run). Every DAG
//! node is printed once, in children-first order; the conditions the prover
//! proves are these same expressions composed (`symbolic::artifact`), so the
//! shipped code is the verified expression, node for node.
//!
//! The generated crate has no dependencies: the helper routines of
//! `koopcert-runtime` (Sontag's formula, elementary functions for `no_std`)
//! are copied in verbatim as `src/runtime.rs`. Code goes through `quote!` →
//! `syn::File` → `prettyplease::unparse`, so the text is formatted and the
//! bytes are deterministic (the simplifier runs under iteration and node
//! limits only: its wall-clock limit is set out of reach, see
//! [`deterministic_limits`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::escape::{md_cell_code, md_code, text_line};
use proc_macro2::{Literal, Span, TokenStream};
use quote::{format_ident, quote};
use symbolic::artifact::CompiledArtifact;
use symbolic::model::Model;
use symbolic::{Graph, Id, Op, Tape};

/// The controller IR and its evaluator live in [`symbolic::controller`]; they
/// are re-exported here for the writer's callers.
pub use symbolic::controller::{
    deterministic_limits, eval_tape, sontag_into, ControlEval, ControllerIr, ControllerTapes,
    MathLib, SlotTape, TapeScratch,
};

/// The helper routines copied into every generated crate (`src/runtime.rs`).
pub const RUNTIME_SOURCE: &str = runtime::HELPERS_SOURCE;

/// Errors of the Rust writer.
#[derive(Debug, thiserror::Error)]
pub enum EmitError {
    /// The model's shapes do not fit.
    #[error("model: {0}")]
    Shape(#[from] symbolic::nn::ShapeError),
    /// The generated tokens did not parse as a Rust file (a writer bug).
    #[error("generated {file} does not parse: {detail}")]
    Parse {
        /// Which file.
        file: String,
        /// The syn error.
        detail: String,
    },
    /// The `toml` serializer refused the manifest (a writer bug).
    #[error("generated Cargo.toml: {0}")]
    Toml(String),
    /// Writing a file failed (the error names it).
    #[error("writing {0}")]
    Io(#[from] koopcert_io::IoError),
}

/// Options of the writer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EmitOptions {
    /// Use the Lin–Sontag bounded formula (`‖u‖₂ < ū`) instead of Sontag's.
    pub saturate: bool,
    /// Markdown lines summarising the certificate, put into the README as
    /// they are (the caller escapes the text it quotes, see [`crate::escape`]).
    pub certificate_summary: Option<String>,
    /// Where the model came from (printed, escaped, in the `@generated` header).
    pub source_name: String,
    /// The operating point the model's states and inputs are deviations
    /// from (the spec's `x_eq`, `u_eq`); `None`: the origin. With one, the
    /// crate also has `STATE_EQ`, `INPUT_EQ` and `control_plant`, the
    /// feedback in the plant's own coordinates.
    pub operating_point: Option<symbolic::plant::OperatingPoint>,
    /// σ of the deployed law (`Some(σ)`: the formula on `(σa, σb)`, the law
    /// of the CLF `σW`, with the crate constant `LAW_SCALE`); `None`: the
    /// formula on `(a, b)` itself (σ = 1, and no constant).
    pub law_scale: Option<f64>,
}

/// A generated crate: relative paths and their contents, in a fixed order.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedCrate {
    /// The package name (`<system>-controller`).
    pub package: String,
    /// The library name (`<system>_controller`).
    pub lib_name: String,
    /// `(relative path, text)`.
    pub files: Vec<(PathBuf, String)>,
}

impl GeneratedCrate {
    /// The text of `path` (e.g. `src/lib.rs`).
    pub fn file(&self, path: &str) -> Option<&str> {
        self.files
            .iter()
            .find(|(p, _)| p == Path::new(path))
            .map(|(_, s)| s.as_str())
    }

    /// Write every file under `dir` (created if needed), each atomically
    /// (temporary file + rename).
    pub fn write_to(&self, dir: &Path) -> Result<(), EmitError> {
        for (rel, text) in &self.files {
            let path = dir.join(rel);
            koopcert_io::write_atomic(&path, text.as_bytes())?;
        }
        Ok(())
    }
}

/// Crate-name stem from a system name: lowercase ASCII letters, digits and `_`.
fn name_stem(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert_str(0, "sys_");
    }
    s
}

/// The generated crate's `Cargo.toml`, as a typed value: the file has exactly
/// these keys, and every string in it is written by the `toml` serializer
/// (outside text is never formatted into TOML by hand).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CargoManifest {
    /// `[package]`.
    pub package: CargoPackage,
    /// `[lib]`.
    pub lib: CargoLib,
    /// `[dependencies]`: always empty (the crate has none).
    pub dependencies: std::collections::BTreeMap<String, String>,
    /// `[workspace]`: empty, a workspace of its own, so the crate builds
    /// wherever it is put.
    pub workspace: std::collections::BTreeMap<String, String>,
}

/// `[package]` of a [`CargoManifest`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CargoPackage {
    /// `<stem>-controller`.
    pub name: String,
    /// `0.1.0`.
    pub version: String,
    /// `2021`.
    pub edition: String,
    /// `false`.
    pub publish: bool,
    /// Names the system.
    pub description: String,
}

/// `[lib]` of a [`CargoManifest`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CargoLib {
    /// `<stem>_controller`.
    pub name: String,
    /// `src/lib.rs`.
    pub path: String,
}

/// The text of `Cargo.toml` for `package` / `lib_name`, describing `system`.
fn cargo_toml(package: &str, lib_name: &str, system: &str) -> Result<String, EmitError> {
    let manifest = CargoManifest {
        package: CargoPackage {
            name: package.into(),
            version: "0.1.0".into(),
            edition: "2021".into(),
            publish: false,
            // on one line (cargo shows it as a summary); TOML quoting is the serializer's
            description: format!(
                "Sontag controller for the `{}` system, generated by koopcert",
                text_line(system)
            ),
        },
        lib: CargoLib {
            name: lib_name.into(),
            path: "src/lib.rs".into(),
        },
        dependencies: Default::default(),
        workspace: Default::default(),
    };
    let body = toml::to_string(&manifest).map_err(|e| EmitError::Toml(e.to_string()))?;
    // the header holds only our own text: no outside text escapes the serializer
    Ok(format!(
        "# @generated by koopcert {}: do not edit.\n\
         # The empty [workspace] makes the crate a workspace of its own, so it builds wherever it is put.\n{body}",
        env!("CARGO_PKG_VERSION")
    ))
}

/// Generate the controller crate of a model (its controller IR built here;
/// no artifact hash is printed: use [`generate_from_artifact`] for a crate
/// that ships a certificate's artifact).
pub fn generate(model: &Model, opts: &EmitOptions) -> Result<GeneratedCrate, EmitError> {
    let ir = ControllerIr::build(model, &deterministic_limits())?;
    generate_from_ir(model, &ir, opts)
}

/// Generate the controller crate that prints the controller of a compiled
/// artifact, with the artifact's hash (`ARTIFACT_SHA256`).
pub fn generate_from_artifact(
    model: &Model,
    artifact: &CompiledArtifact,
    opts: &EmitOptions,
) -> Result<GeneratedCrate, EmitError> {
    generate_crate(model, &artifact.controller, Some(artifact.sha256()), opts)
}

/// Generate the controller crate from an already built [`ControllerIr`].
pub fn generate_from_ir(
    model: &Model,
    ir: &ControllerIr,
    opts: &EmitOptions,
) -> Result<GeneratedCrate, EmitError> {
    generate_crate(model, ir, None, opts)
}

fn generate_crate(
    model: &Model,
    ir: &ControllerIr,
    artifact_sha256: Option<&str>,
    opts: &EmitOptions,
) -> Result<GeneratedCrate, EmitError> {
    let stem = name_stem(&model.system.name);
    let package = format!("{}-controller", stem.replace('_', "-"));
    let lib_name = format!("{stem}_controller");
    let tapes =
        ControllerTapes::new(ir, opts.saturate).with_law_scale(opts.law_scale.unwrap_or(1.0));
    let samples = recorded_states(model, 8);
    let recorded: Vec<(Vec<f64>, ControlEval)> = samples
        .into_iter()
        .map(|x| {
            let e = tapes.eval(&x);
            (x, e)
        })
        .collect();
    let lib = lib_rs(model, ir, artifact_sha256, opts, &recorded)?;
    let cargo = cargo_toml(&package, &lib_name, &model.system.name)?;
    let readme = readme(model, ir, opts, &lib_name);
    let runtime = format!(
        "// @generated by koopcert {}: a verbatim copy of koopcert-runtime's helpers.rs.\n{RUNTIME_SOURCE}",
        env!("CARGO_PKG_VERSION")
    );
    Ok(GeneratedCrate {
        package,
        lib_name,
        files: vec![
            ("Cargo.toml".into(), cargo),
            ("README.md".into(), readme),
            ("src/lib.rs".into(), lib),
            ("src/runtime.rs".into(), runtime),
        ],
    })
}

/// Deterministic states inside X for the recorded test pairs: a Halton
/// sequence (bases 2, 3, 5, …) mapped onto the box, skipping the origin.
fn recorded_states(model: &Model, count: usize) -> Vec<Vec<f64>> {
    const PRIMES: [u32; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];
    let n = model.system.states.len();
    (1..=count as u32)
        .map(|k| {
            (0..n)
                .map(|i| {
                    let base = PRIMES[i % PRIMES.len()];
                    let (mut f, mut r, mut j) = (1.0, 0.0, k);
                    while j > 0 {
                        f /= base as f64;
                        r += f * (j % base) as f64;
                        j /= base;
                    }
                    let (lo, hi) = (model.system.x_lb[i], model.system.x_ub[i]);
                    lo + r * (hi - lo)
                })
                .collect()
        })
        .collect()
}

/// An f64 literal that reads back to exactly `v` (shortest round-trip digits).
fn lit(v: f64) -> TokenStream {
    if v.is_nan() {
        return quote!(f64::NAN);
    }
    if v.is_infinite() {
        return if v > 0.0 {
            quote!(f64::INFINITY)
        } else {
            quote!(f64::NEG_INFINITY)
        };
    }
    let mut repr = format!("{:?}", v.abs());
    if !repr.contains(['.', 'e']) {
        repr.push_str(".0");
    }
    let l = syn::LitFloat::new(&repr, Span::call_site());
    if v.is_sign_negative() {
        quote!(-#l)
    } else {
        quote!(#l)
    }
}

/// Straight-line code for `roots` of `g`: one assignment per interior node
/// in children-first order into a slot array `s` (slots are reused once a
/// value's last reader has run, so the array holds only the live values),
/// variables read as `input[i]`, constants inlined. Returns the statements
/// (starting with the slot array's declaration) and one expression per root.
///
/// Assignments into an array rather than one `let` per node: rustc
/// overflows its stack on functions with tens of thousands of nested `let`
/// scopes (measured: SIGSEGV on the cart-pole-sized model).
fn straight_line(
    g: &Graph,
    roots: &[Id],
    input: &syn::Ident,
) -> (Vec<TokenStream>, Vec<TokenStream>) {
    let tape = Tape::new(g, roots);
    let ins = tape.instrs();
    let interior = |k: usize| ins[k].op.arity() > 0;
    let children = |k: usize| {
        let i = ins[k];
        let cs = [i.a as usize, i.b as usize];
        (cs, i.op.arity())
    };
    // last reader of every instruction; outputs live to the end
    let mut last_use = vec![0usize; ins.len()];
    for k in 0..ins.len() {
        let (cs, ar) = children(k);
        for &c in &cs[..ar] {
            last_use[c] = k;
        }
    }
    for &o in tape.outputs() {
        last_use[o as usize] = usize::MAX;
    }
    let mut free: Vec<usize> = Vec::new();
    let mut n_slots = 0usize;
    let mut slot_of = vec![usize::MAX; ins.len()];
    let mut atom: Vec<Option<TokenStream>> = vec![None; ins.len()];
    let mut stmts = Vec::new();
    let mut dom = RustTokens { input };
    for k in 0..ins.len() {
        let (cs, ar) = children(k);
        let args: Vec<TokenStream> = cs[..ar]
            .iter()
            .map(|&c| atom[c].clone().expect("child before parent"))
            .collect();
        let expr = ins[k].op.apply(&mut dom, &args);
        if !interior(k) {
            // constants and inputs are inlined
            atom[k] = Some(expr);
            continue;
        }
        // children whose last reader is this node give their slots back first
        for &c in &cs[..ar] {
            if interior(c) && last_use[c] == k && slot_of[c] != usize::MAX {
                free.push(slot_of[c]);
                slot_of[c] = usize::MAX;
            }
        }
        free.sort_unstable_by(|a, b| b.cmp(a));
        free.dedup();
        let slot = free.pop().unwrap_or_else(|| {
            n_slots += 1;
            n_slots - 1
        });
        slot_of[k] = slot;
        let slot = Literal::usize_unsuffixed(slot);
        stmts.push(quote!(s[#slot] = #expr;));
        atom[k] = Some(quote!(s[#slot]));
    }
    let outs = tape
        .outputs()
        .iter()
        .map(|&o| atom[o as usize].clone().expect("root reached"))
        .collect();
    if n_slots > 0 {
        let n_slots = Literal::usize_unsuffixed(n_slots);
        stmts.insert(0, quote!(let mut s = [0.0f64; #n_slots];));
    }
    (stmts, outs)
}

/// Rust expressions of the generated crate as a domain: a value is the
/// expression's tokens; variables are `input[i]`, constants exact literals,
/// the functions the runtime's of the same name ([`Op::name`]), and the
/// internal `sign` an inline `if`/`else` block.
struct RustTokens<'a> {
    input: &'a syn::Ident,
}

impl RustTokens<'_> {
    /// `runtime::<name>(a)`.
    fn call(op: Op, a: &TokenStream) -> TokenStream {
        let f = format_ident!("{}", op.name());
        quote!(runtime::#f(#a))
    }
}

impl symbolic::Domain for RustTokens<'_> {
    type Val = TokenStream;
    fn constant(&mut self, v: f64) -> TokenStream {
        lit(v)
    }
    fn var(&mut self, i: u32) -> TokenStream {
        let (input, i) = (self.input, Literal::usize_unsuffixed(i as usize));
        quote!(#input[#i])
    }
    fn add(&mut self, a: &TokenStream, b: &TokenStream) -> TokenStream {
        quote!(#a + #b)
    }
    fn sub(&mut self, a: &TokenStream, b: &TokenStream) -> TokenStream {
        quote!(#a - #b)
    }
    fn mul(&mut self, a: &TokenStream, b: &TokenStream) -> TokenStream {
        quote!(#a * #b)
    }
    fn div(&mut self, a: &TokenStream, b: &TokenStream) -> TokenStream {
        quote!(#a / #b)
    }
    fn neg(&mut self, a: &TokenStream) -> TokenStream {
        quote!(-(#a))
    }
    fn powi(&mut self, a: &TokenStream, k: i32) -> TokenStream {
        let p = Literal::i32_unsuffixed(k);
        quote!(runtime::powi(#a, #p))
    }
    fn sqrt(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Sqrt, a)
    }
    fn abs(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Abs, a)
    }
    fn tanh(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Tanh, a)
    }
    fn sin(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Sin, a)
    }
    fn cos(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Cos, a)
    }
    fn exp(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Exp, a)
    }
    fn atan(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Atan, a)
    }
    fn log(&mut self, a: &TokenStream) -> TokenStream {
        Self::call(Op::Log, a)
    }
    fn sign(&mut self, a: &TokenStream) -> TokenStream {
        // inline comparisons, as `symbolic::op::sign_f64` (0.0 at ±0, NaN
        // for NaN; not `f64::signum`, which is ±1 at ±0)
        quote!({
            let t: f64 = #a;
            if t > 0.0 {
                1.0
            } else if t < 0.0 {
                -1.0
            } else if t == 0.0 {
                0.0
            } else {
                t
            }
        })
    }
}

fn doc(text: &str) -> TokenStream {
    quote!(#[doc = #text])
}

fn arr(vals: &[f64]) -> TokenStream {
    let items = vals.iter().map(|&v| lit(v));
    quote!([#(#items),*])
}

fn lib_rs(
    model: &Model,
    ir: &ControllerIr,
    artifact_sha256: Option<&str>,
    opts: &EmitOptions,
    recorded: &[(Vec<f64>, ControlEval)],
) -> Result<String, EmitError> {
    let (n, m, nz) = (ir.n_state(), ir.n_input(), ir.n_lifted());
    let (n_l, m_l, nz_l) = (
        Literal::usize_unsuffixed(n),
        Literal::usize_unsuffixed(m),
        Literal::usize_unsuffixed(nz),
    );
    let sys = &model.system;
    let law = if opts.saturate {
        "the Lin–Sontag bounded formula (‖u‖₂ < ū where the CLF condition holds, projected onto ‖u‖₂ ≤ ū elsewhere)"
    } else {
        "Sontag's universal formula in its stable form (unbounded)"
    };
    let mut header = String::new();
    let _ = writeln!(
        header,
        " @generated by koopcert {} from {}: do not edit.",
        env!("CARGO_PKG_VERSION"),
        md_code(&opts.source_name)
    );
    let _ = writeln!(header);
    let _ = writeln!(
        header,
        " Controller for the {} system (n = {n}, m = {m}, lifted dimension N = {nz}).",
        md_code(&sys.name)
    );
    let _ = writeln!(
        header,
        " States: {}. Inputs: {}.",
        md_list(&sys.states, md_code),
        md_list(&sys.inputs, md_code)
    );
    if ir.plant_terms.is_some() {
        let _ = writeln!(
            header,
            " `control` applies {law} to the plant's Lie derivatives of the neural CLF W = V(Φ(x)):"
        );
        let _ = writeln!(
            header,
            " a = ∇W·f(x), b_i = ∇W·g_i(x) (`plant_decrease_terms`), so dW/dt = a + b·u on the true plant."
        );
        let _ = writeln!(
            header,
            " V was learned with the lifted model z⁺ = K_d z + Σ B_i z u_i (`decrease_terms` gives its a, b)."
        );
    } else {
        let _ = writeln!(
            header,
            " `control` applies {law} to the neural CLF V of the lifted model"
        );
    }
    if ir.plant_terms.is_some() {
    } else if model.lifted.is_input_affine() {
        let _ = writeln!(
            header,
            " z⁺ = K_d z + Σ (B_i z + c_i) u_i, with a = ∇V·A z, b_i = ∇V·(Q_i z + q_i), A = (K_d − I)/T, Q_i = B_i/T, q_i = c_i/T."
        );
    } else {
        let _ = writeln!(
            header,
            " z⁺ = K_d z + Σ B_i z u_i, with a = ∇V·A z, b_i = ∇V·Q_i z, A = (K_d − I)/T, Q_i = B_i/T."
        );
    }
    let _ = writeln!(header);
    let _ = writeln!(
        header,
        " The expressions below are the egg-simplified IR that the verifier and the SMT"
    );
    let _ = writeln!(
        header,
        " writer read, printed node for node (Φ: {} → {} nodes; V, a, b: {} → {} nodes).",
        ir.phi_nodes[0], ir.phi_nodes[1], ir.terms_nodes[0], ir.terms_nodes[1]
    );
    if let Some(h) = artifact_sha256 {
        let _ = writeln!(
            header,
            " They come from the compiled artifact with SHA-256 {h} (`ARTIFACT_SHA256`), the one the certificate records."
        );
    }
    let header_docs = header.lines().map(|l| quote!(#![doc = #l]));

    let expressions = expression_items(ir);
    let artifact_const = artifact_sha256.map(|h| {
        quote! {
            /// SHA-256 of the compiled artifact these expressions were printed from
            /// (`artifact_sha256` in the certificate).
            pub const ARTIFACT_SHA256: &str = #h;
        }
    });

    let t = lit(sys.t);
    let u_bar = lit(sys.u_bar);
    let r_goal = lit(sys.r);
    let lb = arr(&sys.x_lb);
    let ub = arr(&sys.x_ub);
    let saturated = opts.saturate;
    let law_call = match (opts.saturate, opts.law_scale) {
        (true, None) => quote!(runtime::lin_sontag(a, &b, U_BAR)),
        (false, None) => quote!(runtime::sontag(a, &b)),
        (true, Some(_)) => quote!(runtime::lin_sontag_scaled(a, &b, U_BAR, LAW_SCALE)),
        (false, Some(_)) => quote!(runtime::sontag_scaled(a, &b, LAW_SCALE)),
    };
    let law_scale_const = opts.law_scale.map(|sc| {
        let sc = lit(sc);
        quote! {
            /// σ of the deployed law: `control` applies the formula to `(σa, σb)`,
            /// the law of the CLF `σW`, whose decrease set is that of W, so the
            /// certificate holds for it unchanged. koopcert chose σ for the loop
            /// under the zero-order hold at `SAMPLE_TIME` (a smaller σ, a lower gain).
            pub const LAW_SCALE: f64 = #sc;
        }
    });
    let d_control = doc(&if ir.plant_terms.is_some() {
        format!(
            " The feedback u(x): {law}, from the plant's a = ∇W·f(x) and b = ∇W·G(x), W = V(Φ(x))."
        )
    } else {
        format!(" The feedback u(x): {law}, from a = ∇V·A z and b = ∇V·Q z at z = Φ(x).")
    });
    let law_terms = if ir.plant_terms.is_some() {
        quote!(plant_decrease_terms(x))
    } else {
        quote!(decrease_terms(&lift(x)))
    };

    let operating_point = opts.operating_point.as_ref().map(|op| {
        let (x_eq, u_eq) = (arr(&op.x_eq), arr(&op.u_eq));
        quote! {
            /// The operating point's state, in the plant's own coordinates: every
            /// state this crate's functions take is a deviation `x − STATE_EQ`.
            pub const STATE_EQ: [f64; N_STATE] = #x_eq;
            /// The input that holds the operating point: `control` returns the
            /// deviation `u − INPUT_EQ`.
            pub const INPUT_EQ: [f64; N_INPUT] = #u_eq;

            /// The feedback in the plant's own coordinates:
            /// `INPUT_EQ + control(x − STATE_EQ)`.
            pub fn control_plant(x: &[f64; N_STATE]) -> [f64; N_INPUT] {
                let deviation: [f64; N_STATE] = core::array::from_fn(|i| x[i] - STATE_EQ[i]);
                let u = control(&deviation);
                core::array::from_fn(|j| u[j] + INPUT_EQ[j])
            }
        }
    });
    let operating_point_test = opts.operating_point.as_ref().map(|_| {
        quote! {
            #[test]
            fn control_plant_is_control_of_the_deviation() {
                for (x, u, _) in RECORDED.iter() {
                    let plant_x: [f64; N_STATE] = core::array::from_fn(|i| x[i] + STATE_EQ[i]);
                    let got = control_plant(&plant_x);
                    for j in 0..N_INPUT {
                        // x + STATE_EQ − STATE_EQ is x only up to rounding
                        let want = u[j] + INPUT_EQ[j];
                        assert!(runtime::abs(got[j] - want) <= 1e-6 * (1.0 + runtime::abs(want)),
                            "control_plant({:?})[{}] = {} (want {})", plant_x, j, got[j], want);
                    }
                }
            }
        }
    });

    let rec_x = recorded.iter().map(|(x, _)| arr(x));
    let rec_u = recorded.iter().map(|(_, e)| arr(&e.u));
    let rec_v = recorded.iter().map(|(_, e)| lit(e.v));
    let k = Literal::usize_unsuffixed(recorded.len());

    let tokens = quote! {
        #(#header_docs)*
        #![no_std]
        #![deny(warnings)]

        #[allow(dead_code, unused_imports, clippy::all)]
        mod runtime;

        /// Number of states n.
        pub const N_STATE: usize = #n_l;
        /// Number of inputs m.
        pub const N_INPUT: usize = #m_l;
        /// Lifted dimension N.
        pub const N_LIFTED: usize = #nz_l;
        /// Sample time T of the model (seconds).
        pub const SAMPLE_TIME: f64 = #t;
        /// The input bound ū the CLF condition was stated for (‖u‖₂ ≤ ū).
        pub const U_BAR: f64 = #u_bar;
        /// Radius of the excluded ball around the origin (the goal set).
        pub const R_GOAL: f64 = #r_goal;
        /// Lower corner of the state box X.
        pub const STATE_LB: [f64; N_STATE] = #lb;
        /// Upper corner of the state box X.
        pub const STATE_UB: [f64; N_STATE] = #ub;
        /// True if `control` uses the bounded Lin–Sontag formula.
        pub const SATURATED: bool = #saturated;

        #law_scale_const

        #artifact_const

        #expressions

        /// The CLF V(Φ(x)).
        pub fn clf(x: &[f64; N_STATE]) -> f64 {
            clf_lifted(&lift(x))
        }

        #d_control
        pub fn control(x: &[f64; N_STATE]) -> [f64; N_INPUT] {
            let (a, b) = #law_terms;
            #law_call
        }

        #operating_point

        #[cfg(test)]
        mod tests {
            use super::*;

            /// States, controls and CLF values recorded by koopcert's in-tool evaluator.
            const RECORDED: [([f64; N_STATE], [f64; N_INPUT], f64); #k] = [
                #((#rec_x, #rec_u, #rec_v)),*
            ];

            fn close(got: f64, want: f64) -> bool {
                runtime::abs(got - want) <= 1e-12 * runtime::abs(want) + 1e-300
            }

            #[test]
            fn matches_recorded_pairs() {
                for (x, u, v) in RECORDED.iter() {
                    let got = control(x);
                    for i in 0..N_INPUT {
                        assert!(close(got[i], u[i]), "control({:?})[{}] = {} (recorded {})", x, i, got[i], u[i]);
                    }
                    assert!(close(clf(x), *v), "clf({:?}) = {} (recorded {})", x, clf(x), v);
                }
            }

            #operating_point_test

            #[test]
            fn origin_is_an_equilibrium_of_the_lifting() {
                let z = lift(&[0.0; N_STATE]);
                for zi in z.iter() {
                    assert!(runtime::abs(*zi) <= 1e-15);
                }
                assert!(runtime::abs(clf(&[0.0; N_STATE])) <= 1e-15);
            }
        }
    };
    let file: syn::File = syn::parse2(tokens).map_err(|e| EmitError::Parse {
        file: "src/lib.rs".into(),
        detail: e.to_string(),
    })?;
    Ok(prettyplease::unparse(&file))
}

/// The three functions that print the artifact's controller expressions
/// (`lift`, `clf_lifted`, `decrease_terms`), as they appear in `src/lib.rs`.
fn expression_items(ir: &ControllerIr) -> TokenStream {
    let x = format_ident!("x");
    let z = format_ident!("z");
    let (phi_stmts, phi_outs) = straight_line(&ir.phi_graph, &ir.phi, &x);
    let (v_stmts, v_out) = straight_line(&ir.terms_graph, &[ir.v], &z);
    let mut ab_roots = vec![ir.a];
    ab_roots.extend(&ir.b);
    let (ab_stmts, ab_outs) = straight_line(&ir.terms_graph, &ab_roots, &z);
    let v_out = &v_out[0];
    let a_out = &ab_outs[0];
    let b_outs = &ab_outs[1..];
    let plant_fn = ir.plant_terms.as_ref().map(|p| {
        let mut roots = vec![p.alpha];
        roots.extend(&p.beta);
        let (stmts, outs) = straight_line(&p.graph, &roots, &x);
        let (alpha, beta) = (&outs[0], &outs[1..]);
        quote! {
            /// The plant's Lie derivatives of W = V(Φ(x)), (∇W·f(x), ∇W·G(x)):
            /// the inputs of the formula that `control` applies.
            pub fn plant_decrease_terms(x: &[f64; N_STATE]) -> (f64, [f64; N_INPUT]) {
                #(#stmts)*
                (#alpha, [#(#beta),*])
            }
        }
    });
    quote! {
        /// The Koopman lifting z = Φ(x) = E(s ⊙ x) − E(0).
        pub fn lift(x: &[f64; N_STATE]) -> [f64; N_LIFTED] {
            #(#phi_stmts)*
            [#(#phi_outs),*]
        }

        /// The CLF V over the lifted coordinates.
        pub fn clf_lifted(z: &[f64; N_LIFTED]) -> f64 {
            #(#v_stmts)*
            #v_out
        }

        /// The decrease terms (a, b) of V̇ = a + b·u along the lifted model.
        pub fn decrease_terms(z: &[f64; N_LIFTED]) -> (f64, [f64; N_INPUT]) {
            #(#ab_stmts)*
            (#a_out, [#(#b_outs),*])
        }

        #plant_fn
    }
}

/// The text of the controller's expression functions (`lift`, `clf_lifted`,
/// `decrease_terms`) exactly as `src/lib.rs` holds them: `koopcert check
/// --controller` looks for it in a shipped crate to confirm that the crate
/// prints the artifact whose hash the certificate records.
pub fn expression_source(ir: &ControllerIr) -> Result<String, EmitError> {
    let tokens = expression_items(ir);
    let file: syn::File = syn::parse2(tokens).map_err(|e| EmitError::Parse {
        file: "expressions".into(),
        detail: e.to_string(),
    })?;
    Ok(prettyplease::unparse(&file))
}

/// Names as Markdown code spans (`quote` is [`md_code`] or [`md_cell_code`]), comma-separated.
fn md_list(names: &[String], quote: fn(&str) -> String) -> String {
    names
        .iter()
        .map(|n| quote(n))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The README; `opts.certificate_summary` is Markdown from the caller, who
/// escapes what it quotes (the CLI's `certificate_markdown`).
fn readme(model: &Model, ir: &ControllerIr, opts: &EmitOptions, lib_name: &str) -> String {
    let sys = &model.system;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<!-- @generated by koopcert {}: do not edit. -->",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        s,
        "# {}: controller for {}\n",
        md_code(lib_name),
        md_code(&sys.name)
    );
    let _ = writeln!(
        s,
        "Generated by koopcert from {} (training seed {}).",
        md_code(&opts.source_name),
        model.seed
    );
    let _ = writeln!(s, "`#![no_std]`, no allocation, no dependencies.\n");
    let _ = writeln!(s, "| item | value |\n|---|---|");
    let _ = writeln!(
        s,
        "| states (n = {}) | {} |",
        ir.n_state(),
        md_list(&sys.states, md_cell_code)
    );
    let _ = writeln!(
        s,
        "| inputs (m = {}) | {} |",
        ir.n_input(),
        md_list(&sys.inputs, md_cell_code)
    );
    let _ = writeln!(s, "| lifted dimension N | {} |", ir.n_lifted());
    let _ = writeln!(s, "| sample time T | {} s |", sys.t);
    let box_ = sys
        .x_lb
        .iter()
        .zip(&sys.x_ub)
        .map(|(l, u)| format!("[{l}, {u}]"))
        .collect::<Vec<_>>()
        .join(" × ");
    let _ = writeln!(s, "| state box X | {box_} |");
    let _ = writeln!(s, "| input bound ū | {} |", sys.u_bar);
    let _ = writeln!(s, "| excluded ball r | {} |", sys.r);
    if let Some(op) = &opts.operating_point {
        let _ = writeln!(
            s,
            "| operating point | x_eq = {:?}, u_eq = {:?} (X, u, r and every function's x and u are deviations from it) |",
            op.x_eq, op.u_eq
        );
    }
    let _ = writeln!(
        s,
        "| control law | {}{} |\n",
        if opts.saturate {
            "Lin–Sontag (bounded, ‖u‖₂ ≤ ū)"
        } else {
            "Sontag (stable form, unbounded)"
        },
        if ir.plant_terms.is_some() {
            " on the plant's ∇W·f, ∇W·G"
        } else {
            ""
        }
    );
    let _ = writeln!(s, "## API\n");
    let _ = writeln!(s, "```rust\npub fn lift(x: &[f64; N_STATE]) -> [f64; N_LIFTED];   // z = Φ(x)\npub fn clf(x: &[f64; N_STATE]) -> f64;                 // V(Φ(x))\npub fn control(x: &[f64; N_STATE]) -> [f64; N_INPUT];  // u(x)\n```\n");
    if opts.operating_point.is_some() {
        let _ = writeln!(s, "In the plant's own coordinates: `control_plant(x) = INPUT_EQ + control(x − STATE_EQ)` (`STATE_EQ`, `INPUT_EQ`: the operating point).\n");
    }
    let _ = writeln!(s, "Call `control` once per sample period T and hold u constant in between (zero-order hold).\n");
    let _ = writeln!(s, "## Certificate\n");
    match &opts.certificate_summary {
        Some(c) => {
            let _ = writeln!(s, "{}", c.trim_end());
        }
        None => {
            let _ = writeln!(s, "No certificate was given when this crate was emitted: the CLF conditions of this controller are **not verified**.");
        }
    }
    let _ = writeln!(s, "\nThe lifted-model certificate's claim is about the learned lifted model, on X minus the ball ‖x‖ < r. A closed-loop certificate's claim (when the summary above has one) is about the true plant's continuous-time loop ẋ = f(x) + G(x)·control(x) on its certified level set. Running `control` at T under a zero-order hold is tested by simulation (koopcert's report), not proved.");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use symbolic::controller::{eval_tape, MathLib, SlotTape};

    /// Every op (the internal `sign` and the derivatives of `abs` and `sign`
    /// included) through the writer's straight-line code: a program printing
    /// each root's bits at fixed points (0 and −0 among them) builds with
    /// rustc under `deny(warnings)` and agrees bit for bit with the in-tool
    /// evaluator (the runtime's math, [`MathLib::Runtime`]).
    #[test]
    fn straight_line_code_of_every_op_compiles_and_matches_the_evaluator() {
        let mut g = Graph::with_vars(&["x", "y"]);
        let (x, y) = (g.var(0), g.var(1));
        let one = g.constant(1.0);
        let y2 = g.mul(y, y);
        let d = g.add(one, y2);
        let x2 = g.powi(x, 2);
        let e = g.add(one, x2);
        let q = g.constant(0.25);
        let xy = g.mul(x, y);
        let xyq = g.sub(xy, q);
        let ax = g.abs(x);
        let axx = g.mul(ax, x);
        let sx = g.sign(x);
        let mut roots = vec![
            g.add(x, y),
            g.sub(x, y),
            xy,
            g.div(x, d),
            g.neg(x),
            g.powi(x, 0),
            g.powi(x, 1),
            x2,
            g.powi(x, 3),
            g.powi(e, -2),
            g.sqrt(d),
            ax,
            g.tanh(x),
            g.sin(x),
            g.cos(y),
            g.exp(x),
            sx,
            g.sign(xyq),
            g.atan(xy),
            g.log(d),
            g.log(x),
        ];
        // every op kind but the leaves is a root (a new op fails to compile
        // here until it is listed, and then this test until it is a root)
        let kind = |op: Op| match op {
            Op::Const(_) | Op::Var(_) => None,
            Op::Add => Some(0),
            Op::Sub => Some(1),
            Op::Mul => Some(2),
            Op::Div => Some(3),
            Op::Neg => Some(4),
            Op::Powi(_) => Some(5),
            Op::Sqrt => Some(6),
            Op::Abs => Some(7),
            Op::Tanh => Some(8),
            Op::Sin => Some(9),
            Op::Cos => Some(10),
            Op::Exp => Some(11),
            Op::Sign => Some(12),
            Op::Atan => Some(13),
            Op::Log => Some(14),
        };
        let mut covered: Vec<usize> = roots.iter().filter_map(|&r| kind(g.node(r).op)).collect();
        covered.sort_unstable();
        covered.dedup();
        assert_eq!(
            covered,
            (0..15).collect::<Vec<_>>(),
            "an op kind is not a root"
        );
        // d(|x| x) = |x| + x sign(x); d sign(x) = 0 / x (NaN at 0)
        roots.extend(g.grad(axx, &[x]));
        roots.extend(g.grad(sx, &[x]));

        let pts: [[f64; 2]; 9] = [
            [0.0, 0.0],
            [-0.0, 1.0],
            [0.5, 0.5],
            [0.5, -1.5],
            [-1.25, 0.75],
            [2.0, 0.5],
            [-3.0, -2.0],
            [1e-300, 0.0],
            [-1e-300, 3.0],
        ];
        let input = format_ident!("input");
        let (stmts, outs) = straight_line(&g, &roots, &input);
        let k = Literal::usize_unsuffixed(roots.len());
        let np = Literal::usize_unsuffixed(pts.len());
        let rows = pts.iter().map(|p| arr(p));
        let prog = quote! {
            #![deny(warnings)]
            #[allow(dead_code)]
            mod runtime;
            fn eval(input: &[f64; 2]) -> [f64; #k] {
                #(#stmts)*
                [#(#outs),*]
            }
            fn main() {
                let pts: [[f64; 2]; #np] = [#(#rows),*];
                for p in pts.iter() {
                    let r = eval(p);
                    let s: Vec<String> = r.iter().map(|v| format!("{:016x}", v.to_bits())).collect();
                    println!("{}", s.join(" "));
                }
            }
        };
        let src = prettyplease::unparse(&syn::parse2(prog).expect("generated code parses"));
        let dir = std::env::temp_dir().join(format!("emit_every_op_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("main.rs"), &src).unwrap();
        std::fs::write(dir.join("runtime.rs"), RUNTIME_SOURCE).unwrap();
        let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
        let bin = dir.join("every_op");
        let out = std::process::Command::new(rustc)
            .args(["--edition", "2021", "-O", "-o"])
            .arg(&bin)
            .arg(dir.join("main.rs"))
            .output()
            .expect("run rustc");
        assert!(
            out.status.success(),
            "rustc failed:\n{}\n{src}",
            String::from_utf8_lossy(&out.stderr)
        );
        let run = std::process::Command::new(&bin)
            .output()
            .expect("run program");
        assert!(run.status.success());
        let text = String::from_utf8(run.stdout).unwrap();
        let tape = SlotTape::new(&g, &roots);
        let mut scratch = vec![0.0; tape.tape.len()];
        let mut want = vec![0.0; roots.len()];
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), pts.len());
        for (p, line) in pts.iter().zip(lines) {
            eval_tape(&tape, MathLib::Runtime, p, &mut scratch, &mut want);
            let got: Vec<f64> = line
                .split(' ')
                .map(|h| f64::from_bits(u64::from_str_radix(h, 16).unwrap()))
                .collect();
            for (r, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "root {r} ({}) at {p:?}: generated {a}, evaluator {b}",
                    g.to_infix(roots[r])
                );
            }
        }
        // sign is exactly 0 at ±0 in the generated code (not ±1 as signum)
        let first: Vec<&str> = text.lines().next().unwrap().split(' ').collect();
        assert_eq!(first[16], format!("{:016x}", 0.0f64.to_bits()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
