//! opde-api's tests: one module per concern.

mod demo;
mod ends_gate;
mod grid;
mod onboard;
mod revolution_gate;
mod scene;
mod shift;
mod shift_suite;
