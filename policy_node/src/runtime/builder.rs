//! The one builder of the controller. `main`, `examples/replay.rs` and the property tests build
//! it here, so a replay and the tests run the controller the node runs: the policy checked
//! against the robot's MJCF, the IMU mount and its start-up check, the target rate limit, the
//! excitation, the e-stop heartbeat and the IMU frame. Nothing else constructs a
//! [`Controller`] (`tests/layers.rs` checks it; core's own unit tests aside).

use crate::core::contract::Policy;
use crate::core::imu_check::CheckMode;
use crate::core::imu_mount::ImuMount;
use crate::core::mjcf::actuated_joints_of;
use crate::core::safety::Refusal;
use crate::core::target_rate::{limits_for, profile_limits, RateLimiter, DEFAULT_PROFILE};
use crate::core::tick::Controller;
use crate::runtime::config::{ConfigError, NodeConfig, MJCF_FROM_CONTRACT};
use anyhow::{Context as _, Result};
use log::{error, info, warn};
use std::path::Path;

/// Load the policy of `cfg.policy_dir` (relative to `cwd`) and build its controller.
pub fn build(cfg: &NodeConfig, cwd: &Path) -> Result<Controller> {
    let policy_dir = cfg.resolve(&cfg.policy_dir, cwd);
    let policy = Policy::load(&policy_dir)
        .with_context(|| format!("refusing policy {}", policy_dir.display()))?;
    let policy_dir = policy_dir.as_path();
    let c = &policy.contract;
    if !cfg.expected_joints.is_empty() {
        c.check_joint_set(cfg.expected_joints.iter().map(String::as_str))
            .context("refusing policy: parameter expected_joints")?;
    }
    let mjcf = cfg.mjcf_file(&c.mjcf_file, cwd, policy_dir);
    match &mjcf {
        Some(mjcf) => {
            c.check_mjcf(mjcf)
                .context("refusing policy: parameter mjcf_path")?;
            // The hash says which file; the joints say whether the policy drives this robot.
            let actuated = actuated_joints_of(mjcf)?;
            c.check_joint_set(actuated.iter().map(String::as_str))
                .context("refusing policy: the MJCF's actuated joints (parameter mjcf_path)")?;
            info!(
                "robot model {} (its sha256 is the contract's)",
                mjcf.display()
            );
        }
        None if cfg.mjcf_path == MJCF_FROM_CONTRACT => warn!(
            "mjcf_path contract: {} (the file the contract names) is neither under {} nor \
             above {}: no robot model, the contract's MJCF hash is not checked",
            c.mjcf_file,
            cwd.display(),
            policy_dir.display()
        ),
        None => info!(
            "mjcf_path \"\": no robot model, the contract's MJCF hash {} is not checked",
            c.mjcf_sha256
        ),
    }
    assemble(cfg, policy, mjcf.as_deref())
}

/// The controller of a loaded `policy` under `cfg`, on the robot model `mjcf` (checked against
/// the contract by [`build`]) or with none: a check that needs the model then fails closed.
pub fn assemble(cfg: &NodeConfig, policy: Policy, mjcf: Option<&Path>) -> Result<Controller> {
    let names: Vec<String> = policy.contract.joint_names().map(String::from).collect();
    let (safety, cmd) = (cfg.safety_for(&policy.contract), cfg.command.params());
    let ctl = equip(cfg, Controller::new(policy, safety, cmd), &names)?;
    let ctl = match mjcf {
        Some(mjcf) => ctl.with_mount_check(cfg.mount_check(mjcf, &names)?),
        None if cfg.imu.imu_mount_check != CheckMode::Off => {
            // a check that cannot run fails closed: it refuses `walk` (DEPLOYING.md)
            error!(
                "imu_mount_check {:?} needs mjcf_path (the legs' kinematics): the IMU mount \
                 cannot be checked, so `walk` is refused; set mjcf_path, or imu_mount_check: \
                 off to walk unchecked",
                cfg.imu.imu_mount_check
            );
            ctl.with_walk_refusal(Refusal::MountCheckCannotRun)
        }
        None => ctl,
    };
    Ok(ctl)
}

/// The configuration's IMU mount, target rate limit, excitation, e-stop heartbeat and IMU frame.
fn equip(cfg: &NodeConfig, ctl: Controller, names: &[String]) -> Result<Controller, ConfigError> {
    let invalid = |name: &str, detail: String| ConfigError::Invalid {
        name: name.into(),
        detail,
    };
    let mount = ImuMount::from_param(&cfg.imu.imu_mount)
        .map_err(|e| invalid("imu_mount", e.to_string()))?;
    let rate = if cfg.targets.target_rate_limit {
        let profile = profile_limits(DEFAULT_PROFILE)
            .map_err(|e| invalid("target_max_rate", e.to_string()))?;
        let limits = limits_for(names, &cfg.targets.target_max_rate, &profile)
            .map_err(|e| invalid("target_max_rate", e.to_string()))?;
        Some(RateLimiter::new(limits))
    } else {
        None
    };
    Ok(ctl
        .with_imu_mount(mount)
        .with_rate_limit(rate)
        .with_excitation(cfg.excitation.params())
        .with_estop_timeout(cfg.estop.estop_timeout_s)
        .with_imu_frame(&cfg.imu.imu_frame_id))
}
