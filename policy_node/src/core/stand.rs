//! STANDING, in one place: the ramp from the measured pose to the default one (or the snap when
//! the robot already stands there), the settle, and what STANDING gates: the IMU mount check
//! samples gravity while it holds the default pose, and a `walk` waits for the excitation and
//! for the check's verdict. The mode changes themselves are [`ModeMachine`]'s (`safety.rs`);
//! the excitation's own rules are `excitation.rs`'s, the check's `imu_check.rs`'s.
//!
//! [`ModeMachine`]: crate::core::safety::ModeMachine

use crate::core::imu_check::{MountCheck, Verdict};
use crate::core::imu_mount::ImuMount;
use crate::core::safety::{interpolate, ramp_fraction, SafetyParams};

/// STANDING's snap (`stand_snap_rad`) is decided again on the mean of up to this many first
/// samples (0.1 s at 50 Hz) when the first alone did not snap: noise averages down by √5.
pub const SNAP_SAMPLES: u32 = 5;

/// One STANDING's pose, ramp and start-up check.
#[derive(Debug, Clone)]
pub struct Stand {
    /// The default pose (the contract's), policy order.
    defaults: Vec<f64>,
    /// Where this STANDING's ramp starts (the measured pose, or the default pose after a snap).
    from: Vec<f64>,
    /// This STANDING's ramp (s): 0 when it snapped to the default pose.
    ramp_s: f64,
    /// While STANDING may still snap (its first [`SNAP_SAMPLES`] ticks): the mean pose of its
    /// samples so far, and how many.
    snap_window: Option<(Vec<f64>, u32)>,
    /// The IMU mount checked against the legs' gravity once STANDING holds the default pose;
    /// `None` = not checked (no MJCF, or `imu_mount_check` off).
    mount_check: Option<MountCheck>,
}

impl Stand {
    pub fn new(defaults: Vec<f64>) -> Stand {
        Stand {
            from: vec![0.0; defaults.len()],
            defaults,
            ramp_s: 0.0,
            snap_window: None,
            mount_check: None,
        }
    }

    pub fn set_mount_check(&mut self, check: Option<MountCheck>) {
        self.mount_check = check;
    }

    pub fn mount_check(&self) -> Option<&MountCheck> {
        self.mount_check.as_ref()
    }

    /// STANDING began with the robot at `q`: ramp from there, unless the first samples snap.
    pub fn begin(&mut self, q: &[f64], p: &SafetyParams) {
        self.from.copy_from_slice(q);
        self.ramp_s = p.stand_ramp_s;
        // `stand_snap_rad` 0: always the ramp
        self.snap_window = p.snaps(0.0).then(|| (vec![0.0; self.defaults.len()], 0));
        if let Some(c) = self.mount_check.as_mut() {
            c.restart();
        }
    }

    /// A tick, `standing` or not, with the pose `q` when the sensors are valid and fresh.
    /// True when STANDING snapped to the default pose now (the mode machine skips its ramp).
    ///
    /// Already standing at the default pose: no ramp, since a ramp from one noisy sample
    /// would move a robot that balances on a few millimetres of sole (0.016 rad at the ankles
    /// tips REEM-C). Decided on the first sample, and while that did not snap, again on the
    /// mean of the first [`SNAP_SAMPLES`]: one sample's noise can put a joint past
    /// `stand_snap_rad` (the box's noise x2 does on ~15 % of starts), and a weak servo cannot
    /// hold the default pose through a 2 s ramp and the settle. The ramp has moved < 5 % of the
    /// way by then, so a pose truly off stays off.
    pub fn snap(&mut self, standing: bool, q: Option<&[f64]>, p: &SafetyParams) -> bool {
        if !standing {
            self.snap_window = None;
            return false;
        }
        let (Some(q), Some((mean, n))) = (q, self.snap_window.as_mut()) else {
            return false;
        };
        *n += 1;
        let k = f64::from(*n);
        for (m, x) in mean.iter_mut().zip(q) {
            *m += (x - *m) / k;
        }
        let off = mean
            .iter()
            .zip(&self.defaults)
            .map(|(m, d)| (m - d).abs())
            .fold(0.0, f64::max);
        let last = *n >= SNAP_SAMPLES;
        if p.snaps(off) {
            self.snap_window = None;
            self.from.copy_from_slice(&self.defaults);
            self.ramp_s = 0.0;
            return true;
        }
        if last {
            self.snap_window = None;
        }
        false
    }

    /// While `standing` (since `since`) holds the default pose: how long since its ramp ended.
    pub fn held(&self, standing: bool, now: f64, since: f64) -> Option<f64> {
        standing
            .then_some(now - since - self.ramp_s + 1e-9)
            .filter(|h| *h >= 0.0)
    }

