//! The controller as IR and its in-tool evaluator.
//!
//! [`ControllerIr`] holds the simplified expressions the generated crate
//! prints: `z = Φ(x)` over the states, and `[V, a, b_1..b_m]` over the lifted
//! variables (`a = ∇V·A z`, `b_i = ∇V·Q_i z`, built by [`crate::nn::ClfTerms`]),
//! both from ONE egg run under iteration and node limits only
//! ([`deterministic_limits`]), so the result is the same on every machine.
//! [`ControllerTapes`] runs that IR on compiled tapes with the runtime crate's
//! elementary functions and its Sontag / Lin–Sontag helpers
//! (`runtime::sontag_into`, `runtime::lin_sontag_into`, the very code the
//! generated crate calls), so the in-tool controller and a generated crate
//! agree bit for bit. The writer (`emit::rust`) only prints this IR.

use crate::model::Model;
use crate::nn::{ClfTerms, ShapeError};
use crate::op::{Domain, F64Point};
use crate::simplify::{simplify, Limits, SimplifyReport};
use crate::{Graph, Id, Tape};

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
    /// DAG nodes of Φ before and after simplification.
    pub phi_nodes: [usize; 2],
    /// DAG nodes of V, a, b before and after simplification.
    pub terms_nodes: [usize; 2],
    /// The report of the one egg run.
    pub report: SimplifyReport,
    /// Under a plant law: the plant's Lie derivatives of `W = V∘Φ` over the
    /// states, which then replace `a, b` as the inputs of Sontag's formula.
    /// `None` for the lifted-model laws (set by `crate::artifact`).
    pub plant_terms: Option<PlantTerms>,
}

/// The inputs of a plant law, `α = ∇ₓW·f(x)` and `β_i = ∇ₓW·g_i(x)`, over
/// the states: composed from the simplified Φ and V and the plant's f, G and
/// differentiated, with no further rewriting (the same nodes the closed-loop
/// conditions prove).
#[derive(Clone, Debug)]
pub struct PlantTerms {
    /// Graph over the states `x0..x{n-1}`.
    pub graph: Graph,
    /// `α = ∇ₓW·f`.
    pub alpha: Id,
    /// `β_i = ∇ₓW·g_i`, m of them.
    pub beta: Vec<Id>,
}

impl ControllerIr {
    /// Build and simplify the controller IR of a validated model: Φ over the
    /// states and V, a, b over the lifted variables go into one graph (over
    /// `x0..x{n-1}, z0..z{N-1}`) and through ONE egg run, then are split into
    /// the two graphs the writer prints (an import, which rewrites nothing).
    pub fn build(model: &Model, limits: &Limits) -> Result<Self, ShapeError> {
        model.validate()?;
        Ok(Self::build_unvalidated(model, limits))
    }

    /// [`ControllerIr::build`] without the model's validation (names are not
    /// looked at; the shapes must fit, or the builders panic): for writers
    /// that are fed names past validation, like the audit's tests.
    pub fn build_unvalidated(model: &Model, limits: &Limits) -> Self {
        let n = model.system.states.len();
        let terms = ClfTerms::build(&model.clf, &model.lifted);
        let n_z = terms.graph.num_vars();
        let x_names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let z_names: Vec<String> = (0..n_z).map(|i| format!("z{i}")).collect();
        let mut names = x_names.clone();
        names.extend(z_names.iter().cloned());
        let mut g = Graph::with_vars(&names);
        let all = g.vars();
        let (x, z) = all.split_at(n);
        let phi = model.encoder.build(&mut g, x);
        let mut term_roots = vec![terms.v, terms.a];
        term_roots.extend(&terms.b);
        let t = g.import(&terms.graph, &term_roots, z);
        let phi_before = g.count_nodes(&phi);
        let terms_before = g.count_nodes(&t);
        let mut roots = phi.clone();
        roots.extend(&t);
        let s = simplify(&g, &roots, limits);
        let (phi_s, t_s) = s.roots.split_at(phi.len());

        // split: Φ reads only x, the terms only z (variables keep their meaning)
        let mut phi_graph = Graph::with_vars(&x_names);
        let xv = phi_graph.vars();
        let phi = phi_graph.import(&s.graph, phi_s, &xv);
        let mut terms_graph = Graph::with_vars(&z_names);
        let zv = terms_graph.vars();
        let mut map = vec![zv.first().copied().unwrap_or(Id(0)); n];
        map.extend(&zv);
        let t = terms_graph.import(&s.graph, t_s, &map);
        ControllerIr {
            states: model.system.states.clone(),
            inputs: model.system.inputs.clone(),
            phi_nodes: [phi_before, phi_graph.count_nodes(&phi)],
            terms_nodes: [terms_before, terms_graph.count_nodes(&t)],
            phi_graph,
            phi,
            v: t[0],
            a: t[1],
            b: t[2..].to_vec(),
            terms_graph,
            u_bar: model.system.u_bar,
            t: model.system.t,
            report: s.report,
            plant_terms: None,
        }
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
    /// V alone over z: under a plant law the control needs V(Φ(x)) but not
    /// the lifted a, b, which are most of `terms` (pendulum: 1,581 nodes).
    value: SlotTape,
    /// `[α, β]` over x under a plant law.
    plant: Option<SlotTape>,
    n: usize,
    m: usize,
    u_bar: f64,
    saturate: bool,
    /// σ of the deployed law: the formula on `(σa, σb)`, the law of the CLF
    /// `σW` ([`ControllerTapes::with_law_scale`]; 1 by default).
    law_scale: f64,
    math: MathLib,
}

/// f64 arithmetic with the runtime crate's elementary functions at the
/// point `x`: the arithmetic of the generated crate, op for op (the std
/// functions are [`F64Point`]).
#[derive(Clone, Copy, Debug)]
pub struct RuntimeF64<'a>(pub &'a [f64]);

