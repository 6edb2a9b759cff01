//! Integration tests of opde-model: one binary, one module per concern.

mod backends;
mod certification;
mod envelope;
mod evidence;
mod fixture;
mod input;
mod live_bytes;
mod network;
mod refine;
mod train;
