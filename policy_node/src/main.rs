//! `policy_node`: runs an exported walking policy as a ROS 2 node.
//!
//! ```text
//! policy_node --policy-dir weights/random_init --mode lockstep --use-sim-time
//! policy_node --params-file config.yaml -p stand_ramp_s=3.0 -p auto_walk=false
//! policy_node --policy-dir weights/x --check     # validate and exit, no DDS
//! # as `ros2 run` / `ros2 launch` pass it (rcl's syntax):
//! policy_node --check --ros-args -p policy_dir:=weights/x -r /imu/data:=/base_imu -r __ns:=/reemc
//! ```
//! DDS stays on loopback unless `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`; the domain is
//! `ROS_DOMAIN_ID`.

use anyhow::{anyhow, Context as _, Result};
use clap::Parser;
use log::{error, info, warn};
use policy_node::io::node::{run, Logger};
use policy_node::runtime::builder::build;
use policy_node::runtime::config::{discovery_range, domain_id, LoopMode, NodeConfig};
use policy_node::runtime::ros_args::{self, RosArgs};
use policy_node::runtime::ros_names::NodeIdentity;
use policy_node::runtime::ros_params::ParamTable;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Runs an exported REEM-C walking policy as a ROS 2 node",
    after_help = ROS_ARGS_HELP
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
    /// dds (ROS 2, default) or ros1 (parameter transport).
    #[arg(long)]
    transport: Option<String>,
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

const ROS_ARGS_HELP: &str = "\
ROS arguments (rcl's syntax, as `ros2 run` and `ros2 launch` pass them), after --ros-args up to
`--` or the end; they apply after --params-file and before the flags above:
  -p, --param [node:]NAME:=VALUE   a parameter (YAML value); node-specific with node:
  --params-file FILE               ROS 2 parameters YAML (`/**:` or `[/ns/]node:`, ros__parameters)
  -r, --remap [node:]FROM:=TO      a topic remap (relative, absolute or ~/ names)
  -r __node:=NAME, -r __ns:=/NS    the node's name and namespace
  --log-level [LOGGER:=]LEVEL, --log-config-file, --log-file-name, -e/--enclave,
  --enable-/--disable-{stdout,rosout,external-lib}-logs   accepted (logging is RUST_LOG's)
With --check the resolved node name and topics are printed.
Example: policy_node --check --ros-args -p policy_dir:=weights/reemc_walk_v2 \\
           -r /imu/data:=/base_imu -r __ns:=/reemc
A real REEM-C (PAL's topics, IMU mount, leg controllers): --params-file config/reemc_pal.yaml";

fn config(cli: &Cli, ros: &RosArgs) -> Result<NodeConfig> {
    let mut cfg = NodeConfig::default();
    if let Some(f) = &cli.params_file {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        cfg.merge_yaml(&text, &f.display().to_string())?;
    }
    // --ros-args: parameters for this node's name as remapped, then its topics remapped.
    let table = ParamTable::from_sources(&ros.params, |p| std::fs::read_to_string(p))?;
    let id = NodeIdentity::resolve(&cfg.node_name, &cfg.namespace, &ros.remaps)?;
    let matched = cfg.apply_ros_params(&table, &id.fully_qualified())?;
    if matched == 0 && !ros.params.is_empty() {
        warn!(
            "--ros-args: no parameter section names node {} (sections: {:?})",
            id.fully_qualified(),
            table.node_keys()
        );
    }
    if let Some(d) = &cli.policy_dir {
        cfg.set("policy_dir", serde_yaml::Value::String(d.clone()))?;
    }
    if let Some(m) = &cli.mode {
        cfg.set("mode", serde_yaml::Value::String(m.clone()))?;
    }
    if let Some(t) = &cli.transport {
        cfg.set("transport", serde_yaml::Value::String(t.clone()))?;
    }
    if cli.use_sim_time {
        cfg.use_sim_time = true;
    }
    for p in &cli.params {
        cfg.apply_override(p)?;
    }
    // The identity again: the parameters may have named the node; `__node`/`__ns` still win.
    let id = NodeIdentity::resolve(&cfg.node_name, &cfg.namespace, &ros.remaps)?;
    cfg.node_name.clone_from(&id.name);
    cfg.namespace.clone_from(&id.namespace);
    cfg.resolve_topics(&id, &ros.remaps)?;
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
    // Our switches are taken even inside the ROS section (a common slip); anything else there
    // that rcl does not know is an error naming it.
    // `env::args` would panic on an argument that is not UTF-8: refuse it by name instead.
    let argv = std::env::args_os()
        .map(|a| {
            a.into_string()
                .map_err(|a| anyhow!("argument {a:?} is not valid UTF-8"))
        })
        .collect::<Result<Vec<String>>>()?;
    let ros = ros_args::parse_with(argv, &["--check", "--use-sim-time"])?;
    let cli = Cli::parse_from(&ros.other);
    for a in &ros.own_in_ros_section {
        warn!("{a} inside --ros-args: taken as policy_node's own (end the ROS section with `--`)");
    }
    let cfg = config(&cli, &ros)?;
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
    let ctl = build(&cfg, &cwd)?;
    let c = &ctl.policy().contract;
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
    let names: Vec<String> = c.joint_names().map(String::from).collect();
    let controllers = cfg.targets.controllers(&names, c.control_period_s)?;
    if cfg.excitation.excitation_enabled && cfg.safety.auto_walk {
        warn!(
            "excitation_enabled with auto_walk: STANDING walks as soon as it settles, before an \
             `excite` can start; set auto_walk false to identify"
        );
    }
    if cli.check {
        println!(
            "policy ok: {} ({} joints); parameters ok",
            ctl.policy().contract.name,
            ctl.policy().contract.joints.len()
        );
        if let Some((id, _)) = &cfg.names {
            println!("node: {}", id.fully_qualified());
        }
        for t in cfg.topics() {
            println!("{:<3} {:<36} {:<28} ({})", t.dir, t.topic, t.ty, t.param);
        }
        for (name, topic) in controllers.names().zip(controllers.topics()) {
            let topic = cfg.resolve_topic(&topic)?;
            println!(
                "out {topic:<36} {:<28} (controller_joints.{name})",
                "trajectory_msgs/JointTrajectory"
            );
        }
        return Ok(());
    }
    let stop = Arc::new(AtomicBool::new(false));
    run(cfg, ctl, controllers, range, domain, stop, logger)
}
