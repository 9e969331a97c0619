//! ROS 2's command-line arguments, parsed as rcl parses them (`rcl/src/rcl/arguments.c`, Jazzy):
//! what `ros2 run pkg exe --ros-args …` and `ros2 launch` pass to a node.
//!
//! * ROS arguments sit between `--ros-args` and `--` (or the end); there may be several such
//!   sections, and a `--ros-args` inside one is ignored. Everything else is the program's own.
//! * `-p`/`--param [node:]name:=yaml`, `--params-file FILE`, `-r`/`--remap [node:]from:=to`
//!   (incl. `__ns:=/ns`, `__node:=name`, `rostopic://` / `rosservice://`), `--log-level
//!   [logger:=]level`, `--log-config-file`, `--log-file-name`, `-e`/`--enclave`,
//!   `--enable-`/`--disable-` `stdout-logs` / `rosout-logs` / `external-lib-logs`.
//! * A malformed rule is an error naming it (rcl: `RCL_RET_INVALID_ROS_ARGS`); an argument rcl
//!   does not know is an error too, listing them all (rclcpp's `UnknownROSArgsError`).
//!
//! rcl's deprecated bare `from:=to` outside `--ros-args` is not taken as a remap here: outside
//! the section, arguments are the program's own flags (`-p NAME:=VALUE` among them).
//!
//! Pure: strings in, a [`RosArgs`] out. Resolving names and parameters is
//! [`crate::runtime::ros_names`] and [`crate::runtime::ros_params`].

use std::path::PathBuf;

/// Where a parameter value comes from, in command-line order (later sources override earlier
/// ones for the same node section, as rcl merges them into one structure).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParamSource {
    /// `--params-file FILE`.
    File(PathBuf),
    /// `-p [node:]name:=value`; `node` is `None` for all nodes (rcl's `/**`).
    Rule {
        node: Option<String>,
        name: String,
        /// YAML text of the value, as given.
        value: String,
    },
}

/// Which names a name-remap rule applies to (`rostopic://`, `rosservice://` or both).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RemapScope {
    TopicsAndServices,
    Topics,
    Services,
}

/// What a remap rule replaces.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RemapKind {
    /// `__node:=name` (or ROS 1's `__name:=name`).
    NodeName(String),
    /// `__ns:=/ns`.
    Namespace(String),
    /// `from:=to` (relative, absolute or `~/` private names).
    Name {
        scope: RemapScope,
        from: String,
        to: String,
    },
}

/// One `-r` rule; `node` restricts it to the node of that name (`node:from:=to`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    pub node: Option<String>,
    pub kind: RemapKind,
}

/// `--log-level [logger:=]level`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLevel {
    /// `None`: the default level of every logger.
    pub logger: Option<String>,
    /// Upper case: `UNSET`, `DEBUG`, `INFO`, `WARN`, `ERROR`, `FATAL`.
    pub level: String,
}

/// Everything parsed from one argv.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RosArgs {
    /// The arguments outside `--ros-args` sections, in order (the program name first if given).
    pub other: Vec<String>,
    pub params: Vec<ParamSource>,
    pub remaps: Vec<Remap>,
    pub log_levels: Vec<LogLevel>,
    pub log_config_file: Option<String>,
    pub log_file_name: Option<String>,
    pub enclave: Option<String>,
    /// `--enable-stdout-logs` (true) / `--disable-stdout-logs` (false); last one wins.
    pub stdout_logs: Option<bool>,
    pub rosout_logs: Option<bool>,
    pub external_lib_logs: Option<bool>,
    /// The program's own flags found inside a ROS section ([`parse_with`]); also in `other`.
    pub own_in_ros_section: Vec<String>,
}

impl RosArgs {
    /// Whether any ROS argument was given.
    pub fn is_empty(&self) -> bool {
        *self
            == RosArgs {
                other: self.other.clone(),
                ..RosArgs::default()
            }
    }
}

/// Why an argv cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RosArgsError {
    #[error("--ros-args: {flag} at the end needs {what} after it")]
    MissingValue { flag: String, what: &'static str },
    #[error("--ros-args: {flag} {arg:?} is not a valid {what}: {why}")]
    Invalid {
        flag: String,
        arg: String,
        what: &'static str,
        why: String,
    },
    #[error(
        "--ros-args: unknown ROS argument(s) {0:?}; known: -p/--param, --params-file, \
         -r/--remap, --log-level, --log-config-file, --log-file-name, -e/--enclave, \
         --enable-/--disable-{{stdout,rosout,external-lib}}-logs; end the section with --"
    )]
    Unknown(Vec<String>),
}

