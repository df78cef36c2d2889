//! koopcert writers, all reading the same simplified IR: SMT-LIB 2 text
//! ([`smt`]), standalone Rust controller crates ([`rust`]) and audit
//! print-outs ([`audit`]).

pub mod audit;
pub mod rust;
pub mod smt;
