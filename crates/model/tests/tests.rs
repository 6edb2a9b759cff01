//! Integration tests of opde-model: one binary, one module per concern.

mod fixture;
mod input;
mod network;
mod train;
