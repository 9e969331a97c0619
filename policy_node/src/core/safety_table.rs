//! The safety table: what every input does in every mode (issue 23), as data.
//!
//! One table, read three ways: `tests/safety_props.rs` steps a reference model with it alone
//! and checks the [`ModeMachine`](crate::core::safety::ModeMachine) against that model over every
//! event sequence up to a length; the README's table is [`markdown`] (a test here refuses a
//! README that differs, so the document cannot drift); and a reader looks a case up.
//!
//! Requests (operator, e-stop) take effect in the order they arrive, from the mode the
//! requests before them lead to; the mode changes at the next tick at the latest (the real-time
//! loop ticks at once on an engaged e-stop). Within a tick: requests first, then the sensors,
//! then the stand, then the targets' guard.

use crate::core::safety::Mode;

/// Every kind of input, with the condition that picks its row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// Operator `walk`, the e-stop released.
    Walk,
    /// Operator `walk` while the e-stop is engaged.
    WalkEstopEngaged,
    /// Operator `stop`.
    Stop,
    /// Operator `reset`, the e-stop released.
    Reset,
    /// Operator `reset` while the e-stop is engaged.
    ResetEstopEngaged,
    /// An e-stop sample `true`.
    EstopEngaged,
    /// An e-stop sample `false`.
    EstopReleased,
    /// A velocity command, whatever its value.
    CmdVel,
    /// Tick: joint and IMU data fresh and valid, no fall.
    SensorsOk,
    /// Tick: joint or IMU data stale, missing or invalid.
    SensorsBad,
    /// Tick: data fresh and valid, but a fall (tilt, base height).
    Fall,
    /// Tick in STANDING: the ramp done and a `walk` remembered.
    RampDoneWalk,
    /// Tick in STANDING: ramp and settle done, `auto_walk` on its first start-up (no DAMPING
    /// yet), no `walk` remembered.
    StandDoneAutoWalk,
    /// Tick in STANDING: otherwise (ramping, settling, or waiting for a `walk`).
    StillStanding,
    /// Tick: a computed target is not finite.
    NonFiniteTarget,
}

/// What an input does in one mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Nothing changes.
    Stays,
    /// The mode becomes this one. Entering DAMPING forgets every pending request.
    To(Mode),
    /// The `walk` is remembered until STANDING can use it.
    Remembered,
    /// A remembered `walk` is forgotten; the mode stays.
    Forgets,
    /// Refused: logged, counted (`counters.refused_requests`), nothing changes.
    Refused,
    /// Does not arise in this mode.
    Never,
}

/// One row: an input and its outcome in WAITING, STANDING, WALKING, DAMPING.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Row {
    pub input: Input,
    pub label: &'static str,
    pub outcomes: [Outcome; 4],
}

/// The table's columns.
pub const MODES: [Mode; 4] = [Mode::Waiting, Mode::Standing, Mode::Walking, Mode::Damping];

use Outcome::{Forgets, Never, Refused, Remembered, Stays, To};
const DAMP: Outcome = To(Mode::Damping);

