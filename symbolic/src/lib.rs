//! The one IR of koopcert.
//!
//! An expression DAG, hash-consed, with nodes stored children-first (a node's
//! children always have smaller ids). Everything downstream — the prover, the
//! SMT-LIB writer, the Rust writer — reads the same graph, so the verified
//! expression and the shipped expression cannot drift apart.
//!
//! * [`op`]: the one table of operations: a [`op::Domain`] trait (one method
//!   per primitive), `Op::apply` and `Op::der` written once over any domain,
//!   and the printed names.
//! * [`graph`]: the DAG, builders and f64 evaluation.
//! * [`tape`]: a compiled instruction tape for batched evaluation in hot loops.
//! * [`interval`]: interval arithmetic with outward rounding.
//! * [`names`]: the rules for system, state and input names (spec files and
//!   model files alike).
//! * [`fsutil`]: crash-safe (atomic, fsynced) file writes for every output.
//! * [`budget`]: the shared budget of a run (wall-clock limit, Ctrl-C flag)
//!   that the trainer, the CEGIS loop and the searches check.
//! * [`diff`]: gradients (reverse mode) and JVPs (forward mode) as new IR nodes.
//! * [`parse`]: infix expression strings as used in spec files.
//! * [`simplify`]: egg rewriting with sound real-arithmetic rules.
//! * [`smt`]: SMT-LIB 2.6 text (exact literals, symbols, terms per dialect,
//!   scripts), shared by the writers and the verifier's queries and lemmas.
//! * [`nn`]: network weights and builders for Φ, V, a, b from trained weights.
//! * [`plant`]: the true plant, the deployed feedback law and the closed-loop
//!   expressions `W = V∘Φ`, `k(x)`, `Ẇ = ∇W·(f + G k)`.

pub mod budget;
pub mod diff;
pub mod fsutil;
pub mod graph;
pub mod interval;
pub mod names;
pub mod nn;
pub mod op;
pub mod parse;
pub mod plant;
pub mod simplify;
pub mod smt;
pub mod tape;

pub use graph::{Graph, Id, Node};
pub use interval::Interval;
pub use op::{Domain, Op};
pub use tape::Tape;
