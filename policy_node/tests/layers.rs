//! The library's shape, checked: `core` uses nothing of `runtime` or `io`, `runtime` nothing of
//! `io`, and no module imports another in a circle (a circle is two modules that can only be
//! understood together). Read from the sources, test code left out: a test may use any helper.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const LAYERS: [&str; 3] = ["core", "runtime", "io"];

/// `layer::module` → the `layer::module`s its non-test code names through `crate::`.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut g = BTreeMap::new();
    for layer in LAYERS {
        let dir = src.join(layer);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "rs"))
            .collect();
        files.sort();
        for file in files {
            let module = file.file_stem().unwrap().to_str().unwrap().to_string();
            if module == "mod" {
                continue;
            }
            let text = std::fs::read_to_string(&file).unwrap();
            g.insert(format!("{layer}::{module}"), uses(&text, layer, &module));
        }
    }
    g
}

/// The `layer::module`s named as `crate::layer::module` in code before `#[cfg(test)]`,
/// comments left out (a doc link is not a dependency).
fn uses(text: &str, layer: &str, module: &str) -> BTreeSet<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let mut out = BTreeSet::new();
    for line in code.lines() {
        let line = line.trim_start();
        if line.starts_with("//") {
            continue;
        }
        let mut rest = line;
        while let Some(at) = rest.find("crate::") {
            rest = &rest[at + "crate::".len()..];
            let Some((l, after)) = rest.split_once("::") else {
                continue;
            };
            if !LAYERS.contains(&l) {
                continue;
            }
            let names: Vec<String> = match after.strip_prefix('{') {
                // `crate::core::{a, b::Y}`: the first name of each part, at the group's depth
                Some(group) => top_level_parts(group).iter().map(|p| ident(p)).collect(),
                None => vec![ident(after)],
            };
            for m in names {
                let own = l == layer && m == module;
                if !m.is_empty() && !own {
                    out.insert(format!("{l}::{m}"));
                }
            }
        }
    }
    out
}

fn ident(s: &str) -> String {
    s.trim_start()
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect()
}

/// The comma-separated parts of a `{…}` group up to its closing brace, nested groups kept whole.
fn top_level_parts(group: &str) -> Vec<&str> {
    let (mut depth, mut start, mut parts) = (0usize, 0usize, Vec::new());
    for (i, c) in group.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => {
                parts.push(&group[start..i]);
                return parts;
            }
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&group[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&group[start..]);
    parts
}

fn rank(qualified: &str) -> usize {
    let layer = qualified.split("::").next().unwrap();
    LAYERS.iter().position(|l| *l == layer).unwrap()
}

#[test]
fn every_module_sits_in_a_layer() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let loose: Vec<String> = std::fs::read_dir(&src)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".rs"))
        .filter(|n| !["lib.rs", "main.rs", "test_support.rs"].contains(&n.as_str()))
        .collect();
    assert!(
        loose.is_empty(),
        "modules outside core/runtime/io: {loose:?}"
    );
    let g = graph();
    assert!(
        g.len() >= 25,
        "found only {} modules: {:?}",
        g.len(),
        g.keys()
    );
    for (m, deps) in &g {
        for d in deps {
            assert!(g.contains_key(d), "{m} names {d}, which is not a module");
        }
    }
}

#[test]
fn layers_use_only_the_layers_before_them() {
    let g = graph();
    let upward: Vec<String> = g
        .iter()
        .flat_map(|(m, deps)| {
            deps.iter()
                .filter(|d| rank(d) > rank(m))
                .map(move |d| format!("{m} -> {d}"))
        })
        .collect();
    assert!(upward.is_empty(), "uses of a later layer: {upward:?}");
    // the check sees real uses: the control step is built from the core's pieces
    assert!(g["core::tick"].contains("core::observation"));
    assert!(g["io::node"].iter().any(|d| d.starts_with("runtime::")));
}

#[test]
fn no_module_imports_another_in_a_circle() {
    let g = graph();
    // depth-first search; a back edge to a module on the path closes a circle
    fn visit<'a>(
        m: &'a str,
        g: &'a BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
        circles: &mut Vec<String>,
    ) {
        if let Some(at) = path.iter().position(|p| *p == m) {
            circles.push(format!("{} -> {m}", path[at..].join(" -> ")));
            return;
        }
        if !done.insert(m) {
            return;
        }
        path.push(m);
        for d in g.get(m).into_iter().flatten() {
            visit(d, g, path, done, circles);
        }
        path.pop();
    }
    let mut circles = Vec::new();
    let mut done = BTreeSet::new();
    for m in g.keys() {
        visit(m, &g, &mut Vec::new(), &mut done, &mut circles);
    }
    assert!(circles.is_empty(), "import circles: {circles:?}");
}

