//! The e-stop's changes in the log, bounded: the first change of a burst is logged as it
//! comes, the rest of the burst is counted and written out as one line once a window has
//! passed (issue 23.4). `/policy/state` counts every change (`counters.estop_engaged`,
//! `counters.estop_released`); the log is the operator's record and must stay readable under a
//! flood of samples (a 5 s flood of alternating samples used to write 5,000 lines).
//!
//! Pure: the caller passes the instant of each change and of each look at the clock.

use std::time::{Duration, Instant};

/// A change less than this after the last e-stop line is counted, not logged at once.
pub const BURST_WINDOW: Duration = Duration::from_secs(1);

/// What has been logged of the e-stop's changes.
#[derive(Debug, Clone, Default)]
pub struct EstopLog {
    /// When the last e-stop line was written.
    last_line: Option<Instant>,
    /// Changes since then that were not logged, from the first to the last of them.
    unlogged: u64,
    unlogged_span: Option<(Instant, Instant)>,
    /// The level after the latest change.
    engaged: bool,
}

fn level(engaged: bool) -> &'static str {
    if engaged {
        "ENGAGED"
    } else {
        "released"
    }
}

impl EstopLog {
    /// The e-stop changed to `engaged` at `at`: the line to log now, if any.
    pub fn change(&mut self, engaged: bool, at: Instant) -> Option<String> {
        self.engaged = engaged;
        match self.last_line {
            Some(t) if at.saturating_duration_since(t) < BURST_WINDOW => {
                let first = self.unlogged_span.map_or(at, |(f, _)| f);
                self.unlogged_span = Some((first, at));
                self.unlogged += 1;
                None
            }
            _ => {
                self.last_line = Some(at);
                Some(format!("emergency stop {}", level(engaged)))
            }
        }
    }

    /// At `at`: one line for the changes counted but not logged, once [`BURST_WINDOW`] has
    /// passed since the last line (call it often: each drain of the subscriptions).
    pub fn flush(&mut self, at: Instant) -> Option<String> {
        let last = self.last_line?;
        if self.unlogged == 0 || at.saturating_duration_since(last) < BURST_WINDOW {
            return None;
        }
        let over = self
            .unlogged_span
            .take()
            .map_or(0.0, |(f, l)| l.saturating_duration_since(f).as_secs_f64());
        let n = std::mem::take(&mut self.unlogged);
        self.last_line = Some(at);
        Some(format!(
            "emergency stop: {n} more change{} in {over:.1} s, not logged one by one \
             (counted in /policy/state); now {}",
            if n == 1 { "" } else { "s" },
            level(self.engaged)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lone_change_is_logged_at_once() {
        let t0 = Instant::now();
        let mut l = EstopLog::default();
        assert_eq!(l.change(true, t0).unwrap(), "emergency stop ENGAGED");
        assert_eq!(l.flush(t0 + 2 * BURST_WINDOW), None, "nothing counted");
        let later = t0 + BURST_WINDOW;
        assert_eq!(l.change(false, later).unwrap(), "emergency stop released");
    }

    #[test]
    fn a_flood_is_the_first_change_then_one_count_a_window() {
        let t0 = Instant::now();
        let mut l = EstopLog::default();
        let mut lines = Vec::new();
        // 5 s of alternating samples, one a millisecond, flushed at each "drain"
        for i in 0..5000u32 {
            let at = t0 + Duration::from_millis(u64::from(i));
            lines.extend(l.flush(at));
            lines.extend(l.change(i % 2 == 0, at));
        }
        lines.extend(l.flush(t0 + Duration::from_secs(7)));
        assert!(lines.len() <= 7, "{lines:#?}");
        assert_eq!(lines[0], "emergency stop ENGAGED");
        let counted: u64 = lines[1..]
            .iter()
            .map(|s| {
                let n = s.strip_prefix("emergency stop: ").unwrap();
                n.split(' ').next().unwrap().parse::<u64>().unwrap()
            })
            .sum();
        assert_eq!(counted, 4999, "{lines:#?}");
        assert!(
            lines.last().unwrap().ends_with("now released"),
            "{lines:#?}"
        );
    }

    #[test]
    fn a_short_pulse_shows_both_edges() {
        let t0 = Instant::now();
        let mut l = EstopLog::default();
        assert!(l.change(true, t0).is_some());
        assert_eq!(l.change(false, t0 + Duration::from_micros(50)), None);
        assert_eq!(
            l.flush(t0 + Duration::from_millis(500)),
            None,
            "window open"
        );
        let line = l.flush(t0 + BURST_WINDOW).unwrap();
        assert!(
            line.starts_with("emergency stop: 1 more change in 0.0 s"),
            "{line}"
        );
        assert!(line.ends_with("now released"), "{line}");
    }
}
