//! A per-joint limit on how fast position targets may move (rad/s), counting every clip.
//!
//! A target that jumps faster than the joint can move is a glitch a real drive should not see:
//! the servo slams to its effort limit. The default limits are REEM-C's URDF velocity limits
//! (`profiles/reemc_velocity_limits.yaml`, embedded here); the parameter `target_max_rate`
//! replaces them with one value for every joint or one per joint.
//!
//! The limiter follows the targets it is given: [`RateLimiter::limit`] moves its memory to the
//! limited targets, [`RateLimiter::follow`] to targets taken as they are (DAMPING following the
//! measured pose must not lag behind a fall), [`RateLimiter::reset`] forgets them (WAITING).

use std::collections::HashMap;

/// The embedded default profile.
pub const DEFAULT_PROFILE: &str = include_str!("../../profiles/reemc_velocity_limits.yaml");

/// Why limits cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RateError {
    #[error("target_max_rate: {0}")]
    Param(String),
    #[error("velocity limits profile: {0}")]
    Profile(String),
    #[error(
        "velocity limits profile has no limit for policy joints {0:?} (give target_max_rate, \
         or target_rate_limit:=false)"
    )]
    Missing(Vec<String>),
}

/// Per-joint velocity limits from a profile's text (`velocity_limits: {joint: rad/s}`).
pub fn profile_limits(text: &str) -> Result<HashMap<String, f64>, RateError> {
    #[derive(serde::Deserialize)]
    struct Profile {
        velocity_limits: HashMap<String, f64>,
    }
    let p: Profile = serde_yaml::from_str(text).map_err(|e| RateError::Profile(e.to_string()))?;
    for (j, v) in &p.velocity_limits {
        if !(v.is_finite() && *v > 0.0) {
            return Err(RateError::Profile(format!(
                "{j}: {v} is not a finite rate > 0"
            )));
        }
    }
    Ok(p.velocity_limits)
}

/// The limits for the policy's joints: `param` empty → the profile's, one value → every
/// joint, one per joint → as given (policy order).
pub fn limits_for(
    joints: &[String],
    param: &[f64],
    profile: &HashMap<String, f64>,
) -> Result<Vec<f64>, RateError> {
    if param.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(RateError::Param(format!(
            "{param:?}: every value must be a finite rate > 0 (rad/s)"
        )));
    }
    match param.len() {
        0 => {
            let missing: Vec<String> = joints
                .iter()
                .filter(|j| !profile.contains_key(*j))
                .cloned()
                .collect();
            if !missing.is_empty() {
                return Err(RateError::Missing(missing));
            }
            Ok(joints.iter().map(|j| profile[j]).collect())
        }
        1 => Ok(vec![param[0]; joints.len()]),
        n if n == joints.len() => Ok(param.to_vec()),
        n => Err(RateError::Param(format!(
            "{n} values for {} joints (give none, one, or one per joint)",
            joints.len()
        ))),
    }
}

/// What the limiter did, for `/policy/state`.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RateCounters {
    /// Ticks on which at least one target was clipped.
    pub clipped_ticks: u64,
    /// Clips per joint, policy order.
    pub clipped_joints: Vec<u64>,
}

/// The limiter's state: the last targets sent.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    max_rate: Vec<f64>,
    last: Option<Vec<f64>>,
    counters: RateCounters,
}

impl RateLimiter {
    pub fn new(max_rate: Vec<f64>) -> RateLimiter {
        let n = max_rate.len();
        RateLimiter {
            max_rate,
            last: None,
            counters: RateCounters {
                clipped_ticks: 0,
                clipped_joints: vec![0; n],
            },
        }
    }

    pub fn max_rate(&self) -> &[f64] {
        &self.max_rate
    }

    pub fn counters(&self) -> &RateCounters {
        &self.counters
    }

    /// Forget the last targets (the next ones pass unchanged).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Take `targets` as they are as the last ones sent.
    pub fn follow(&mut self, targets: &[f64]) {
        self.last = Some(targets.to_vec());
    }

