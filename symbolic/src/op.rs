//! The one table of operations.
//!
//! Each op's meaning is written once here, generic over the domain (as
//! CasADi's `calculus.hpp` writes each op's value and derivative once over a
//! scalar type): [`Domain`] has one method per primitive, [`Op::apply`] is
//! the one exhaustive dispatch from an op to that method, and [`Op::der`]
//! writes each op's partial derivatives once in the domain's own ops. The
//! domains: f64 ([`F64Point`]), outward-rounded intervals ([`IntervalBox`]),
//! the IR builder ([`Graph`], so derivatives are new nodes), forward-mode
//! duals over any of them ([`Dual`]), and, outside this module, egg nodes
//! (`simplify`), SMT-LIB terms (`smt`), batched f64 chunks (`tape`), affine
//! forms (`verify::affine`), Rust tokens (`emit::rust`) and the per-box
//! lemma writers' interval steps (`verify::solver::{ground, lemmas}`). Names
//! (infix, function, SMT-LIB, uninterpreted-function) are declared here
//! once. A new op fails to compile until [`Domain`] has its method, so every
//! domain must give it a meaning. Which ops the per-box lemma writers can
//! state affinely is declared here too ([`Op::lemma_step`], an
//! [`LemmaStep`] per op), so no writer matches over [`Op`] with a wildcard.

use crate::graph::{Graph, Id};
use crate::interval::Interval;

/// One operation of the IR.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Op {
    /// A constant: the f64 (stored as bits, `-0.0` normalised to `0.0`) read as an exact rational.
    Const(u64),
    /// The variable with this index.
    Var(u32),
    /// `a + b`
    Add,
    /// `a - b`
    Sub,
    /// `a * b`
    Mul,
    /// `a / b`
    Div,
    /// `-a`
    Neg,
    /// `a ^ k` for an integer `k`.
    Powi(i32),
    /// `sqrt(a)` (defined for `a >= 0`).
    Sqrt,
    /// `|a|`
    Abs,
    /// `tanh(a)`
    Tanh,
    /// `sin(a)`
    Sin,
    /// `cos(a)`
    Cos,
    /// `exp(a)`
    Exp,
    /// `atan(a)`, in `(−π/2, π/2)`.
    Atan,
    /// `log(a)`, the natural logarithm (defined for `a > 0`).
    Log,
    /// `sign(a)`: 1, 0, −1 for `a > 0`, `a = 0`, `a < 0`. Internal: the
    /// derivative of `abs` (not a function of the expression syntax, see
    /// [`Op::FUNCTIONS`]).
    Sign,
}

impl Op {
    /// A constant op for this value (`-0.0` becomes `0.0`, so both hash alike).
    pub fn constant(v: f64) -> Op {
        let v = if v == 0.0 { 0.0 } else { v };
        Op::Const(v.to_bits())
    }

