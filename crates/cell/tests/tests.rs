//! opde-cell's tests: one binary, a module per concern.

mod common;
mod episodes;
mod rules;
