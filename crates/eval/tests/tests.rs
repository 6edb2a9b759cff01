mod calibration;
mod plot;
mod policies;
