//! The one table of operations.
//!
//! Each op defines, in exhaustive matches: its arity, its f64 value, its
//! partial derivatives (as new IR nodes), its interval extension with outward
//! rounding, and its printed names (infix and SMT-LIB). Writers elsewhere
//! (Rust tokens in `emit`) also match exhaustively on [`Op`], so adding an op
//! fails to compile until every table is extended.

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
            _ => None,
        }
    }

    /// Number of children.
    pub fn arity(self) -> usize {
        match self {
            Op::Const(_) | Op::Var(_) => 0,
            Op::Neg | Op::Powi(_) | Op::Sqrt | Op::Abs | Op::Tanh | Op::Sin | Op::Cos | Op::Exp => {
                1
            }
            Op::Add | Op::Sub | Op::Mul | Op::Div => 2,
        }
    }

    /// f64 value given the children's values (`a`, `b`; `b` unused for unary ops).
    /// A variable's value is not known here; callers substitute it.
    #[inline]
    pub fn eval(self, a: f64, b: f64) -> f64 {
        match self {
            Op::Const(bits) => f64::from_bits(bits),
            Op::Var(_) => f64::NAN,
            Op::Add => a + b,
            Op::Sub => a - b,
            Op::Mul => a * b,
            Op::Div => a / b,
            Op::Neg => -a,
            Op::Powi(k) => a.powi(k),
            Op::Sqrt => a.sqrt(),
            Op::Abs => a.abs(),
            Op::Tanh => a.tanh(),
            Op::Sin => a.sin(),
            Op::Cos => a.cos(),
            Op::Exp => a.exp(),
        }
    }

    /// Interval extension with outward rounding given the children's intervals.
    pub fn interval(self, a: Interval, b: Interval) -> Interval {
        match self {
            Op::Const(bits) => Interval::point(f64::from_bits(bits)),
            Op::Var(_) => Interval::ENTIRE,
            Op::Add => a + b,
            Op::Sub => a - b,
            Op::Mul => a * b,
            Op::Div => a / b,
            Op::Neg => -a,
            Op::Powi(k) => a.powi(k),
            Op::Sqrt => a.sqrt(),
            Op::Abs => a.abs(),
            Op::Tanh => a.tanh(),
            Op::Sin => a.sin(),
            Op::Cos => a.cos(),
            Op::Exp => a.exp(),
        }
    }

    /// Partial derivatives `[∂/∂a, ∂/∂b]` of the node `this = op(a, b)`, as IR
    /// nodes in `g` (the second entry is meaningless for unary ops). Reuses
    /// `this` where the derivative is expressed through the value (tanh, exp).
    pub fn partials(self, g: &mut Graph, this: Id, a: Id, b: Id) -> [Id; 2] {
        let zero = g.constant(0.0);
        match self {
            Op::Const(_) | Op::Var(_) => [zero, zero],
            Op::Add => {
                let one = g.constant(1.0);
                [one, one]
            }
            Op::Sub => {
                let one = g.constant(1.0);
                let m1 = g.constant(-1.0);
                [one, m1]
            }
            Op::Mul => [b, a],
            Op::Div => {
                // d/da = 1/b ; d/db = -a/b^2 = -this/b
                let one = g.constant(1.0);
                let inv_b = g.div(one, b);
                let t = g.div(this, b);
                let db = g.neg(t);
                [inv_b, db]
            }
            Op::Neg => [g.constant(-1.0), zero],
            Op::Powi(k) => {
                let d = match k {
                    0 => zero,
                    1 => g.constant(1.0),
                    2 => {
                        let two = g.constant(2.0);
                        g.mul(two, a)
                    }
                    _ => {
                        let kc = g.constant(k as f64);
                        let p = g.powi(a, k - 1);
                        g.mul(kc, p)
                    }
                };
                [d, zero]
            }
            Op::Sqrt => {
                // 1 / (2 sqrt a)
                let half = g.constant(0.5);
                let d = g.div(half, this);
                [d, zero]
            }
            Op::Abs => {
                // sign(a) = a / |a| (undefined at 0, like the derivative)
                let d = g.div(a, this);
                [d, zero]
            }
            Op::Tanh => {
                let one = g.constant(1.0);
                let sq = g.mul(this, this);
                [g.sub(one, sq), zero]
            }
            Op::Sin => [g.cos(a), zero],
            Op::Cos => {
                let s = g.sin(a);
                [g.neg(s), zero]
            }
            Op::Exp => [this, zero],
        }
    }

    /// Printed name: the infix operator or function name.
    pub fn name(self) -> &'static str {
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
        }
    }

    /// SMT-LIB spelling of the operator (`None` for leaves; `Powi` is
    /// written as repeated multiplication by the writer, `Abs`/`Sqrt`/
    /// transcendental functions need the target dialect's support or lemmas).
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
        }
    }

    /// True for ops whose value is not a rational function of the children.
    pub fn is_transcendental(self) -> bool {
        match self {
            Op::Tanh | Op::Sin | Op::Cos | Op::Exp | Op::Sqrt => true,
            Op::Const(_)
            | Op::Var(_)
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Powi(_)
            | Op::Abs => false,
        }
    }
}
