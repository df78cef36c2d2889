//! One module per subcommand.

pub mod audit;
pub mod check;
pub mod check_spec;
pub mod data;
pub mod emit;
pub mod eval;
pub mod new;
pub mod run;
pub mod simulate;
pub mod smt;
pub mod systems;
pub mod train;
pub mod verify;
