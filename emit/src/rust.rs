//! Standalone Rust controller crates from the simplified IR.
//!
//! [`ControllerIr::build`] turns a trained model into two simplified
//! expression DAGs: `z = Φ(x)` over the states, and `[V, a, b_1..b_m]` over the
//! lifted variables (`a = ∇V·A z`, `b_i = ∇V·Q_i z`, built by
//! [`symbolic::nn::ClfTerms`] and simplified by [`symbolic::simplify`]). The
//! writer prints every DAG node once, as a `let` binding in children-first
//! order, so the shipped code is the verified expression, node for node.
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
use symbolic::nn::{ClfTerms, ModelFile};
use symbolic::simplify::{simplify, Limits, SimplifyReport};
use symbolic::{Graph, Id, Op, Tape};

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
    /// Writing a file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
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
}

/// Simplifier limits that make emission deterministic: iteration and node
/// limits only, the time limit set out of reach.
pub fn deterministic_limits() -> Limits {
    Limits {
        iterations: 8,
        nodes: 50_000,
        seconds: 1.0e6,
    }
}

/// The simplified IR of a controller: what the writer prints and what the
/// in-tool evaluator ([`ControllerTapes`]) runs.
#[derive(Clone, Debug)]
pub struct ControllerIr {
    /// State names (n).
    pub states: Vec<String>,
    /// Input names (m).
    pub inputs: Vec<String>,
    /// Graph of Φ over the states `x0..x{n-1}`.
    pub phi_graph: Graph,
    /// Roots of Φ (N of them).
    pub phi: Vec<Id>,
    /// Graph of V, a, b over the lifted variables `z0..z{N-1}`.
    pub terms_graph: Graph,
    /// V(z).
    pub v: Id,
    /// a(z).
    pub a: Id,
    /// b_i(z), m of them.
    pub b: Vec<Id>,
    /// Certified input bound ū.
    pub u_bar: f64,
    /// Sample time T.
    pub t: f64,
    /// Simplifier reports for Φ and for the terms.
    pub reports: [SimplifyReport; 2],
}

impl ControllerIr {
    /// Build and simplify the controller IR of a validated model.
    pub fn build(model: &ModelFile, limits: &Limits) -> Result<Self, EmitError> {
        model.validate()?;
        let n = model.system.states.len();
        let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let mut g = Graph::with_vars(&names);
        let x = g.vars();
        let phi = model.encoder.build(&mut g, &x);
        let phi_s = simplify(&g, &phi, limits);

        let terms = ClfTerms::build(&model.clf, &model.lifted);
        let mut roots = vec![terms.v, terms.a];
        roots.extend(&terms.b);
        let terms_s = simplify(&terms.graph, &roots, limits);
        Ok(ControllerIr {
            states: model.system.states.clone(),
            inputs: model.system.inputs.clone(),
            phi_graph: phi_s.graph,
            phi: phi_s.roots,
            terms_graph: terms_s.graph,
            v: terms_s.roots[0],
            a: terms_s.roots[1],
            b: terms_s.roots[2..].to_vec(),
            u_bar: model.system.u_bar,
            t: model.system.t,
            reports: [phi_s.report, terms_s.report],
        })
    }

    /// n.
    pub fn n_state(&self) -> usize {
        self.states.len()
    }
    /// m.
    pub fn n_input(&self) -> usize {
        self.inputs.len()
    }
    /// N.
    pub fn n_lifted(&self) -> usize {
        self.phi.len()
    }
}

/// Which f64 elementary functions a [`ControllerTapes`] uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MathLib {
    /// The runtime crate's functions: the same arithmetic as the generated
    /// crate, so the two agree bit for bit (the in-tool evaluator).
    Runtime,
    /// std's functions (glibc here): an independent reference; differs from
    /// the runtime by a few ulp per `tanh`.
    Std,
}

/// The in-tool evaluator of a [`ControllerIr`]: compiled tapes plus the
/// runtime's Sontag logic, replayed operation for operation.
#[derive(Clone, Debug)]
pub struct ControllerTapes {
    phi: SlotTape,
    terms: SlotTape,
    n: usize,
    m: usize,
    u_bar: f64,
    saturate: bool,
    math: MathLib,
}