    /// Move each target at most `max_rate · dt_s` from the last one; returns how many were
    /// clipped. The first targets after a reset pass unchanged. A non-finite target is left as
    /// it is (the safety layer refuses it) and the memory keeps the last finite value, so the
    /// output is never made non-finite here; a non-finite or negative `dt_s` counts as 0.
    pub fn limit(&mut self, targets: &mut [f64], dt_s: f64) -> usize {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let Some(last) = self.last.as_mut() else {
            self.last = Some(targets.to_vec());
            return 0;
        };
        if last.len() != targets.len() {
            *last = targets.to_vec();
            return 0;
        }
        let mut clipped = 0;
        for (i, t) in targets.iter_mut().enumerate() {
            if !t.is_finite() {
                continue;
            }
            let step = self.max_rate[i] * dt;
            let lo = last[i] - step;
            let hi = last[i] + step;
            if *t < lo || *t > hi {
                *t = t.clamp(lo, hi);
                clipped += 1;
                self.counters.clipped_joints[i] += 1;
            }
            last[i] = *t;
        }
        if clipped > 0 {
            self.counters.clipped_ticks += 1;
        }
        clipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::leg_joint_names;

    #[test]
    fn default_profile_covers_the_legs_from_one_source() {
        let p = profile_limits(DEFAULT_PROFILE).unwrap();
        let names = leg_joint_names();
        let l = limits_for(&names, &[], &p).unwrap();
        // URDF leg_version v1, same for both legs: 2.74, 3.94, 6.0, 4.25, 4.0, 3.94 rad/s.
        assert_eq!(&l[..6], &[2.74, 3.94, 6.0, 4.25, 4.0, 3.94]);
        assert_eq!(&l[..6], &l[6..]);
        assert!(DEFAULT_PROFILE.contains("leg_version=v1"));
        // Overrides: one value for all, one per joint; anything else is named.
        assert_eq!(limits_for(&names, &[1.5], &p).unwrap(), vec![1.5; 12]);
        assert_eq!(limits_for(&names, &[2.0; 12], &p).unwrap(), vec![2.0; 12]);
        for bad in [&[1.0, 2.0][..], &[0.0], &[f64::NAN], &[-1.0]] {
            let e = limits_for(&names, bad, &p).unwrap_err();
            assert!(e.to_string().contains("target_max_rate"), "{e}");
        }
        let mut other = names.clone();
        other[3] = "leg_left_9_joint".into();
        assert_eq!(
            limits_for(&other, &[], &p),
            Err(RateError::Missing(vec!["leg_left_9_joint".into()]))
        );
        assert!(profile_limits("velocity_limits: {a: 0}").is_err());
        assert!(profile_limits("limits: {}").is_err());
    }

    #[test]
    fn clips_and_counts() {
        let mut r = RateLimiter::new(vec![1.0, 2.0]);
        let mut t = [0.5, -0.5];
        assert_eq!(r.limit(&mut t, 0.02), 0, "the first targets pass");
        assert_eq!(t, [0.5, -0.5]);
        // 1 rad/s · 20 ms = 0.02 rad; 2 rad/s · 20 ms = 0.04 rad.
        let mut t = [0.6, -0.5 + 0.03];
        assert_eq!(r.limit(&mut t, 0.02), 1);
        assert!((t[0] - 0.52).abs() < 1e-12 && (t[1] + 0.47).abs() < 1e-12);
        let mut t = [0.0, -1.0];
        assert_eq!(r.limit(&mut t, 0.02), 2);
        assert!((t[0] - 0.50).abs() < 1e-12 && (t[1] + 0.51).abs() < 1e-12);
        assert_eq!(
            r.counters(),
            &RateCounters {
                clipped_ticks: 2,
                clipped_joints: vec![2, 1]
            }
        );
        // Following (DAMPING) moves the memory without limiting; a reset forgets it.
        r.follow(&[3.0, 3.0]);
        let mut t = [3.01, 2.99];
        assert_eq!(r.limit(&mut t, 0.02), 0);
        r.reset();
        let mut t = [-3.0, 9.0];
        assert_eq!(r.limit(&mut t, 0.02), 0);
        assert_eq!(t, [-3.0, 9.0]);
    }

    #[test]
    fn never_makes_a_value_non_finite() {
        let mut r = RateLimiter::new(vec![1.0; 3]);
        r.limit(&mut [0.0, 0.0, 0.0], 0.02);
        let mut t = [f64::NAN, f64::INFINITY, 1.0];
        r.limit(&mut t, 0.02);
        assert!(
            t[0].is_nan() && t[1].is_infinite(),
            "left for the safety layer"
        );
        assert!((t[2] - 0.02).abs() < 1e-12);
        // The memory kept the last finite values: the next finite target moves from there.
        let mut t = [1.0, 1.0, 1.0];
        r.limit(&mut t, 0.02);
        assert!((t[0] - 0.02).abs() < 1e-12 && (t[1] - 0.02).abs() < 1e-12);
        assert!((t[2] - 0.04).abs() < 1e-12);
        // A bad dt holds the targets.
        for dt in [f64::NAN, -1.0, 0.0] {
            let mut t = [5.0, 5.0, 5.0];
            r.limit(&mut t, dt);
            assert!((t[0] - 0.02).abs() < 1e-12, "{dt}");
        }
    }
}
