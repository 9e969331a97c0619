//! The identification's excitation: a small, smooth motion about the default pose that the node
//! plays while STANDING, so a bag of it tells where the robot sits in the robustness box
//! (`launch_scripts/identify`, DESIGN §11).
//!
//! Each leg joint of type n (1 hip yaw … 6 ankle roll, `n = index mod 6`, both legs alike so
//! the robot sways as one) sums four sines at `0.5 + 0.125 (n + 6 i)` Hz, i = 0..3 (0.5–3.4 Hz,
//! no two joint types share one), phases `π i² / 4 + n`, each `amplitude / 4`, under a
//! raised-cosine taper of [`TAPER_S`] at both ends. So:
//!
//! * every offset is at most `amplitude` (≤ [`MAX_AMPLITUDE_RAD`], 0.03 rad);
//! * it starts and ends at the default pose with zero velocity;
//! * its speed is at most `amplitude · (2π · 3.375 + π / (2 · TAPER_S))` ≈ 0.68 rad/s at
//!   0.03 rad, a third of the lowest URDF velocity limit (2.27 rad/s, v0 hip roll).
//!
//! It is an operator request (`excite` on `/policy/operator`), refused unless the parameter
//! `excitation` is on, the node is STANDING with the ramp and settle done and its sensors fresh.
//! Anything that leaves STANDING (a fault, a fall, `stop`, the e-stop) ends it: DAMPING does
//! what it always does. A `walk` waits until it is done.

use serde::Serialize;
use std::f64::consts::PI;

/// No excitation moves a joint further than this from its default (rad).
pub const MAX_AMPLITUDE_RAD: f64 = 0.03;
/// Length of the raised-cosine taper at each end (s).
pub const TAPER_S: f64 = 1.0;
/// Highest frequency of the multi-sine (Hz): `0.5 + 0.125 · (5 + 18)`.
pub const MAX_FREQUENCY_HZ: f64 = 3.375;

/// The `excitation*` parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationParams {
    /// `excite` is played (otherwise refused). Off by default.
    pub enabled: bool,
    /// Peak offset of every joint (rad), at most [`MAX_AMPLITUDE_RAD`].
    pub amplitude_rad: f64,
    /// Whole length including both tapers (s), at least `2 · TAPER_S`.
    pub duration_s: f64,
}

impl Default for ExcitationParams {
    fn default() -> Self {
        ExcitationParams {
            enabled: false,
            amplitude_rad: MAX_AMPLITUDE_RAD,
            duration_s: 12.0,
        }
    }
}

impl ExcitationParams {
    /// Why these parameters cannot be played, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        if !(self.amplitude_rad.is_finite()
            && self.amplitude_rad > 0.0
            && self.amplitude_rad <= MAX_AMPLITUDE_RAD)
        {
            return Err(format!(
                "excitation_amplitude_rad must be in (0, {MAX_AMPLITUDE_RAD}], found {}",
                self.amplitude_rad
            ));
        }
        if !(self.duration_s.is_finite() && self.duration_s >= 2.0 * TAPER_S) {
            return Err(format!(
                "excitation_duration_s must be finite and >= {}, found {}",
                2.0 * TAPER_S,
                self.duration_s
            ));
        }
        Ok(())
    }

    /// An upper bound of any joint's target speed (rad/s).
    pub fn max_speed(&self) -> f64 {
        self.amplitude_rad * (2.0 * PI * MAX_FREQUENCY_HZ + PI / (2.0 * TAPER_S))
    }
}

/// Is this `/policy/operator` payload the excitation's request (`excite`; case and surrounding
/// white space ignored, as the other requests)?
pub fn is_request(s: &str) -> bool {
    s.trim().eq_ignore_ascii_case("excite")
}

/// Offset of joint `index` (policy order) at `t` seconds into an excitation of `duration_s`.
pub fn offset(index: usize, t: f64, amplitude: f64, duration_s: f64) -> f64 {
    if !(0.0..=duration_s).contains(&t) {
        return 0.0;
    }
    let n = (index % 6) as f64;
    let mut s = 0.0;
    for i in 0..4 {
        let i = i as f64;
        let f = 0.5 + 0.125 * (n + 6.0 * i);
        s += amplitude / 4.0 * (2.0 * PI * f * t + PI * i * i / 4.0 + n).sin();
    }
    let ramp = (t.min(duration_s - t) / TAPER_S).clamp(0.0, 1.0);
    s * 0.5 * (1.0 - (PI * ramp).cos())
}

