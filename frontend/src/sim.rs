//! RK4 simulation of `ẋ = f(x) + Σ_i g_i(x) u_i` with zero-order hold on u.
//!
//! f and g are compiled once into one [`Tape`] (outputs `f_0..f_{n-1}`, then
//! column `g_0`, then `g_1`, ...), so a step is four flat tape runs with no
//! tree walking. Hot loops use [`Plant::step_into`] with a [`Scratch`] so no
//! allocation happens per step; `Plant` itself is immutable and `Sync`.

use symbolic::plant::PlantIr;
use symbolic::{Graph, Id, Tape};

/// The plant: a compiled tape of f and g over x.
#[derive(Clone, Debug)]
pub struct Plant {
    tape: Tape,
    n: usize,
    m: usize,
}

/// Reusable buffers for [`Plant::deriv_into`] and [`Plant::step_into`].
#[derive(Clone, Debug)]
pub struct Scratch {
    slots: Vec<f64>,
    fg: Vec<f64>,
    k: [Vec<f64>; 4],
    xt: Vec<f64>,
}

impl Plant {
    /// Compile a plant's f and g (a spec's, from
    /// [`crate::spec::SystemSpec::require_plant`]).
    pub fn new(plant: &PlantIr) -> Plant {
        Self::from_graph(&plant.graph, &plant.f, &plant.g)
    }

