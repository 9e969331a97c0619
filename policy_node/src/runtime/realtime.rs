//! Optional real-time settings for the control loop, as a robot integrator expects them
//! (`ros2_control_node` offers the same three): locked memory (`mlockall`), CPU affinity and a
//! `SCHED_FIFO` priority. Each is off by default and logged when applied. Where the OS refuses
//! (no `CAP_SYS_NICE` or `RLIMIT_RTPRIO` for FIFO, `RLIMIT_MEMLOCK` too small, a CPU outside the
//! cgroup's set) the node warns, says why, and runs on without that setting: a loop without
//! them is what it had before, so refusing to start would only take the robot's controller away.
//!
//! Applied by the loop's thread once DDS is up, so the DDS threads keep the default policy and
//! CPUs (a FIFO DDS thread busy with a flood would starve everything else on its core). The OS
//! calls go through safe wrappers (`nix`, `thread-priority`); the crate stays `unsafe`-free.

use log::{info, warn};
use serde::Serialize;

/// What the parameters ask for.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RealtimeSettings {
    /// `SCHED_FIFO` priority 1..=99 for the control loop's thread; 0 = leave the policy alone.
    pub sched_fifo_priority: u8,
    /// CPUs the control loop's thread may run on; empty = any.
    pub cpu_affinity: Vec<usize>,
    /// Lock the process's memory (current and future), so a page fault never stalls a tick.
    pub lock_memory: bool,
}

/// Highest CPU index accepted (the kernel's default `CPU_SETSIZE`).
pub const MAX_CPU: usize = 1023;

impl RealtimeSettings {
    /// From the parameters' raw values; the error names the parameter.
    pub fn from_params(
        sched_fifo_priority: i64,
        cpu_affinity: &[i64],
        lock_memory: bool,
    ) -> Result<RealtimeSettings, (&'static str, String)> {
        let sched_fifo_priority = u8::try_from(sched_fifo_priority)
            .ok()
            .filter(|p| *p <= 99)
            .ok_or((
                "sched_fifo_priority",
                format!("must be 0 (off) or 1..=99, found {sched_fifo_priority}"),
            ))?;
        let mut cpus = Vec::with_capacity(cpu_affinity.len());
        for &c in cpu_affinity {
            let cpu = usize::try_from(c)
                .ok()
                .filter(|c| *c <= MAX_CPU)
                .ok_or(("cpu_affinity", format!("CPU {c} is not in 0..={MAX_CPU}")))?;
            if cpus.contains(&cpu) {
                return Err(("cpu_affinity", format!("CPU {cpu} is listed twice")));
            }
            cpus.push(cpu);
        }
        Ok(RealtimeSettings {
            sched_fifo_priority,
            cpu_affinity: cpus,
            lock_memory,
        })
    }

    pub fn is_empty(&self) -> bool {
        *self == RealtimeSettings::default()
    }
}

/// What is in force after [`apply`] (startup log and `/policy/state` → `realtime`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct InForce {
    /// The control loop's `SCHED_FIFO` priority, if set.
    pub sched_fifo_priority: Option<u8>,
    /// The CPUs the control loop runs on, if pinned.
    pub cpu_affinity: Option<Vec<usize>>,
    pub memory_locked: bool,
    /// Settings asked for that the OS refused, each with its reason.
    pub refused: Vec<String>,
}

impl std::fmt::Display for InForce {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        if let Some(p) = self.sched_fifo_priority {
            parts.push(format!("SCHED_FIFO priority {p}"));
        }
        if let Some(c) = &self.cpu_affinity {
            parts.push(format!("CPUs {c:?}"));
        }
        if self.memory_locked {
            parts.push("memory locked".into());
        }
        if parts.is_empty() {
            f.write_str("none (default scheduling, any CPU, memory not locked)")
        } else {
            f.write_str(&parts.join(", "))
        }
    }
}

/// The OS calls, so the fallback rules can be tested without privileges.
pub trait Os {
    fn lock_memory(&mut self) -> Result<(), String>;
    /// Pin the calling thread to `cpus`.
    fn set_affinity(&mut self, cpus: &[usize]) -> Result<(), String>;
    /// `SCHED_FIFO` at `priority` for the calling thread.
    fn set_fifo(&mut self, priority: u8) -> Result<(), String>;
}

