//! `policy_node`: runs an exported walking policy as a ROS 2 node.
//!
//! ```text
//! policy_node --policy-dir weights/random_init --mode lockstep --use-sim-time
//! policy_node --params-file config.yaml -p stand_ramp_s=3.0 -p auto_walk=false
//! policy_node --policy-dir weights/x --check     # validate and exit, no DDS
//! ```
//! DDS stays on loopback unless `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`; the domain is
//! `ROS_DOMAIN_ID`.

use anyhow::{anyhow, Context as _, Result};
use clap::Parser;
use log::{error, info};
use policy_node::config::{discovery_range, domain_id, LoopMode, NodeConfig};
use policy_node::contract::Policy;
use policy_node::node::{run, Logger};
use policy_node::tick::Controller;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Runs an exported REEM-C walking policy as a ROS 2 node"
)]
struct Cli {
    /// ROS 2 parameters YAML (`<node>: ros__parameters: {...}` or `/**:`).
    #[arg(long)]
    params_file: Option<PathBuf>,
    /// Folder with policy.json and policy.safetensors (parameter policy_dir).
    #[arg(long)]
    policy_dir: Option<String>,
    /// realtime or lockstep (parameter mode).
    #[arg(long)]
    mode: Option<String>,
    /// Follow /clock (parameter use_sim_time).
    #[arg(long)]
    use_sim_time: bool,
    /// Parameter override NAME=VALUE (or NAME:=VALUE), applied last; repeatable.
    #[arg(short = 'p', long = "param")]
    params: Vec<String>,
    /// Validate the parameters and the policy, print a summary, and exit without starting DDS.
    #[arg(long)]
    check: bool,
}

fn config(cli: &Cli) -> Result<NodeConfig> {
    let mut cfg = NodeConfig::default();
    if let Some(f) = &cli.params_file {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        cfg.merge_yaml(&text, &f.display().to_string())?;
    }
    if let Some(d) = &cli.policy_dir {
        cfg.set("policy_dir", serde_yaml::Value::String(d.clone()))?;
    }
    if let Some(m) = &cli.mode {
        cfg.set("mode", serde_yaml::Value::String(m.clone()))?;
    }
    if cli.use_sim_time {
        cfg.use_sim_time = true;
    }
    for p in &cli.params {
        cfg.apply_override(p)?;
    }
    cfg.validate()?;
    Ok(cfg)
}

fn main() {
    let logger = Logger::install();
    if let Err(e) = real_main(logger) {
        error!("{e:#}");
        std::process::exit(2);
    }
}

fn real_main(logger: &'static Logger) -> Result<()> {
    let cli = Cli::parse();
    let cfg = config(&cli)?;
    let range = discovery_range(
        std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .ok()
            .as_deref(),
    )
    .map_err(|e| anyhow!(e))?;
    let domain =
        domain_id(std::env::var("ROS_DOMAIN_ID").ok().as_deref()).map_err(|e| anyhow!(e))?;

    // Load and validate everything before any DDS entity exists.
    let cwd = std::env::current_dir()?;
    let dir = cfg.resolve(&cfg.policy_dir, &cwd);
    let policy =
        Policy::load(&dir).with_context(|| format!("refusing policy {}", dir.display()))?;
    let c = &policy.contract;
    if !cfg.expected_joints.is_empty() {
        c.check_joint_set(cfg.expected_joints.iter().map(String::as_str))
            .context("refusing policy: parameter expected_joints")?;
    }
    if !cfg.mjcf_path.is_empty() {
        c.check_mjcf(&cfg.resolve(&cfg.mjcf_path, &cwd))
            .context("refusing policy: parameter mjcf_path")?;
    } else {
        info!(
            "mjcf_path not set: the contract's MJCF hash {} is not checked",
            c.mjcf_sha256
        );
    }
    info!(
        "policy {:?} from {}: {} joints {:?}, obs {}, hidden {:?}, period {} s, gait cycle {} s",
        c.name,
        dir.display(),
        c.joints.len(),
        c.joint_names().collect::<Vec<_>>(),
        c.observation_size,
        c.hidden_sizes,
        c.control_period_s,
        c.gait.cycle_s
    );
    if cfg.mode == LoopMode::Lockstep && !cfg.use_sim_time {
        info!("lockstep mode: ticks follow sensor stamps (use_sim_time is off)");
    }
    let safety = cfg.safety(c);
    let cmd = cfg.command();
    let ctl = Controller::new(policy, safety, cmd);
    if cli.check {
        println!(
            "policy ok: {} ({} joints); parameters ok",
            ctl.policy().contract.name,
            ctl.policy().contract.joints.len()
        );
        return Ok(());
    }
    let stop = Arc::new(AtomicBool::new(false));
    run(cfg, ctl, range, domain, stop, logger)
}