impl Domain for RuntimeF64<'_> {
    type Val = f64;
    #[inline]
    fn constant(&mut self, v: f64) -> f64 {
        v
    }
    #[inline]
    fn var(&mut self, i: u32) -> f64 {
        F64Point(self.0).var(i)
    }
    #[inline]
    fn add(&mut self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    #[inline]
    fn sub(&mut self, a: &f64, b: &f64) -> f64 {
        a - b
    }
    #[inline]
    fn mul(&mut self, a: &f64, b: &f64) -> f64 {
        a * b
    }
    #[inline]
    fn div(&mut self, a: &f64, b: &f64) -> f64 {
        a / b
    }
    #[inline]
    fn neg(&mut self, a: &f64) -> f64 {
        -a
    }
    #[inline]
    fn powi(&mut self, a: &f64, k: i32) -> f64 {
        runtime::powi(*a, k)
    }
    #[inline]
    fn sqrt(&mut self, a: &f64) -> f64 {
        runtime::sqrt(*a)
    }
    #[inline]
    fn abs(&mut self, a: &f64) -> f64 {
        runtime::abs(*a)
    }
    #[inline]
    fn tanh(&mut self, a: &f64) -> f64 {
        runtime::tanh(*a)
    }
    #[inline]
    fn sin(&mut self, a: &f64) -> f64 {
        runtime::sin(*a)
    }
    #[inline]
    fn cos(&mut self, a: &f64) -> f64 {
        runtime::cos(*a)
    }
    #[inline]
    fn exp(&mut self, a: &f64) -> f64 {
        runtime::exp(*a)
    }
    #[inline]
    fn atan(&mut self, a: &f64) -> f64 {
        runtime::atan(*a)
    }
    #[inline]
    fn log(&mut self, a: &f64) -> f64 {
        runtime::log(*a)
    }
    #[inline]
    fn sign(&mut self, a: &f64) -> f64 {
        // the generated crate writes the same comparisons inline
        crate::op::sign_f64(*a)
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
    match math {
        MathLib::Std => run_tape(tape, &mut F64Point(x), scratch, out),
        MathLib::Runtime => run_tape(tape, &mut RuntimeF64(x), scratch, out),
    }
}

/// The tape's instructions in order through the op table over `d`.
#[inline]
fn run_tape<D: Domain<Val = f64>>(
    tape: &SlotTape,
    d: &mut D,
    scratch: &mut [f64],
    out: &mut [f64],
) {
    for (k, ins) in tape.tape.instrs().iter().enumerate() {
        scratch[k] = ins
            .op
            .apply(d, &[scratch[ins.a as usize], scratch[ins.b as usize]]);
    }
    for (o, &s) in out.iter_mut().zip(&tape.outputs) {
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
    /// The lifted model's a(z).
    pub a: f64,
    /// The lifted model's b(z).
    pub b: Vec<f64>,
    /// Under a plant law, the law's inputs `(∇ₓW·f, ∇ₓW·G)`.
    pub plant: Option<(f64, Vec<f64>)>,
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
        let plant = ir.plant_terms.as_ref().map(|p| {
            let mut r = vec![p.alpha];
            r.extend(&p.beta);
            SlotTape::new(&p.graph, &r)
        });
        ControllerTapes {
            phi: SlotTape::new(&ir.phi_graph, &ir.phi),
            terms: SlotTape::new(&ir.terms_graph, &roots),
            value: SlotTape::new(&ir.terms_graph, &[ir.v]),
            plant,
            n: ir.n_state(),
            m: ir.n_input(),
            u_bar: ir.u_bar,
            saturate,
            law_scale: 1.0,
            math,
        }
    }

    /// The same tapes with the law applied to `(σa, σb)` (`scale` = σ > 0):
    /// Sontag's or Lin–Sontag's formula of the CLF `σW`, whose decrease set
    /// is that of W, so the same certificate covers it (docs/closed-loop.md,
    /// "The law's scale"). The generated crate's `LAW_SCALE`.
    pub fn with_law_scale(mut self, scale: f64) -> Self {
        self.law_scale = scale;
        self
    }

    /// σ of the deployed law (1 unless [`ControllerTapes::with_law_scale`]).
    pub fn law_scale(&self) -> f64 {
        self.law_scale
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
        let plant = self.plant.as_ref().map(|p| {
            let mut o = vec![0.0; self.m + 1];
            eval_tape(p, self.math, x, &mut p.tape.scratch(), &mut o);
            (o[0], o[1..].to_vec())
        });
        let u = match &plant {
            Some((pa, pb)) => sontag_dyn(*pa, pb, self.u_bar, self.saturate, self.law_scale),
            None => sontag_dyn(a, &b, self.u_bar, self.saturate, self.law_scale),
        };
        ControlEval {
            z,
            v,
            a,
            b,
            plant,
            u,
        }
    }

    /// Write the control into `u` and return V(Φ(x)), without allocation
    /// (scratch from [`ControllerTapes::scratch`]).
    pub fn control_with(&self, x: &[f64], scratch: &mut TapeScratch, u: &mut [f64]) -> f64 {
        eval_tape(&self.phi, self.math, x, &mut scratch.phi, &mut scratch.z);
        // a plant law reads V only (the same nodes, so the same bits as
        // the full tape's V)
        let terms = match self.plant {
            Some(_) => &self.value,
            None => &self.terms,
        };
        eval_tape(
            terms,
            self.math,
            &scratch.z,
            &mut scratch.terms,
            &mut scratch.out,
        );
        match &self.plant {
            Some(p) => {
                eval_tape(p, self.math, x, &mut scratch.plant, &mut scratch.plant_out);
                let (a, b) = (scratch.plant_out[0], &scratch.plant_out[1..]);
                sontag_scaled_into(a, b, self.u_bar, self.saturate, self.law_scale, u);
            }
            None => {
                let (a, b) = (scratch.out[1], &scratch.out[2..]);
                sontag_scaled_into(a, b, self.u_bar, self.saturate, self.law_scale, u);
            }
        }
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
            plant: self.plant.as_ref().map_or(Vec::new(), |p| p.tape.scratch()),
            plant_out: vec![0.0; self.m + 1],
        }
    }
}

