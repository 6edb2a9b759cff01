mod calibration;
mod certify;
mod common;
mod ends_alike;
mod plot;
mod policies;
mod rules;
mod task_rule;
