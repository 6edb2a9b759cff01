//! What a service is started with.

use std::path::{Path, PathBuf};
use std::time::Duration;

/// Limits on one request; the defaults are `opde serve`'s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub body_bytes: usize,
    pub points: usize,
    pub poses: usize,
    /// From admission to the answer.
    pub deadline: Duration,
    /// For the request's header and, separately, its body.
    pub read_timeout: Duration,
}

impl Limits {
    /// Limits from a command line's numbers (MiB and seconds), each checked.
    pub fn new(
        body_mib: usize,
        points: usize,
        poses: usize,
        deadline_s: f64,
        read_timeout_s: f64,
    ) -> Result<Self, String> {
        let seconds = |v: f64, flag: &str| {
            if v.is_finite() && v > 0.0 && v <= 86_400.0 {
                Ok(Duration::from_secs_f64(v))
            } else {
                Err(format!("{flag} must be within (0, 86400] seconds, got {v}"))
            }
        };
        if body_mib == 0 || body_mib > 4096 || points == 0 || poses == 0 {
            return Err(
                "--max-body-mib (1..=4096), --max-points and --max-poses must be positive".into(),
            );
        }
        Ok(Self {
            body_bytes: body_mib << 20,
            points,
            poses,
            deadline: seconds(deadline_s, "--deadline-s")?,
            read_timeout: seconds(read_timeout_s, "--read-timeout-s")?,
        })
    }
}

/// The token a `--token-file` holds: its first line, at least 16 characters.
pub fn read_token_file(path: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("--token-file {}: cannot read: {e}", path.display()))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    if token.len() < 16 {
        return Err(format!(
            "--token-file {}: the token must be one line of at least 16 characters",
            path.display()
        ));
    }
    Ok(token)
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            body_bytes: 64 << 20,
            points: 5_000_000,
            poses: 1000,
            deadline: Duration::from_secs(60),
            read_timeout: Duration::from_secs(10),
        }
    }
}

/// The service's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeConfig {
    /// Model folders; each is named by its folder's name.
    pub models: Vec<PathBuf>,
    /// Required as `Authorization: Bearer …` on every endpoint but `/healthz`.
    pub token: Option<String>,
    pub limits: Limits,
    /// Requests computed at once.
    pub workers: usize,
    /// Requests admitted to wait for a worker; beyond workers + queue, 503.
    pub queue: usize,
}

impl ServeConfig {
    pub fn new(models: Vec<PathBuf>) -> Self {
        Self {
            models,
            token: None,
            limits: Limits::default(),
            workers: 1,
            queue: 4,
        }
    }
}