/// Parse a whole argv (pass `std::env::args()`), as `rcl_parse_arguments` does.
pub fn parse<I, S>(argv: I) -> Result<RosArgs, RosArgsError>
where
    I: IntoIterator<Item = S>,
    S: Into<String>,
{
    parse_with(argv, &[])
}

/// [`parse`], except that the program's own switches in `own` (flags without a value, such as
/// `--check`) are taken as the program's even inside a ROS section, where rcl would call them
/// unknown: `node --ros-args -r a:=b --check` is a common slip. Listed in `own_in_ros_section`
/// so the caller can say so.
pub fn parse_with<I, S>(argv: I, own: &[&str]) -> Result<RosArgs, RosArgsError>
where
    I: IntoIterator<Item = S>,
    S: Into<String>,
{
    let argv: Vec<String> = argv.into_iter().map(Into::into).collect();
    let mut out = RosArgs::default();
    let mut unknown = Vec::new();
    let mut in_ros = false;
    let mut i = 0;
    while i < argv.len() {
        let arg = argv[i].as_str();
        i += 1;
        if !in_ros {
            if arg == "--ros-args" {
                in_ros = true;
            } else {
                out.other.push(arg.to_owned());
            }
            continue;
        }
        match arg {
            "--ros-args" => {}
            "--" => in_ros = false,
            "-p" | "--param" | "-r" | "--remap" | "--params-file" | "--log-level"
            | "--log-config-file" | "--log-file-name" | "-e" | "--enclave" => {
                let Some(value) = argv.get(i) else {
                    return Err(RosArgsError::MissingValue {
                        flag: arg.to_owned(),
                        what: what_follows(arg),
                    });
                };
                i += 1;
                let invalid = |what: &'static str, why: String| RosArgsError::Invalid {
                    flag: arg.to_owned(),
                    arg: value.clone(),
                    what,
                    why,
                };
                match arg {
                    "-p" | "--param" => {
                        let (node, name, value) =
                            param_rule(value).map_err(|w| invalid("parameter rule", w))?;
                        out.params.push(ParamSource::Rule { node, name, value });
                    }
                    "-r" | "--remap" => {
                        out.remaps
                            .push(remap_rule(value).map_err(|w| invalid("remap rule", w))?);
                    }
                    "--params-file" => out.params.push(ParamSource::File(value.into())),
                    "--log-level" => out
                        .log_levels
                        .push(log_level(value).map_err(|w| invalid("log level", w))?),
                    "--log-config-file" => out.log_config_file = Some(value.clone()),
                    "--log-file-name" => out.log_file_name = Some(value.clone()),
                    _ => out.enclave = Some(value.clone()),
                }
            }
            _ => {
                let flag = |suffix: &str| match arg.strip_suffix(suffix) {
                    Some("--enable-") => Some(true),
                    Some("--disable-") => Some(false),
                    _ => None,
                };
                if let Some(v) = flag("stdout-logs") {
                    out.stdout_logs = Some(v);
                } else if let Some(v) = flag("rosout-logs") {
                    out.rosout_logs = Some(v);
                } else if let Some(v) = flag("external-lib-logs") {
                    out.external_lib_logs = Some(v);
                } else if own.contains(&arg) {
                    out.other.push(arg.to_owned());
                    out.own_in_ros_section.push(arg.to_owned());
                } else {
                    unknown.push(arg.to_owned());
                }
            }
        }
    }
    if !unknown.is_empty() {
        return Err(RosArgsError::Unknown(unknown));
    }
    Ok(out)
}

fn what_follows(flag: &str) -> &'static str {
    match flag {
        "-p" | "--param" => "a parameter rule (name:=value)",
        "-r" | "--remap" => "a remap rule (from:=to)",
        "--log-level" => "a log level",
        "-e" | "--enclave" => "an enclave path",
        _ => "a file path",
    }
}

/// rcl's lexemes (`rcl/lexer.h`) that the rules are made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lex {
    Eof,
    TildeSlash,
    UrlService,
    UrlTopic,
    Colon,
    Node,
    Ns,
    Separator,
    Backref,
    Token,
    Slash,
    WildOne,
    WildMulti,
    Dot,
    /// Not a lexeme (`{`, a space, a leading digit, `__x`…).
    None,
}