impl ControllerTapes {
    /// Buffers for [`ControllerTapes::control_lanes`] with up to `lanes` points.
    pub fn lane_scratch(&self, lanes: usize) -> LaneScratch {
        LaneScratch {
            lanes,
            phi: self.phi.tape.lane_scratch(lanes),
            z: vec![0.0; self.phi.outputs.len() * lanes],
            terms: self.terms.tape.lane_scratch(lanes),
            out: vec![0.0; (self.m + 2) * lanes],
            plant: self
                .plant
                .as_ref()
                .map_or(Vec::new(), |p| p.tape.lane_scratch(lanes)),
            plant_out: vec![0.0; (self.m + 1) * lanes],
        }
    }

    /// [`ControllerTapes::control_with`] at `lanes` points at once (batched
    /// tapes, [`Tape::eval_lanes`]): `xs` row-major (`lanes × n`), the
    /// controls into `u` (`lanes × m`), V(Φ(x)) into `v` (`lanes`). Bit for
    /// bit the values of `control_with` point by point (the same f64
    /// operations per lane, the same Sontag helper).
    ///
    /// # Panics
    /// If `lanes` exceeds the scratch's lanes or a buffer is too small.
    pub fn control_lanes(
        &self,
        xs: &[f64],
        lanes: usize,
        s: &mut LaneScratch,
        u: &mut [f64],
        v: &mut [f64],
    ) {
        assert!(
            lanes <= s.lanes,
            "control_lanes: {lanes} lanes > scratch's {}",
            s.lanes
        );
        let n_z = self.phi.outputs.len();
        // a plant law reads V only: one output per lane
        let (terms, n_t) = match self.plant {
            Some(_) => (&self.value, 1),
            None => (&self.terms, self.m + 2),
        };
        match self.math {
            MathLib::Std => {
                let m = F64Point(&[]);
                self.phi
                    .tape
                    .eval_lanes(m, xs, self.n, lanes, &mut s.phi, &mut s.z);
                terms
                    .tape
                    .eval_lanes(m, &s.z, n_z, lanes, &mut s.terms, &mut s.out);
                if let Some(p) = &self.plant {
                    p.tape
                        .eval_lanes(m, xs, self.n, lanes, &mut s.plant, &mut s.plant_out);
                }
            }
            MathLib::Runtime => {
                let m = RuntimeF64(&[]);
                self.phi
                    .tape
                    .eval_lanes(m, xs, self.n, lanes, &mut s.phi, &mut s.z);
                terms
                    .tape
                    .eval_lanes(m, &s.z, n_z, lanes, &mut s.terms, &mut s.out);
                if let Some(p) = &self.plant {
                    p.tape
                        .eval_lanes(m, xs, self.n, lanes, &mut s.plant, &mut s.plant_out);
                }
            }
        }
        let n_p = self.m + 1;
        for j in 0..lanes {
            let t = &s.out[j * n_t..(j + 1) * n_t];
            let (a, b) = if self.plant.is_some() {
                let p = &s.plant_out[j * n_p..(j + 1) * n_p];
                (p[0], &p[1..])
            } else {
                (t[1], &t[2..])
            };
            sontag_scaled_into(
                a,
                b,
                self.u_bar,
                self.saturate,
                self.law_scale,
                &mut u[j * self.m..(j + 1) * self.m],
            );
            v[j] = t[0];
        }
    }
}

