//! koopcert verification: the CLF conditions as IR, a sound branch-and-bound
//! prover over boxes in x, the counterexample-guided loop, certificate files
//! and an independent certificate checker.
//!
//! * [`conditions`]: `−V < 0`, `a < 0`, `a² − ū² s < 0` over x through Φ: the compiled artifact's or the raw ones.
//! * [`prover`]: interval, affine and mean-value branch-and-bound, parallel with rayon.
//! * [`affine`]: first-order affine arithmetic over the state box (keeps the correlation of `z = Φ(x)`).
//! * [`quadratic`]: second-order affine forms (the closed-loop conditions' evaluator).
//! * [`closed_loop`]: the certified region of attraction of the deployed controller on the true plant.
//! * [`cegis`]: train → prove → add counterexamples → train … (learner is a trait).
//! * [`certificate`]: `certificate.json` + the model copy, written atomically.
//! * [`check`]: re-checks a certificate folder without the search code or egg, and its compiled artifact.

// `!(x < 0.0)` is deliberate throughout: a NaN bound must count as "not proved".
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod affine;
pub mod cegis;
pub mod certificate;
pub mod check;
pub mod closed_loop;
pub mod conditions;
pub mod error;
pub mod hash;
pub mod prover;
pub mod quadratic;
pub mod solver;

pub use certificate::Certificate;
pub use conditions::{Conditions, Region};
pub use error::VerifyError;
pub use prover::{prove, ProofResult, ProverConfig, Verdict, VerdictKind};
