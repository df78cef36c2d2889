//! The closed-loop certificate on the true plant: a certified region of
//! attraction of the deployed controller, found in one branch-and-bound pass.
//!
//! With `W = V∘Φ`, the deployed law `k` (the emitted crate's `control`) and
//! `Ẇ = ∇ₓW·(f + G k)` ([`symbolic::plant::ClosedLoopIr`]), the certificate
//! states the largest level `c` found such that, with `Ω_c = {x ∈ X : W(x) ≤ c}`:
//! 1. `W > c` on the boundary ∂X;
//! 2. `W > 0` and `Ẇ < 0` on `{x ∈ Ω_c \ B_r : W(x) ≥ c_r}` (for Lin–Sontag
//!    also the lifted decrease `a < ū‖b‖₂`, which makes the runtime's
//!    projection onto `‖u‖ ≤ ū` the identity); inside `Ω_{c_r}`, where the
//!    claim ends, nothing is asked (`sublevel` leaves);
//! 3. `c > c_r`, where `c_r` is a proved upper bound of W over the closed ball `B_r`.
//!
//! Then every trajectory of `ẋ = f(x) + G(x) k(x)` from Ω_c stays in Ω_c and
//! enters `Ω_{c_r}` in finite time, and stays there (docs/closed-loop.md).
//!
//! Search: boxes of X are processed lowest lower bound of W first
//! ([`SearchOrder`]; level by level is the benchmark's baseline). A box on which the
//! obligations of 2 are proved needs nothing more; a box that is not proved
//! bounds `c` from above by its proved lower bound of W (Ω_c must miss it), and
//! a box that touches ∂X bounds `c` by its lower bound of W on the touching
//! faces. An upper estimate `c_hi` of the achievable level (W at re-checked
//! counterexamples and at face centres) and the least bound the leaves so far
//! put on `c` that no refinement can raise (a counterexample, a box at the
//! minimum width) tell which boxes can still lower the level: an unproved box is
//! refined only while its lower bound of W is below
//! `(1 − rel_tol)·min(c_hi, leaves' bound)`. A box left because its bound is
//! already at or above that limit does not lower it (it would ratchet the
//! limit down by `rel_tol` per such box), so the level ends within `rel_tol`
//! of what the search can reach. A box on which W is proved below
//! a bound of W on `B_r` found first needs no proof. A ball too large for W's
//! level sets (W on it above half the sampled level W allows) is shrunk
//! first ([`BallFit`]); the certificate records the radius used. Boxes meeting `B_r` are refined to `ball_width` so the
//! bound `c_r` is tight. The result is sound whatever the budget: a box left
//! when the budget ends is a bounding box with its proved lower bound of W.
//! The run's shared budget (time limit, Ctrl-C) is different: it stops the
//! search before the next box without enclosing what is left, and the verdict
//! is then `unknown` with no level (the leaves so far do not cover X).
//!
//! Every enclosure is the intersection of natural interval evaluation and
//! first-order affine arithmetic (both outward rounded), on the compiled
//! artifact's closed loop ([`ClosedLoopConditions::from_artifact`]: W, k and Ẇ
//! built from the simplified V, a, b the crate prints) in `koopcert run` and
//! `verify`, or on the raw IR ([`ClosedLoopConditions::build`]) that the
//! independent checker re-proves first.

use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use symbolic::artifact::CompiledArtifact;
use symbolic::budget::Budget;
use symbolic::model::Model;
use symbolic::op::Definedness;
use symbolic::plant::{
    ClosedLoopIr, ControlLaw, PlantIr, PlantMismatch, CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ,
    CL_NEG_W, CL_NUM, CL_W, CL_WDOT_DIRECT, CL_WDOT_STABLE,
};
use symbolic::{Interval, Tape};

use crate::affine::{noise_range, AffineScratch, AffineTape};
use crate::conditions::Region;
use crate::prover::{bisect_at, scaled_side, smear_side, widest_side, Argument, SplitRule};

mod certificate;
mod conditions;
mod result;
mod search;
pub use certificate::*;
pub use conditions::*;
pub use result::*;
pub use search::*;