/// Scratch buffers of [`ControllerTapes::control_lanes`].
#[derive(Clone, Debug)]
pub struct LaneScratch {
    lanes: usize,
    phi: Vec<f64>,
    z: Vec<f64>,
    terms: Vec<f64>,
    out: Vec<f64>,
    plant: Vec<f64>,
    plant_out: Vec<f64>,
}

/// Scratch buffers of [`ControllerTapes`].
#[derive(Clone, Debug)]
pub struct TapeScratch {
    phi: Vec<f64>,
    z: Vec<f64>,
    terms: Vec<f64>,
    out: Vec<f64>,
    plant: Vec<f64>,
    plant_out: Vec<f64>,
}

/// Sontag's formula (stable form) or, with `saturate`, Lin–Sontag's bounded
/// formula for a runtime-sized `b`: the runtime crate's own slice helpers
/// (`runtime::sontag_into`, `runtime::lin_sontag_into`), which its array
/// forms — the ones a generated crate calls — also run.
pub fn sontag_into(a: f64, b: &[f64], u_bar: f64, saturate: bool, u: &mut [f64]) {
    sontag_scaled_into(a, b, u_bar, saturate, 1.0, u);
}

/// [`sontag_into`] of the CLF `σW` (`scale` = σ): the runtime's
/// `sontag_scaled_into` / `lin_sontag_scaled_into`, which the generated
/// crate's `control` calls with its `LAW_SCALE`.
pub fn sontag_scaled_into(
    a: f64,
    b: &[f64],
    u_bar: f64,
    saturate: bool,
    scale: f64,
    u: &mut [f64],
) {
    if saturate {
        runtime::lin_sontag_scaled_into(a, b, u_bar, scale, u);
    } else {
        runtime::sontag_scaled_into(a, b, scale, u);
    }
}

fn sontag_dyn(a: f64, b: &[f64], u_bar: f64, saturate: bool, scale: f64) -> Vec<f64> {
    let mut u = vec![0.0; b.len()];
    sontag_scaled_into(a, b, u_bar, saturate, scale, &mut u);
    u
}
