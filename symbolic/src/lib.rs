//! The one IR of koopcert.
//!
//! An expression DAG, hash-consed, with nodes stored children-first (a node's
//! children always have smaller ids). Everything downstream — the prover, the
//! checker, the SMT-LIB writers, the audit, the Rust writer and the closed
//! loop — reads one [`artifact::CompiledArtifact`] (one egg run), so the
//! verified expression and the shipped expression are the same nodes.
//!
//! * [`op`]: the one table of operations: a [`op::Domain`] trait (one method
//!   per primitive), `Op::apply` and `Op::der` written once over any domain,
//!   and the printed names.
//! * [`graph`]: the DAG, builders and f64 evaluation.
//! * [`tape`]: a compiled instruction tape for batched evaluation in hot loops.
//! * [`interval`]: interval arithmetic with outward rounding.
//! * [`names`]: the rules for system, state and input names (spec files and
//!   model files alike).
//! * [`budget`]: the shared budget of a run (wall-clock limit, Ctrl-C flag)
//!   that the trainer, the CEGIS loop and the searches check.
//! * [`diff`]: gradients (reverse mode) and JVPs (forward mode) as new IR nodes.
//! * [`parse`]: infix expression strings as used in spec files.
//! * [`simplify`]: egg rewriting with sound real-arithmetic rules.
//! * [`smt`]: SMT-LIB 2.6 text (exact literals, symbols, terms per dialect,
//!   scripts), shared by the writers and the verifier's queries and lemmas.
//! * [`nn`]: network weights and builders for Φ, V, a, b from trained weights.
//! * [`model`]: the trained model in memory ([`model::Model`]: system summary,
//!   networks, lifted model, training record) and its shape checks; no file
//!   format (that is `koopcert-io`'s).
//! * [`controller`]: the controller IR (Φ; V, a, b) and its in-tool evaluator.
//! * [`artifact`]: the one compiled artifact (controller, conditions, closed
//!   loop) from one egg run, with its canonical bytes and hash.
//! * [`hash`]: SHA-256 of model files and of compiled artifacts.
//! * [`plant`]: the true plant, the deployed feedback law and the closed-loop
//!   expressions `W = V∘Φ`, `k(x)`, `Ẇ = ∇W·(f + G k)`.

pub mod artifact;
pub mod budget;
pub mod controller;
pub mod diff;
pub mod graph;
pub mod hash;
pub mod interval;
pub mod model;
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
