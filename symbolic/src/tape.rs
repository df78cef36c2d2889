//! A compiled instruction tape: the reachable sub-DAG of some roots,
//! renumbered into dense slots, evaluated by a flat loop (no tree walking).
//!
//! [`Tape::new`] is the one place that turns roots into a children-first slot
//! program: slot `k` holds the `k`-th node of [`Graph::reachable`]. The f64
//! and interval evaluators here, the affine prover (`verify::affine`), the
//! controller evaluator and the slot-allocating Rust writer (`emit::rust`)
//! all read a [`Tape`]'s instructions.

use crate::graph::{Graph, Id};
use crate::interval::Interval;
use crate::op::{Domain, F64Point, IntervalBox, Op};

/// One instruction: `slot[k] = op(slot[a], slot[b])`, with `k` the position in the tape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instr {
    /// The op (`Var(i)` reads input `i`, `Const` loads the constant).
    pub op: Op,
    /// First child slot.
    pub a: u32,
    /// Second child slot.
    pub b: u32,
}

/// A compiled tape for evaluating several roots at many points.
#[derive(Clone, Debug)]
pub struct Tape {
    instrs: Vec<Instr>,
    outputs: Vec<u32>,
    num_vars: usize,
}

impl Tape {
    /// Compile the roots of `g`.
    pub fn new(g: &Graph, roots: &[Id]) -> Self {
        let order = g.reachable(roots);
        let mut slot = vec![u32::MAX; g.len()];
        let mut instrs = Vec::with_capacity(order.len());
        let mut num_vars = g.num_vars();
        for (k, id) in order.iter().enumerate() {
            let n = g.node(*id);
            let ar = n.op.arity();
            let a = if ar >= 1 { slot[n.args[0].index()] } else { 0 };
            let b = if ar >= 2 { slot[n.args[1].index()] } else { 0 };
            if let Op::Var(i) = n.op {
                num_vars = num_vars.max(i as usize + 1);
            }
            instrs.push(Instr { op: n.op, a, b });
            slot[id.index()] = k as u32;
        }
        let outputs = roots.iter().map(|r| slot[r.index()]).collect();
        Tape {
            instrs,
            outputs,
            num_vars,
        }
    }

    /// Number of instructions.
    pub fn len(&self) -> usize {
        self.instrs.len()
    }

    /// True if there are no instructions.
    pub fn is_empty(&self) -> bool {
        self.instrs.is_empty()
    }

    /// Number of outputs.
    pub fn num_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// Number of inputs the tape reads (at least the graph's variable count).
    pub fn num_vars(&self) -> usize {
        self.num_vars
    }

    /// The instructions.
    pub fn instrs(&self) -> &[Instr] {
        &self.instrs
    }

    /// The slot of every root, in the order the roots were given.
    pub fn outputs(&self) -> &[u32] {
        &self.outputs
    }

    /// A scratch buffer of the right size for [`Tape::eval_with`].
    pub fn scratch(&self) -> Vec<f64> {
        vec![0.0; self.instrs.len()]
    }

    /// Evaluate at `x`, writing the outputs to `out`, using `scratch`
    /// (from [`Tape::scratch`]) so no allocation happens per call.
    #[inline]
    pub fn eval_with(&self, x: &[f64], scratch: &mut [f64], out: &mut [f64]) {
        for (k, ins) in self.instrs.iter().enumerate() {
            let args = [scratch[ins.a as usize], scratch[ins.b as usize]];
            scratch[k] = ins.op.apply(&mut F64Point(x), &args);
        }
        for (o, &s) in out.iter_mut().zip(&self.outputs) {
            *o = scratch[s as usize];
        }
    }