    /// The constant's value, if this is a constant.
    pub fn const_value(self) -> Option<f64> {
        match self {
            Op::Const(bits) => Some(f64::from_bits(bits)),
            Op::Var(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Powi(_)
            | Op::Sqrt
            | Op::Abs
            | Op::Tanh
            | Op::Sin
            | Op::Cos
            | Op::Exp
            | Op::Atan
            | Op::Log
            | Op::Sign => None,
        }
    }

    /// The variable's index, if this is a variable.
    pub fn var_index(self) -> Option<u32> {
        match self {
            Op::Var(i) => Some(i),
            Op::Const(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Powi(_)
            | Op::Sqrt
            | Op::Abs
            | Op::Tanh
            | Op::Sin
            | Op::Cos
            | Op::Exp
            | Op::Atan
            | Op::Log
            | Op::Sign => None,
        }
    }

    /// Number of children.
    pub fn arity(self) -> usize {
        match self {
            Op::Const(_) | Op::Var(_) => 0,
            Op::Neg
            | Op::Powi(_)
            | Op::Sqrt
            | Op::Abs
            | Op::Tanh
            | Op::Sin
            | Op::Cos
            | Op::Exp
            | Op::Atan
            | Op::Log
            | Op::Sign => 1,
            Op::Add | Op::Sub | Op::Mul | Op::Div => 2,
        }
    }

    /// f64 value given the children's values (`a`, `b`; `b` unused for unary ops).
    /// A variable's value is not known here (NaN); callers substitute it.
    #[inline]
    pub fn eval(self, a: f64, b: f64) -> f64 {
        self.apply(&mut F64Point(&[]), &[a, b])
    }

    /// Interval extension with outward rounding given the children's
    /// intervals (a variable ranges over the whole line here).
    #[inline]
    pub fn interval(self, a: Interval, b: Interval) -> Interval {
        self.apply(&mut IntervalBox(&[]), &[a, b])
    }

    /// The value of `op(args)` in the domain `d`: the one dispatch from op to
    /// the domain's primitive. `args` holds the children's values (`arity()`
    /// of them are read; leaves read none).
    #[inline(always)]
    pub fn apply<D: Domain + ?Sized>(self, d: &mut D, args: &[D::Val]) -> D::Val {
        match self {
            Op::Const(bits) => d.constant(f64::from_bits(bits)),
            Op::Var(i) => d.var(i),
            Op::Add => d.add(&args[0], &args[1]),
            Op::Sub => d.sub(&args[0], &args[1]),
            Op::Mul => d.mul(&args[0], &args[1]),
            Op::Div => d.div(&args[0], &args[1]),
            Op::Neg => d.neg(&args[0]),
            Op::Powi(k) => d.powi(&args[0], k),
            Op::Sqrt => d.sqrt(&args[0]),
            Op::Abs => d.abs(&args[0]),
            Op::Tanh => d.tanh(&args[0]),
            Op::Sin => d.sin(&args[0]),
            Op::Cos => d.cos(&args[0]),
            Op::Exp => d.exp(&args[0]),
            Op::Atan => d.atan(&args[0]),
            Op::Log => d.log(&args[0]),
            Op::Sign => d.sign(&args[0]),
        }
    }

    /// Partial derivatives `[∂/∂a, ∂/∂b]` of `this = op(a, b)` written once in
    /// the domain's own ops (over [`Graph`]: new IR nodes; over f64: numbers;
    /// over intervals: enclosures of the derivative wherever the arguments
    /// range). The second entry is 0 for unary ops, both are 0 for leaves.
    /// `this` is reused where the derivative is expressed through the value
    /// (`d tanh = 1 − this²`, `d exp = this`, `d sqrt = 0.5 / this`,
    /// `d/db (a/b) = −this/b`).
    pub fn der<D: Domain + ?Sized>(self, d: &mut D, this: &D::Val, args: &[D::Val]) -> [D::Val; 2] {
        let zero = d.constant(0.0);
        match self {
            Op::Const(_) | Op::Var(_) => [zero.clone(), zero],
            Op::Add => {
                let one = d.constant(1.0);
                [one.clone(), one]
            }
            Op::Sub => {
                let one = d.constant(1.0);
                let m1 = d.constant(-1.0);
                [one, m1]
            }
            Op::Mul => [args[1].clone(), args[0].clone()],
            Op::Div => {
                // d/da = 1/b ; d/db = -a/b^2 = -this/b
                let one = d.constant(1.0);
                let inv_b = d.div(&one, &args[1]);
                let t = d.div(this, &args[1]);
                let db = d.neg(&t);
                [inv_b, db]
            }
            Op::Neg => [d.constant(-1.0), zero],
            Op::Powi(k) => {
                let da = match k {
                    0 => zero.clone(),
                    1 => d.constant(1.0),
                    2 => {
                        let two = d.constant(2.0);
                        d.mul(&two, &args[0])
                    }
                    _ => {
                        let kc = d.constant(k as f64);
                        let p = d.powi(&args[0], k - 1);
                        d.mul(&kc, &p)
                    }
                };
                [da, zero]
            }
            Op::Sqrt => {
                // 1 / (2 sqrt a)
                let half = d.constant(0.5);
                [d.div(&half, this), zero]
            }
            // sign(a): the derivative away from 0 and, at 0, 0 — a member of
            // the Clarke gradient [-1, 1] (the interval domain encloses the
            // whole gradient over a box containing 0), so a linearisation at
            // 0 is finite.
            Op::Abs => [d.sign(&args[0]), zero],
            Op::Tanh => {
                let one = d.constant(1.0);
                let sq = d.mul(this, this);
                [d.sub(&one, &sq), zero]
            }
            Op::Sin => [d.cos(&args[0]), zero],
            Op::Cos => {
                let s = d.sin(&args[0]);
                [d.neg(&s), zero]
            }
            Op::Exp => [this.clone(), zero],
            Op::Atan => {
                // 1 / (1 + a²)
                let one = d.constant(1.0);
                let sq = d.mul(&args[0], &args[0]);
                let den = d.add(&one, &sq);
                [d.div(&one, &den), zero]
            }
            Op::Log => {
                let one = d.constant(1.0);
                [d.div(&one, &args[0]), zero]
            }
            // 0 away from 0, undefined at 0: `0 / a` (NaN at 0 in f64, ENTIRE
            // over an interval containing 0).
            Op::Sign => [d.div(&zero, &args[0]), zero],
        }
    }

    /// Printed name: the infix operator or function name.
    pub const fn name(self) -> &'static str {
        match self {
            Op::Const(_) => "const",
            Op::Var(_) => "var",
            Op::Add => "+",
            Op::Sub => "-",
            Op::Mul => "*",
            Op::Div => "/",
            Op::Neg => "neg",
            Op::Powi(_) => "^",
            Op::Sqrt => "sqrt",
            Op::Abs => "abs",
            Op::Tanh => "tanh",
            Op::Sin => "sin",
            Op::Cos => "cos",
            Op::Exp => "exp",
            Op::Atan => "atan",
            Op::Log => "log",
            Op::Sign => "sign",
        }
    }

    /// SMT-LIB spelling of the operator (`None` for leaves and for `Sign`,
    /// which SMT-LIB has no function for: the writer spells it with `ite`;
    /// `Powi` is written as repeated multiplication by the writer, `Abs`/
    /// `Sqrt`/transcendental functions need the target dialect's support or
    /// lemmas).
    pub fn smt_name(self) -> Option<&'static str> {
        match self {
            Op::Const(_) | Op::Var(_) => None,
            Op::Add => Some("+"),
            Op::Sub => Some("-"),
            Op::Mul => Some("*"),
            Op::Div => Some("/"),
            Op::Neg => Some("-"),
            Op::Powi(_) => Some("^"),
            Op::Sqrt => Some("sqrt"),
            Op::Abs => Some("abs"),
            Op::Tanh => Some("tanh"),
            Op::Sin => Some("sin"),
            Op::Cos => Some("cos"),
            Op::Exp => Some("exp"),
            Op::Atan => Some("atan"),
            Op::Log => Some("log"),
            Op::Sign => None,
        }
    }

