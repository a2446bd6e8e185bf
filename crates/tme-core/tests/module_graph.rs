//! The modules of `src/` form an acyclic graph: one module uses another (`use crate::x`,
//! `crate::x::f()`, `super::y`, `child::z`) only if that one does not use it back, even
//! through others. A parent re-exporting a child's items (`pub use child::Item`) is not a
//! use of the child; a parent calling into its child is. Comments, strings and
//! `#[cfg(test)]` items are left out: a unit test may use anything.

mod rust_source;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use rust_source::{analyse, Module};

/// A module's path from the crate root (empty for `lib.rs`), e.g. `["format", "names"]`.
type ModPath = Vec<String>;

/// The crate's sources, read from `src/`: module path -> source text.
fn read_sources() -> BTreeMap<ModPath, String> {
    fn walk(dir: &Path, prefix: &[String], out: &mut BTreeMap<ModPath, String>) {
        for entry in std::fs::read_dir(dir).expect("src/ is readable") {
            let path = entry.expect("directory entry").path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let mut module = prefix.to_vec();
            if path.is_dir() {
                module.push(name);
                walk(&path, &module, out);
                continue;
            }
            let Some(stem) = name.strip_suffix(".rs") else {
                continue;
            };
            if !(prefix.is_empty() && stem == "lib" || stem == "mod") {
                module.push(stem.to_string());
            }
            let text = std::fs::read_to_string(&path).expect("source is UTF-8");
            out.insert(module, text);
        }
    }
    let mut out = BTreeMap::new();
    walk(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("src"),
        &[],
        &mut out,
    );
    out
}

struct Crate {
    modules: BTreeMap<ModPath, Module>,
}

impl Crate {
    fn new(sources: &BTreeMap<ModPath, String>) -> Crate {
        let modules = sources
            .iter()
            .map(|(path, text)| (path.clone(), analyse(text)))
            .collect();
        Crate { modules }
    }

    fn is_module(&self, path: &[String]) -> bool {
        self.modules.contains_key(path)
    }

    /// The module a path used in `from` points into, following `use` declarations
    /// (re-exports); `None` for a path outside the crate (std, other crates, locals).
    fn resolve(&self, from: &[String], path: &[String], depth: usize) -> Option<ModPath> {
        let mut pos: ModPath = from.to_vec();
        let mut rest = path;
        match rest.first().map(String::as_str) {
            Some("crate") => {
                pos.clear();
                rest = &rest[1..];
            }
            Some("self") => rest = &rest[1..],
            Some("super") => {
                while rest.first().map(String::as_str) == Some("super") {
                    pos.pop()?;
                    rest = &rest[1..];
                }
            }
            Some(first) => {
                let mut child = pos.clone();
                child.push(first.to_string());
                if !self.is_module(&child) {
                    // A name a `use` of this module binds (`use crate::format;` then
                    // `format::parse()`), else not the crate's (std, a local, a type).
                    let import = self.modules[from]
                        .imports
                        .iter()
                        .find(|im| im.binds.as_deref() == Some(first) && im.path.len() > 1)?;
                    if depth >= 16 {
                        return None;
                    }
                    let mut target = import.path.clone();
                    target.extend_from_slice(&rest[1..]);
                    return self.resolve(from, &target, depth + 1);
                }
            }
            None => return None,
        }
        while let Some(next) = rest.first() {
            let mut child = pos.clone();
            child.push(next.clone());
            if !self.is_module(&child) {
                break;
            }
            pos = child;
            rest = &rest[1..];
        }
        if let (Some(name), true) = (rest.first(), depth < 16) {
            let import = self.modules[&pos]
                .imports
                .iter()
                .find(|im| im.binds.as_deref() == Some(name.as_str()));
            if let Some(im) = import {
                let mut target = im.path.clone();
                target.extend_from_slice(&rest[1..]);
                if let Some(found) = self.resolve(&pos, &target, depth + 1) {
                    return Some(found);
                }
            }
        }
        Some(pos)
    }

    /// Module -> the modules it uses.
    fn edges(&self) -> BTreeMap<ModPath, BTreeSet<ModPath>> {
        let mut edges: BTreeMap<ModPath, BTreeSet<ModPath>> = BTreeMap::new();
        for (name, module) in &self.modules {
            let uses = edges.entry(name.clone()).or_default();
            for im in &module.imports {
                let Some(target) = self.resolve(name, &im.path, 0) else {
                    continue;
                };
                let reexports_child =
                    im.public && target.len() > name.len() && target.starts_with(name);
                if target != *name && !reexports_child {
                    uses.insert(target);
                }
            }
            for path in &module.paths {
                if let Some(target) = self.resolve(name, path, 0) {
                    if target != *name {
                        uses.insert(target);
                    }
                }
            }
        }
        edges
    }
}

fn show(path: &[String]) -> String {
    if path.is_empty() {
        "crate".to_string()
    } else {
        path.join("::")
    }
}