#[test]
fn the_check_finds_a_circle_and_ignores_tests_and_comments() {
    let a = "use crate::core::b::X;\n// crate::io::node\n#[cfg(test)]\nuse crate::io::ports;";
    assert_eq!(
        uses(a, "core", "a"),
        BTreeSet::from(["core::b".to_string()])
    );
    let grouped = "use crate::core::{a, b::{Y, Z}, c};\nfn f() { crate::runtime::clock::now(); }";
    // a grouped use names each module of its group; its own module does not count
    let want = ["core::a", "core::b", "runtime::clock"].map(String::from);
    assert_eq!(uses(grouped, "core", "c"), BTreeSet::from(want));
}

/// Every `.rs` file under `dirs` of the crate, with its text.
fn sources(dirs: &[&str]) -> Vec<(PathBuf, String)> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).into_iter().flatten() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for d in dirs {
        walk(&root.join(d), &mut files);
    }
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let text = std::fs::read_to_string(&f).unwrap();
            (f.strip_prefix(root).unwrap().to_path_buf(), text)
        })
        .collect()
}

/// Non-test code: before `#[cfg(test)]`, comments left out.
fn code_of(text: &str) -> Vec<&str> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    code.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect()
}

/// `(name, first line, length in lines)` of each `fn` with a body: from its `fn` line to the
/// closing brace at the same indentation (rustfmt's layout).
fn functions(lines: &[&str]) -> Vec<(String, usize, usize)> {
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        let at = [
            "fn ",
            "pub fn ",
            "pub(crate) fn ",
            "async fn ",
            "pub async fn ",
            "const fn ",
        ]
        .iter()
        .find(|p| t.starts_with(**p));
        let Some(p) = at else { continue };
        let indent = l.len() - t.len();
        let close = format!("{}}}", " ".repeat(indent));
        // a declaration without a body (a trait's) ends in `;` before any `{`
        let body = lines[i..]
            .iter()
            .position(|x| x.contains('{') || x.trim_end().ends_with(';'))
            .is_some_and(|k| lines[i + k].contains('{'));
        if !body {
            continue;
        }
        if let Some(len) = lines[i..].iter().position(|x| x.trim_end() == close) {
            out.push((ident(&t[p.len()..]), i + 1, len + 1));
        }
    }
    out
}

/// The layers' rule on size: no function outside tests is over 100 lines (a reader holds one
/// on a screen or two; `Controller::tick` reached 175 before it was split).
#[test]
fn no_function_outside_tests_is_over_100_lines() {
    let mut long = Vec::new();
    let mut seen = 0;
    for (file, text) in sources(&["src", "examples"]) {
        if file.ends_with("test_support.rs") {
            continue;
        }
        for (name, line, len) in functions(&code_of(&text)) {
            seen += 1;
            if len > 100 {
                long.push(format!("{}:{line} {name} ({len} lines)", file.display()));
            }
        }
    }
    assert!(
        seen > 300,
        "found only {seen} functions: the scan is broken"
    );
    assert!(long.is_empty(), "functions over 100 lines: {long:#?}");
}

/// One builder: outside core's own unit tests and the test fixtures, only
/// `runtime/builder.rs` constructs a `Controller` (main, the replay and the property tests
/// call it), so none of them can run a controller the node does not.
#[test]
fn only_the_builder_constructs_a_controller() {
    let mut makers = Vec::new();
    for (file, text) in sources(&["src", "examples", "tests", "benches"]) {
        let f = file.to_string_lossy().into_owned();
        // core's unit and integration tests of the controller itself, and their fixtures
        let exempt = f.ends_with("core/tick.rs")
            || f.ends_with("test_support.rs")
            || f.ends_with("tests/layers.rs")
            || [
                "tests/controller.rs",
                "tests/pal_inputs.rs",
                "tests/lockstep.rs",
            ]
            .iter()
            .chain(&["tests/identification.rs"])
            .any(|t| f.ends_with(t));
        if exempt {
            continue;
        }
        let code = if f.starts_with("tests") {
            text.lines().collect()
        } else {
            code_of(&text)
        };
        if code.iter().any(|l| l.contains("Controller::new(")) {
            makers.push(f);
        }
    }
    assert_eq!(
        makers,
        ["src/runtime/builder.rs"],
        "constructors of a Controller"
    );
    // the callers that must build as the node builds
    for (file, must) in [
        ("src/main.rs", "build(&cfg"),
        ("examples/replay.rs", "build("),
        ("tests/safety_props.rs", "builder::assemble("),
    ] {
        let text =
            std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(file)).unwrap();
        assert!(
            text.contains(must),
            "{file} does not call the builder ({must})"
        );
    }
}

#[test]
fn the_length_check_measures_functions() {
    let text = "fn a() {\n    x();\n}\n\nimpl T {\n    pub fn b(\n        y: u8,\n    ) -> u8 {\n        y\n    }\n    fn decl(&self);\n}\n";
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        functions(&lines),
        [("a".to_string(), 1, 3), ("b".to_string(), 6, 5)]
    );
}