    /// The functions of the expression syntax, in the order they are listed
    /// to users (their [`Op::name`]s are reserved words, see [`crate::names`]).
    pub const FUNCTIONS: [Op; 8] = [
        Op::Sin,
        Op::Cos,
        Op::Tanh,
        Op::Exp,
        Op::Sqrt,
        Op::Abs,
        Op::Atan,
        Op::Log,
    ];

    /// The function of the expression syntax called `name`, if any.
    pub fn function(name: &str) -> Option<Op> {
        Op::FUNCTIONS.into_iter().find(|op| op.name() == name)
    }

    /// Name of the uninterpreted function standing for this op in SMT-LIB
    /// text that leaves its meaning open (translation validation, lemmas):
    /// `f_<name>` for the non-rational functions, `None` for the rest.
    pub fn uf_name(self) -> Option<&'static str> {
        match self {
            Op::Tanh => Some("f_tanh"),
            Op::Sin => Some("f_sin"),
            Op::Cos => Some("f_cos"),
            Op::Exp => Some("f_exp"),
            Op::Atan => Some("f_atan"),
            Op::Log => Some("f_log"),
            Op::Sqrt => Some("f_sqrt"),
            Op::Const(_)
            | Op::Var(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Powi(_)
            | Op::Abs
            | Op::Sign => None,
        }
    }

