//! The house rules that code can check (docs/ARCHITECTURE.md):
//!
//! 1. no import circle between the modules (files) of any crate — an arrow `a → b` wherever `a`
//!    names `crate::b…` or `super::b…` (or an item that `b`'s parent re-exports from `b`), test
//!    code excluded; arrows to a module's own ancestors are the usual `mod.rs` pattern and are
//!    not counted;
//! 2. no function longer than [`MAX_FN_LINES`] lines in the loops that must read top to bottom:
//!    learner/, actor/, discriminator-svc/ and the train launcher.
//!
//! `scripts/architecture.sh` runs this test with its listing printed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Longest function allowed in [`LOOP_DIRS`].
const MAX_FN_LINES: usize = 80;

/// Where every function must stay under [`MAX_FN_LINES`].
const LOOP_DIRS: [&str; 4] = [
    "learner/src",
    "actor/src",
    "discriminator-svc/src",
    "cli/src/cmd/train",
];

/// Functions longer than this are listed (not failed) everywhere else.
const LIST_FN_LINES: usize = 60;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the workspace")
        .to_path_buf()
}

/// Every crate's `src/` directory.
fn crate_sources() -> Vec<PathBuf> {
    let root = workspace();
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).unwrap();
    let members = manifest
        .split("members = [")
        .nth(1)
        .and_then(|s| s.split(']').next())
        .expect("a members list");
    members
        .split(',')
        .map(|m| m.trim().trim_matches('"'))
        .filter(|m| !m.is_empty())
        .map(|m| root.join(m).join("src"))
        .filter(|p| p.is_dir())
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The module path of a file inside `src` (`env::grid` for `src/env/grid.rs`, `` for lib.rs).
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_owned());
    }
    parts
}

/// The file's code without its test module: by the project's convention `#[cfg(test)]`
/// modules come last, and a `tests.rs` file is test code as a whole.
fn non_test_code(file: &Path) -> String {
    if file.file_name().is_some_and(|n| n == "tests.rs") {
        return String::new();
    }
    let text = std::fs::read_to_string(file).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        if line.trim_start() == "#[cfg(test)]" {
            break;
        }
        // Comments and doc comments name modules without importing them.
        let code = line.split("//").next().unwrap_or("");
        out.push_str(code);
        out.push('\n');
    }
    out
}

/// Every path that follows `prefix` (`crate::`, `super::`) in `code`, with one level of braces
/// expanded: `crate::{a::b, c}` gives `a::b` and `c`.
fn paths_after(code: &str, prefix: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    for (at, _) in code.match_indices(prefix) {
        let before = code[..at].chars().next_back();
        if before.is_some_and(|c| ident(c) || c == ':') {
            continue;
        }
        let rest = &code[at + prefix.len()..];
        let mut segs: Vec<String> = Vec::new();
        let mut cur = rest;
        loop {
            let word: String = cur.chars().take_while(|&c| ident(c)).collect();
            if word.is_empty() {
                break;
            }
            cur = &cur[word.len()..];
            segs.push(word);
            if let Some(next) = cur.strip_prefix("::") {
                cur = next;
            } else {
                break;
            }
        }
        if let Some(group) = cur.strip_prefix('{') {
            let inner = group.split('}').next().unwrap_or("");
            for item in inner.split(',') {
                let item: Vec<String> = item
                    .trim()
                    .split("::")
                    .map(|s| s.trim().to_owned())
                    .take_while(|s| !s.is_empty() && s.chars().all(ident))
                    .collect();
                if !item.is_empty() {
                    out.push(segs.iter().cloned().chain(item).collect());
                }
            }
        } else if !segs.is_empty() {
            out.push(segs);
        }
    }
    out
}

