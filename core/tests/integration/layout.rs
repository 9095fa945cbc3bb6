//! The core's layout, checked: every folder of `core/src` is a stage of the pipeline, listed in
//! order in `lib.rs`'s doc comment, and the module import graph runs one way only.
//!
//! Each file under `core/src` is read as text: comments are dropped, `#[cfg(test)]` items (unit
//! tests may use the whole crate) are cut out, and every module path it names is collected:
//! `use` trees (`crate::`, `super::`, `self::`, and a `mod.rs`'s own children), and paths written
//! inline (`crate::a::b::f(...)`, `super::x`, a serde `"crate::a::f"`). A path resolves to the
//! longest prefix that is a module file; the crate root (`lib.rs`, the facade) ranks above every
//! stage, so a module that names `crate::Foo` through a re-export imports upwards. Then:
//!
//! (a) no module imports a module of a later stage;
//! (b) the graph has no circle besides the solver's own pair, `lmi::dense_ipm` and `lmi::problem`.
//!
//! The offending edges are printed with the file and the path that made them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The one circle the layout allows: the interior-point solver and the problem it solves call
/// each other (the problem hands itself to the solver, the solver reads the problem's blocks).
const ALLOWED_CIRCLE: [&str; 2] = ["lmi::dense_ipm", "lmi::problem"];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The stages in order, from `lib.rs`'s doc comment: the lines `//! N. `folder/` ...`.
fn declared_stages(lib: &str) -> Vec<String> {
    lib.lines()
        .filter_map(|l| l.strip_prefix("//!"))
        .filter_map(|l| {
            let l = l.trim_start();
            let (n, rest) = l.split_once(". `")?;
            n.parse::<u32>().ok()?;
            let (folder, _) = rest.split_once("/`")?;
            Some(folder.to_string())
        })
        .collect()
}

/// Every `.rs` file under `dir`, as (module path, file path relative to `src`).
fn modules(dir: &Path, prefix: &[String], out: &mut BTreeMap<String, PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            let mut p = prefix.to_vec();
            p.push(name);
            modules(&path, &p, out);
        } else if let Some(stem) = name.strip_suffix(".rs") {
            let mut p = prefix.to_vec();
            if stem != "mod" && stem != "lib" {
                p.push(stem.to_string());
            }
            out.insert(p.join("::"), path.strip_prefix(src()).unwrap().to_path_buf());
        }
    }
}