    /// Where the op is defined: everywhere, or only where one child (by
    /// position) is non-zero (`a / d`, `d ^ k` with `k < 0`), non-negative
    /// (`sqrt`) or positive (`log`).
    pub fn definedness(self) -> Definedness {
        match self {
            Op::Div => Definedness::NonZero(1),
            Op::Powi(k) if k < 0 => Definedness::NonZero(0),
            Op::Sqrt => Definedness::NonNegative(0),
            Op::Log => Definedness::Positive(0),
            Op::Powi(_)
            | Op::Const(_)
            | Op::Var(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Neg
            | Op::Abs
            | Op::Tanh
            | Op::Sin
            | Op::Cos
            | Op::Exp
            | Op::Atan
            | Op::Sign => Definedness::Everywhere,
        }
    }

    /// The increasing transcendental functions written through `exp`
    /// (`tanh x = 1 − 2/(exp(2x) + 1)`), for writers that state their facts
    /// through `exp`; `None` for every other op.
    pub fn exp_based(self) -> Option<ExpBased> {
        match self {
            Op::Tanh => Some(ExpBased::Tanh),
            Op::Exp => Some(ExpBased::Exp),
            Op::Const(_)
            | Op::Var(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Powi(_)
            | Op::Sqrt
            | Op::Abs
            | Op::Sin
            | Op::Cos
            | Op::Atan
            | Op::Log
            | Op::Sign => None,
        }
    }

    /// How the per-box lemma writers (`verify::solver::{ground, lemmas,
    /// quantized}`) state this op's step: which ops are linear (exact in
    /// both their interval and affine sections) and which have an affine
    /// lemma. The one place that says so: a new op fails to compile here
    /// until it is given a [`LemmaStep`], and a new `LemmaStep` fails to
    /// compile in every writer until each handles it.
    pub fn lemma_step(self) -> LemmaStep {
        match self {
            Op::Const(_) => LemmaStep::Constant,
            Op::Var(i) => LemmaStep::Variable(i),
            Op::Add => LemmaStep::Add,
            Op::Sub => LemmaStep::Sub,
            Op::Neg => LemmaStep::Neg,
            Op::Mul => LemmaStep::Mul,
            Op::Powi(2) => LemmaStep::Square,
            Op::Abs => LemmaStep::Abs,
            Op::Tanh => LemmaStep::Tanh,
            Op::Powi(_)
            | Op::Div
            | Op::Sqrt
            | Op::Sin
            | Op::Cos
            | Op::Exp
            | Op::Atan
            | Op::Log
            | Op::Sign => LemmaStep::Unsupported,
        }
    }

    /// True for ops whose value is not a rational function of the children.
    pub fn is_transcendental(self) -> bool {
        match self {
            Op::Tanh | Op::Sin | Op::Cos | Op::Exp | Op::Atan | Op::Log | Op::Sqrt => true,
            Op::Const(_)
            | Op::Var(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Powi(_)
            | Op::Abs
            | Op::Sign => false,
        }
    }
}

/// The increasing transcendental functions written through `exp` (see [`Op::exp_based`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ExpBased {
    /// `tanh`, as `1 − 2/(exp(2x) + 1)`.
    Tanh,
    /// `exp`.
    Exp,
}

impl ExpBased {
    /// The op.
    pub fn op(self) -> Op {
        match self {
            ExpBased::Tanh => Op::Tanh,
            ExpBased::Exp => Op::Exp,
        }
    }
}

/// How the per-box lemma writers state an op's step (see
/// [`Op::lemma_step`]). `Add`, `Sub`, `Neg` are linear, `Mul` is linear in
/// each operand. The prover forms every op affinely (`verify::affine`); the
/// lemma writers' affine sections re-state only these steps and reject a
/// node whose step is [`LemmaStep::Unsupported`], so the caller refines its
/// box or proves the root by intervals instead.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LemmaStep {
    /// A constant: its value, exact (no step).
    Constant,
    /// Variable `i`: the box's centre and radius (`x_i = m_i + r_i ε_i`).
    Variable(u32),
    /// `a + b`: exact on the forms.
    Add,
    /// `a - b`: exact on the forms.
    Sub,
    /// `-a`: exact on the forms.
    Neg,
    /// `a · b`: linear with a constant operand, a square when both operands
    /// are one node, else the product of two forms.
    Mul,
    /// `a ^ 2`.
    Square,
    /// `|a|`, with `a` on one side of 0.
    Abs,
    /// `tanh a`: the mean-value step with end-point facts.
    Tanh,
    /// No affine lemma (`/`, other powers, `sqrt`, `sin`, `cos`, `exp`,
    /// `atan`, `log`, `sign`).
    Unsupported,
}

/// Where an op is defined (see [`Op::definedness`]); the `usize` is the
/// position of the child the condition is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Definedness {
    /// Defined for all real arguments.
    Everywhere,
    /// Defined where this child is not 0.
    NonZero(usize),
    /// Defined where this child is at least 0.
    NonNegative(usize),
    /// Defined where this child is above 0.
    Positive(usize),
}