/// `pub use child::{A, B}` / `pub use child::A` lines of a module: item name → child module.
fn re_exports(code: &str) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    for stmt in code.split(';') {
        let stmt = stmt.trim();
        let Some(rest) = stmt.strip_prefix("pub use ") else {
            continue;
        };
        let Some((child, items)) = rest.split_once("::") else {
            continue;
        };
        let child = child.trim();
        if matches!(child, "crate" | "super" | "self") || child.contains(' ') {
            continue;
        }
        let items = items.trim().trim_start_matches('{').trim_end_matches('}');
        for item in items.split(',') {
            let name = item.rsplit("::").next().unwrap_or("").trim();
            let name = name.split(" as ").last().unwrap_or(name).trim();
            if !name.is_empty() {
                map.insert(name.to_owned(), child.to_owned());
            }
        }
    }
    map
}

/// The module graph of one crate: module → modules it imports from.
fn module_graph(src: &Path) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let code: BTreeMap<Vec<String>, String> = files
        .iter()
        .filter(|f| !f.ends_with("main.rs") || !src.join("lib.rs").exists())
        .map(|f| (module_of(src, f), non_test_code(f)))
        .collect();
    let modules: BTreeSet<Vec<String>> = code.keys().cloned().collect();
    let exports: BTreeMap<Vec<String>, BTreeMap<String, String>> = code
        .iter()
        .map(|(m, c)| (m.clone(), re_exports(c)))
        .collect();
    // The longest known module that `path` (absolute, from the crate root) lies in, looking
    // through the re-exports of the module it stops at.
    let resolve = |path: &[String]| -> Vec<String> {
        let mut best: Vec<String> = Vec::new();
        for len in (0..=path.len()).rev() {
            if modules.contains(&path[..len]) {
                best = path[..len].to_vec();
                break;
            }
        }
        if let Some(item) = path.get(best.len())
            && let Some(child) = exports.get(&best).and_then(|e| e.get(item))
        {
            let mut via = best.clone();
            via.push(child.clone());
            if modules.contains(&via) {
                return via;
            }
        }
        best
    };
    let mut graph = BTreeMap::new();
    for (m, c) in &code {
        let mut targets = BTreeSet::new();
        for p in paths_after(c, "crate::") {
            targets.insert(resolve(&p));
        }
        for p in paths_after(c, "super::") {
            let mut abs: Vec<String> = m[..m.len().saturating_sub(1)].to_vec();
            abs.extend(p);
            targets.insert(resolve(&abs));
        }
        // Arrows to itself or to its own ancestors are the mod.rs pattern, not circles.
        targets.retain(|t| !m.starts_with(t));
        graph.insert(m.clone(), targets);
    }
    graph
}

/// The strongly connected components with more than one module (Tarjan).
fn circles(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<String>> {
    struct State<'a> {
        graph: &'a BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'a Vec<String>, usize>,
        low: BTreeMap<&'a Vec<String>, usize>,
        stack: Vec<&'a Vec<String>>,
        on_stack: BTreeSet<&'a Vec<String>>,
        next: usize,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a Vec<String>) {
        s.index.insert(v, s.next);
        s.low.insert(v, s.next);
        s.next += 1;
        s.stack.push(v);
        s.on_stack.insert(v);
        let graph = s.graph;
        for w in graph.get(v).into_iter().flatten() {
            let Some((w, _)) = graph.get_key_value(w) else {
                continue;
            };
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if s.on_stack.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(if w.is_empty() {
                    "(root)".to_owned()
                } else {
                    w.join("::")
                });
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.out.push(component);
            }
        }
    }
    let mut s = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out
}

#[test]
fn no_crate_has_an_import_circle() {
    let mut found = Vec::new();
    for src in crate_sources() {
        for circle in circles(&module_graph(&src)) {
            found.push(format!("{}: {}", src.display(), circle.join(" ↔ ")));
        }
    }
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}

