//! Where the network runs. The model code is backend-agnostic: burn picks the backend from the
//! `Device`. This build carries the Flex CPU backend; a GPU needs burn's wgpu backend, which is
//! not compiled in yet (see ARCHITECTURE.md).

pub use burn::prelude::Device;

use crate::ModelError;

/// The device named on the command line: `cpu` (Flex).
pub fn device_by_name(name: &str) -> Result<Device, ModelError> {
    match name {
        "cpu" => Ok(Device::flex()),
        "gpu" => Err(ModelError::Config(
            "--device gpu needs a build with burn's wgpu backend, which this opde does not have yet; use --device cpu".into(),
        )),
        other => Err(ModelError::Config(format!(
            "unknown device {other:?}: expected cpu or gpu"
        ))),
    }
}