/// The source without comments, with string and character literals' braces blanked (a string's
/// text is kept: serde attributes name functions in strings).
fn code(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < c.len() {
        let at = |k: usize| c.get(k).copied().unwrap_or('\0');
        if c[i] == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            loop {
                if at(i) == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if at(i) == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else if i >= c.len() {
                    break;
                } else {
                    i += 1;
                }
            }
            out.push(' ');
        } else if c[i] == 'r'
            && (at(i + 1) == '"' || (at(i + 1) == '#' && (at(i + 2) == '"' || at(i + 2) == '#')))
            && !(i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_'))
        {
            let mut j = i + 1;
            let mut hashes = 0;
            while at(j) == '#' {
                hashes += 1;
                j += 1;
            }
            j += 1;
            while j < c.len() && !(c[j] == '"' && (1..=hashes).all(|h| at(j + h) == '#')) {
                out.push(blank(c[j]));
                j += 1;
            }
            i = j + 1 + hashes;
            out.push(' ');
        } else if c[i] == '"' {
            out.push(' ');
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    i += 1;
                } else {
                    out.push(blank(c[i]));
                }
                i += 1;
            }
            i += 1;
            out.push(' ');
        } else if c[i] == '\'' && (at(i + 1) == '\\' || at(i + 2) == '\'') {
            let mut j = i + 1;
            if at(j) == '\\' {
                j += 1;
            }
            j += 1;
            while j < c.len() && c[j] != '\'' {
                j += 1;
            }
            i = j + 1;
            out.push_str(" ' ");
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

fn blank(ch: char) -> char {
    if matches!(ch, '{' | '}' | ';') {
        ' '
    } else {
        ch
    }
}

/// The end of the item that starts at `from` (after its attribute): its `;` or its closing brace.
fn item_end(c: &[u8], mut from: usize) -> usize {
    let mut depth = 0usize;
    let mut bracket = 0usize;
    while from < c.len() {
        match c[from] {
            b'[' => bracket += 1,
            b']' => bracket = bracket.saturating_sub(1),
            b'{' => depth += 1,
            b'}' => {
                depth -= 1;
                if depth == 0 {
                    return from + 1;
                }
            }
            b';' if depth == 0 && bracket == 0 => return from + 1,
            _ => {}
        }
        from += 1;
    }
    c.len()
}

/// The code with every `#[cfg(test)]` item cut out.
fn without_tests(code: &str) -> String {
    const ATTR: &str = "#[cfg(test)]";
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find(ATTR) {
        out.push_str(&rest[..at]);
        let after = at + ATTR.len();
        let end = item_end(rest.as_bytes(), after);
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

fn is_ident(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

/// The inline modules (`mod name { ... }`) of the code: name and byte range.
fn inline_modules(code: &str) -> Vec<(String, std::ops::Range<usize>)> {
    let b = code.as_bytes();
    let mut found = Vec::new();
    let mut i = 0;
    while let Some(at) = code[i..].find("mod ") {
        let start = i + at;
        i = start + 4;
        if start > 0 && is_ident(b[start - 1]) {
            continue;
        }
        let name_end = (i..b.len()).find(|&k| !is_ident(b[k])).unwrap_or(b.len());
        let name = &code[i..name_end];
        let open = (name_end..b.len()).find(|&k| !b[k].is_ascii_whitespace()).unwrap_or(b.len());
        if name.is_empty() || b.get(open) != Some(&b'{') {
            continue;
        }
        found.push((name.to_string(), open..item_end(b, open)));
    }
    found
}

/// Expands a `use` tree (`a::{b, c::{d, e as f}}`) into its paths.
fn expand(tree: &str) -> Vec<String> {
    // `x as y` keeps x: mark the rename before the spaces go.
    let words: Vec<&str> = tree.split_whitespace().collect();
    let tree: String = words.join(" ").replace(" as ", "@").chars().filter(|c| !c.is_whitespace()).collect();
    fn rec(prefix: &str, t: &str, out: &mut Vec<String>) {
        let mut depth = 0;
        let mut item = String::new();
        let mut items = Vec::new();
        for ch in t.chars() {
            match ch {
                '{' => depth += 1,
                '}' => depth -= 1,
                _ => {}
            }
            if ch == ',' && depth == 0 {
                items.push(std::mem::take(&mut item));
            } else {
                item.push(ch);
            }
        }
        items.push(item);
        for it in items.into_iter().filter(|i| !i.is_empty()) {
            match it.find('{') {
                Some(k) => rec(&format!("{prefix}{}", &it[..k]), &it[k + 1..it.len() - 1], out),
                None => out.push(format!("{prefix}{}", it.split('@').next().unwrap_or(&it))),
            }
        }
    }
    let mut out = Vec::new();
    rec("", &tree, &mut out);
    out
}

/// The paths a file names, each with the module (file module plus inline modules) it is named in.
fn paths(code: &str, file_module: &[String], children: &BTreeSet<String>) -> Vec<(Vec<String>, String)> {
    let inline = inline_modules(code);
    let scope = |pos: usize| {
        let mut m = file_module.to_vec();
        m.extend(inline.iter().filter(|(_, r)| r.contains(&pos)).map(|(n, _)| n.clone()));
        m
    };
    let b = code.as_bytes();
    let mut found = Vec::new();
    // `use` declarations.
    let mut i = 0;
    while let Some(at) = code[i..].find("use ") {
        let start = i + at;
        i = start + 4;
        if start > 0 && is_ident(b[start - 1]) {
            continue;
        }
        let end = code[i..].find(';').map_or(code.len(), |e| i + e);
        for p in expand(&code[i..end]) {
            let first = p.split("::").next().unwrap_or("");
            if matches!(first, "crate" | "super" | "self") || (p.contains("::") && children.contains(first)) {
                found.push((scope(start), p));
            }
        }
    }
    // Paths written inline: `crate::`, `super::`, `self::`, and a mod.rs's `child::`.
    let mut k = 0;
    while k < b.len() {
        if is_ident(b[k]) && (k == 0 || !(is_ident(b[k - 1]) || b[k - 1] == b':')) {
            let mut end = k;
            loop {
                while end < b.len() && is_ident(b[end]) {
                    end += 1;
                }
                if code[end..].starts_with("::") && b.get(end + 2).is_some_and(|&c| is_ident(c)) {
                    end += 2;
                } else {
                    break;
                }
            }
            let p = &code[k..end];
            let first = p.split("::").next().unwrap_or("");
            if p.contains("::") && (matches!(first, "crate" | "super" | "self") || children.contains(first)) {
                found.push((scope(k), p.to_string()));
            }
            k = end;
        } else {
            k += 1;
        }
    }
    found
}

/// The module a path names: the longest prefix that is a module file.
fn resolve(
    scope: &[String],
    path: &str,
    children: &BTreeSet<String>,
    known: &BTreeMap<String, PathBuf>,
) -> String {
    let segs: Vec<&str> = path.split("::").collect();
    let mut abs: Vec<String> = scope.to_vec();
    let mut rest = &segs[..];
    if segs[0] == "crate" {
        abs.clear();
        rest = &segs[1..];
    } else if children.contains(segs[0]) {
        // relative to the module itself
    } else {
        while let Some((&s, tail)) = rest.split_first() {
            match s {
                "super" => {
                    abs.pop();
                }
                "self" => {}
                _ => break,
            }
            rest = tail;
        }
    }
    abs.extend(rest.iter().map(|s| s.to_string()));
    (0..=abs.len()).rev().map(|n| abs[..n].join("::")).find(|m| known.contains_key(m)).unwrap_or_default()
}

fn stage(module: &str) -> &str {
    if module.is_empty() {
        "lib.rs"
    } else {
        module.split("::").next().unwrap()
    }
}

type Edges = BTreeMap<String, BTreeMap<String, String>>;

/// The import graph: module -> (imported module -> the first file:path that names it).
fn graph() -> (Vec<String>, Edges) {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let stages = declared_stages(&lib);
    let mut known = BTreeMap::new();
    modules(&src(), &[], &mut known);
    let mut edges: Edges = BTreeMap::new();
    for (module, file) in &known {
        let text = std::fs::read_to_string(src().join(file)).unwrap();
        let code = without_tests(&code(&text));
        let own: Vec<String> =
            if module.is_empty() { vec![] } else { module.split("::").map(String::from).collect() };
        let children: BTreeSet<String> = known
            .keys()
            .filter_map(|k| {
                let tail =
                    if module.is_empty() { Some(k.as_str()) } else { k.strip_prefix(&format!("{module}::")) };
                tail.filter(|t| !t.is_empty() && !t.contains("::")).map(String::from)
            })
            .collect();
        let is_dir_module = file.ends_with("mod.rs") || file.ends_with("lib.rs");
        let children = if is_dir_module { children } else { BTreeSet::new() };
        let out = edges.entry(module.clone()).or_default();
        for (scope, path) in paths(&code, &own, &children) {
            let target = resolve(&scope, &path, &children, &known);
            if &target != module {
                out.entry(target).or_insert_with(|| format!("src/{}: {path}", file.display()));
            }
        }
    }
    (stages, edges)
}

#[test]
fn every_folder_is_a_declared_stage() {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let stages = declared_stages(&lib);
    assert!(stages.len() >= 5, "lib.rs's doc comment lists the stages as `N. `folder/` -> ...`: {stages:?}");
    let mut folders = BTreeSet::new();
    for entry in std::fs::read_dir(src()).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            folders.insert(name);
        } else {
            assert_eq!(name, "lib.rs", "core/src holds lib.rs and the stages' folders only");
        }
    }
    let declared: BTreeSet<String> = stages.iter().cloned().collect();
    assert_eq!(declared.len(), stages.len(), "a stage listed twice: {stages:?}");
    assert_eq!(folders, declared, "the folders of core/src and the stages listed in lib.rs");
}

#[test]
fn no_import_runs_up_the_stages() {
    let (stages, edges) = graph();
    let rank = |m: &str| {
        let s = stage(m);
        stages.iter().position(|x| x == s).unwrap_or(stages.len())
    };
    let mut upward = Vec::new();
    for (from, targets) in &edges {
        for (to, at) in targets {
            if rank(to) > rank(from) {
                upward.push(format!(
                    "{} ({}) imports {} ({}), at {at}",
                    if from.is_empty() { "crate" } else { from },
                    stage(from),
                    if to.is_empty() { "crate" } else { to },
                    stage(to)
                ));
            }
        }
    }
    assert!(
        upward.is_empty(),
        "imports from a lower stage to a higher one (order: {stages:?}):\n{}",
        upward.join("\n")
    );
}

#[test]
fn no_import_circle_but_the_solvers() {
    let (_, edges) = graph();
    let mut circles = Vec::new();
    for component in strongly_connected(&edges) {
        let mut allowed: Vec<String> = ALLOWED_CIRCLE.iter().map(|s| s.to_string()).collect();
        allowed.sort();
        if component == allowed {
            continue;
        }
        circles.push(describe_circle(&component, &edges));
    }
    assert!(circles.is_empty(), "import circles:\n{}", circles.join("\n\n"));
}

/// One circle through the component, edge by edge.
fn describe_circle(component: &[String], edges: &Edges) -> String {
    let inside: BTreeSet<&String> = component.iter().collect();
    let start = &component[0];
    // Breadth-first from start back to start inside the component.
    let mut previous: BTreeMap<&String, &String> = BTreeMap::new();
    let mut queue = std::collections::VecDeque::from([start]);
    let mut last = None;
    'search: while let Some(m) = queue.pop_front() {
        for to in edges[m].keys().filter(|t| inside.contains(t)) {
            if to == start {
                last = Some(m);
                break 'search;
            }
            if !previous.contains_key(to) {
                previous.insert(to, m);
                queue.push_back(to);
            }
        }
    }
    let mut chain = vec![start];
    let mut m = last.expect("a component has a circle");
    while m != start {
        chain.push(m);
        m = previous[m];
    }
    chain.push(start);
    chain.reverse();
    let name = |m: &str| if m.is_empty() { "crate".to_string() } else { m.to_string() };
    let mut text = format!("circle among {:?}:", component.iter().map(|m| name(m)).collect::<Vec<_>>());
    for pair in chain.windows(2) {
        text.push_str(&format!("\n  {} -> {}  ({})", name(pair[0]), name(pair[1]), edges[pair[0]][pair[1]]));
    }
    text
}

/// Tarjan's strongly connected components with more than one module, each sorted.
fn strongly_connected(edges: &Edges) -> Vec<Vec<String>> {
    struct State<'a> {
        edges: &'a Edges,
        index: BTreeMap<&'a String, usize>,
        low: BTreeMap<&'a String, usize>,
        stack: Vec<&'a String>,
        on_stack: BTreeSet<&'a String>,
        found: Vec<Vec<String>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a String) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on_stack.insert(v);
        let edges = s.edges;
        for w in edges[v].keys() {
            let w = edges.get_key_value(w).map(|(k, _)| k).unwrap_or_else(|| panic!("unknown module {w}"));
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
            loop {
                let w = s.stack.pop().unwrap();
                s.on_stack.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.found.push(component);
            }
        }
    }
    let mut s = State {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        found: Vec::new(),
    };
    for v in edges.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.found
}

#[test]
fn the_reader_sees_paths_as_written() {
    let children = BTreeSet::from(["cases".to_string()]);
    let code = without_tests(&code(
        "use crate::a::{b, c::{D, e as f}};\n// use crate::comment::X;\nuse super::g;\nfn x() { cases::run(); let s = \"{\"; crate::h::i(); }\n#[cfg(test)]\nmod tests { use crate::tested::Y; }\n",
    ));
    let got: Vec<String> =
        paths(&code, &["m".to_string(), "n".to_string()], &children).into_iter().map(|(_, p)| p).collect();
    for want in ["crate::a::b", "crate::a::c::D", "crate::a::c::e", "super::g", "cases::run", "crate::h::i"] {
        assert!(got.iter().any(|p| p == want), "{want} not in {got:?}");
    }
    assert!(!got.iter().any(|p| p.contains("comment") || p.contains("tested")), "{got:?}");
}