/// The rules, every input × mode.
pub const TABLE: [Row; 15] = [
    Row {
        input: Input::Walk,
        label: "`walk`, e-stop released",
        outcomes: [Remembered, Remembered, Stays, Refused],
    },
    Row {
        input: Input::WalkEstopEngaged,
        label: "`walk`, e-stop engaged",
        outcomes: [Never, Never, Never, Refused],
    },
    Row {
        input: Input::Stop,
        label: "`stop`",
        outcomes: [DAMP, DAMP, DAMP, Stays],
    },
    Row {
        input: Input::Reset,
        label: "`reset`, e-stop released",
        outcomes: [Forgets, Forgets, Stays, To(Mode::Waiting)],
    },
    Row {
        input: Input::ResetEstopEngaged,
        label: "`reset`, e-stop engaged",
        outcomes: [Never, Never, Never, Refused],
    },
    Row {
        input: Input::EstopEngaged,
        label: "e-stop `true` (any sample, however short)",
        outcomes: [DAMP, DAMP, DAMP, Stays],
    },
    Row {
        input: Input::EstopReleased,
        label: "e-stop `false`",
        outcomes: [Stays, Stays, Stays, Stays],
    },
    Row {
        input: Input::CmdVel,
        label: "`/cmd_vel` (non-finite: refused and counted)",
        outcomes: [Stays, Stays, Stays, Stays],
    },
    Row {
        input: Input::SensorsOk,
        label: "tick: joint and IMU data fresh and valid",
        outcomes: [To(Mode::Standing), Stays, Stays, Stays],
    },
    Row {
        input: Input::SensorsBad,
        label: "tick: joint or IMU data stale, missing or invalid",
        outcomes: [Stays, DAMP, DAMP, Stays],
    },
    Row {
        input: Input::Fall,
        label: "tick: a fall (tilt, base height)",
        outcomes: [DAMP, DAMP, DAMP, Stays],
    },
    Row {
        input: Input::RampDoneWalk,
        label: "tick: ramp done, a `walk` remembered",
        outcomes: [Never, To(Mode::Walking), Never, Never],
    },
    Row {
        input: Input::StandDoneAutoWalk,
        label: "tick: ramp and settle done, `auto_walk`, first start-up",
        outcomes: [Never, To(Mode::Walking), Never, Never],
    },
    Row {
        input: Input::StillStanding,
        label: "tick: ramping, settling, or no `walk` yet",
        outcomes: [Never, Stays, Never, Never],
    },
    Row {
        input: Input::NonFiniteTarget,
        label: "tick: a computed target not finite",
        outcomes: [Never, DAMP, DAMP, Never],
    },
];

impl Row {
    pub fn outcome(&self, mode: Mode) -> Outcome {
        self.outcomes[column(mode)]
    }
}

fn column(mode: Mode) -> usize {
    match mode {
        Mode::Waiting => 0,
        Mode::Standing => 1,
        Mode::Walking => 2,
        Mode::Damping => 3,
    }
}

/// The row of `input`.
pub fn row(input: Input) -> &'static Row {
    TABLE
        .iter()
        .find(|r| r.input == input)
        .expect("every input has a row")
}

/// The outcome of `input` in `mode`.
pub fn outcome(input: Input, mode: Mode) -> Outcome {
    row(input).outcome(mode)
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stays => f.write_str("—"),
            To(m) => write!(f, "→ {m}"),
            Remembered => f.write_str("remembered"),
            Forgets => f.write_str("forgets a `walk`"),
            Refused => f.write_str("refused, logged"),
            Never => f.write_str("·"),
        }
    }
}

/// The table in Markdown, as the README shows it.
pub fn markdown() -> String {
    let mut s = String::from("| input | WAITING | STANDING | WALKING | DAMPING |\n");
    s.push_str("|---|---|---|---|---|\n");
    for r in &TABLE {
        s.push_str(&format!("| {} |", r.label));
        for o in r.outcomes {
            s.push_str(&format!(" {o} |"));
        }
        s.push('\n');
    }
    s
}

/// The README's markers around the generated table.
pub const README_BEGIN: &str = "<!-- safety table: generated from src/core/safety_table.rs -->";
pub const README_END: &str = "<!-- end of safety table -->";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_input_has_one_row() {
        for r in &TABLE {
            assert_eq!(TABLE.iter().filter(|x| x.input == r.input).count(), 1);
            assert_eq!(row(r.input), r);
        }
    }

    /// The README's table is this one. `UPDATE_SAFETY_TABLE=1 cargo test -p policy_node --lib
    /// safety_table` writes it.
    #[test]
    fn readme_shows_this_table() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md");
        let text = std::fs::read_to_string(&path).expect("README.md");
        let begin = text
            .find(README_BEGIN)
            .expect("README: no safety table marker")
            + README_BEGIN.len();
        let end = begin
            + text[begin..]
                .find(README_END)
                .expect("README: no end marker");
        let want = format!("\n{}", markdown());
        if text[begin..end] == want {
            return;
        }
        if std::env::var_os("UPDATE_SAFETY_TABLE").is_some() {
            let new = format!("{}{want}{}", &text[..begin], &text[end..]);
            std::fs::write(&path, new).expect("writing README.md");
            return;
        }
        panic!(
            "policy_node/README.md's safety table differs from src/core/safety_table.rs; run \
             UPDATE_SAFETY_TABLE=1 cargo test -p policy_node --lib safety_table\nwanted:\n{want}"
        );
    }
}