/// A cycle of the graph, as a list of modules whose last uses the first; `None` if
/// the graph is acyclic.
fn find_cycle(edges: &BTreeMap<ModPath, BTreeSet<ModPath>>) -> Option<Vec<ModPath>> {
    #[derive(Clone, Copy, PartialEq)]
    enum State {
        New,
        Open,
        Done,
    }
    fn visit(
        node: &ModPath,
        edges: &BTreeMap<ModPath, BTreeSet<ModPath>>,
        state: &mut BTreeMap<ModPath, State>,
        stack: &mut Vec<ModPath>,
    ) -> Option<Vec<ModPath>> {
        state.insert(node.clone(), State::Open);
        stack.push(node.clone());
        for next in edges.get(node).into_iter().flatten() {
            match state.get(next).copied().unwrap_or(State::New) {
                State::Open => {
                    let at = stack.iter().position(|m| m == next).unwrap_or(0);
                    return Some(stack[at..].to_vec());
                }
                State::New => {
                    if let Some(cycle) = visit(next, edges, state, stack) {
                        return Some(cycle);
                    }
                }
                State::Done => {}
            }
        }
        stack.pop();
        state.insert(node.clone(), State::Done);
        None
    }
    let mut state = BTreeMap::new();
    for node in edges.keys() {
        if state.get(node).copied().unwrap_or(State::New) == State::New {
            if let Some(cycle) = visit(node, edges, &mut state, &mut Vec::new()) {
                return Some(cycle);
            }
        }
    }
    None
}

fn module(path: &str) -> ModPath {
    path.split("::")
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect()
}

/// Sources keyed by module path, from (path, text) pairs.
fn sources_of<const N: usize>(modules: [(&str, &str); N]) -> BTreeMap<ModPath, String> {
    modules
        .into_iter()
        .map(|(p, s)| (module(p), s.to_string()))
        .collect()
}

#[test]
fn the_module_graph_is_acyclic() {
    let krate = Crate::new(&read_sources());
    for (name, m) in &krate.modules {
        assert!(
            m.inline_modules.is_empty(),
            "`{}` declares inline modules {:?}: give each a file, so that this test sees it",
            show(name),
            m.inline_modules
        );
    }
    let edges = krate.edges();
    // The analysis sees the uses it should (not vacuously acyclic).
    for (from, to) in [
        ("error", "parts"),
        ("model", "format"),
        ("format", "format::names"),
        ("format::build", "format::values"),
        ("control::filter", "limits"),
        ("control::controller", "predict"),
    ] {
        assert!(
            edges[&module(from)].contains(&module(to)),
            "expected `{from}` to use `{to}`; found {:?}",
            edges[&module(from)]
                .iter()
                .map(|p| show(p))
                .collect::<Vec<_>>()
        );
    }
    if let Some(cycle) = find_cycle(&edges) {
        let mut text: Vec<String> = cycle.iter().map(|p| show(p)).collect();
        text.push(show(&cycle[0]));
        panic!("module cycle in tme-core: {}", text.join(" -> "));
    }
}

#[test]
fn a_cycle_through_a_re_export_is_found() {
    let sources = sources_of([
        ("", "mod a; mod b; pub use a::Thing; pub use b::Other;"),
        ("a", "use crate::Other; // crate::b, through the root\npub struct Thing;"),
        ("b", "/// Uses [`crate::a`] in a comment only.\npub struct Other;\nfn f() { let _ = \"crate::a::x\"; }"),
    ]);
    assert_eq!(find_cycle(&Crate::new(&sources).edges()), None);

    let mut sources = sources;
    sources.insert(
        module("b"),
        "fn f() -> crate::Thing { super::a::Thing }".to_string(),
    );
    let cycle = find_cycle(&Crate::new(&sources).edges()).expect("a cycle");
    assert_eq!(cycle.len(), 2, "{cycle:?}");

    // A parent re-exporting its child is not a use; calling into it is, and so is a
    // child's use of its parent.
    let family = sources_of([
        ("", "mod p;"),
        (
            "p",
            "mod c; pub use c::Item; pub(crate) use self::c::{Other as O};",
        ),
        (
            "p::c",
            "use super::helper; pub struct Item; pub struct Other;",
        ),
    ]);
    assert_eq!(find_cycle(&Crate::new(&family).edges()), None);
    let mut family = family;
    family.insert(
        module("p"),
        "mod c; pub use c::Item; fn helper() { c::make(); }".to_string(),
    );
    assert!(find_cycle(&Crate::new(&family).edges()).is_some());

    // #[cfg(test)] items are left out.
    let tested = sources_of([
        ("", "mod x; mod y;"),
        ("x", "use crate::y::f;"),
        (
            "y",
            "pub fn f() {}\n#[cfg(test)]\nmod tests { use crate::x; }",
        ),
    ]);
    assert_eq!(find_cycle(&Crate::new(&tested).edges()), None);
}
