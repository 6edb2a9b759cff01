use opde_eval::{CalibrationCase, fit_temperature, mean_nll};

/// A small deterministic generator (xorshift64*), so the test needs no RNG crate.
struct Xorshift(u64);

impl Xorshift {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Cases whose true bin is drawn from `softmax(logits / t_true)`: a model whose logits are right
/// up to the temperature `t_true`.
fn cases_with_temperature(t_true: f64, n: usize) -> Vec<CalibrationCase> {
    let mut rng = Xorshift(0x9E37_79B9_7F4A_7C15);
    (0..n)
        .map(|_| {
            let logits: Vec<f32> = (0..40).map(|_| (4.0 * rng.uniform()) as f32).collect();
            let w: Vec<f64> = logits.iter().map(|&l| (l as f64 / t_true).exp()).collect();
            let total: f64 = w.iter().sum();
            let mut u = rng.uniform() * total;
            let truth = w
                .iter()
                .position(|&x| {
                    u -= x;
                    u <= 0.0
                })
                .unwrap_or(w.len() - 1);
            CalibrationCase::new(logits, truth).expect("valid")
        })
        .collect()
}

#[test]
fn mean_nll_matches_a_hand_computed_value() {
    // softmax([0, ln 3]) = [1/4, 3/4]: −ln(3/4) = 0.287 682; at T = 1/2 the logits double:
    // softmax([0, ln 9]) = [1/10, 9/10]: −ln(0.9) = 0.105 361.
    let c = CalibrationCase::new(vec![0.0, 3f32.ln()], 1).expect("valid");
    assert!((mean_nll(std::slice::from_ref(&c), 1.0) - 0.287_682).abs() < 1e-6);
    assert!((mean_nll(&[c], 0.5) - 0.105_361).abs() < 1e-6);
}

#[test]
fn fit_temperature_recovers_the_temperature_of_the_data() {
    for t_true in [0.5, 1.0, 2.0] {
        let cases = cases_with_temperature(t_true, 4000);
        let t = fit_temperature(&cases).expect("cases") as f64;
        assert!(
            (t / t_true - 1.0).abs() < 0.08,
            "fitted {t}, data made at {t_true}"
        );
        // It is the minimum: nudging it either way costs.
        let best = mean_nll(&cases, t);
        assert!(best <= mean_nll(&cases, t * 1.1) && best <= mean_nll(&cases, t / 1.1));
    }
}

#[test]
fn fit_temperature_refuses_no_cases_and_bad_logits() {
    assert!(fit_temperature(&[]).is_err());
    assert!(CalibrationCase::new(vec![0.0, f32::NAN], 0).is_err());
    assert!(CalibrationCase::new(vec![0.0, 1.0], 2).is_err());
}
