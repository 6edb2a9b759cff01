//! Integration tests of opde-model: one binary, one module per concern.

mod backends;
mod fixture;
mod input;
mod network;
mod train;