impl Definedness {
    /// Whether an enclosure `arg` of the conditioned child shows the op
    /// defined at every point it covers (a NaN end point shows nothing).
    pub fn holds_on(self, arg: Interval) -> bool {
        match self {
            Definedness::Everywhere => true,
            Definedness::NonZero(_) => arg.lo > 0.0 || arg.hi < 0.0,
            Definedness::NonNegative(_) => arg.lo >= 0.0,
            Definedness::Positive(_) => arg.lo > 0.0,
        }
    }
}

/// A domain the ops are evaluated in: one method per primitive. [`Op::apply`]
/// maps an op to its method and [`Op::der`] writes derivatives through these
/// methods, so a domain only says what each primitive means for its values.
pub trait Domain {
    /// A value of the domain (a number, an interval, a node id, a term, ...).
    type Val: Clone;
    /// The constant `v` (an exact rational).
    fn constant(&mut self, v: f64) -> Self::Val;
    /// Variable `i`.
    fn var(&mut self, i: u32) -> Self::Val;
    /// `a + b`
    fn add(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val;
    /// `a - b`
    fn sub(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val;
    /// `a * b`
    fn mul(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val;
    /// `a / b`
    fn div(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val;
    /// `-a`
    fn neg(&mut self, a: &Self::Val) -> Self::Val;
    /// `a ^ k`
    fn powi(&mut self, a: &Self::Val, k: i32) -> Self::Val;
    /// `sqrt(a)`
    fn sqrt(&mut self, a: &Self::Val) -> Self::Val;
    /// `|a|`
    fn abs(&mut self, a: &Self::Val) -> Self::Val;
    /// `tanh(a)`
    fn tanh(&mut self, a: &Self::Val) -> Self::Val;
    /// `sin(a)`
    fn sin(&mut self, a: &Self::Val) -> Self::Val;
    /// `cos(a)`
    fn cos(&mut self, a: &Self::Val) -> Self::Val;
    /// `exp(a)`
    fn exp(&mut self, a: &Self::Val) -> Self::Val;
    /// `atan(a)`
    fn atan(&mut self, a: &Self::Val) -> Self::Val;
    /// `log(a)` (natural logarithm)
    fn log(&mut self, a: &Self::Val) -> Self::Val;
    /// `sign(a)`: 1, 0, −1 for `a > 0`, `a = 0`, `a < 0` (the derivative of
    /// `abs`; an interval domain encloses the Clarke gradient, `[-1, 1]`
    /// over an interval containing 0).
    fn sign(&mut self, a: &Self::Val) -> Self::Val;
}

/// f64 arithmetic (std's functions) at the point `x` (variable `i` is
/// `x[i]`, NaN beyond it). Every value is the same f64 operation the IR has
/// always meant, so results are bit-for-bit those of [`Graph::eval`].
#[derive(Clone, Copy, Debug)]
pub struct F64Point<'a>(pub &'a [f64]);

impl Domain for F64Point<'_> {
    type Val = f64;
    #[inline]
    fn constant(&mut self, v: f64) -> f64 {
        v
    }
    #[inline]
    fn var(&mut self, i: u32) -> f64 {
        self.0.get(i as usize).copied().unwrap_or(f64::NAN)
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
        a.powi(k)
    }
    #[inline]
    fn sqrt(&mut self, a: &f64) -> f64 {
        a.sqrt()
    }
    #[inline]
    fn abs(&mut self, a: &f64) -> f64 {
        a.abs()
    }
    #[inline]
    fn tanh(&mut self, a: &f64) -> f64 {
        a.tanh()
    }
    #[inline]
    fn sin(&mut self, a: &f64) -> f64 {
        a.sin()
    }
    #[inline]
    fn cos(&mut self, a: &f64) -> f64 {
        a.cos()
    }
    #[inline]
    fn exp(&mut self, a: &f64) -> f64 {
        a.exp()
    }
    #[inline]
    fn atan(&mut self, a: &f64) -> f64 {
        a.atan()
    }
    #[inline]
    fn log(&mut self, a: &f64) -> f64 {
        a.ln()
    }
    #[inline]
    fn sign(&mut self, a: &f64) -> f64 {
        sign_f64(*a)
    }
}

/// `sign(a)` in f64: exactly `0.0` at ±0 (unlike [`f64::signum`], which is
/// ±1 there), 1 above, −1 below, NaN for NaN. The generated controller
/// writes the same comparisons inline (`emit::rust`).
#[inline]
pub fn sign_f64(a: f64) -> f64 {
    if a > 0.0 {
        1.0
    } else if a < 0.0 {
        -1.0
    } else if a == 0.0 {
        0.0
    } else {
        a
    }
}

/// Outward-rounded interval arithmetic over the box `x` (variable `i` ranges
/// over `x[i]`, the whole line beyond it): every real value of an expression
/// over the box lies in its interval.
#[derive(Clone, Copy, Debug)]
pub struct IntervalBox<'a>(pub &'a [Interval]);

impl Domain for IntervalBox<'_> {
    type Val = Interval;
    #[inline]
    fn constant(&mut self, v: f64) -> Interval {
        Interval::point(v)
    }
    #[inline]
    fn var(&mut self, i: u32) -> Interval {
        self.0.get(i as usize).copied().unwrap_or(Interval::ENTIRE)
    }
    #[inline]
    fn add(&mut self, a: &Interval, b: &Interval) -> Interval {
        *a + *b
    }
    #[inline]
    fn sub(&mut self, a: &Interval, b: &Interval) -> Interval {
        *a - *b
    }
    #[inline]
    fn mul(&mut self, a: &Interval, b: &Interval) -> Interval {
        *a * *b
    }
    #[inline]
    fn div(&mut self, a: &Interval, b: &Interval) -> Interval {
        *a / *b
    }
    #[inline]
    fn neg(&mut self, a: &Interval) -> Interval {
        -*a
    }
    #[inline]
    fn powi(&mut self, a: &Interval, k: i32) -> Interval {
        a.powi(k)
    }
    #[inline]
    fn sqrt(&mut self, a: &Interval) -> Interval {
        a.sqrt()
    }
    #[inline]
    fn abs(&mut self, a: &Interval) -> Interval {
        a.abs()
    }
    #[inline]
    fn tanh(&mut self, a: &Interval) -> Interval {
        a.tanh()
    }
    #[inline]
    fn sin(&mut self, a: &Interval) -> Interval {
        a.sin()
    }
    #[inline]
    fn cos(&mut self, a: &Interval) -> Interval {
        a.cos()
    }
    #[inline]
    fn exp(&mut self, a: &Interval) -> Interval {
        a.exp()
    }
    #[inline]
    fn atan(&mut self, a: &Interval) -> Interval {
        a.atan()
    }
    #[inline]
    fn log(&mut self, a: &Interval) -> Interval {
        a.ln()
    }
    #[inline]
    fn sign(&mut self, a: &Interval) -> Interval {
        a.sign()
    }
}