/// Evaluate one op with the chosen elementary functions.
#[inline]
pub fn eval_op(math: MathLib, op: Op, a: f64, b: f64) -> f64 {
    if math == MathLib::Std {
        return op.eval(a, b);
    }
    match op {
        Op::Powi(k) => runtime::powi(a, k),
        Op::Sqrt => runtime::sqrt(a),
        Op::Abs => runtime::abs(a),
        Op::Tanh => runtime::tanh(a),
        Op::Sin => runtime::sin(a),
        Op::Cos => runtime::cos(a),
        Op::Exp => runtime::exp(a),
        Op::Const(_) | Op::Var(_) | Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Neg => {
            op.eval(a, b)
        }
    }
}

/// A [`Tape`] with the slots of its outputs (a tape's slot `k` holds the
/// `k`-th node of `Graph::reachable(roots)`, see `Tape::new`).
#[derive(Clone, Debug)]
pub struct SlotTape {
    /// The tape.
    pub tape: Tape,
    /// Slot of every root.
    pub outputs: Vec<u32>,
}

impl SlotTape {
    /// Compile `roots` of `g`.
    pub fn new(g: &Graph, roots: &[Id]) -> Self {
        let tape = Tape::new(g, roots);
        let outputs = tape.outputs().to_vec();
        SlotTape { tape, outputs }
    }
}

/// Run `tape` at `x` with `math`, writing the outputs into `out`.
pub fn eval_tape(tape: &SlotTape, math: MathLib, x: &[f64], scratch: &mut [f64], out: &mut [f64]) {
    let (outputs, tape) = (&tape.outputs, &tape.tape);
    for (k, ins) in tape.instrs().iter().enumerate() {
        scratch[k] = match ins.op {
            Op::Var(i) => x[i as usize],
            op => eval_op(math, op, scratch[ins.a as usize], scratch[ins.b as usize]),
        };
    }
    for (o, &s) in out.iter_mut().zip(outputs) {
        *o = scratch[s as usize];
    }
}

/// One evaluation: lifted state, V, a, b and the control.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlEval {
    /// z = Φ(x).
    pub z: Vec<f64>,
    /// V(z).
    pub v: f64,
    /// a(z).
    pub a: f64,
    /// b(z).
    pub b: Vec<f64>,
    /// u(x).
    pub u: Vec<f64>,
}

impl ControllerTapes {
    /// Compile the tapes (runtime math: the in-tool evaluator).
    pub fn new(ir: &ControllerIr, saturate: bool) -> Self {
        Self::with_math(ir, saturate, MathLib::Runtime)
    }

    /// Compile the tapes with the chosen elementary functions.
    pub fn with_math(ir: &ControllerIr, saturate: bool, math: MathLib) -> Self {
        let mut roots = vec![ir.v, ir.a];
        roots.extend(&ir.b);
        ControllerTapes {
            phi: SlotTape::new(&ir.phi_graph, &ir.phi),
            terms: SlotTape::new(&ir.terms_graph, &roots),
            n: ir.n_state(),
            m: ir.n_input(),
            u_bar: ir.u_bar,
            saturate,
            math,
        }
    }

    /// Evaluate everything at `x`.
    pub fn eval(&self, x: &[f64]) -> ControlEval {
        assert_eq!(x.len(), self.n, "state dimension");
        let mut z = vec![0.0; self.phi.outputs.len()];
        eval_tape(
            &self.phi,
            self.math,
            x,
            &mut self.phi.tape.scratch(),
            &mut z,
        );
        let mut t = vec![0.0; self.m + 2];
        eval_tape(
            &self.terms,
            self.math,
            &z,
            &mut self.terms.tape.scratch(),
            &mut t,
        );
        let (v, a, b) = (t[0], t[1], t[2..].to_vec());
        let u = sontag_dyn(a, &b, self.u_bar, self.saturate);
        ControlEval { z, v, a, b, u }
    }

