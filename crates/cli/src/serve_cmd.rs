//! `opde serve`: validated settings, then `opde_serve::run` until SIGTERM or Ctrl-C.

use anyhow::{Result, anyhow};
use opde_serve::{Limits, ServeConfig, read_token_file};

use crate::args::ServeArgs;

pub fn run(a: ServeArgs) -> Result<()> {
    let limits = Limits::new(
        a.max_body_mib,
        a.max_points,
        a.max_poses,
        a.deadline_s,
        a.read_timeout_s,
    )
    .map_err(|m| anyhow!(m))?;
    let token = a
        .token_file
        .as_deref()
        .map(read_token_file)
        .transpose()
        .map_err(|m| anyhow!(m))?;
    let config = ServeConfig {
        models: a.models,
        token,
        limits,
        workers: a.workers,
        queue: a.queue,
    };
    opde_serve::run(&config, &a.listen)?;
    Ok(())
}
