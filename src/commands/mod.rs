//! The subcommands of `obm`, one module each: argument parsing and console output only; the work is
//! done by the library crates.

pub mod eval;
pub mod simulate;
pub mod train;
