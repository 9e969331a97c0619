//! The one builder of the controller. `main` and `examples/replay.rs` build it here, so a
//! replay runs the controller the node runs: the policy checked against the robot's MJCF,
//! the IMU mount and its start-up check, the target rate limit, the excitation, the e-stop
//! heartbeat and the IMU frame. (The property tests still assemble theirs with
//! `NodeConfig::equip`: their synthetic policy has no MJCF.)

use crate::core::contract::Policy;
use crate::core::imu_check::CheckMode;
use crate::core::mjcf::actuated_joints_of;
use crate::core::safety::Refusal;
use crate::core::tick::Controller;
use crate::runtime::config::{NodeConfig, MJCF_FROM_CONTRACT};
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
    let names: Vec<String> = c.joint_names().map(String::from).collect();
    let (safety, cmd) = (cfg.safety(c), cfg.command());
    let ctl = cfg.equip(Controller::new(policy, safety, cmd))?;
    let ctl = match &mjcf {
        Some(mjcf) => ctl.with_mount_check(cfg.mount_check(mjcf, &names)?),
        None if cfg.imu_mount_check != CheckMode::Off => {
            // a check that cannot run fails closed: it refuses `walk` (DEPLOYING.md)
            error!(
                "imu_mount_check {:?} needs mjcf_path (the legs' kinematics): the IMU mount \
                 cannot be checked, so `walk` is refused; set mjcf_path, or imu_mount_check: \
                 off to walk unchecked",
                cfg.imu_mount_check
            );
            ctl.with_walk_refusal(Refusal::MountCheckCannotRun)
        }
        None => ctl,
    };
    Ok(ctl)
}
