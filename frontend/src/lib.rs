//! koopcert inputs: system specs (TOML with symbolic dynamics, the built-in
//! benchmarks), RK4 simulation on the compiled tape, data sets (generate,
//! CSV write/read) and the dfdx learner (encoder, decoder, CLF, EDMD).

pub mod closed_loop;
pub mod data;
pub mod learn;
pub mod sim;
pub mod spec;
