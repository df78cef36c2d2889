//! koopcert writers, all reading the same simplified IR: SMT-LIB 2 text
//! ([`smt`]), standalone Rust controller crates ([`rust`]) and audit
//! print-outs ([`audit`]); [`escape`] holds the one escaping routine per
//! format for outside text.

pub mod audit;
pub mod escape;
pub mod rust;
pub mod smt;
