//! opde's decisions: the pose distribution over the candidate grid, the task policies
//! (reflection, pose window, n-fold), and coverage/precision tables. Scores any
//! `PoseDistribution`, whatever produced it (no dependency on the network).

mod calibration;
mod certify;
mod curves;
mod distribution;
mod error;
mod metrics;
mod plot;
mod policy;
mod reliability;
mod revolution_check;
mod rules;

pub use calibration::{
    CalibrationCase, TEMPERATURE_RANGE, Temperatures, fit_revolution_power, fit_temperatures,
    log_sum_exp, mean_nll, mean_nlls, mean_reflection_nll, paired_difference,
};
pub use certify::{
    Bootstrap, Certificate, ScoredCase, binomial_cdf, certify, certify_at_least,
    clopper_pearson_lower, clopper_pearson_upper, min_decisions, scene_bootstrap, score_case,
};
pub use curves::{Curve, plot_curves};
pub use distribution::{CircularStats, PoseDistribution, Window};
pub use error::EvalError;
pub use metrics::{Evaluation, Row, Tally, Unscored};
pub use plot::{PlotError, plot_distribution, register_bundled_font, title};
pub use policy::{Action, DEFAULT_TAU, DEFAULT_WINDOW_DEG, Decision, Outcome, Policy};
pub use reliability::{
    RELIABILITY_BINS, ReliabilityBin, ReliabilityPanel, expected_calibration_error,
    plot_reliability, reliability,
};
pub use revolution_check::RevolutionCheck;
pub use rules::{Rule, Threshold};