/// Linux, through safe wrappers.
pub struct Linux;

impl Os for Linux {
    fn lock_memory(&mut self) -> Result<(), String> {
        use nix::sys::mman::{mlockall, MlockAllFlags};
        mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
            .map_err(|e| format!("mlockall: {} (RLIMIT_MEMLOCK? `ulimit -l`)", e.desc()))
    }

    fn set_affinity(&mut self, cpus: &[usize]) -> Result<(), String> {
        use nix::sched::{sched_setaffinity, CpuSet};
        let mut set = CpuSet::new();
        for &c in cpus {
            set.set(c).map_err(|e| format!("CPU {c}: {}", e.desc()))?;
        }
        // pid 0: the calling thread
        sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(|e| {
            format!(
                "sched_setaffinity {cpus:?}: {} (CPUs outside this process's set?)",
                e.desc()
            )
        })
    }

    fn set_fifo(&mut self, priority: u8) -> Result<(), String> {
        use thread_priority::{
            set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
            ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        };
        let value = ThreadPriorityValue::try_from(priority).map_err(|e| e.to_string())?;
        set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        )
        .map_err(|e| match e {
            thread_priority::Error::OS(code) => format!(
                "SCHED_FIFO {priority}: {} (needs CAP_SYS_NICE or RLIMIT_RTPRIO ≥ {priority})",
                nix::errno::Errno::from_raw(code).desc()
            ),
            other => format!("SCHED_FIFO {priority}: {other}"),
        })
    }
}