    /// Compile `f` (n nodes) and the columns `g[i]` (n nodes each) of `graph`,
    /// whose variables `0..n` are the states.
    ///
    /// # Panics
    /// If a column of `g` does not have `f.len()` entries.
    pub fn from_graph(graph: &Graph, f: &[Id], g: &[Vec<Id>]) -> Plant {
        let n = f.len();
        let mut roots = f.to_vec();
        for (i, col) in g.iter().enumerate() {
            assert_eq!(
                col.len(),
                n,
                "column g[{i}] has {} entries, expected {n}",
                col.len()
            );
            roots.extend_from_slice(col);
        }
        let tape = Tape::new(graph, &roots);
        Plant {
            tape,
            n,
            m: g.len(),
        }
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Input dimension m.
    pub fn m(&self) -> usize {
        self.m
    }

    /// Buffers for the `_into` methods.
    pub fn scratch(&self) -> Scratch {
        Scratch {
            slots: self.tape.scratch(),
            fg: vec![0.0; self.n * (self.m + 1)],
            k: std::array::from_fn(|_| vec![0.0; self.n]),
            xt: vec![0.0; self.n],
        }
    }

    fn deriv_raw(&self, x: &[f64], u: &[f64], slots: &mut [f64], fg: &mut [f64], out: &mut [f64]) {
        self.tape.eval_with(x, slots, fg);
        let n = self.n;
        out.copy_from_slice(&fg[..n]);
        for (i, &ui) in u.iter().enumerate() {
            let col = &fg[n * (i + 1)..n * (i + 2)];
            for (o, &gij) in out.iter_mut().zip(col) {
                *o += gij * ui;
            }
        }
    }

    /// `out = f(x) + Σ_i g_i(x) u_i` without allocating.
    pub fn deriv_into(&self, x: &[f64], u: &[f64], s: &mut Scratch, out: &mut [f64]) {
        debug_assert_eq!(x.len(), self.n);
        debug_assert_eq!(u.len(), self.m);
        self.deriv_raw(x, u, &mut s.slots, &mut s.fg, out);
    }

    /// `f(x) + Σ_i g_i(x) u_i`.
    pub fn deriv(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        let mut s = self.scratch();
        let mut out = vec![0.0; self.n];
        self.deriv_into(x, u, &mut s, &mut out);
        out
    }

    /// One classical RK4 step of length `dt` with `u` held constant, written to `out`.
    pub fn step_into(&self, x: &[f64], u: &[f64], dt: f64, s: &mut Scratch, out: &mut [f64]) {
        assert_eq!(
            x.len(),
            self.n,
            "state has {} entries, expected {}",
            x.len(),
            self.n
        );
        assert_eq!(
            u.len(),
            self.m,
            "input has {} entries, expected {}",
            u.len(),
            self.m
        );
        let n = self.n;
        let Scratch { slots, fg, k, xt } = s;
        let [k1, k2, k3, k4] = k;
        let xt = &mut xt[..n];
        self.deriv_raw(x, u, slots, fg, k1);
        for j in 0..n {
            xt[j] = x[j] + 0.5 * dt * k1[j];
        }
        self.deriv_raw(xt, u, slots, fg, k2);
        for j in 0..n {
            xt[j] = x[j] + 0.5 * dt * k2[j];
        }
        self.deriv_raw(xt, u, slots, fg, k3);
        for j in 0..n {
            xt[j] = x[j] + dt * k3[j];
        }
        self.deriv_raw(xt, u, slots, fg, k4);
        for j in 0..n {
            out[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }

    /// One RK4 step (zero-order hold on u): the black-box `h(x, u)`.
    pub fn step(&self, x: &[f64], u: &[f64], dt: f64) -> Vec<f64> {
        let mut s = self.scratch();
        let mut out = vec![0.0; self.n];
        self.step_into(x, u, dt, &mut s, &mut out);
        out
    }

    /// Open-loop simulation: `inputs.len()` = H inputs give H+1 states
    /// (the first is `x0`).
    pub fn simulate(&self, x0: &[f64], inputs: &[Vec<f64>], dt: f64) -> Vec<Vec<f64>> {
        let mut s = self.scratch();
        let mut states = Vec::with_capacity(inputs.len() + 1);
        states.push(x0.to_vec());
        for u in inputs {
            let mut next = vec![0.0; self.n];
            self.step_into(states.last().expect("non-empty"), u, dt, &mut s, &mut next);
            states.push(next);
        }
        states
    }

    /// Buffers for [`Plant::step_lanes`] with up to `lanes` points.
    pub fn lane_scratch(&self, lanes: usize) -> LaneScratch {
        let n = self.n;
        LaneScratch {
            lanes,
            slots: self.tape.lane_scratch(lanes),
            fg: vec![0.0; n * (self.m + 1) * lanes],
            k: std::array::from_fn(|_| vec![0.0; n * lanes]),
            xt: vec![0.0; n * lanes],
        }
    }

    /// `out = f(x) + Σ_i g_i(x) u_i` at `lanes` points (row-major, batched tape).
    fn deriv_lanes(
        &self,
        xs: &[f64],
        us: &[f64],
        lanes: usize,
        slots: &mut [f64],
        fg: &mut [f64],
        out: &mut [f64],
    ) {
        let (n, m) = (self.n, self.m);
        let w = n * (m + 1);
        self.tape
            .eval_lanes(symbolic::op::F64Point(&[]), xs, n, lanes, slots, fg);
        for j in 0..lanes {
            let fgj = &fg[j * w..(j + 1) * w];
            let o = &mut out[j * n..(j + 1) * n];
            o.copy_from_slice(&fgj[..n]);
            for (i, &ui) in us[j * m..(j + 1) * m].iter().enumerate() {
                let col = &fgj[n * (i + 1)..n * (i + 2)];
                for (oj, &gij) in o.iter_mut().zip(col) {
                    *oj += gij * ui;
                }
            }
        }
    }

    /// [`Plant::step_into`] at `lanes` points at once: `xs` (`lanes × n`)
    /// and `us` (`lanes × m`) row-major, the next states into `out`. Bit for
    /// bit the point-by-point steps (the same f64 operations per lane).
    ///
    /// # Panics
    /// If `lanes` exceeds the scratch's lanes or a buffer is too small.
    pub fn step_lanes(
        &self,
        xs: &[f64],
        us: &[f64],
        dt: f64,
        lanes: usize,
        s: &mut LaneScratch,
        out: &mut [f64],
    ) {
        assert!(
            lanes <= s.lanes,
            "step_lanes: {lanes} lanes > scratch's {}",
            s.lanes
        );
        let n = self.n;
        let len = n * lanes;
        let LaneScratch {
            slots, fg, k, xt, ..
        } = s;
        let [k1, k2, k3, k4] = k;
        self.deriv_lanes(xs, us, lanes, slots, fg, k1);
        for j in 0..len {
            xt[j] = xs[j] + 0.5 * dt * k1[j];
        }
        self.deriv_lanes(xt, us, lanes, slots, fg, k2);
        for j in 0..len {
            xt[j] = xs[j] + 0.5 * dt * k2[j];
        }
        self.deriv_lanes(xt, us, lanes, slots, fg, k3);
        for j in 0..len {
            xt[j] = xs[j] + dt * k3[j];
        }
        self.deriv_lanes(xt, us, lanes, slots, fg, k4);
        for j in 0..len {
            out[j] = xs[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
}

/// Reusable buffers for [`Plant::step_lanes`].
#[derive(Clone, Debug)]
pub struct LaneScratch {
    lanes: usize,
    slots: Vec<f64>,
    fg: Vec<f64>,
    k: [Vec<f64>; 4],
    xt: Vec<f64>,
}
