//! egg simplification (to be written).