/// The lexeme at the start of `s` and its length in bytes: rcl's lexer state machine
/// (`rcl/src/rcl/lexer.c`). Tokens are `[A-Za-z_][A-Za-z0-9_]*` without a double underscore
/// (`_` after `_` ends a token), and never start with a digit.
fn lex(s: &str) -> (Lex, usize) {
    let b = s.as_bytes();
    let at = |i: usize| b.get(i).copied();
    // rcl's states S9 (after a letter or digit) and S10 (after an underscore): a second
    // underscore in a row ends the token.
    let token_end = |mut after_underscore: bool| {
        let mut i = 1;
        loop {
            match at(i) {
                Some(c) if c.is_ascii_alphanumeric() => after_underscore = false,
                Some(b'_') if !after_underscore => after_underscore = true,
                _ => return i,
            }
            i += 1;
        }
    };
    match at(0) {
        None => (Lex::Eof, 0),
        Some(b'/') => (Lex::Slash, 1),
        Some(b'.') => (Lex::Dot, 1),
        Some(b'\\') if at(1).is_some_and(|c| (b'1'..=b'9').contains(&c)) => (Lex::Backref, 2),
        Some(b'~') if at(1) == Some(b'/') => (Lex::TildeSlash, 2),
        Some(b'*') if at(1) == Some(b'*') => (Lex::WildMulti, 2),
        Some(b'*') => (Lex::WildOne, 1),
        Some(b':') if at(1) == Some(b'=') => (Lex::Separator, 2),
        Some(b':') => (Lex::Colon, 1),
        Some(b'_') if at(1) == Some(b'_') => {
            if s.starts_with("__ns") {
                (Lex::Ns, 4)
            } else if s.starts_with("__node") || s.starts_with("__name") {
                (Lex::Node, 6)
            } else {
                (Lex::None, 0)
            }
        }
        Some(c) if c == b'_' || c.is_ascii_alphabetic() => {
            if s.starts_with("rostopic://") {
                (Lex::UrlTopic, 11)
            } else if s.starts_with("rosservice://") {
                (Lex::UrlService, 13)
            } else {
                (Lex::Token, token_end(c == b'_'))
            }
        }
        _ => (Lex::None, 0),
    }
}

/// A cursor over a rule's lexemes.
struct Lexer<'a> {
    text: &'a str,
    pos: usize,
}

impl<'a> Lexer<'a> {
    fn new(text: &'a str) -> Self {
        Lexer { text, pos: 0 }
    }
    fn peek(&self) -> Lex {
        lex(&self.text[self.pos..]).0
    }
    fn peek2(&self) -> (Lex, Lex) {
        let (a, n) = lex(&self.text[self.pos..]);
        (a, lex(&self.text[self.pos + n..]).0)
    }
    /// Consume the next lexeme and return its text.
    fn accept(&mut self) -> &'a str {
        let (_, n) = lex(&self.text[self.pos..]);
        let t = &self.text[self.pos..self.pos + n];
        self.pos += n;
        t
    }
    fn expect(&mut self, want: Lex, what: &str) -> Result<&'a str, String> {
        let got = self.peek();
        if got == want {
            Ok(self.accept())
        } else {
            Err(format!("expected {what} at {:?}", self.rest()))
        }
    }
    fn rest(&self) -> &'a str {
        &self.text[self.pos..]
    }
    /// `token:` before the rule names the node it applies to.
    fn node_prefix(&mut self) -> Option<String> {
        if self.peek2() == (Lex::Token, Lex::Colon) {
            let n = self.accept().to_owned();
            self.accept();
            Some(n)
        } else {
            None
        }
    }
}

fn name_token(lx: &mut Lexer<'_>) -> Result<(), String> {
    match lx.peek() {
        Lex::Token => {
            lx.accept();
            Ok(())
        }
        Lex::WildOne | Lex::WildMulti => {
            Err("wildcards are not implemented in remap rules (as in rcl)".into())
        }
        Lex::Backref => Err("backreferences are not implemented (as in rcl)".into()),
        _ => Err(format!("expected a name token at {:?}", lx.rest())),
    }
}