    /// Settled: held the default pose for `stand_settle_s` (the excitation may start).
    pub fn settled(held: Option<f64>, p: &SafetyParams) -> bool {
        held.is_some_and(|h| h >= p.stand_settle_s)
    }

    /// The check's sample while the default pose is `held` and the excitation is not playing
    /// (it moves the joints): gravity measured through `mount`, the joints at `q`. The verdict
    /// when this sample gave it, with the corrected mount for `apply`.
    pub fn check_mount(
        &mut self,
        held: Option<f64>,
        excitation_plays: bool,
        now: f64,
        measured: Option<([f64; 3], &[f64])>,
        mount: &ImuMount,
    ) -> Option<(Verdict, Option<ImuMount>)> {
        let (c, (g, q)) = (self.mount_check.as_mut()?, measured?);
        if held.is_none() || excitation_plays {
            return None;
        }
        c.sample(now, g, q, mount)
    }

    /// A `walk` (or auto_walk) waits while the excitation plays, while a start-up gate refuses
    /// it, and until the IMU check has decided; after a verdict against the mount it never
    /// comes ([`Stand::refuses_walk`]).
    pub fn holds_walk(&self, excitation_holds: bool, gated: bool) -> bool {
        excitation_holds
            || gated
            || self
                .mount_check
                .as_ref()
                .is_some_and(MountCheck::holds_walk)
    }

    /// The IMU check's verdict was against the mount: a `walk` is refused, not kept.
    pub fn refuses_walk(&self) -> bool {
        self.mount_check
            .as_ref()
            .is_some_and(MountCheck::refuses_walk)
    }

    /// STANDING's targets `elapsed` s after it began: along the ramp to the default pose.
    pub fn targets(&self, elapsed: f64, p: &SafetyParams, out: &mut [f64]) {
        let s = ramp_fraction(elapsed, p.stand_ramp_s);
        interpolate(&self.from, &self.defaults, s, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::quick_safety_params;

    fn params(snap: f64) -> SafetyParams {
        SafetyParams {
            stand_ramp_s: 2.0,
            stand_snap_rad: snap,
            ..quick_safety_params()
        }
    }

    #[test]
    fn a_pose_near_the_default_snaps_and_skips_the_ramp() {
        let p = params(0.05);
        let mut s = Stand::new(vec![0.0, 1.0]);
        s.begin(&[0.01, 1.01], &p);
        assert!(s.snap(true, Some(&[0.01, 1.01]), &p));
        assert_eq!(s.held(true, 0.0, 0.0).map(|h| h > 0.0), Some(true));
        let mut out = [9.0; 2];
        s.targets(0.0, &p, &mut out);
        assert_eq!(out, [0.0, 1.0], "from the default pose: no ramp");
    }

    #[test]
    fn a_pose_off_ramps_and_the_window_closes_after_snap_samples() {
        let p = params(0.05);
        let mut s = Stand::new(vec![0.0]);
        s.begin(&[0.2], &p);
        for _ in 0..SNAP_SAMPLES {
            assert!(!s.snap(true, Some(&[0.2]), &p));
        }
        // the window is closed: even the default pose now does not snap
        assert!(!s.snap(true, Some(&[0.0]), &p));
        assert_eq!(s.held(true, 1.0, 0.0), None, "still on the 2 s ramp");
        let mut out = [0.0];
        s.targets(1.0, &p, &mut out);
        assert!((out[0] - 0.1).abs() < 1e-12, "half way (smoothstep at 0.5)");
        assert!(Stand::settled(s.held(true, 2.2, 0.0), &p));
    }

    #[test]
    fn one_noisy_first_sample_is_outvoted_by_the_mean() {
        let p = params(0.05);
        let mut s = Stand::new(vec![0.0]);
        s.begin(&[0.08], &p);
        assert!(!s.snap(true, Some(&[0.08]), &p), "0.08 > 0.05");
        assert!(s.snap(true, Some(&[0.0]), &p), "mean 0.04 ≤ 0.05");
    }

    #[test]
    fn no_snap_without_valid_sensors_or_out_of_standing() {
        let p = params(0.05);
        let mut s = Stand::new(vec![0.0]);
        s.begin(&[0.0], &p);
        assert!(!s.snap(true, None, &p));
        assert!(
            !s.snap(false, Some(&[0.0]), &p),
            "left STANDING: the window closes"
        );
        assert!(!s.snap(true, Some(&[0.0]), &p));
        // snap 0: always the ramp
        let p0 = params(0.0);
        s.begin(&[0.0], &p0);
        assert!(!s.snap(true, Some(&[0.0]), &p0));
    }

    #[test]
    fn walk_is_held_by_any_gate() {
        let s = Stand::new(vec![0.0]);
        assert!(!s.holds_walk(false, false));
        assert!(s.holds_walk(true, false));
        assert!(s.holds_walk(false, true));
        assert!(!s.refuses_walk(), "no check: nothing refused");
    }
}
