//! The counters `/metrics` shows in Prometheus' text format.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

/// Latency bucket bounds, seconds.
const BUCKETS: [f64; 12] = [
    0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
];

#[derive(Default)]
pub struct Metrics {
    by_status: Mutex<BTreeMap<u16, u64>>,
    buckets: [AtomicU64; BUCKETS.len()],
    count: AtomicU64,
    sum_us: AtomicU64,
    pub cancelled: AtomicU64,
    /// Admitted predict requests not yet answered (waiting or computing).
    pub pending: AtomicUsize,
    /// Of those, computing now.
    pub active: AtomicUsize,
    pub act: AtomicU64,
    pub reorient: AtomicU64,
    pub no_decision: AtomicU64,
}

impl Metrics {
    /// One request answered with `status` after `took`.
    pub fn record(&self, status: u16, took: Duration) {
        if let Ok(mut m) = self.by_status.lock() {
            *m.entry(status).or_default() += 1;
        }
        let s = took.as_secs_f64();
        for (b, bound) in self.buckets.iter().zip(BUCKETS) {
            if s <= bound {
                b.fetch_add(1, Ordering::Relaxed);
            }
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_us
            .fetch_add(took.as_micros() as u64, Ordering::Relaxed);
    }

    /// The text `/metrics` answers.
    pub fn render(&self) -> String {
        let mut out = String::from(
            "# HELP opde_requests_total Requests answered, by HTTP status.\n# TYPE opde_requests_total counter\n",
        );
        if let Ok(m) = self.by_status.lock() {
            for (status, n) in m.iter() {
                out.push_str(&format!("opde_requests_total{{status=\"{status}\"}} {n}\n"));
            }
        }
        out.push_str(
            "# HELP opde_request_seconds Request latency.\n# TYPE opde_request_seconds histogram\n",
        );
        for (b, bound) in self.buckets.iter().zip(BUCKETS) {
            out.push_str(&format!(
                "opde_request_seconds_bucket{{le=\"{bound}\"}} {}\n",
                b.load(Ordering::Relaxed)
            ));
        }
        let count = self.count.load(Ordering::Relaxed);
        out.push_str(&format!(
            "opde_request_seconds_bucket{{le=\"+Inf\"}} {count}\nopde_request_seconds_sum {}\nopde_request_seconds_count {count}\n",
            self.sum_us.load(Ordering::Relaxed) as f64 / 1e6
        ));
        let pending = self.pending.load(Ordering::Relaxed);
        let active = self.active.load(Ordering::Relaxed);
        out.push_str(&format!(
            "# HELP opde_queue_depth Admitted predict requests waiting for a worker.\n# TYPE opde_queue_depth gauge\nopde_queue_depth {}\n# HELP opde_active_requests Predict requests computing.\n# TYPE opde_active_requests gauge\nopde_active_requests {active}\n",
            pending.saturating_sub(active)
        ));
        out.push_str(&format!(
            "# HELP opde_cancelled_total Predict requests whose client went away before the answer.\n# TYPE opde_cancelled_total counter\nopde_cancelled_total {}\n",
            self.cancelled.load(Ordering::Relaxed)
        ));
        out.push_str("# HELP opde_decisions_total Poses answered, by outcome.\n# TYPE opde_decisions_total counter\n");
        for (name, n) in [
            ("act", &self.act),
            ("reorient", &self.reorient),
            ("no_decision", &self.no_decision),
        ] {
            out.push_str(&format!(
                "opde_decisions_total{{outcome=\"{name}\"}} {}\n",
                n.load(Ordering::Relaxed)
            ));
        }
        out
    }
}
