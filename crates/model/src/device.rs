//! Where the network runs. The model code is backend-agnostic: burn picks the backend from the
//! `Device`. Every build has the Flex CPU backend; the `wgpu` cargo feature adds burn's wgpu
//! backend (Vulkan, Metal, DX12; on a CPU-only Linux machine Mesa's lavapipe software Vulkan).

pub use burn::prelude::Device;

use crate::ModelError;

/// The device named on the command line: `cpu` (Flex) or `gpu` (wgpu, with the feature).
pub fn device_by_name(name: &str) -> Result<Device, ModelError> {
    match name {
        "cpu" => Ok(Device::flex()),
        "gpu" => gpu(),
        other => Err(ModelError::Device(format!(
            "unknown device {other:?}: expected cpu or gpu"
        ))),
    }
}

#[cfg(feature = "wgpu")]
fn gpu() -> Result<Device, ModelError> {
    use burn::prelude::Tensor;
    let device = Device::wgpu(burn::tensor::DeviceKind::DefaultDevice);
    // The device comes up lazily, and a machine without a usable adapter makes the backend
    // panic on first use: probe it once here and turn that into an error.
    let probe = device.clone();
    let works = std::panic::catch_unwind(move || {
        Tensor::<1>::zeros([1], &probe).into_data();
    })
    .is_ok();
    if works {
        Ok(device)
    } else {
        Err(ModelError::Device(
            "--device gpu: no usable GPU adapter (wgpu found no Vulkan, Metal or DX12 device; on Linux install a Vulkan driver, e.g. Debian's mesa-vulkan-drivers); use --device cpu".into(),
        ))
    }
}

#[cfg(not(feature = "wgpu"))]
fn gpu() -> Result<Device, ModelError> {
    Err(ModelError::Device(
        "--device gpu needs opde built with the wgpu feature (cargo install … --features wgpu); use --device cpu".into(),
    ))
}
