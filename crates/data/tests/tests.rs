//! Integration tests of opde-data: one binary, one module per concern.

mod bad_input;
mod bop;
mod common;
mod depth;
mod object_spec;
mod poses;
mod real_data;
mod regressions;
mod round_trips;
