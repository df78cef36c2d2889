//! SHA-256, re-exported from [`symbolic::hash`] (where the compiled artifact is hashed too).

pub use symbolic::hash::sha256_hex;
