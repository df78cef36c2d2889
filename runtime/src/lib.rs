//! no_std, allocation-free helper routines (Sontag's formula, saturation,
//! small mat-vec), compiled and tested here and copied verbatim into every
//! generated controller crate. (being written)
#![no_std]