/// The IR builder as a domain: values are (hash-consed) node ids, so
/// [`Op::der`] over a graph builds the derivative as new IR nodes.
impl Domain for Graph {
    type Val = Id;
    fn constant(&mut self, v: f64) -> Id {
        Graph::constant(self, v)
    }
    fn var(&mut self, i: u32) -> Id {
        Graph::var(self, i)
    }
    fn add(&mut self, a: &Id, b: &Id) -> Id {
        self.add_node(Op::Add, [*a, *b])
    }
    fn sub(&mut self, a: &Id, b: &Id) -> Id {
        self.add_node(Op::Sub, [*a, *b])
    }
    fn mul(&mut self, a: &Id, b: &Id) -> Id {
        self.add_node(Op::Mul, [*a, *b])
    }
    fn div(&mut self, a: &Id, b: &Id) -> Id {
        self.add_node(Op::Div, [*a, *b])
    }
    fn neg(&mut self, a: &Id) -> Id {
        self.add_node(Op::Neg, [*a, *a])
    }
    fn powi(&mut self, a: &Id, k: i32) -> Id {
        self.add_node(Op::Powi(k), [*a, *a])
    }
    fn sqrt(&mut self, a: &Id) -> Id {
        self.add_node(Op::Sqrt, [*a, *a])
    }
    fn abs(&mut self, a: &Id) -> Id {
        self.add_node(Op::Abs, [*a, *a])
    }
    fn tanh(&mut self, a: &Id) -> Id {
        self.add_node(Op::Tanh, [*a, *a])
    }
    fn sin(&mut self, a: &Id) -> Id {
        self.add_node(Op::Sin, [*a, *a])
    }
    fn cos(&mut self, a: &Id) -> Id {
        self.add_node(Op::Cos, [*a, *a])
    }
    fn exp(&mut self, a: &Id) -> Id {
        self.add_node(Op::Exp, [*a, *a])
    }
    fn atan(&mut self, a: &Id) -> Id {
        self.add_node(Op::Atan, [*a, *a])
    }
    fn log(&mut self, a: &Id) -> Id {
        self.add_node(Op::Log, [*a, *a])
    }
    fn sign(&mut self, a: &Id) -> Id {
        self.add_node(Op::Sign, [*a, *a])
    }
}

