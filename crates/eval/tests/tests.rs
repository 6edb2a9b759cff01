mod calibration;
mod certify;
mod plot;
mod policies;
mod rules;
mod task_rule;
