//! opde-cell's tests: one binary, a module per concern.

mod approach;
mod common;
mod episodes;
mod rules;
