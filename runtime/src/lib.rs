//! no_std, allocation-free helper routines for koopcert controllers:
//! Sontag's formula (stable form), the Lin–Sontag bounded variant,
//! saturation, small mat-vec, and the elementary functions that `core` lacks
//! for `f64` (`sqrt`, `exp`, `expm1`, `tanh`, `sin`, `cos`, `atan`, `log`,
//! `powi`).
//!
//! The code lives in `src/helpers.rs`, which is compiled and tested here and
//! copied verbatim (as `src/runtime.rs`) into every generated controller
//! crate, like CasADi's runtime helpers: the generated crate has no
//! dependencies. [`HELPERS_SOURCE`] is that file's text.
#![no_std]
// The msun constants are kept digit for digit as published, and `x - x`
// is msun's way to turn inf into NaN.
#![allow(clippy::excessive_precision, clippy::approx_constant, clippy::eq_op)]

include!("helpers.rs");

/// The verbatim source of the helpers, for code generators.
pub const HELPERS_SOURCE: &str = include_str!("helpers.rs");
