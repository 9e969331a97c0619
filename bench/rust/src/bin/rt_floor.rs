//! The operating system's own wake-up jitter at the node's control period: the floor for the
//! node's real-time loop. Three absolute-deadline loops run side by side for the same duration:
//!
//! * `sleep`: `std::thread::sleep(deadline - now)` (clock_nanosleep, nanosecond timeout);
//! * `sleep_twin`: the same loop again, [`TWIN_LEAD`] earlier: two identical loops in the same
//!   window, so their ratio is how far apart identical code lands on this host in this run (the
//!   resolution of any node-vs-floor ratio);
//! * `poll_then_sleep`: `mio::Poll::poll` until [`EARLY_WAKE`] before the deadline (epoll,
//!   millisecond timeout), then `thread::sleep` the rest: the wait of `policy_node`'s real-time
//!   loop, without its work (so node vs this loop is the node's work, this loop vs `sleep` the
//!   mechanism's cost).
//!
//! Where in the period a deadline falls matters on a VM: host activity at a fixed phase of the
//! monotonic clock makes loops at some phases far noisier at p99 than at others (BENCHMARKS §4).
//! `--align-monotonic-ns` (a `CLOCK_MONOTONIC` instant of one of the node's ticks) puts the
//! loops at the node's phase, each a little before it ([`SLEEP_LEAD`] and the others), so they
//! see the host at the same phase as the node without waking while it works. Without it they
//! run at whatever phase they start.
//!
//! For each wake-up it records the lateness behind the deadline and the period error
//! |Δt − period|; a wake-up more than one period late is an overrun.
//! `rt_floor --period-s 0.02 --duration-s 300 --out x.json`
//!
//! `--sched-fifo-priority`, `--cpu-affinity`, `--lock-memory`: the node's real-time settings
//! (applied to both loops' threads through `policy_node::realtime`, with the same fallback), so
//! a paired run compares like with like; what was in force is written to the JSON (`realtime`).

use anyhow::Result;
use clap::Parser;
use policy_node::realtime::{self, InForce, RealtimeSettings};
use policy_node::schedule::EARLY_WAKE;
use reemc_bench::{write_samples, Stats};
use ros2_client::dds::rustdds::mio1::{Events, Poll};
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How long before the aligned instant each loop's deadlines fall: apart by more than a
/// wake-up takes, so the three loops and the node do not queue behind each other.
const SLEEP_LEAD: Duration = Duration::from_micros(300);
const TWIN_LEAD: Duration = Duration::from_micros(600);
const POLL_LEAD: Duration = Duration::from_micros(900);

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
    /// A `CLOCK_MONOTONIC` instant (ns) at the node's tick phase: the loops' deadlines are put
    /// just before that phase (absent: the phase they start at).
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
/// ahead (so every loop, its lead taken off, still starts in the future).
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
    let spawn = |poll_first: bool, lead: Duration| {
        let s = thread_only.clone();
        std::thread::spawn(move || {
            let f = realtime::apply(&s, &mut realtime::Linux);
            run(period, ticks, poll_first, phase - lead).map(|r| (r, f))
        })
    };
    let hp = spawn(true, POLL_LEAD);
    let ht = spawn(false, TWIN_LEAD);
    let in_force: InForce = realtime::apply(&settings, &mut realtime::Linux);
    let s = run(period, ticks, false, phase - SLEEP_LEAD)?;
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
    let first = |lead: Duration| (phase_ns - lead.as_nanos() as i128) as i64;
    res.insert(
        "phase".into(),
        json!({"aligned_to_monotonic_ns": a.align_monotonic_ns,
            "lead_us": {"sleep": SLEEP_LEAD.as_micros() as u64,
                "sleep_twin": TWIN_LEAD.as_micros() as u64,
                "poll_then_sleep": POLL_LEAD.as_micros() as u64},
            "first_deadline_monotonic_ns": {"sleep": first(SLEEP_LEAD),
                "sleep_twin": first(TWIN_LEAD), "poll_then_sleep": first(POLL_LEAD)}}),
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
    use super::ahead_to_phase_ns;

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
