//! The gait clock of the contract: `phi = (k · period / cycle) mod 1`, `k` = control ticks since
//! WALKING began (k = 0 on the first policy tick), observed as `(sin 2πφ, cos 2πφ)`.

use crate::core::contract::Contract;

/// Which feet are on the ground at a phase (`gait_clock.schedule` of the contract).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Support {
    /// φ ∈ [0, d) or [0.5, 0.5 + d).
    Double,
    /// φ ∈ [d, 0.5): the left foot swings.
    LeftSwing,
    /// φ ∈ [0.5 + d, 1): the right foot swings.
    RightSwing,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitClock {
    period_s: f64,
    cycle_s: f64,
    /// Double support as a fraction of the cycle.
    d: f64,
}

impl GaitClock {
    pub fn new(contract: &Contract) -> GaitClock {
        GaitClock {
            period_s: contract.control_period_s,
            cycle_s: contract.gait.cycle_s,
            d: contract.gait.double_support_s / contract.gait.cycle_s,
        }
    }

    /// φ ∈ [0, 1) at tick `k`.
    pub fn phase(&self, k: u64) -> f64 {
        // k · period / cycle in f64 is exact to ~1e-16 relative; for k < 2^53 the phase error
        // stays far below f32 resolution.
        let phi = (k as f64 * self.period_s / self.cycle_s).rem_euclid(1.0);
        if phi >= 1.0 {
            0.0
        } else {
            phi
        }
    }

    /// The observation's clock inputs `[sin 2πφ, cos 2πφ]`.
    pub fn inputs(&self, k: u64) -> [f32; 2] {
        let a = std::f64::consts::TAU * self.phase(k);
        [a.sin() as f32, a.cos() as f32]
    }

    /// Foot support at a phase.
    pub fn support(&self, phi: f64) -> Support {
        if phi < self.d || (0.5..0.5 + self.d).contains(&phi) {
            Support::Double
        } else if phi < 0.5 {
            Support::LeftSwing
        } else {
            Support::RightSwing
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clock(period: f64, ds: f64, ss: f64) -> GaitClock {
        GaitClock {
            period_s: period,
            cycle_s: 2.0 * (ds + ss),
            d: ds / (2.0 * (ds + ss)),
        }
    }

    #[test]
    fn phase_starts_at_zero_and_wraps() {
        let c = clock(0.02, 0.1, 0.4); // cycle 1.0 s = 50 ticks
        assert_eq!(c.phase(0), 0.0);
        assert_eq!(c.inputs(0), [0.0, 1.0]);
        assert!((c.phase(25) - 0.5).abs() < 1e-12);
        assert!(c.phase(50) < 1e-12 || (1.0 - c.phase(50)) < 1e-12);
        assert!((c.phase(51) - 0.02).abs() < 1e-12);
        let [s, co] = c.inputs(12); // φ = 0.24
        assert!((s - (0.24 * std::f32::consts::TAU).sin()).abs() < 1e-6);
        assert!((co - (0.24 * std::f32::consts::TAU).cos()).abs() < 1e-6);
        // long runs: no drift
        assert!((c.phase(50 * 1_000_000 + 10) - 0.2).abs() < 1e-6);
        for k in 0..1000 {
            let p = c.phase(k);
            assert!((0.0..1.0).contains(&p), "{k}: {p}");
        }
    }

    #[test]
    fn paper_timing_cycle() {
        let c = clock(0.02, 0.35, 0.75); // cycle 2.2 s = 110 ticks
        assert!((c.phase(55) - 0.5).abs() < 1e-12);
        assert!((c.phase(11) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn schedule() {
        let c = clock(0.02, 0.1, 0.4); // d = 0.1
        assert_eq!(c.support(0.0), Support::Double);
        assert_eq!(c.support(0.099), Support::Double);
        assert_eq!(c.support(0.1), Support::LeftSwing);
        assert_eq!(c.support(0.499), Support::LeftSwing);
        assert_eq!(c.support(0.5), Support::Double);
        assert_eq!(c.support(0.599), Support::Double);
        assert_eq!(c.support(0.6), Support::RightSwing);
        assert_eq!(c.support(0.999), Support::RightSwing);
    }
}