    /// Write the control into `u` and return V(Φ(x)), without allocation
    /// (scratch from [`ControllerTapes::scratch`]).
    pub fn control_with(&self, x: &[f64], scratch: &mut TapeScratch, u: &mut [f64]) -> f64 {
        eval_tape(&self.phi, self.math, x, &mut scratch.phi, &mut scratch.z);
        eval_tape(
            &self.terms,
            self.math,
            &scratch.z,
            &mut scratch.terms,
            &mut scratch.out,
        );
        let (a, b) = (scratch.out[1], &scratch.out[2..]);
        sontag_into(a, b, self.u_bar, self.saturate, u);
        scratch.out[0]
    }

    /// n.
    pub fn n_state(&self) -> usize {
        self.n
    }

    /// m.
    pub fn n_input(&self) -> usize {
        self.m
    }

    /// Scratch buffers for [`ControllerTapes::control_with`].
    pub fn scratch(&self) -> TapeScratch {
        TapeScratch {
            phi: self.phi.tape.scratch(),
            z: vec![0.0; self.phi.outputs.len()],
            terms: self.terms.tape.scratch(),
            out: vec![0.0; self.m + 2],
        }
    }
}

/// Scratch buffers of [`ControllerTapes`].
#[derive(Clone, Debug)]
pub struct TapeScratch {
    phi: Vec<f64>,
    z: Vec<f64>,
    terms: Vec<f64>,
    out: Vec<f64>,
}

/// Sontag's formula (stable form) or, with `saturate`, Lin–Sontag's bounded
/// formula for a runtime-sized `b`: the operations of `runtime::sontag` /
/// `runtime::lin_sontag` in the same order, so the results are identical.
pub fn sontag_into(a: f64, b: &[f64], u_bar: f64, saturate: bool, u: &mut [f64]) {
    let dot = |v: &[f64]| v.iter().fold(0.0, |s, x| s + x * x);
    if !saturate {
        let s = dot(b);
        if s == 0.0 {
            u.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        let r = runtime::sqrt(a * a + s * s);
        let k = if a <= 0.0 { s / (r - a) } else { (a + r) / s };
        for (ui, bi) in u.iter_mut().zip(b) {
            *ui = -bi * k;
        }
        return;
    }
    let mut s = 0.0;
    for bi in b {
        let beta = u_bar * bi;
        s += beta * beta;
    }
    if s == 0.0 {
        u.iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    let r = runtime::sqrt(a * a + s * s);
    let d = 1.0 + runtime::sqrt(1.0 + s);
    let k = if a <= 0.0 {
        s / ((r - a) * d)
    } else {
        (a + r) / (s * d)
    };
    for (ui, bi) in u.iter_mut().zip(b) {
        *ui = -u_bar * (u_bar * bi) * k;
    }
    let norm = runtime::sqrt(dot(u));
    if norm > u_bar {
        let f = u_bar / norm;
        u.iter_mut().for_each(|v| *v *= f);
    }
}

fn sontag_dyn(a: f64, b: &[f64], u_bar: f64, saturate: bool) -> Vec<f64> {
    let mut u = vec![0.0; b.len()];
    sontag_into(a, b, u_bar, saturate, &mut u);
    u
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
            write_atomic(&path, text.as_bytes())?;
        }
        Ok(())
    }
}

/// Write `bytes` to `path` atomically (hidden fsynced temp file in the same
/// folder, then rename; see [`symbolic::fsutil::write_atomic`]). Creates the
/// folder if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EmitError> {
    let io = |source| EmitError::Io {
        path: path.to_path_buf(),
        source,
    };
    let parent = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io)?;
    symbolic::fsutil::write_atomic(path, bytes).map_err(io)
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

/// Generate the controller crate of a model.
pub fn generate(model: &ModelFile, opts: &EmitOptions) -> Result<GeneratedCrate, EmitError> {
    let ir = ControllerIr::build(model, &deterministic_limits())?;
    generate_from_ir(model, &ir, opts)
}