/// Apply `s` for the calling thread (affinity, FIFO) and the process (memory lock), in that
/// order of cost to undo: memory first (before the loop allocates), the priority last (so no
/// setup runs at FIFO). Each is logged; each refusal warned and recorded, the others still
/// tried.
pub fn apply(s: &RealtimeSettings, os: &mut impl Os) -> InForce {
    let mut out = InForce::default();
    let mut refused = |what: &str, why: String| {
        warn!("real-time setting {what} not applied, running without it: {why}");
        out.refused.push(format!("{what}: {why}"));
    };
    let mut locked = false;
    if s.lock_memory {
        match os.lock_memory() {
            Ok(()) => locked = true,
            Err(e) => refused("lock_memory", e),
        }
    }
    let mut pinned = None;
    if !s.cpu_affinity.is_empty() {
        match os.set_affinity(&s.cpu_affinity) {
            Ok(()) => pinned = Some(s.cpu_affinity.clone()),
            Err(e) => refused("cpu_affinity", e),
        }
    }
    let mut fifo = None;
    if s.sched_fifo_priority > 0 {
        match os.set_fifo(s.sched_fifo_priority) {
            Ok(()) => fifo = Some(s.sched_fifo_priority),
            Err(e) => refused("sched_fifo_priority", e),
        }
    }
    out.memory_locked = locked;
    out.cpu_affinity = pinned;
    out.sched_fifo_priority = fifo;
    info!("real-time settings in force for the control loop: {out}");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records the calls; refuses those named in `refuse`.
    #[derive(Default)]
    struct FakeOs {
        refuse: Vec<&'static str>,
        calls: Vec<String>,
    }

    impl FakeOs {
        fn call(&mut self, what: &'static str, detail: String) -> Result<(), String> {
            self.calls.push(format!("{what} {detail}"));
            if self.refuse.contains(&what) {
                Err(format!("{what}: Operation not permitted"))
            } else {
                Ok(())
            }
        }
    }

    impl Os for FakeOs {
        fn lock_memory(&mut self) -> Result<(), String> {
            self.call("lock", String::new())
        }
        fn set_affinity(&mut self, cpus: &[usize]) -> Result<(), String> {
            self.call("affinity", format!("{cpus:?}"))
        }
        fn set_fifo(&mut self, priority: u8) -> Result<(), String> {
            self.call("fifo", priority.to_string())
        }
    }

    fn all() -> RealtimeSettings {
        RealtimeSettings {
            sched_fifo_priority: 80,
            cpu_affinity: vec![1],
            lock_memory: true,
        }
    }

    #[test]
    fn nothing_asked_nothing_done() {
        let mut os = FakeOs::default();
        let f = apply(&RealtimeSettings::default(), &mut os);
        assert!(os.calls.is_empty());
        assert_eq!(f, InForce::default());
        assert!(f.to_string().starts_with("none"));
        assert!(RealtimeSettings::default().is_empty());
    }

    #[test]
    fn everything_applied_in_order() {
        let mut os = FakeOs::default();
        let f = apply(&all(), &mut os);
        assert_eq!(os.calls, ["lock ", "affinity [1]", "fifo 80"]);
        assert_eq!(f.sched_fifo_priority, Some(80));
        assert_eq!(f.cpu_affinity, Some(vec![1]));
        assert!(f.memory_locked && f.refused.is_empty());
        assert_eq!(
            f.to_string(),
            "SCHED_FIFO priority 80, CPUs [1], memory locked"
        );
        let j = serde_json::to_value(&f).unwrap();
        assert_eq!(j["sched_fifo_priority"], 80);
        assert_eq!(j["cpu_affinity"][0], 1);
    }

    #[test]
    fn a_refusal_falls_back_and_the_rest_still_applies() {
        let mut os = FakeOs {
            refuse: vec!["fifo", "lock"],
            ..Default::default()
        };
        let f = apply(&all(), &mut os);
        assert_eq!(os.calls.len(), 3, "every setting tried");
        assert_eq!(f.sched_fifo_priority, None);
        assert!(!f.memory_locked);
        assert_eq!(f.cpu_affinity, Some(vec![1]));
        assert_eq!(f.refused.len(), 2);
        assert!(f.refused[0].starts_with("lock_memory: "), "{:?}", f.refused);
        assert!(f.refused[1].starts_with("sched_fifo_priority: "));
        assert_eq!(f.to_string(), "CPUs [1]");
    }

    #[test]
    fn parameters_are_checked() {
        let s = RealtimeSettings::from_params(10, &[0, 3], true).unwrap();
        assert_eq!(s.sched_fifo_priority, 10);
        assert_eq!(s.cpu_affinity, vec![0, 3]);
        assert!(RealtimeSettings::from_params(0, &[], false)
            .unwrap()
            .is_empty());
        for (p, cpus, name) in [
            (100, &[][..], "sched_fifo_priority"),
            (-1, &[][..], "sched_fifo_priority"),
            (0, &[-1][..], "cpu_affinity"),
            (0, &[1024][..], "cpu_affinity"),
            (0, &[2, 2][..], "cpu_affinity"),
        ] {
            let e = RealtimeSettings::from_params(p, cpus, false).unwrap_err();
            assert_eq!(e.0, name, "{e:?}");
        }
    }

    /// The real calls on this machine, on a thread of their own: applied, or refused with a
    /// reason, and what is reported matches what the OS then says.
    #[test]
    fn linux_applies_or_explains() {
        std::thread::spawn(|| {
            let s = RealtimeSettings {
                sched_fifo_priority: 1,
                cpu_affinity: vec![0],
                lock_memory: false, // process-wide: not in a test process
            };
            let f = apply(&s, &mut Linux);
            let cpus = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)).unwrap();
            if f.cpu_affinity.is_some() {
                assert!(cpus.is_set(0).unwrap() && !cpus.is_set(1).unwrap_or(false));
            }
            let policy = thread_priority::thread_schedule_policy().unwrap();
            let fifo = thread_priority::ThreadSchedulePolicy::Realtime(
                thread_priority::RealtimeThreadSchedulePolicy::Fifo,
            );
            assert_eq!(f.sched_fifo_priority.is_some(), policy == fifo, "{f:?}");
            assert_eq!(
                f.refused.len(),
                usize::from(f.cpu_affinity.is_none())
                    + usize::from(f.sched_fifo_priority.is_none())
            );
            for r in &f.refused {
                assert!(r.contains(": "), "{r}");
            }
            // a CPU this machine does not have is refused, not fatal
            let f = apply(
                &RealtimeSettings {
                    cpu_affinity: vec![MAX_CPU],
                    ..RealtimeSettings::default()
                },
                &mut Linux,
            );
            assert_eq!(f.cpu_affinity, None);
            assert!(
                f.refused[0].starts_with("cpu_affinity: "),
                "{:?}",
                f.refused
            );
        })
        .join()
        .unwrap();
    }
}
