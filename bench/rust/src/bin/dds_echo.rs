//! The floor of the sensor → command round trip: a RustDDS (ros2-client) participant that does
//! what `policy_node --mode lockstep` does on the wire and nothing else. It subscribes
//! `/joint_states` and `/imu/data` with the node's QoS (best effort, keep last 10), and as soon as
//! it holds a JointState and an Imu with the same new stamp it publishes a `/joint_commands`
//! JointState (the 12 received names and positions, that stamp) with the node's QoS (reliable,
//! keep last 1), from the same kind of mio poll loop.
//!
//! `ROS_DOMAIN_ID=N dds_echo --duration-s 60` (inside `unshare -n`; loopback only).

use anyhow::{anyhow, Result};
use clap::Parser;
use msgs::builtin_interfaces::Time;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::Header;
use reemc_bench::loopback_context;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use std::time::{Duration, Instant};

const SENSOR_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .history(History::KeepLast { depth: 10 });
const COMMAND_OUT_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 1 });

#[derive(Parser)]
struct Args {
    /// exit after this many seconds
    #[arg(long, default_value_t = 120.0)]
    duration_s: f64,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let ctx = loopback_context()?;
    let mut node = ctx
        .new_node(
            NodeName::new("/", "bench_echo").map_err(|e| anyhow!("{e:?}"))?,
            NodeOptions::new().enable_rosout(false),
        )
        .map_err(|e| anyhow!("node: {e:?}"))?;
    let spinner = node.spinner().map_err(|e| anyhow!("spinner: {e:?}"))?;
    std::thread::spawn(move || futures_lite_block_on(spinner));
    let topic = |n: &str, pkg: &str, ty: &str, q: &QosProfile| {
        node.create_topic(
            &Name::new("/", n).map_err(|e| anyhow!("{e:?}"))?,
            MessageTypeName::new(pkg, ty),
            q,
        )
        .map_err(|e| anyhow!("topic {n}: {e:?}"))
    };
    let t_js = topic("joint_states", "sensor_msgs", "JointState", &SENSOR_QOS)?;
    let t_imu = Name::new("/imu", "data").map_err(|e| anyhow!("{e:?}"))?;
    let t_imu = node
        .create_topic(
            &t_imu,
            MessageTypeName::new("sensor_msgs", "Imu"),
            &SENSOR_QOS,
        )
        .map_err(|e| anyhow!("topic imu: {e:?}"))?;
    let t_jc = topic(
        "joint_commands",
        "sensor_msgs",
        "JointState",
        &COMMAND_OUT_QOS,
    )?;
    let mut js_sub = node
        .create_subscription::<JointState>(&t_js, Some(SENSOR_QOS))
        .map_err(|e| anyhow!("{e:?}"))?;
    let mut imu_sub = node
        .create_subscription::<Imu>(&t_imu, Some(SENSOR_QOS))
        .map_err(|e| anyhow!("{e:?}"))?;
    let jc = node
        .create_publisher::<JointState>(&t_jc, Some(COMMAND_OUT_QOS))
        .map_err(|e| anyhow!("{e:?}"))?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut js_sub, Token(0), Interest::READABLE)?;
    poll.registry()
        .register(&mut imu_sub, Token(1), Interest::READABLE)?;
    let mut events = Events::with_capacity(16);
    let end = Instant::now() + Duration::from_secs_f64(a.duration_s);
    let (mut js_last, mut imu_stamp, mut answered): (
        Option<JointState>,
        Option<Time>,
        Option<Time>,
    ) = (None, None, None);
    let mut n = 0u64;
    while Instant::now() < end {
        poll.poll(&mut events, Some(Duration::from_millis(50)))?;
        while let Ok(Some((m, _))) = js_sub.take() {
            js_last = Some(m);
        }
        while let Ok(Some((m, _))) = imu_sub.take() {
            imu_stamp = Some(m.header.stamp);
        }
        if let (Some(js), Some(is)) = (&js_last, imu_stamp) {
            if js.header.stamp == is && answered != Some(is) {
                let cmd = JointState {
                    header: Header {
                        stamp: is,
                        frame_id: String::new(),
                    },
                    name: js.name.clone(),
                    position: js.position.clone(),
                    velocity: vec![],
                    effort: vec![],
                };
                if jc.publish(cmd).is_err() {
                    eprintln!("dds_echo: publish failed");
                }
                answered = Some(is);
                n += 1;
            }
        }
    }
    eprintln!("dds_echo: answered {n} ticks");
    Ok(())
}

fn futures_lite_block_on(spinner: ros2_client::Spinner) {
    if let Err(e) = futures::executor::block_on(spinner.spin()) {
        eprintln!("spinner stopped: {e:?}");
    }
}
