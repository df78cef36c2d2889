//! The built-in benchmark systems, embedded from `examples/systems/`.

use super::SystemSpec;

const BUILTIN_NAMES: [&str; 5] = ["pendulum", "vanderpol", "cartpole", "cartpole_paper", "hcw"];

/// Names of the built-in benchmark systems.
pub fn builtin_names() -> &'static [&'static str] {
    &BUILTIN_NAMES
}

/// The TOML text of a built-in system (embedded from `examples/systems/NAME.toml`).
pub fn builtin_source(name: &str) -> Option<&'static str> {
    Some(match name {
        "pendulum" => include_str!("../../../examples/systems/pendulum.toml"),
        "vanderpol" => include_str!("../../../examples/systems/vanderpol.toml"),
        "cartpole" => include_str!("../../../examples/systems/cartpole.toml"),
        "cartpole_paper" => include_str!("../../../examples/systems/cartpole_paper.toml"),
        "hcw" => include_str!("../../../examples/systems/hcw.toml"),
        _ => return None,
    })
}

/// A built-in benchmark spec (origin `builtin:NAME`), or `None` for an unknown name.
///
/// # Panics
/// If an embedded spec does not parse (a test checks that all do).
pub fn builtin(name: &str) -> Option<SystemSpec> {
    let src = builtin_source(name)?;
    Some(
        SystemSpec::from_toml_str(src, &format!("builtin:{name}"))
            .unwrap_or_else(|e| panic!("built-in spec '{name}' is invalid: {e}")),
    )
}
