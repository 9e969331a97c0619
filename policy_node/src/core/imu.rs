//! The IMU's reading as the policy uses it: orientation and gyro in the base frame, the gravity
//! direction they imply and the tilt from upright. Plain values and maths, used by the mount
//! ([`crate::core::imu_mount`]), the observation ([`crate::core::observation`]) and the fall guard.

use msgs::builtin_interfaces::Time;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// The IMU quantities the policy uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub stamp: Time,
    /// Unit quaternion, ROS order `[x, y, z, w]`.
    pub orientation: [f64; 4],
    /// Angular velocity in the base frame (rad/s).
    pub gyro: [f64; 3],
}

impl ImuSample {
    /// `R(q)ᵀ · (0, 0, −1)`: gravity direction in the base frame.
    pub fn projected_gravity(&self) -> [f64; 3] {
        projected_gravity(self.orientation)
    }
}

/// `R(q)ᵀ · (0, 0, −1)` for a ROS-order quaternion `[x, y, z, w]`.
pub fn projected_gravity(q: [f64; 4]) -> [f64; 3] {
    // nalgebra's Quaternion::new takes w first.
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
    let g = uq.inverse_transform_vector(&Vector3::new(0.0, 0.0, -1.0));
    [g.x, g.y, g.z]
}

/// Tilt of the base from upright: the angle between projected gravity and `(0, 0, −1)`.
pub fn tilt_rad(projected_gravity: [f64; 3]) -> f64 {
    let [x, y, z] = projected_gravity;
    let n = (x * x + y * y + z * z).sqrt();
    if n.is_nan() || n <= 0.0 {
        return f64::NAN;
    }
    (-z / n).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_upright_and_tilted() {
        let g = projected_gravity([0.0, 0.0, 0.0, 1.0]);
        assert_eq!(g, [0.0, 0.0, -1.0]);
        // Yaw does not change projected gravity.
        let h = std::f64::consts::FRAC_PI_4;
        let g = projected_gravity([0.0, 0.0, h.sin(), h.cos()]);
        assert!(g[0].abs() < 1e-12 && g[1].abs() < 1e-12 && (g[2] + 1.0).abs() < 1e-12);
        // Pitch forward by +θ about y (nose down): gravity in the base frame gains +x:
        // R_y(θ)ᵀ (0,0,-1) = (sin θ, 0, -cos θ).
        let t: f64 = 0.3;
        let g = projected_gravity([0.0, (t / 2.0).sin(), 0.0, (t / 2.0).cos()]);
        assert!((g[0] - t.sin()).abs() < 1e-12, "{g:?}");
        assert!(g[1].abs() < 1e-12);
        assert!((g[2] + t.cos()).abs() < 1e-12);
        assert!((tilt_rad(g) - t).abs() < 1e-12);
        // Roll by +φ about x: R_x(φ)ᵀ (0,0,-1) = (0, -sin φ, -cos φ).
        let g = projected_gravity([(t / 2.0).sin(), 0.0, 0.0, (t / 2.0).cos()]);
        assert!(
            g[0].abs() < 1e-12 && (g[1] + t.sin()).abs() < 1e-12 && (g[2] + t.cos()).abs() < 1e-12
        );
        // Closed form: -(2(xz - wy), 2(yz + wx), 1 - 2(x² + y²)).
        let q = [0.1, -0.2, 0.3, (1.0f64 - 0.14).sqrt()];
        let [x, y, z, w] = q;
        let want = [
            -(2.0 * (x * z - w * y)),
            -(2.0 * (y * z + w * x)),
            -(1.0 - 2.0 * (x * x + y * y)),
        ];
        let g = projected_gravity(q);
        for i in 0..3 {
            assert!((g[i] - want[i]).abs() < 1e-12, "{g:?} vs {want:?}");
        }
        // The w-first mistake gives a different answer: this test would catch it.
        let wrong = projected_gravity([q[3], q[0], q[1], q[2]]);
        assert!((wrong[2] - want[2]).abs() > 0.1);
        assert!(tilt_rad([0.0, 0.0, 0.0]).is_nan());
        assert!((tilt_rad([0.0, 0.0, 1.0]) - std::f64::consts::PI).abs() < 1e-12);
    }
}
