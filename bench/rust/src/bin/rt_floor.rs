//! The operating system's own wake-up jitter at the node's control period: the floor for the
//! node's real-time loop. Three absolute-deadline loops run side by side for the same duration:
//!
//! * `sleep`: `std::thread::sleep(deadline - now)` (clock_nanosleep, nanosecond timeout);
//! * `sleep_twin`: the same loop again, half a period later: two identical loops in the same
//!   window, so their ratio is how far apart identical code lands on this host in this run (the
//!   resolution of any node-vs-floor ratio);
//! * `poll_then_sleep`: `mio::Poll::poll` until [`EARLY_WAKE`] before the deadline (epoll,
//!   millisecond timeout), then `thread::sleep` the rest: the wait of `policy_node`'s real-time
//!   loop, without its work (so node vs this loop is the node's work, this loop vs `sleep` the
//!   mechanism's cost).
//!
//! Each loop wakes alone, milliseconds from the others and from the node's tick
//! ([`SLEEP_AT`] and the others: fractions of the period after the phase). On a VM a wake-up
//! that comes within a few hundred µs of another one on the same vCPU is faster and steadier
//! (likely because the host has not yet descheduled the vCPU; the guest cannot see that), so
//! loops bunched together, or a floor just before the node, would each measure another wake-up
//! than the node's (BENCHMARKS §4).
//! `--align-monotonic-ns` (a `CLOCK_MONOTONIC` instant of one of the node's ticks) takes the
//! phase from the node, so the layout around its tick is known; without it, from the start.
//!
//! `--sched-fifo-priority`, `--cpu-affinity`, `--lock-memory`: the node's real-time settings
//! (applied to both loops' threads through `policy_node::runtime::realtime`, with the same
//! fallback), so a paired run compares like with like; what was in force is written to the JSON
//! (`realtime`).

use anyhow::Result;
use clap::Parser;
use policy_node::runtime::realtime::{self, InForce, RealtimeSettings};
use policy_node::runtime::schedule::EARLY_WAKE;
use reemc_bench::{write_samples, Stats};
use ros2_client::dds::rustdds::mio1::{Events, Poll};
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Where in the period each loop's deadlines fall, after the phase (the node's tick when
/// aligned): apart from each other, from the node's tick (0) and from the jitter benchmark's
/// sensor feed (mid-period) by a quarter or an eighth of a period (5 and 2.5 ms at 50 Hz).
const SLEEP_AT: f64 = 0.25;
const POLL_AT: f64 = 0.375;
const TWIN_AT: f64 = 0.75;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 0.02)]
    period_s: f64,
    #[arg(long, default_value_t = 300.0)]
    duration_s: f64,
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    samples: Option<PathBuf>,
    /// SCHED_FIFO priority of both loops' threads (0 = off), as the node's parameter.
    #[arg(long, default_value_t = 0)]
    sched_fifo_priority: i64,
    /// CPUs both loops' threads run on, e.g. `1` or `0,1` (empty = any).
    #[arg(long, value_delimiter = ',')]
    cpu_affinity: Vec<i64>,
    /// mlockall (current and future), as the node's `lock_memory`.
    #[arg(long)]
    lock_memory: bool,
    /// A `CLOCK_MONOTONIC` instant (ns) at the node's tick phase: the loops' deadlines are laid
    /// out around that phase (absent: around the phase they start at).
    #[arg(long)]
    align_monotonic_ns: Option<i64>,
}

struct Run {
    lateness_ns: Vec<u64>,
    period_err_ns: Vec<u64>,
    overruns: u64,
    /// When each overrun was seen (s since the loop started), to line up with other logs.
    overrun_at_s: Vec<f64>,
}

/// `CLOCK_MONOTONIC` now, in ns (the clock `Instant` reads on Linux, as a number other
/// processes can share).
fn monotonic_ns() -> Result<i128> {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)?;
    Ok(i128::from(t.tv_sec()) * 1_000_000_000 + i128::from(t.tv_nsec()))
}

/// How far ahead of `now_ns` the next `align_ns + k·period` lies that is at least one period
/// ahead.
fn ahead_to_phase_ns(align_ns: i128, now_ns: i128, period_ns: i128) -> i128 {
    (align_ns - now_ns - period_ns).rem_euclid(period_ns) + period_ns
}

/// The instant the loops' phase is taken from, and it on `CLOCK_MONOTONIC`: at the aligned
/// phase, or one period ahead when not aligned.
fn phase_instant(period: Duration, align_ns: Option<i64>) -> Result<(Instant, i128)> {
    let (now, now_ns) = (Instant::now(), monotonic_ns()?);
    let p = period.as_nanos() as i128;
    let ahead = align_ns.map_or(p, |a| ahead_to_phase_ns(a.into(), now_ns, p));
    Ok((now + Duration::from_nanos(ahead as u64), now_ns + ahead))
}

