//! The node's logger: `log` records to stderr and, once the node exists, to `/rosout`. Every
//! record is bounded ([`payload::RECORD_BYTES`]) on both.

use crate::core::payload;
use ros2_client::RosoutRaw;

/// Forwards `log` records to stderr and, once the node exists, to `/rosout`.
pub struct Logger {
    stderr: env_logger::Logger,
    rosout: std::sync::OnceLock<ros2_client::NodeLoggingHandle>,
}

impl Logger {
    /// Install as the global logger (level from `RUST_LOG`, default info).
    pub fn install() -> &'static Logger {
        let stderr = env_logger::Builder::from_env(
            env_logger::Env::default().default_filter_or("info,rustdds=error,ros2_client=warn"),
        )
        .build();
        let level = stderr.filter();
        let me: &'static Logger = Box::leak(Box::new(Logger {
            stderr,
            rosout: std::sync::OnceLock::new(),
        }));
        if log::set_logger(me).is_ok() {
            log::set_max_level(level);
        }
        me
    }

    pub fn attach(&self, node: &ros2_client::Node) {
        let _ = self.rosout.set(node.logging_handle());
    }
}

impl log::Log for Logger {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        self.stderr.enabled(m)
    }

    fn log(&self, r: &log::Record<'_>) {
        if !self.stderr.matches(r) {
            return;
        }
        let text = r.args().to_string();
        let text = payload::cut(&text, payload::RECORD_BYTES);
        self.stderr.log(
            &log::Record::builder()
                .args(format_args!("{text}"))
                .metadata(r.metadata().clone())
                .module_path(r.module_path())
                .file(r.file())
                .line(r.line())
                .build(),
        );
        // Only our own records go to /rosout (not the DDS stack's chatter).
        if r.target().starts_with("policy_node") {
            if let Some(h) = self.rosout.get() {
                let level = match r.level() {
                    log::Level::Error => ros2_client::log::LogLevel::Error,
                    log::Level::Warn => ros2_client::log::LogLevel::Warn,
                    log::Level::Info => ros2_client::log::LogLevel::Info,
                    _ => ros2_client::log::LogLevel::Debug,
                };
                h.rosout_raw(
                    ros2_client::builtin_interfaces::Time::now(),
                    level,
                    h.base_name(),
                    &text,
                    r.file().unwrap_or(""),
                    r.module_path().unwrap_or(""),
                    r.line().unwrap_or(0),
                );
            }
        }
    }

    fn flush(&self) {
        self.stderr.flush();
    }
}
