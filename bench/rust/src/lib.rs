//! Helpers shared by the benchmark programs: percentiles, raw-sample output, loopback DDS setup.

use anyhow::{anyhow, Context as _, Result};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use serde::Serialize;
use std::net::{IpAddr, Ipv4Addr};
use std::path::Path;

/// Percentiles in microseconds of nanosecond samples.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Stats {
    pub n: usize,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub min: f64,
    pub mean: f64,
}

impl Stats {
    pub fn from_ns(samples: &[u64]) -> Stats {
        let mut v = samples.to_vec();
        v.sort_unstable();
        let n = v.len();
        let q = |p: f64| {
            if n == 0 {
                f64::NAN
            } else {
                v[((n - 1) as f64 * p).round() as usize] as f64 / 1e3
            }
        };
        Stats {
            n,
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            p999: q(0.999),
            max: q(1.0),
            min: q(0.0),
            mean: if n == 0 {
                f64::NAN
            } else {
                v.iter().map(|&x| x as f64).sum::<f64>() / n as f64 / 1e3
            },
        }
    }
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:.2} µs  p99 {:.2}  max {:.2}  min {:.2}  (n={})",
            self.p50, self.p99, self.max, self.min, self.n
        )
    }
}

/// Write `{"name": [ns, ...], ...}`.
pub fn write_samples(path: &Path, sets: &[(&str, &[u64])]) -> Result<()> {
    let m: serde_json::Map<String, serde_json::Value> = sets
        .iter()
        .map(|(k, v)| ((*k).to_owned(), serde_json::json!(v)))
        .collect();
    std::fs::write(path, serde_json::to_vec(&m)?).with_context(|| format!("writing {path:?}"))
}

/// The domain from `ROS_DOMAIN_ID` (default 0).
pub fn domain() -> Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) => s
            .trim()
            .parse()
            .map_err(|e| anyhow!("ROS_DOMAIN_ID={s:?}: {e}")),
        Err(_) => Ok(0),
    }
}

/// A ROS context on a loopback-only participant (the project's default; see DESIGN §7).
pub fn loopback_context() -> Result<ros2_client::Context> {
    let dp = DomainParticipantBuilder::new(domain()?)
        .with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)])
        .build()
        .context("creating the DDS participant")?;
    ros2_client::Context::from_domain_participant(dp).context("creating the ROS context")
}