fn run(period: Duration, ticks: usize, poll_first: bool, first: Instant) -> Result<Run> {
    let mut poll = Poll::new()?;
    let mut events = Events::with_capacity(4);
    let start = Instant::now();
    let mut deadline = first;
    let mut last: Option<Instant> = None;
    let mut r = Run {
        lateness_ns: Vec::with_capacity(ticks),
        period_err_ns: Vec::with_capacity(ticks),
        overruns: 0,
        overrun_at_s: Vec::new(),
    };
    for _ in 0..ticks {
        loop {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            let rem = deadline - now;
            if poll_first && rem > EARLY_WAKE {
                poll.poll(&mut events, Some(rem - EARLY_WAKE))?;
            } else {
                std::thread::sleep(rem);
            }
        }
        let now = Instant::now();
        let late = now - deadline;
        if late > period {
            r.overruns += 1;
            r.overrun_at_s.push((now - start).as_secs_f64());
            let skipped = (late.as_nanos() / period.as_nanos()) as u32;
            deadline += period * skipped;
        }
        deadline += period;
        r.lateness_ns.push(late.as_nanos() as u64);
        if let Some(l) = last {
            let dt = (now - l).as_nanos() as i128;
            r.period_err_ns
                .push((dt - period.as_nanos() as i128).unsigned_abs() as u64);
        }
        last = Some(now);
    }
    Ok(r)
}

fn main() -> Result<()> {
    let a = Args::parse();
    let period = Duration::from_secs_f64(a.period_s);
    let ticks = (a.duration_s / a.period_s).round() as usize;
    let settings =
        RealtimeSettings::from_params(a.sched_fifo_priority, &a.cpu_affinity, a.lock_memory)
            .map_err(|(name, why)| anyhow::anyhow!("--{}: {why}", name.replace('_', "-")))?;
    // memory once for the process (here, before the threads), affinity and FIFO per thread
    let thread_only = RealtimeSettings {
        lock_memory: false,
        ..settings.clone()
    };
    let (phase, phase_ns) = phase_instant(period, a.align_monotonic_ns)?;
    let at = |frac: f64| phase + period.mul_f64(frac);
    let spawn = |poll_first: bool, frac: f64| {
        let s = thread_only.clone();
        let first = at(frac);
        std::thread::spawn(move || {
            let f = realtime::apply(&s, &mut realtime::Linux);
            run(period, ticks, poll_first, first).map(|r| (r, f))
        })
    };
    let hp = spawn(true, POLL_AT);
    let ht = spawn(false, TWIN_AT);
    let in_force: InForce = realtime::apply(&settings, &mut realtime::Linux);
    let s = run(period, ticks, false, at(SLEEP_AT))?;
    let join = |h: std::thread::JoinHandle<Result<(Run, InForce)>>| {
        h.join()
            .map_err(|_| anyhow::anyhow!("a floor thread panicked"))?
    };
    let (p, poll_in_force) = join(hp)?;
    let (t, twin_in_force) = join(ht)?;
    println!("real-time settings in force: {in_force}");
    for r in in_force
        .refused
        .iter()
        .chain(&poll_in_force.refused)
        .chain(&twin_in_force.refused)
    {
        println!("refused (running without it): {r}");
    }
    let mut res = serde_json::Map::new();
    res.insert(
        "realtime".into(),
        json!({"sleep": in_force, "sleep_twin": twin_in_force, "poll_then_sleep": poll_in_force,
            "summary": in_force.to_string()}),
    );
    let first = |frac: f64| (phase_ns + period.mul_f64(frac).as_nanos() as i128) as i64;
    res.insert(
        "phase".into(),
        json!({"aligned_to_monotonic_ns": a.align_monotonic_ns,
            "at_fraction_of_period": {"sleep": SLEEP_AT, "sleep_twin": TWIN_AT,
                "poll_then_sleep": POLL_AT},
            "first_deadline_monotonic_ns": {"sleep": first(SLEEP_AT),
                "sleep_twin": first(TWIN_AT), "poll_then_sleep": first(POLL_AT)}}),
    );
    for (k, r) in [("sleep", &s), ("sleep_twin", &t), ("poll_then_sleep", &p)] {
        let late = Stats::from_ns(&r.lateness_ns);
        let err = Stats::from_ns(&r.period_err_ns);
        println!(
            "{k:15}: period error {err}; lateness {late}; overruns {}",
            r.overruns
        );
        res.insert(
            k.into(),
            json!({"period_error_us": err, "lateness_us": late, "overruns": r.overruns,
                "overrun_at_s": r.overrun_at_s, "ticks": ticks}),
        );
    }
    std::fs::write(&a.out, serde_json::to_string_pretty(&res)?)?;
    if let Some(path) = &a.samples {
        write_samples(
            path,
            &[
                ("sleep_period_err", &s.period_err_ns),
                ("sleep_twin_period_err", &t.period_err_ns),
                ("poll_then_sleep_period_err", &p.period_err_ns),
            ],
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{ahead_to_phase_ns, POLL_AT, SLEEP_AT, TWIN_AT};

    #[test]
    fn each_loop_wakes_an_eighth_of_a_period_or_more_from_every_other_wake_up() {
        // the node's tick at 0 (= 1), the sensor feed at mid-period, and the three loops
        let at = [0.0, 0.5, SLEEP_AT, POLL_AT, TWIN_AT];
        for (i, a) in at.iter().enumerate() {
            for b in &at[i + 1..] {
                let d = (a - b).rem_euclid(1.0);
                assert!(d.min(1.0 - d) >= 0.125, "{a} and {b}");
            }
        }
    }

    #[test]
    fn the_phase_is_the_aligned_ones_and_a_period_or_more_ahead() {
        let p = 20_000_000;
        for (align, now) in [
            (0, 0),
            (0, 1),
            (5, 3),
            (-7, 1_000_000_123),
            (i64::MAX.into(), 17),
        ] {
            let a = ahead_to_phase_ns(align, now, p);
            assert!((p..2 * p).contains(&a), "{align} {now}: {a}");
            assert_eq!((now + a - align).rem_euclid(p), 0, "{align} {now}");
        }
    }
}