/// Where the excitation is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Not played since start (or since the last one ended).
    #[default]
    Idle,
    Running,
    /// Played to its end.
    Done,
    /// Cut short: the node left STANDING.
    Aborted,
}

/// What a tick tells the excitation about the node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Situation {
    /// Mode is STANDING.
    pub standing: bool,
    /// STANDING's ramp and settle are done.
    pub settled: bool,
    /// Sensors fresh and valid (no fault this tick).
    pub sensors_ok: bool,
}

/// The excitation's state (one per controller).
#[derive(Debug, Clone, Default)]
pub struct Excitation {
    params: ExcitationParams,
    phase: Phase,
    started_at: f64,
    elapsed: f64,
    requested: bool,
    refused: Option<String>,
    count: u64,
}

/// `/policy/state`'s `excitation` object.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ExcitationStatus {
    pub state: Phase,
    pub enabled: bool,
    pub elapsed_s: f64,
    pub duration_s: f64,
    pub amplitude_rad: f64,
    /// Excitations started so far.
    pub count: u64,
    /// Why the last request was refused, if it was.
    pub refused: Option<String>,
}

impl Excitation {
    pub fn new(params: ExcitationParams) -> Excitation {
        Excitation {
            params,
            ..Excitation::default()
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// True while it runs: the node must not start walking.
    pub fn holds_walk(&self) -> bool {
        self.phase == Phase::Running
    }

    /// The operator asked for it; judged on the next tick.
    pub fn request(&mut self) {
        self.requested = true;
    }

    /// One tick at `now`: start a pending request if allowed, end a finished or interrupted
    /// run, and add this tick's offsets to `targets` (policy order) while running. Returns a
    /// refusal's reason when a request was refused this tick.
    pub fn tick(&mut self, s: Situation, now: f64, targets: &mut [f64]) -> Option<String> {
        let mut refusal = None;
        if self.phase == Phase::Running && !s.standing {
            self.phase = Phase::Aborted;
        }
        if std::mem::take(&mut self.requested) {
            let why = if !self.params.enabled {
                Some("the parameter `excitation` is off".to_owned())
            } else if self.phase == Phase::Running {
                Some("an excitation is already running".to_owned())
            } else if !s.standing {
                Some("only while STANDING".to_owned())
            } else if !s.settled {
                Some("STANDING has not settled (ramp and settle time)".to_owned())
            } else if !s.sensors_ok {
                Some("sensors are not fresh".to_owned())
            } else {
                None
            };
            match why {
                Some(w) => {
                    self.refused = Some(w.clone());
                    refusal = Some(w);
                }
                None => {
                    self.phase = Phase::Running;
                    self.started_at = now;
                    self.elapsed = 0.0;
                    self.refused = None;
                    self.count += 1;
                }
            }
        }
        if self.phase == Phase::Running && s.standing {
            let t = now - self.started_at;
            self.elapsed = t;
            if t >= self.params.duration_s {
                self.phase = Phase::Done;
            } else {
                for (i, x) in targets.iter_mut().enumerate() {
                    *x += offset(i, t, self.params.amplitude_rad, self.params.duration_s);
                }
            }
        }
        refusal
    }

    pub fn status(&self) -> ExcitationStatus {
        ExcitationStatus {
            state: self.phase,
            enabled: self.params.enabled,
            elapsed_s: self.elapsed,
            duration_s: self.params.duration_s,
            amplitude_rad: self.params.amplitude_rad,
            count: self.count,
            refused: self.refused.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: Situation = Situation {
        standing: true,
        settled: true,
        sensors_ok: true,
    };

    fn on() -> ExcitationParams {
        ExcitationParams {
            enabled: true,
            ..ExcitationParams::default()
        }
    }

    /// Amplitude and speed stay within their bounds; the motion starts and ends at rest.
    #[test]
    fn bounded_smooth_and_back_at_the_default() {
        let p = on();
        p.check().unwrap();
        let dt = 1e-3;
        let mut peak: f64 = 0.0;
        let mut speed: f64 = 0.0;
        for j in 0..12 {
            let mut prev = offset(j, 0.0, p.amplitude_rad, p.duration_s);
            assert_eq!(prev, 0.0);
            let mut t = dt;
            while t <= p.duration_s {
                let x = offset(j, t, p.amplitude_rad, p.duration_s);
                peak = peak.max(x.abs());
                speed = speed.max((x - prev).abs() / dt);
                prev = x;
                t += dt;
            }
            assert!(offset(j, p.duration_s, p.amplitude_rad, p.duration_s).abs() < 1e-12);
            assert!(offset(j, p.duration_s - 1e-3, p.amplitude_rad, p.duration_s).abs() < 1e-6);
        }
        assert!(peak <= MAX_AMPLITUDE_RAD + 1e-12, "{peak}");
        assert!(peak > 0.5 * MAX_AMPLITUDE_RAD, "it moves: {peak}");
        assert!(speed <= p.max_speed(), "{speed} > {}", p.max_speed());
        // the lowest URDF velocity limit of a leg joint (v0 hip roll / ankle roll, 2.27 rad/s)
        assert!(p.max_speed() < 2.27 / 3.0, "{}", p.max_speed());
    }

    #[test]
    fn joint_types_use_distinct_frequencies() {
        let mut fs: Vec<f64> = (0..6)
            .flat_map(|n| (0..4).map(move |i| 0.5 + 0.125 * (n as f64 + 6.0 * i as f64)))
            .collect();
        fs.sort_by(f64::total_cmp);
        fs.dedup();
        assert_eq!(fs.len(), 24);
        assert!(fs[0] >= 0.5 && *fs.last().unwrap() <= 4.0);
        assert_eq!(*fs.last().unwrap(), MAX_FREQUENCY_HZ);
    }

    #[test]
    fn parameters_are_checked() {
        let mut p = on();
        p.amplitude_rad = 0.05;
        assert!(p.check().unwrap_err().contains("amplitude"));
        p.amplitude_rad = 0.02;
        p.duration_s = 1.0;
        assert!(p.check().unwrap_err().contains("duration"));
    }

    #[test]
    fn refused_unless_on_standing_settled_and_fresh() {
        let mut t = [0.0; 12];
        let mut e = Excitation::new(ExcitationParams::default());
        e.request();
        assert!(e.tick(OK, 0.0, &mut t).unwrap().contains("off"));
        assert_eq!(e.phase(), Phase::Idle);
        let mut e = Excitation::new(on());
        for (s, word) in [
            (
                Situation {
                    standing: false,
                    ..OK
                },
                "STANDING",
            ),
            (
                Situation {
                    settled: false,
                    ..OK
                },
                "settled",
            ),
            (
                Situation {
                    sensors_ok: false,
                    ..OK
                },
                "fresh",
            ),
        ] {
            e.request();
            let why = e.tick(s, 0.0, &mut t).unwrap();
            assert!(why.contains(word), "{why}");
            assert_eq!(e.status().refused.as_deref(), Some(why.as_str()));
        }
        assert_eq!(t, [0.0; 12], "nothing moved");
        assert_eq!(e.status().count, 0);
    }

    #[test]
    fn plays_to_the_end_then_done_and_back_at_the_default() {
        let p = on();
        let mut e = Excitation::new(p);
        e.request();
        let mut now = 10.0;
        let mut moved = false;
        while now < 10.0 + p.duration_s + 0.1 {
            let mut t = [1.0; 12];
            assert!(e.tick(OK, now, &mut t).is_none());
            moved |= t.iter().any(|x| (x - 1.0).abs() > 1e-3);
            if e.phase() == Phase::Done {
                assert_eq!(t, [1.0; 12], "back at the default when done");
            }
            assert!(t.iter().all(|x| (x - 1.0).abs() <= MAX_AMPLITUDE_RAD));
            assert_eq!(e.holds_walk(), e.phase() == Phase::Running);
            now += 0.02;
        }
        assert!(moved);
        assert_eq!(e.phase(), Phase::Done);
        assert_eq!(e.status().count, 1);
        // it may be played again
        e.request();
        e.tick(OK, now, &mut [0.0; 12]);
        assert_eq!(e.phase(), Phase::Running);
    }

    #[test]
    fn leaving_standing_aborts_it() {
        let mut e = Excitation::new(on());
        e.request();
        let mut t = [0.0; 12];
        e.tick(OK, 0.0, &mut t);
        e.tick(OK, 1.5, &mut t);
        assert_eq!(e.phase(), Phase::Running);
        let mut t = [0.0; 12];
        let damping = Situation {
            standing: false,
            settled: false,
            sensors_ok: false,
        };
        e.tick(damping, 1.52, &mut t);
        assert_eq!(e.phase(), Phase::Aborted);
        assert_eq!(t, [0.0; 12], "DAMPING's targets are left alone");
        assert!(!e.holds_walk());
        let j = serde_json::to_value(e.status()).unwrap();
        assert_eq!(j["state"], "aborted");
    }
}
