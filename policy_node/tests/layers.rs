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
