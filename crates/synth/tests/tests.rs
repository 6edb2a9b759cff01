//! Integration tests of opde-synth: one binary, one module per concern.

mod bad_input;
mod common;
mod dataset;
mod noise;
mod parts;
mod physics;
mod render;