/// `[~/|/]token(/token)*` up to `stop` (the separator, or the end).
fn name(lx: &mut Lexer<'_>, stop: Lex) -> Result<String, String> {
    let start = lx.pos;
    if matches!(lx.peek(), Lex::TildeSlash | Lex::Slash) {
        lx.accept();
    }
    name_token(lx)?;
    while lx.peek() != stop {
        lx.expect(Lex::Slash, "'/'")?;
        name_token(lx)?;
    }
    Ok(lx.text[start..lx.pos].to_owned())
}

/// `-r` rule: `[node:](__node:=token | __ns:=/fqn | [rostopic://|rosservice://]from:=to)`.
pub fn remap_rule(rule: &str) -> Result<Remap, String> {
    let mut lx = Lexer::new(rule);
    let node = lx.node_prefix();
    let kind = match lx.peek() {
        Lex::Node => {
            lx.accept();
            lx.expect(Lex::Separator, "':='")?;
            let n = lx.expect(Lex::Token, "a node name (letters, digits, '_')")?;
            RemapKind::NodeName(n.to_owned())
        }
        Lex::Ns => {
            lx.accept();
            lx.expect(Lex::Separator, "':='")?;
            let start = lx.pos;
            lx.expect(Lex::Slash, "a fully qualified namespace starting with '/'")?;
            while lx.peek() == Lex::Token {
                lx.accept();
                if lx.peek() != Lex::Slash {
                    break;
                }
                lx.accept();
            }
            RemapKind::Namespace(rule[start..lx.pos].to_owned())
        }
        _ => {
            let scope = match lx.peek() {
                Lex::UrlTopic => RemapScope::Topics,
                Lex::UrlService => RemapScope::Services,
                _ => RemapScope::TopicsAndServices,
            };
            if scope != RemapScope::TopicsAndServices {
                lx.accept();
            }
            let from = name(&mut lx, Lex::Separator)?;
            lx.expect(Lex::Separator, "':='")?;
            let to = name(&mut lx, Lex::Eof)?;
            RemapKind::Name { scope, from, to }
        }
    };
    if lx.peek() != Lex::Eof {
        return Err(format!("unexpected {:?} at the end", lx.rest()));
    }
    Ok(Remap { node, kind })
}

/// `-p` rule: `[node:]name(.name)*:=value`; name tokens may contain `/` (QoS overrides such as
/// `qos_overrides./foo.publisher.depth`). The value is YAML and may not be empty.
pub fn param_rule(rule: &str) -> Result<(Option<String>, String, String), String> {
    let mut lx = Lexer::new(rule);
    let node = lx.node_prefix();
    let start = lx.pos;
    loop {
        if !matches!(lx.peek(), Lex::Token | Lex::Slash) {
            return Err(format!("expected a parameter name at {:?}", lx.rest()));
        }
        while matches!(lx.peek(), Lex::Token | Lex::Slash) {
            lx.accept();
        }
        match lx.peek() {
            Lex::Dot => {
                lx.accept();
            }
            Lex::Separator => break,
            _ => return Err(format!("expected '.' or ':=' at {:?}", lx.rest())),
        }
    }
    let name = rule[start..lx.pos].to_owned();
    lx.accept();
    let value = lx.rest();
    if value.trim().is_empty() {
        return Err("no value after ':='".into());
    }
    Ok((node, name, value.to_owned()))
}