/// Generate the controller crate from an already built [`ControllerIr`].
pub fn generate_from_ir(
    model: &ModelFile,
    ir: &ControllerIr,
    opts: &EmitOptions,
) -> Result<GeneratedCrate, EmitError> {
    let stem = name_stem(&model.system.name);
    let package = format!("{}-controller", stem.replace('_', "-"));
    let lib_name = format!("{stem}_controller");
    let tapes = ControllerTapes::new(ir, opts.saturate);
    let samples = recorded_states(model, 8);
    let recorded: Vec<(Vec<f64>, ControlEval)> = samples
        .into_iter()
        .map(|x| {
            let e = tapes.eval(&x);
            (x, e)
        })
        .collect();
    let lib = lib_rs(model, ir, opts, &recorded)?;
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
fn recorded_states(model: &ModelFile, count: usize) -> Vec<Vec<f64>> {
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
/// and the functions the runtime's of the same name ([`Op::name`]).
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
}

fn doc(text: &str) -> TokenStream {
    quote!(#[doc = #text])
}

fn arr(vals: &[f64]) -> TokenStream {
    let items = vals.iter().map(|&v| lit(v));
    quote!([#(#items),*])
}

fn lib_rs(
    model: &ModelFile,
    ir: &ControllerIr,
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
    let _ = writeln!(
        header,
        " `control` applies {law} to the neural CLF V of the lifted model"
    );
    if model.lifted.is_input_affine() {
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
        ir.reports[0].nodes_before,
        ir.reports[0].nodes_after,
        ir.reports[1].nodes_before,
        ir.reports[1].nodes_after
    );
    let header_docs = header.lines().map(|l| quote!(#![doc = #l]));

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

    let t = lit(sys.t);
    let u_bar = lit(sys.u_bar);
    let r_goal = lit(sys.r);
    let lb = arr(&sys.x_lb);
    let ub = arr(&sys.x_ub);
    let saturated = opts.saturate;
    let law_call = if opts.saturate {
        quote!(runtime::lin_sontag(a, &b, U_BAR))
    } else {
        quote!(runtime::sontag(a, &b))
    };
    let d_control = doc(&format!(
        " The feedback u(x): {law}, from a = ∇V·A z and b = ∇V·Q z at z = Φ(x)."
    ));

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

        /// The CLF V(Φ(x)).
        pub fn clf(x: &[f64; N_STATE]) -> f64 {
            clf_lifted(&lift(x))
        }

        #d_control
        pub fn control(x: &[f64; N_STATE]) -> [f64; N_INPUT] {
            let (a, b) = decrease_terms(&lift(x));
            #law_call
        }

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
fn readme(model: &ModelFile, ir: &ControllerIr, opts: &EmitOptions, lib_name: &str) -> String {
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
    let _ = writeln!(
        s,
        "| control law | {} |\n",
        if opts.saturate {
            "Lin–Sontag (bounded, ‖u‖₂ ≤ ū)"
        } else {
            "Sontag (stable form, unbounded)"
        }
    );
    let _ = writeln!(s, "## API\n");
    let _ = writeln!(s, "```rust\npub fn lift(x: &[f64; N_STATE]) -> [f64; N_LIFTED];   // z = Φ(x)\npub fn clf(x: &[f64; N_STATE]) -> f64;                 // V(Φ(x))\npub fn control(x: &[f64; N_STATE]) -> [f64; N_INPUT];  // u(x)\n```\n");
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
    let _ = writeln!(s, "\nWhat a certificate claims holds for the lifted model, on X minus the ball ‖x‖ < r; the true plant is only tested (closed-loop simulation), not proved.");
    s
}

/// Sizes of a [`synthetic_model`].
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticSpec {
    /// System name.
    pub name: String,
    /// n.
    pub n_state: usize,
    /// m.
    pub n_input: usize,
    /// N.
    pub n_lifted: usize,
    /// Hidden widths of the encoder and of the CLF network.
    pub hidden: Vec<usize>,
    /// Rows n_w of W(z) (quadratic CLF).
    pub clf_rows: usize,
    /// State box half-width (X = [−w, w]^n).
    pub half_width: f64,
    /// Sample time T.
    pub t: f64,
    /// Seed of the weights.
    pub seed: u64,
    /// Give the lifted model input-affine columns `c_i` (drawn after all
    /// other weights, so the rest of the model does not change).
    pub input_affine: bool,
}

/// A model with pseudo-random weights (SplitMix64 from `seed`) and the
/// shapes of `spec`: for tests, benchmarks and demos of the writers. It is
/// not trained and claims nothing; `K_d` is a contraction near the identity
/// and the `B_i` are small, so the closed loop is well defined.
pub fn synthetic_model(spec: &SyntheticSpec) -> ModelFile {
    use symbolic::nn::{
        Activation, Clf, Dense, Encoder, LiftedModel, Mlp, SystemSummary, MODEL_FORMAT,
    };
    let mut state = spec.seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mlp = |sizes: &[usize], last: Activation, next: &mut dyn FnMut() -> f64| -> Mlp {
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(k, w)| {
                let scale = 1.0 / (w[0] as f64).sqrt();
                Dense {
                    weight: (0..w[1])
                        .map(|_| (0..w[0]).map(|_| scale * next()).collect())
                        .collect(),
                    bias: (0..w[1]).map(|_| 0.3 * next()).collect(),
                    activation: if k + 2 == sizes.len() {
                        last
                    } else {
                        Activation::Tanh
                    },
                }
            })
            .collect();
        Mlp { layers }
    };
    let (n, m, nz) = (spec.n_state, spec.n_input, spec.n_lifted);
    let mut enc_sizes = vec![n];
    enc_sizes.extend(&spec.hidden);
    enc_sizes.push(nz);
    let encoder = Encoder {
        net: mlp(&enc_sizes, Activation::Linear, &mut next),
        input_scale: vec![1.0 / spec.half_width; n],
    };
    let decoder = mlp(&[nz, 16, n], Activation::Linear, &mut next);
    let mut clf_sizes = vec![nz];
    clf_sizes.extend(&spec.hidden);
    clf_sizes.push(spec.clf_rows * nz);
    let clf = Clf::Quadratic {
        origin: None,
        gamma: 0.1,
        n_w: spec.clf_rows,
        net: mlp(&clf_sizes, Activation::Linear, &mut next),
    };
    let k_d = (0..nz)
        .map(|i| {
            (0..nz)
                .map(|j| if i == j { 1.0 - 0.5 * spec.t } else { 0.0 } + 0.2 * spec.t * next())
                .collect()
        })
        .collect();
    let b = (0..m)
        .map(|_| {
            (0..nz)
                .map(|_| (0..nz).map(|_| spec.t * next()).collect())
                .collect()
        })
        .collect();
    let c = if spec.input_affine {
        (0..m)
            .map(|_| (0..nz).map(|_| spec.t * next()).collect())
            .collect()
    } else {
        Vec::new()
    };
    ModelFile {
        format: MODEL_FORMAT.into(),
        system: SystemSummary {
            name: spec.name.clone(),
            states: (1..=n).map(|i| format!("x{i}")).collect(),
            inputs: (1..=m).map(|i| format!("u{i}")).collect(),
            t: spec.t,
            x_lb: vec![-spec.half_width; n],
            x_ub: vec![spec.half_width; n],
            u_bar: 1.0,
            r: 0.1,
            spec_toml: String::new(),
        },
        encoder,
        decoder,
        clf,
        lifted: LiftedModel {
            k_d,
            b,
            c,
            t: spec.t,
        },
        seed: spec.seed,
        metrics: Default::default(),
        history: Vec::new(),
    }
}

/// [`SyntheticSpec`]s with the paper's network sizes: pendulum and Van der
/// Pol (n = 2, 1×6 networks), cart-pole and HCW (n = 4, 2×32 networks).
/// `lifted` is N (the paper leaves it to the user; 6 and 8 here).
pub fn benchmark_sized_specs() -> Vec<SyntheticSpec> {
    let s = |name: &str, n, m, nz, hidden: Vec<usize>, w, t| SyntheticSpec {
        name: name.into(),
        n_state: n,
        n_input: m,
        n_lifted: nz,
        hidden,
        clf_rows: 2,
        half_width: w,
        t,
        seed: 7,
        input_affine: false,
    };
    vec![
        s("pendulum", 2, 1, 6, vec![6], 1.0, 0.005),
        s("vanderpol", 2, 1, 6, vec![6], 10.0, 0.01),
        s("cartpole", 4, 1, 8, vec![32, 32], 1.0, 0.005),
        s("hcw", 4, 2, 8, vec![32, 32], 10.0, 0.005),
    ]
}