/// Forward-mode differentiation over any domain `D`: a value is
/// `(value, tangent)`, variable `i` has tangent `seed[i]` (0 beyond it), and
/// each op's tangent is `Σ ∂op/∂arg · tangent(arg)` with the partials from
/// [`Op::der`] — so the JVP needs no derivative table of its own.
#[derive(Debug)]
pub struct Dual<'a, D: Domain> {
    /// The domain of values and tangents.
    pub inner: &'a mut D,
    /// Value of every variable.
    pub point: &'a [D::Val],
    /// Tangent of every variable (the direction).
    pub seed: &'a [D::Val],
}

impl<D: Domain> Dual<'_, D> {
    fn lift(&mut self, op: Op, args: &[(D::Val, D::Val)]) -> (D::Val, D::Val) {
        let vals: Vec<D::Val> = args.iter().map(|a| a.0.clone()).collect();
        let v = op.apply(self.inner, &vals);
        let parts = op.der(self.inner, &v, &vals);
        let mut t: Option<D::Val> = None;
        for (p, a) in parts.iter().zip(args) {
            let term = self.inner.mul(p, &a.1);
            t = Some(match t {
                None => term,
                Some(prev) => self.inner.add(&prev, &term),
            });
        }
        let t = t.unwrap_or_else(|| self.inner.constant(0.0));
        (v, t)
    }
}

impl<D: Domain> Domain for Dual<'_, D> {
    type Val = (D::Val, D::Val);
    fn constant(&mut self, v: f64) -> Self::Val {
        (self.inner.constant(v), self.inner.constant(0.0))
    }
    fn var(&mut self, i: u32) -> Self::Val {
        let v = match self.point.get(i as usize) {
            Some(v) => v.clone(),
            None => self.inner.var(i),
        };
        let t = match self.seed.get(i as usize) {
            Some(t) => t.clone(),
            None => self.inner.constant(0.0),
        };
        (v, t)
    }
    fn add(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        self.lift(Op::Add, &[a.clone(), b.clone()])
    }
    fn sub(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        self.lift(Op::Sub, &[a.clone(), b.clone()])
    }
    fn mul(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        self.lift(Op::Mul, &[a.clone(), b.clone()])
    }
    fn div(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        self.lift(Op::Div, &[a.clone(), b.clone()])
    }
    fn neg(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Neg, std::slice::from_ref(a))
    }
    fn powi(&mut self, a: &Self::Val, k: i32) -> Self::Val {
        self.lift(Op::Powi(k), std::slice::from_ref(a))
    }
    fn sqrt(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Sqrt, std::slice::from_ref(a))
    }
    fn abs(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Abs, std::slice::from_ref(a))
    }
    fn tanh(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Tanh, std::slice::from_ref(a))
    }
    fn sin(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Sin, std::slice::from_ref(a))
    }
    fn cos(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Cos, std::slice::from_ref(a))
    }
    fn exp(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Exp, std::slice::from_ref(a))
    }
    fn atan(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Atan, std::slice::from_ref(a))
    }
    fn log(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Log, std::slice::from_ref(a))
    }
    fn sign(&mut self, a: &Self::Val) -> Self::Val {
        self.lift(Op::Sign, std::slice::from_ref(a))
    }
}
