//! The wgpu backend (`--features wgpu`) gives the CPU backend's logits. Runs where a Vulkan (or
//! Metal, DX12) adapter is available — on a CPU-only Linux machine, Debian's
//! `mesa-vulkan-drivers` (lavapipe) is one — and says why it is skipped elsewhere.

#[cfg(feature = "wgpu")]
#[test]
fn wgpu_logits_match_the_cpu_backend() {
    use burn::prelude::*;
    use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use opde_model::{Axes, InputTensors, ModelConfig, device_by_name, prepare};

    use crate::fixture::{seen_by, spec_of, stepped_shaft};

    let gpu = match device_by_name("gpu") {
        Ok(d) => d,
        Err(e) => {
            eprintln!("skipped: {e}");
            return;
        }
    };
    let cpu = Device::flex();
    let mesh = stepped_shaft();
    let spec = spec_of(&mesh);
    let init = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 480.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -0.7),
    );
    let cfg = ModelConfig::cpu();
    let cloud = seen_by(&mesh, &init, 8000, 1);
    let x = prepare(&cloud, &spec, &init, &cfg, Axes::Initial, 1).expect("prepares");
    cpu.seed(3);
    let net = cfg.init(32, &cpu).expect("valid");
    let on_gpu = net.clone().to_device(&gpu);
    let a: Vec<f32> = net
        .forward(&InputTensors::new(&x, &cpu))
        .into_data()
        .try_to_vec()
        .expect("f32");
    let b: Vec<f32> = on_gpu
        .forward(&InputTensors::new(&x, &gpu))
        .into_data()
        .try_to_vec()
        .expect("f32");
    // Tolerance: f32 sums in another order over up to 2,048 terms; 1e-3 absolute on logits of
    // order 0.1–1 is far below what changes a softmax visibly.
    let worst = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f32::max);
    eprintln!(
        "wgpu vs cpu: worst |Δ logit| = {worst:.2e} over {} candidates",
        a.len()
    );
    assert!(
        worst < 1e-3,
        "wgpu logits differ from the CPU's by up to {worst}"
    );
}

#[cfg(not(feature = "wgpu"))]
#[test]
fn wgpu_logits_match_the_cpu_backend() {
    eprintln!(
        "skipped: built without the wgpu feature (cargo test -p opde-model --features wgpu runs it where a Vulkan adapter exists)"
    );
}
