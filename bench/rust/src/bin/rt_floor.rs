//! The operating system's own wake-up jitter at the node's control period: the floor for the
//! node's real-time loop. Two absolute-deadline loops run side by side for the same duration:
//!
//! * `sleep`: `std::thread::sleep(deadline - now)` (clock_nanosleep, nanosecond timeout);
//! * `poll_then_sleep`: `mio::Poll::poll` until [`EARLY_WAKE`] before the deadline (epoll,
//!   millisecond timeout), then `thread::sleep` the rest: the wait of `policy_node`'s real-time
//!   loop, without its work (so node vs this loop is the node's work, this loop vs `sleep` the
//!   mechanism's cost).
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
}

struct Run {
    lateness_ns: Vec<u64>,
    period_err_ns: Vec<u64>,
    overruns: u64,
    /// When each overrun was seen (s since the loop started), to line up with other logs.
    overrun_at_s: Vec<f64>,
}

fn run(period: Duration, ticks: usize, poll_first: bool) -> Result<Run> {
    let mut poll = Poll::new()?;
    let mut events = Events::with_capacity(4);
    let start = Instant::now();
    let mut deadline = start + period;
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
    let h = std::thread::spawn(move || {
        let f = realtime::apply(&thread_only, &mut realtime::Linux);
        run(period, ticks, true).map(|r| (r, f))
    });
    let in_force: InForce = realtime::apply(&settings, &mut realtime::Linux);
    let s = run(period, ticks, false)?;
    let (p, poll_in_force) = h
        .join()
        .map_err(|_| anyhow::anyhow!("poll thread panicked"))??;
    println!("real-time settings in force: {in_force}");
    for r in in_force.refused.iter().chain(&poll_in_force.refused) {
        println!("refused (running without it): {r}");
    }
    let mut res = serde_json::Map::new();
    res.insert(
        "realtime".into(),
        json!({"sleep": in_force, "poll_then_sleep": poll_in_force, "summary": in_force.to_string()}),
    );
    for (k, r) in [("sleep", &s), ("poll_then_sleep", &p)] {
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
                ("poll_then_sleep_period_err", &p.period_err_ns),
            ],
        )?;
    }
    Ok(())
}