    /// Evaluate at `x` (allocates; for convenience).
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        let mut s = self.scratch();
        let mut out = vec![0.0; self.outputs.len()];
        self.eval_with(x, &mut s, &mut out);
        out
    }

    /// Evaluate at many points: `xs` is row-major (`points × n_vars`), the
    /// result row-major (`points × num_outputs`). Instruction-major over
    /// chunks of points: the op is matched once per instruction and chunk, and
    /// the inner loop is a straight loop over the chunk. Every value is
    /// computed by the same f64 operation as [`Op::eval`], so results are
    /// bit-for-bit those of [`Tape::eval`] and [`Graph::eval`].
    ///
    /// Panics if `n_vars` does not cover every variable the tape reads (a
    /// variable would read another column) or `xs.len()` is not a multiple of
    /// `n_vars`. With `n_vars == 0` there are no points and the result is empty.
    pub fn eval_batch(&self, xs: &[f64], n_vars: usize) -> Vec<f64> {
        if n_vars == 0 {
            return Vec::new();
        }
        let reads = self
            .instrs
            .iter()
            .filter_map(|i| i.op.var_index().map(|v| v as usize + 1))
            .max()
            .unwrap_or(0);
        assert!(
            n_vars >= reads,
            "eval_batch: {n_vars} columns but the tape reads variable {}",
            reads.saturating_sub(1)
        );
        assert!(
            xs.len().checked_rem(n_vars) == Some(0),
            "eval_batch: {} values is not a multiple of {n_vars} columns",
            xs.len()
        );
        let n_pts = xs.len() / n_vars;
        let n_out = self.outputs.len();
        let mut out = vec![0.0; n_pts * n_out];
        let mut slots = vec![0.0; self.instrs.len() * CHUNK];
        let mut start = 0;
        while start < n_pts {
            let c = CHUNK.min(n_pts - start);
            let rows = start * n_vars..(start + c) * n_vars;
            self.eval_lanes(
                F64Point(&[]),
                &xs[rows],
                n_vars,
                c,
                &mut slots,
                &mut out[start * n_out..(start + c) * n_out],
            );
            start += c;
        }
        out
    }

    /// A slot buffer for [`Tape::eval_lanes`] with `lanes` points.
    pub fn lane_scratch(&self, lanes: usize) -> Vec<f64> {
        vec![0.0; self.instrs.len() * lanes]
    }

    /// Evaluate at `lanes` points at once without allocating: `xs` is
    /// row-major (`lanes × n_vars`), `out` row-major (`lanes ×
    /// num_outputs`), `slots` from [`Tape::lane_scratch`] with at least
    /// `lanes` lanes. Instruction-major: the op is matched once per
    /// instruction and the inner loop is a straight loop over the lanes.
    /// The elementary functions are `math`'s (a stateless f64 domain such as
    /// `F64Point(&[])` or the controller's `RuntimeF64(&[])`, whose `var` is
    /// never called); every lane's value is computed by the same f64
    /// operation as a point evaluation through `math`, so the results are bit
    /// for bit those of one point at a time.
    ///
    /// # Panics
    /// If a buffer is too small for `lanes` points.
    pub fn eval_lanes<M: Domain<Val = f64> + Copy>(
        &self,
        math: M,
        xs: &[f64],
        n_vars: usize,
        lanes: usize,
        slots: &mut [f64],
        out: &mut [f64],
    ) {
        let n_out = self.outputs.len();
        assert!(
            xs.len() >= lanes * n_vars
                && out.len() >= lanes * n_out
                && slots.len() >= lanes * self.instrs.len(),
            "eval_lanes: buffers too small for {lanes} lanes"
        );
        let mut chunk = Chunk {
            slots,
            k: 0,
            c: lanes,
            stride: lanes,
            xs,
            n_vars,
            math,
        };
        for (k, ins) in self.instrs.iter().enumerate() {
            chunk.k = k;
            ins.op.apply(&mut chunk, &[ins.a, ins.b]);
        }
        for j in 0..lanes {
            for (o, &s) in self.outputs.iter().enumerate() {
                out[j * n_out + o] = chunk.slots[s as usize * lanes + j];
            }
        }
    }

    /// Interval evaluation over the box `x` (outward rounded).
    pub fn eval_interval_with(
        &self,
        x: &[Interval],
        scratch: &mut Vec<Interval>,
        out: &mut [Interval],
    ) {
        scratch.clear();
        for ins in &self.instrs {
            let arg = |s: u32| scratch.get(s as usize).copied().unwrap_or(Interval::ENTIRE);
            let v = ins.op.apply(&mut IntervalBox(x), &[arg(ins.a), arg(ins.b)]);
            scratch.push(v);
        }
        for (o, &s) in out.iter_mut().zip(&self.outputs) {
            *o = scratch[s as usize];
        }
    }

    /// Interval evaluation over the box `x` (allocates).
    pub fn eval_interval(&self, x: &[Interval]) -> Vec<Interval> {
        let mut s = Vec::with_capacity(self.instrs.len());
        let mut out = vec![Interval::ENTIRE; self.outputs.len()];
        self.eval_interval_with(x, &mut s, &mut out);
        out
    }
}

