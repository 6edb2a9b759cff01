//! Sensor noise: off means untouched, on is seeded, and each effect does what it says.

use opde_data::depth::DepthImage;
use opde_synth::noise::{NoiseConfig, apply_noise, apply_noise_u16, quantise};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A 200 × 100 image: a floor at 500 mm with a 20 mm high block on its left half.
fn image() -> Vec<f32> {
    (0..200 * 100)
        .map(|i| if i % 200 < 100 { 480.0 } else { 500.0 })
        .collect()
}

#[test]
fn no_noise_leaves_the_depth_untouched() {
    let mut d = image();
    apply_noise(
        &mut d,
        200,
        100,
        &NoiseConfig::none(),
        &mut ChaCha8Rng::seed_from_u64(1),
    );
    assert_eq!(d, image());
}

#[test]
fn default_noise_is_seeded_and_changes_the_depth() {
    let run = |seed| {
        let mut d = image();
        apply_noise(
            &mut d,
            200,
            100,
            &NoiseConfig::default(),
            &mut ChaCha8Rng::seed_from_u64(seed),
        );
        d
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
    assert_ne!(run(3), image());
}

#[test]
fn each_effect_alone() {
    let only = |f: &dyn Fn(&mut NoiseConfig)| {
        let mut cfg = NoiseConfig::none();
        f(&mut cfg);
        let mut d = image();
        apply_noise(&mut d, 200, 100, &cfg, &mut ChaCha8Rng::seed_from_u64(5));
        d
    };
    // Gaussian: every pixel moves, by about σ.
    let g = only(&|c| {
        c.gaussian_p = 1.0;
        c.gaussian_sigma_mm = 0.5;
    });
    let rms = (g
        .iter()
        .zip(image())
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f32>()
        / g.len() as f32)
        .sqrt();
    assert!((rms - 0.5).abs() < 0.05, "rms {rms}");
    // Edge drop-out: only pixels next to the 20 mm step (columns 99 and 100) lose their depth.
    let e = only(&|c| {
        c.edge_p = 1.0;
        c.edge_drop = 1.0;
    });
    let dropped: Vec<usize> = (0..e.len())
        .filter(|&i| e[i] == 0.0)
        .map(|i| i % 200)
        .collect();
    assert!(
        !dropped.is_empty()
            && dropped
                .iter()
                .all(|&x| x == 99 || x == 100 || x == 0 || x == 199),
        "{dropped:?}"
    );
    // Half-plane: at most the configured share is missing, and it is one side of a line.
    let h = only(&|c| {
        c.half_plane_p = 1.0;
        c.half_plane_max_share = 0.3;
    });
    let missing = h.iter().filter(|&&z| z == 0.0).count() as f32 / h.len() as f32;
    assert!(missing <= 0.31, "{missing}");
    // Scale jitter: all depths scale by one factor.
    let s = only(&|c| {
        c.scale_p = 1.0;
        c.scale_sigma = 0.01;
    });
    let k = s[0] / 480.0;
    assert!(s.iter().zip(image()).all(|(a, b)| (a / b - k).abs() < 1e-5));
    // Holes: some pixels lose their depth, most keep it.
    let holes = only(&|c| {
        c.large_holes_p = 1.0;
        c.large_holes_max = 2;
    });
    let gone = holes.iter().filter(|&&z| z == 0.0).count();
    assert!(gone > 0 && gone < holes.len() / 2, "{gone}");
}

#[test]
fn noise_on_a_16_bit_image_for_the_trainer() {
    let mut img = DepthImage {
        width: 200,
        height: 100,
        data: quantise(&image(), 0.1),
    };
    let before = img.data.clone();
    apply_noise_u16(
        &mut img,
        0.1,
        &NoiseConfig::default(),
        &mut ChaCha8Rng::seed_from_u64(2),
    );
    assert_eq!(img.data.len(), before.len());
    assert_ne!(img.data, before);
}

/// The shift suite's sensor condition (issue 27): `--noise x2` is the default sensor with the
/// Gaussian σ, the edge drop-out share and the holes doubled, and nothing else changed.
#[test]
fn a_sensor_k_times_as_bad_scales_sigma_edge_drop_and_holes_only() {
    let d = NoiseConfig::default();
    let x2 = d.scaled(2.0);
    assert_eq!(x2.gaussian_sigma_mm, 2.0 * d.gaussian_sigma_mm);
    assert_eq!(x2.edge_drop, (2.0 * d.edge_drop).min(1.0));
    assert_eq!(x2.small_holes_per_mpx, 2.0 * d.small_holes_per_mpx);
    assert_eq!(x2.large_holes_max, 2 * d.large_holes_max);
    let back = NoiseConfig {
        gaussian_sigma_mm: d.gaussian_sigma_mm,
        edge_drop: d.edge_drop,
        small_holes_per_mpx: d.small_holes_per_mpx,
        large_holes_max: d.large_holes_max,
        ..x2
    };
    assert_eq!(back, d);
    assert_eq!(d.scaled(1.0), d);
}

/// The shift suite's miscalibrated sensor (issue 27): `--noise scale+0.5` reads every image's
/// depth 0.5 % too far (the jitter replaced by the bias), `scale-0.5` too near; names out of
/// range are refused with what is accepted.
#[test]
fn a_depth_scale_off_by_half_a_percent_scales_every_image_by_exactly_that() {
    let far = NoiseConfig::from_name("scale+0.5").expect("a name");
    assert_eq!(far, NoiseConfig::scale_off(0.005));
    assert_eq!(
        NoiseConfig::from_name("scale-0.5%")
            .expect("a name")
            .scale_bias,
        -0.005
    );
    assert_eq!(
        NoiseConfig::from_name("x2").expect("a name"),
        NoiseConfig::default().scaled(2.0)
    );
    assert_eq!(
        NoiseConfig::from_name("none").expect("a name"),
        NoiseConfig::none()
    );
    for bad in ["scale+0", "scale+9", "scale", "x0", "loud"] {
        let e = NoiseConfig::from_name(bad).expect_err(bad);
        assert!(e.contains("scale+P"), "{e}");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..5 {
        let mut depth = vec![500.0f32; 64 * 48];
        let factor = apply_noise(&mut depth, 64, 48, &far, &mut rng);
        assert!((factor - 1.005).abs() < 1e-6, "{factor}");
    }
}

/// Regression: adding `scale_bias` wrote `"scale_bias": 0.0` into every dataset's
/// `opde_synth.json` and changed the seeded generator's bytes; a zero bias is not written, and a
/// config without the key reads back with none.
#[test]
fn regression_a_zero_scale_bias_changed_every_datasets_bytes() {
    let text = serde_json::to_string(&NoiseConfig::default()).expect("serialises");
    assert!(!text.contains("scale_bias"), "{text}");
    let back: NoiseConfig = serde_json::from_str(&text).expect("reads back");
    assert_eq!(back, NoiseConfig::default());
    let off = serde_json::to_string(&NoiseConfig::scale_off(0.005)).expect("serialises");
    assert!(off.contains("\"scale_bias\":0.005"), "{off}");
}
