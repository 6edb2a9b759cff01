use opde_eval::{
    CalibrationCase, Temperatures, fit_temperatures, mean_nll, mean_reflection_nll,
    paired_difference,
};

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

fn softmax(v: &[f32]) -> Vec<f64> {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let e: Vec<f64> = v.iter().map(|&x| (x as f64 - max).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|x| x / s).collect()
}

/// Cases over 2 × 20 bins whose true bin is drawn from the distribution the logits give under
/// `truth`: a model that is right up to those temperatures.
fn cases_made_with(truth: Temperatures, n: usize) -> Vec<CalibrationCase> {
    let mut rng = Xorshift(0x9E37_79B9_7F4A_7C15);
    (0..n)
        .map(|_| {
            // One half a little likelier, so the reflection is neither sure nor a coin toss.
            let tilt = 3.0 * rng.uniform() - 1.5;
            let logits: Vec<f32> = (0..40)
                .map(|i| (4.0 * rng.uniform() + if i < 20 { tilt } else { 0.0 }) as f32)
                .collect();
            let p = softmax(&truth.apply(&logits, 2));
            let mut u = rng.uniform();
            let index = p
                .iter()
                .position(|&x| {
                    u -= x;
                    u <= 0.0
                })
                .unwrap_or(p.len() - 1);
            CalibrationCase::new(logits, index).expect("valid")
        })
        .collect()
}

#[test]
fn nll_matches_hand_computed_values() {
    // Logits [0, ln 3 | ln 2, ln 2] over 2 × 2 bins: softmax = [1, 3, 2, 2] / 8.
    let logits = vec![0.0, 3f32.ln(), 2f32.ln(), 2f32.ln()];
    let c = CalibrationCase::new(logits.clone(), 1).expect("valid");
    let plain = Temperatures::default();
    let cases = std::slice::from_ref(&c);
    // −ln(3/8) = 0.980 829; the true reflection (half 0) holds 4/8: −ln 0.5 = ln 2.
    assert!((mean_nll(cases, 2, &plain) - 0.980_829).abs() < 1e-6);
    assert!((mean_reflection_nll(cases, 2, &plain) - std::f64::consts::LN_2).abs() < 1e-6);
    // T_r = 1 is plain temperature scaling: at T = 1/2 the weights square: [1, 9, 4, 4] / 18.
    let half = Temperatures {
        revolution: 0.5,
        reflection: 1.0,
    };
    assert!((mean_nll(cases, 2, &half) - (18f64 / 9.0).ln()).abs() < 1e-6);
    // The reflection temperature leaves p(a | r) alone and sharpens p(r): z = [ln 4, ln 4] is
    // even, so any T_r keeps 1/2; calibrated log-probabilities still sum to one.
    let sharp = Temperatures {
        revolution: 1.0,
        reflection: 0.25,
    };
    assert!((mean_reflection_nll(cases, 2, &sharp) - std::f64::consts::LN_2).abs() < 1e-6);
    let total: f64 = softmax(&sharp.apply(&logits, 2)).iter().sum();
    assert!((total - 1.0).abs() < 1e-9);
}

#[test]
fn fit_recovers_the_temperatures_of_the_data() {
    for (rev, refl) in [(1.0, 1.0), (0.5, 1.0), (1.0, 0.4), (2.0, 0.5)] {
        let truth = Temperatures {
            revolution: rev,
            reflection: refl,
        };
        let cases = cases_made_with(truth, 6000);
        let t = fit_temperatures(&cases, 2).expect("cases");
        assert!(
            (t.revolution / rev - 1.0).abs() < 0.1 && (t.reflection / refl - 1.0).abs() < 0.15,
            "fitted {t:?}, data made at {truth:?}"
        );
    }
}

#[test]
fn fit_refuses_no_cases_and_bad_logits() {
    assert!(fit_temperatures(&[], 2).is_err());
    let odd = CalibrationCase::new(vec![0.0, 1.0, 2.0], 0).expect("valid");
    assert!(
        fit_temperatures(&[odd], 2).is_err(),
        "3 bins are not 2 halves"
    );
    assert!(CalibrationCase::new(vec![0.0, f32::NAN], 0).is_err());
    assert!(CalibrationCase::new(vec![0.0, 1.0], 2).is_err());
}

/// The paired difference against hand-computed numbers: differences 1, 2, 3, 6 have mean 3 and
/// sample standard deviation √(14/3), so a standard error of √(14/3) / 2.
#[test]
fn paired_difference_is_the_mean_gap_and_its_standard_error() {
    let b = [0.5, 1.0, -1.0, 2.0];
    let a = [1.5, 3.0, 2.0, 8.0];
    let (mean, se) = paired_difference(&a, &b);
    assert!((mean - 3.0).abs() < 1e-12, "{mean}");
    assert!((se - (14.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12, "{se}");
    // A constant gap is certain; one pair or none says nothing.
    assert_eq!(
        paired_difference(&[2.0, 3.0, 4.0], &[1.0, 2.0, 3.0]),
        (1.0, 0.0)
    );
    assert_eq!(paired_difference(&[1.0], &[0.0]), (0.0, 0.0));
    assert_eq!(paired_difference(&[], &[]), (0.0, 0.0));
}
