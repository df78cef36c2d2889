//! SMT-LIB 2.6 text from the simplified IR. The writer lives in
//! [`symbolic::smt`] (the verifier's queries and lemmas use the same
//! literals and terms without depending on a writer crate); it is
//! re-exported here for the writers' callers.

pub use symbolic::smt::*;
