//! koopcert inputs: system specs (TOML with symbolic dynamics, the built-in
//! benchmarks), RK4 simulation on the compiled tape, data sets (generate,
//! CSV write/read), the dfdx learner (encoder, decoder, CLF, EDMD) and what
//! held-out logged data show about a learned model (`evidence`).

pub mod closed_loop;
pub mod data;
pub mod diagnosis;
pub mod evidence;
pub mod learn;
pub mod sim;
pub mod spec;
