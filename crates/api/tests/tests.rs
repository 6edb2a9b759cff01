//! opde-api's tests: one module per concern.

mod demo;
mod ends_gate;
mod grid;
mod onboard;
mod scene;
mod shift;
mod shift_suite;
