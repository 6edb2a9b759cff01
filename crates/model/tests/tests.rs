//! Integration tests of opde-model: one binary, one module per concern.

mod input;
mod network;