/// `--log-level`: `level` or `logger:=level`, case-insensitive.
fn log_level(arg: &str) -> Result<LogLevel, String> {
    let (logger, level) = match arg.split_once(":=") {
        Some((l, v)) if !l.is_empty() => (Some(l.to_owned()), v),
        Some(_) => return Err("empty logger name before ':='".into()),
        None => (None, arg),
    };
    let level = level.to_ascii_uppercase();
    match level.as_str() {
        "UNSET" | "DEBUG" | "INFO" | "WARN" | "ERROR" | "FATAL" => Ok(LogLevel { logger, level }),
        _ => Err("expected one of unset, debug, info, warn, error, fatal".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ros(rest: &[&str]) -> Result<RosArgs, RosArgsError> {
        let mut argv = vec!["process_name", "--ros-args"];
        argv.extend_from_slice(rest);
        parse(argv)
    }

    /// rcl's `check_known_vs_unknown_args` and `check_valid_vs_invalid_args`
    /// (`rcl/test/rcl/test_arguments.cpp`): every rule it accepts is accepted here, every one it
    /// rejects is rejected.
    #[test]
    fn rcl_valid_and_invalid_rules() {
        for r in [
            "__node:=node_name",
            "old_name:__node:=node_name",
            "old_name:__node:=nodename123",
            "__node:=nodename123",
            "__ns:=/foo/bar",
            "__ns:=/",
            "_:=kq",
            "nodename:__ns:=/foobar",
            "foo:=bar",
            "~/foo:=~/bar",
            "/foo/bar:=bar",
            "foo:=/bar",
            "/foo123:=/bar123",
            "node:/foo123:=/bar123",
            "rostopic:=/foo/bar",
            "rosservice:=baz",
            "rostopic://rostopic:=rosservice",
            "rostopic:///rosservice:=rostopic",
            "rostopic:///foo/bar:=baz",
        ] {
            assert!(ros(&["-r", r]).is_ok(), "-r {r}");
        }
        for p in [
            "foo:=bar",
            "qos_overrides./foo/bar.publisher.history:=keep_last",
            "foo.bar:=bar",
            "node:foo:=bar",
            "fizz123:=buzz456",
        ] {
            assert!(ros(&["-p", p]).is_ok(), "-p {p}");
        }
        for r in [
            ":",
            "1",
            "~",
            ":=",
            "foo:=",
            ":=bar",
            "::=",
            "1:=",
            "~:=",
            "__node:=",
            "__node:=/foo/bar",
            "__ns:=",
            "__ns:=foo",
            ":__node:=nodename",
            "~:__node:=nodename",
            "}foo:=/bar",
            "f oo:=/bar",
            "foo:=/b ar",
            "f{oo:=/bar",
            "foo:=/b}ar",
            "rostopic://:=rosservice",
            "rostopic::=rosservice",
        ] {
            let e = ros(&["-r", r]).unwrap_err();
            assert!(
                matches!(&e, RosArgsError::Invalid { arg, .. } if arg == r),
                "-r {r}: {e}"
            );
            assert!(e.to_string().contains(r), "{e}");
        }
        for p in [
            ":=",
            "foo:=",
            ":=bar",
            ":",
            "1",
            "~",
            "::=",
            "1:=",
            "~:=",
            "__node:=",
            "__node:=/foo/bar",
            "__ns:=foo",
            ":__node:=nodename",
            "~:__node:=nodename",
            "}foo:=/bar",
            "f oo:=/bar",
        ] {
            assert!(ros(&["-p", p]).is_err(), "-p {p}");
            assert!(ros(&["--param", p]).is_err(), "--param {p}");
        }
        for lvl in [
            "UNSET", "DEBUG", "INFO", "WARN", "ERROR", "FATAL", "debug", "Info",
        ] {
            assert!(ros(&["--log-level", lvl]).is_ok(), "{lvl}");
        }
        assert!(ros(&["--log-level", "foo"]).is_err());
        for flags in [
            &["--log-config-file", "file.config"][..],
            &["--log-file-name", "filename"],
            &["--enable-rosout-logs"],
            &["--disable-rosout-logs"],
            &["--enable-stdout-logs"],
            &["--disable-stdout-logs"],
            &["--enable-external-lib-logs"],
            &["--disable-external-lib-logs"],
            &["--params-file", "f.yaml"],
            &["-e", "/enclave"],
        ] {
            assert!(ros(flags).is_ok(), "{flags:?}");
        }
        // Unknown to rcl: a bare rule, a made-up flag, a misspelt one.
        for unknown in [
            &["--custom-ros-arg"][..],
            &["__node:=node_name"],
            &["old_name:__node:=node_name"],
            &["/foo/bar:=bar"],
            &["foo:=/bar"],
            &["file_name.yaml"],
            &["--log", "foo"],
            &["--loglevel", "foo"],
            &["--logfile-name", "filename"],
            &["--log-filename", "filename"],
            &["stdout-logs"],
            &["external-lib-logs"],
        ] {
            let e = ros(unknown).unwrap_err();
            assert!(
                matches!(&e, RosArgsError::Unknown(a) if a[0] == unknown[0]),
                "{e}"
            );
        }
        // A flag with nothing after it.
        for flag in [
            "-r",
            "--remap",
            "-p",
            "--param",
            "-e",
            "--enclave",
            "--params-file",
            "--log-config-file",
            "--log-level",
            "--log-file-name",
        ] {
            let e = ros(&[flag]).unwrap_err();
            assert!(
                matches!(&e, RosArgsError::MissingValue { flag: f, .. } if f == flag),
                "{e}"
            );
            assert!(e.to_string().contains(flag));
        }
    }

    /// rcl's `test_remove_ros_args`: several sections, `--ros-args` repeated, `--` ending one
    /// and a second `--` kept as the program's own.
    #[test]
    fn sections_and_the_programs_own_arguments() {
        let a = parse([
            "process_name",
            "-d",
            "--ros-args",
            "-r",
            "__ns:=/foo/bar",
            "-r",
            "__ns:=/fiz/buz",
            "--",
            "--foo=bar",
            "--baz",
            "--ros-args",
            "--ros-args",
            "-p",
            "bar:=baz",
            "--",
            "--",
            "arg",
        ])
        .unwrap();
        assert_eq!(
            a.other,
            ["process_name", "-d", "--foo=bar", "--baz", "--", "arg"]
        );
        assert_eq!(
            a.remaps,
            [
                Remap {
                    node: None,
                    kind: RemapKind::Namespace("/foo/bar".into())
                },
                Remap {
                    node: None,
                    kind: RemapKind::Namespace("/fiz/buz".into())
                }
            ]
        );
        assert_eq!(
            a.params,
            [ParamSource::Rule {
                node: None,
                name: "bar".into(),
                value: "baz".into()
            }]
        );
        // `--ros-args --` and a trailing `--ros-args`: nothing ROS, `arg` is the program's.
        let a = parse(["process_name", "--ros-args", "--", "arg", "--ros-args"]).unwrap();
        assert_eq!(a.other, ["process_name", "arg"]);
        assert!(a.is_empty());
        assert!(!ros(&["-r", "a:=b"]).unwrap().is_empty());
        // No --ros-args: nothing is taken, `name:=value` is the program's own argument.
        let a = parse(["p", "-p", "auto_walk:=false", "a:=b"]).unwrap();
        assert_eq!(a.other, ["p", "-p", "auto_walk:=false", "a:=b"]);
        assert!(a.is_empty());
    }

    /// The examples of ROS 2's "Passing ROS arguments to nodes via the command-line" guide
    /// (docs.ros.org, Jazzy).
    #[test]
    fn ros_guide_examples() {
        let a = parse([
            "talker",
            "--ros-args",
            "-r",
            "__ns:=/demo",
            "-r",
            "__node:=my_talker",
            "-r",
            "chatter:=my_topic",
        ])
        .unwrap();
        assert_eq!(
            a.remaps.iter().map(|r| &r.kind).collect::<Vec<_>>(),
            [
                &RemapKind::Namespace("/demo".into()),
                &RemapKind::NodeName("my_talker".into()),
                &RemapKind::Name {
                    scope: RemapScope::TopicsAndServices,
                    from: "chatter".into(),
                    to: "my_topic".into()
                },
            ]
        );
        // Node-specific: `-r talker:__node:=my_talker`, `-r my_node:chatter:=my_topic`.
        let a = ros(&["-r", "talker:__node:=my_talker", "-r", "my_node:chatter:=t"]).unwrap();
        assert_eq!(a.remaps[0].node.as_deref(), Some("talker"));
        assert_eq!(a.remaps[0].kind, RemapKind::NodeName("my_talker".into()));
        assert_eq!(a.remaps[1].node.as_deref(), Some("my_node"));
        // Parameters: `-p some_int:=42 -p "a_string:=Hello world" -p "some_lists.some_integers:=[1, 2, 3, 4]"`.
        let a = ros(&[
            "-p",
            "some_int:=42",
            "-p",
            "a_string:=Hello world",
            "-p",
            "some_lists.some_integers:=[1, 2, 3, 4]",
            "-p",
            "parameter_blackboard:use_sim_time:=true",
            "--params-file",
            "demo_params.yaml",
        ])
        .unwrap();
        let rule = |node: Option<&str>, name: &str, value: &str| ParamSource::Rule {
            node: node.map(Into::into),
            name: name.into(),
            value: value.into(),
        };
        assert_eq!(
            a.params,
            [
                rule(None, "some_int", "42"),
                rule(None, "a_string", "Hello world"),
                rule(None, "some_lists.some_integers", "[1, 2, 3, 4]"),
                rule(Some("parameter_blackboard"), "use_sim_time", "true"),
                ParamSource::File("demo_params.yaml".into()),
            ]
        );
        // Logging: `--log-level debug`, `--log-level talker:=DEBUG`, `--disable-stdout-logs`.
        let a = ros(&[
            "--log-level",
            "debug",
            "--log-level",
            "talker.sub:=Warn",
            "--disable-stdout-logs",
            "--enable-rosout-logs",
        ])
        .unwrap();
        assert_eq!(
            a.log_levels,
            [
                LogLevel {
                    logger: None,
                    level: "DEBUG".into()
                },
                LogLevel {
                    logger: Some("talker.sub".into()),
                    level: "WARN".into()
                }
            ]
        );
        assert_eq!((a.stdout_logs, a.rosout_logs), (Some(false), Some(true)));
    }

    /// The issue's command line and the scoped remaps.
    #[test]
    fn issue_command_line_and_scopes() {
        let a = parse([
            "policy_node",
            "--ros-args",
            "-p",
            "policy_dir:=weights/reemc_walk_v1",
            "-r",
            "/imu/data:=/base_imu",
            "-r",
            "__ns:=/reemc",
            "--",
            "--check",
        ])
        .unwrap();
        assert_eq!(a.other, ["policy_node", "--check"]);
        assert_eq!(
            a.remaps[0].kind,
            RemapKind::Name {
                scope: RemapScope::TopicsAndServices,
                from: "/imu/data".into(),
                to: "/base_imu".into()
            }
        );
        let r = remap_rule("rosservice://~/srv:=/x/y").unwrap();
        assert_eq!(
            r.kind,
            RemapKind::Name {
                scope: RemapScope::Services,
                from: "~/srv".into(),
                to: "/x/y".into()
            }
        );
        // A namespace may end with '/', the rule not with anything else.
        assert!(remap_rule("__ns:=/a/b/").is_ok());
        assert!(remap_rule("__ns:=/a b").is_err());
        assert!(remap_rule("__name:=ros1_style").is_ok());
        assert!(remap_rule("foo:=bar/").is_err());
        assert!(remap_rule("foo:=b__ar").is_err(), "double underscore");
        assert!(remap_rule("foo_:=bar_").is_ok(), "a trailing underscore");
        assert!(remap_rule("/a/*:=b").unwrap_err().contains("wildcards"));
        assert!(remap_rule("a:=\\1").unwrap_err().contains("backreferences"));
        // Every unknown argument is listed at once.
        let e = ros(&["--nope", "-r", "a:=b", "stray"]).unwrap_err();
        assert_eq!(
            e,
            RosArgsError::Unknown(vec!["--nope".into(), "stray".into()])
        );
    }

    /// The issue's line puts `--check` after the ROS arguments without `--`: taken as the
    /// program's switch when the program says it is one, still unknown otherwise.
    #[test]
    fn own_switches_inside_a_ros_section() {
        let argv = ["policy_node", "--ros-args", "-r", "__ns:=/reemc", "--check"];
        let a = parse_with(argv, &["--check"]).unwrap();
        assert_eq!(a.other, ["policy_node", "--check"]);
        assert_eq!(a.own_in_ros_section, ["--check"]);
        assert_eq!(
            parse(argv).unwrap_err(),
            RosArgsError::Unknown(vec!["--check".into()])
        );
        let e = parse_with(
            ["p", "--ros-args", "--check", "--mode", "lockstep"],
            &["--check"],
        )
        .unwrap_err();
        assert_eq!(
            e,
            RosArgsError::Unknown(vec!["--mode".into(), "lockstep".into()])
        );
    }

    #[test]
    fn lexer_tokens() {
        assert_eq!(lex("abc/def"), (Lex::Token, 3));
        assert_eq!(lex("a_b_c:"), (Lex::Token, 5));
        assert_eq!(
            lex("a__b"),
            (Lex::Token, 2),
            "'a_' then '_b' is not a lexeme"
        );
        assert_eq!(lex("_x"), (Lex::Token, 2));
        assert_eq!(lex("1a"), (Lex::None, 0));
        assert_eq!(lex("__nsx"), (Lex::Ns, 4));
        assert_eq!(lex("__foo"), (Lex::None, 0));
        assert_eq!(lex("rostopicx"), (Lex::Token, 9));
        assert_eq!(lex("rostopic:/x"), (Lex::Token, 8));
        assert_eq!(lex("~/a"), (Lex::TildeSlash, 2));
        assert_eq!(lex("~a"), (Lex::None, 0));
        assert_eq!(lex(""), (Lex::Eof, 0));
    }
}
