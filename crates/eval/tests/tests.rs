mod calibration;
mod certify;
mod common;
mod plot;
mod policies;
mod rules;
mod task_rule;