/// Chunk size of [`Tape::eval_batch`] (points per instruction pass).
const CHUNK: usize = 64;

/// The batched f64 domain of [`Tape::eval_lanes`]: a value is a slot (the
/// `c` lanes' values of one instruction, `stride` apart per instruction),
/// each method writes instruction `k`'s slot by a straight loop of `math`'s
/// operation, so results are bit-for-bit those of a point evaluation.
struct Chunk<'a, M> {
    /// `stride` values per instruction.
    slots: &'a mut [f64],
    /// The instruction being written.
    k: usize,
    /// Lanes in use.
    c: usize,
    /// Values per instruction in `slots`.
    stride: usize,
    /// All points, row-major.
    xs: &'a [f64],
    /// Columns of `xs`.
    n_vars: usize,
    /// The scalar elementary functions.
    math: M,
}

impl<M: Domain<Val = f64> + Copy> Chunk<'_, M> {
    #[inline(always)]
    fn unary(&mut self, a: u32, mut f: impl FnMut(f64) -> f64) -> u32 {
        let st = self.stride;
        let (before, rest) = self.slots.split_at_mut(self.k * st);
        let a = &before[a as usize * st..a as usize * st + self.c];
        for (d, &x) in rest[..self.c].iter_mut().zip(a) {
            *d = f(x);
        }
        self.k as u32
    }

    #[inline(always)]
    fn binary(&mut self, a: u32, b: u32, mut f: impl FnMut(f64, f64) -> f64) -> u32 {
        let st = self.stride;
        let (before, rest) = self.slots.split_at_mut(self.k * st);
        let a = &before[a as usize * st..a as usize * st + self.c];
        let b = &before[b as usize * st..b as usize * st + self.c];
        for ((d, &x), &y) in rest[..self.c].iter_mut().zip(a).zip(b) {
            *d = f(x, y);
        }
        self.k as u32
    }
}

impl<M: Domain<Val = f64> + Copy> Domain for Chunk<'_, M> {
    type Val = u32;
    #[inline(always)]
    fn constant(&mut self, v: f64) -> u32 {
        let k = self.k;
        let st = self.stride;
        self.slots[k * st..k * st + self.c].fill(v);
        k as u32
    }
    #[inline(always)]
    fn var(&mut self, i: u32) -> u32 {
        let (k, n_vars, st) = (self.k, self.n_vars, self.stride);
        let col = &self.xs[i as usize..];
        for (j, d) in self.slots[k * st..k * st + self.c].iter_mut().enumerate() {
            *d = col[j * n_vars];
        }
        k as u32
    }
    #[inline(always)]
    fn add(&mut self, a: &u32, b: &u32) -> u32 {
        let mut m = self.math;
        self.binary(*a, *b, |x, y| m.add(&x, &y))
    }
    #[inline(always)]
    fn sub(&mut self, a: &u32, b: &u32) -> u32 {
        let mut m = self.math;
        self.binary(*a, *b, |x, y| m.sub(&x, &y))
    }
    #[inline(always)]
    fn mul(&mut self, a: &u32, b: &u32) -> u32 {
        let mut m = self.math;
        self.binary(*a, *b, |x, y| m.mul(&x, &y))
    }
    #[inline(always)]
    fn div(&mut self, a: &u32, b: &u32) -> u32 {
        let mut m = self.math;
        self.binary(*a, *b, |x, y| m.div(&x, &y))
    }
    #[inline(always)]
    fn neg(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.neg(&x))
    }
    #[inline(always)]
    fn powi(&mut self, a: &u32, k: i32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.powi(&x, k))
    }
    #[inline(always)]
    fn sqrt(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.sqrt(&x))
    }
    #[inline(always)]
    fn abs(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.abs(&x))
    }
    #[inline(always)]
    fn tanh(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.tanh(&x))
    }
    #[inline(always)]
    fn sin(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.sin(&x))
    }
    #[inline(always)]
    fn cos(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.cos(&x))
    }
    #[inline(always)]
    fn exp(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.exp(&x))
    }
    #[inline(always)]
    fn atan(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.atan(&x))
    }
    #[inline(always)]
    fn log(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.log(&x))
    }
    #[inline(always)]
    fn sign(&mut self, a: &u32) -> u32 {
        let mut m = self.math;
        self.unary(*a, |x| m.sign(&x))
    }
}