#[test]
fn the_checker_sees_a_circle_and_a_re_export() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::create_dir(src.join("env")).unwrap();
    std::fs::write(src.join("lib.rs"), "pub mod env;\n").unwrap();
    std::fs::write(
        src.join("env/mod.rs"),
        "pub mod grid;\npub mod vec;\npub use vec::{Out, VecEnv};\n",
    )
    .unwrap();
    std::fs::write(src.join("env/grid.rs"), "use super::Out;\n").unwrap();
    std::fs::write(src.join("env/vec.rs"), "use crate::env::grid::Grid;\n").unwrap();
    let graph = module_graph(src);
    let v = |s: &str| s.split("::").map(str::to_owned).collect::<Vec<_>>();
    assert!(graph[&v("env::grid")].contains(&v("env::vec")), "{graph:?}");
    assert_eq!(circles(&graph), vec![vec!["env::grid", "env::vec"]]);
    // Test code does not count.
    std::fs::write(
        src.join("env/grid.rs"),
        "pub struct Grid;\n#[cfg(test)]\nmod tests { use super::super::Out; }\n",
    )
    .unwrap();
    assert!(circles(&module_graph(src)).is_empty());
}

/// Every non-test function of a file: (first line, name, lines).
fn functions(file: &Path) -> Vec<(usize, String, usize)> {
    let code = non_test_code(file);
    let lines: Vec<&str> = code.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        let t = t
            .strip_prefix("pub(crate) ")
            .or_else(|| t.strip_prefix("pub(super) "))
            .or_else(|| t.strip_prefix("pub "))
            .unwrap_or(t);
        let t = t.strip_prefix("async ").unwrap_or(t);
        let t = t.strip_prefix("const ").unwrap_or(t);
        let t = t.strip_prefix("unsafe ").unwrap_or(t);
        let Some(rest) = t.strip_prefix("fn ") else {
            continue;
        };
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        // The body: from the first `{` to its matching `}` (string literals blanked, so their
        // braces do not count); a declaration without a body ends at `;`.
        let mut depth = 0i64;
        let mut opened = false;
        for (j, l) in lines.iter().enumerate().skip(i) {
            let mut in_str = false;
            let mut prev = ' ';
            for c in l.chars() {
                if c == '"' && prev != '\\' {
                    in_str = !in_str;
                } else if !in_str && c == '{' {
                    depth += 1;
                    opened = true;
                } else if !in_str && c == '}' {
                    depth -= 1;
                }
                prev = c;
            }
            if !opened && l.trim_end().ends_with(';') {
                break;
            }
            if opened && depth <= 0 {
                out.push((i + 1, name.clone(), j - i + 1));
                break;
            }
        }
    }
    out
}

#[test]
fn loops_read_top_to_bottom() {
    let root = workspace();
    let mut listing = Vec::new();
    let mut too_long = Vec::new();
    for src in crate_sources() {
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        files.sort();
        for file in files {
            let rel = file
                .strip_prefix(&root)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            let scoped = LOOP_DIRS.iter().any(|d| rel.starts_with(d));
            for (line, name, len) in functions(&file) {
                if len > LIST_FN_LINES {
                    listing.push((len, format!("{rel}:{line} {name}")));
                }
                if scoped && len > MAX_FN_LINES {
                    too_long.push(format!("{rel}:{line} {name}: {len} lines"));
                }
            }
        }
    }
    listing.sort_by(|a, b| b.cmp(a));
    println!("functions over {LIST_FN_LINES} lines (limit {MAX_FN_LINES} in {LOOP_DIRS:?}):");
    for (len, at) in &listing {
        println!("{len:>5}  {at}");
    }
    assert!(
        too_long.is_empty(),
        "functions over {MAX_FN_LINES} lines:\n{}",
        too_long.join("\n")
    );
}

#[test]
fn the_length_counter_counts_bodies_not_strings() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("a.rs");
    std::fs::write(
        &f,
        "fn short() {\n    let s = \"}\";\n}\n\npub async fn three(\n    a: u8,\n) {\n}\nfn decl();\n",
    )
    .unwrap();
    assert_eq!(
        functions(&f),
        vec![(1, "short".to_owned(), 3), (5, "three".to_owned(), 4)]
    );
}
