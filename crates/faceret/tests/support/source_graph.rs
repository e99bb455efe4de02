//! A crate's module graph, read from the source text of its `src/`: every `crate::` and
//! `super::` path in the code (doc comments, comments and string literals skipped: their
//! links are not imports), resolved to the module it names. `tests/layers.rs` checks the
//! layers with it, and the viewer's `tests/layers.rs` (which includes this file) its circles.

#![allow(dead_code)] // each includer uses some of it

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// The module path of a source file under `src/` (`runtime/native/mod.rs` →
/// `["runtime", "native"]`; `lib.rs` → `[]`).
pub fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let file = parts.pop().unwrap_or_default();
    let stem = file.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

/// The code of a file: comments and string literals blanked out.
pub fn code_only(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
            i += 2;
            while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                i += 1;
            }
            i += 2;
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && b.get(i + 2) == Some(&b'\'') {
            // a char literal such as '"'
            i += 3;
            out.push_str("' '");
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

pub fn ident_at(s: &[u8], mut i: usize) -> (String, usize) {
    let start = i;
    while i < s.len() && (s[i].is_ascii_alphanumeric() || s[i] == b'_') {
        i += 1;
    }
    (String::from_utf8_lossy(&s[start..i]).into_owned(), i)
}

/// The inline modules (`mod tests { ... }`) open at each byte of `code`, as the ranges
/// they span and their names.
pub fn inline_modules(code: &str) -> Vec<(usize, usize, String)> {
    let s = code.as_bytes();
    let mut open: Vec<(usize, Option<(usize, String)>)> = Vec::new(); // (depth, module)
    let mut spans = Vec::new();
    let mut pending: Option<String> = None;
    let mut i = 0;
    while i < s.len() {
        let boundary = i == 0 || !(s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_');
        let (word, end) = ident_at(s, i);
        if boundary && word == "mod" {
            let rest = code[end..].trim_start();
            let (name, after) = ident_at(rest.as_bytes(), 0);
            if !name.is_empty() && rest[after..].trim_start().starts_with('{') {
                pending = Some(name);
            }
            i = end;
            continue;
        }
        if !word.is_empty() {
            i = end;
            continue;
        }
        match s[i] {
            b'{' => open.push((open.len(), pending.take().map(|n| (i, n)))),
            b'}' => {
                if let Some((_, Some((start, name)))) = open.pop() {
                    spans.push((start, i, name));
                }
            }
            b';' => pending = None,
            _ => {}
        }
        i += 1;
    }
    spans
}

/// Every path that starts with `crate::` or `super::` in `code`, with `{a, b::c}` groups
/// expanded (each entry's first two segments are enough to place it), each with the inline
/// modules it is written in.
pub fn paths_in(code: &str) -> Vec<(Vec<String>, Vec<String>)> {
    let modules = inline_modules(code);
    let inside = |at: usize| -> Vec<String> {
        let mut m: Vec<&(usize, usize, String)> = modules
            .iter()
            .filter(|(a, b, _)| *a < at && at < *b)
            .collect();
        m.sort_by_key(|(a, ..)| *a);
        m.into_iter().map(|(.., n)| n.clone()).collect()
    };
    let s = code.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let boundary = i == 0 || !(s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_');
        let (word, end) = ident_at(s, i);
        if word.is_empty() {
            i += 1;
            continue;
        }
        if boundary && (word == "crate" || word == "super") && s[end..].starts_with(b"::") {
            let mut segments = vec![word];
            let mut j = end;
            loop {
                if !s[j..].starts_with(b"::") {
                    break;
                }
                j += 2;
                if s.get(j) == Some(&b'{') {
                    // a group: one path per top-level entry
                    let mut depth = 0;
                    let mut entry_start = j + 1;
                    let mut k = j;
                    while k < s.len() {
                        match s[k] {
                            b'{' => depth += 1,
                            b'}' | b',' if depth == 1 => {
                                let entry = code[entry_start..k].trim();
                                let mut p = segments.clone();
                                p.extend(
                                    entry
                                        .split("::")
                                        .take(2)
                                        .map(|x| x.trim().trim_matches('{').trim().to_string())
                                        .filter(|x| !x.is_empty()),
                                );
                                out.push((p, inside(i)));
                                entry_start = k + 1;
                                if s[k] == b'}' {
                                    break;
                                }
                            }
                            b'}' => depth -= 1,
                            _ => {}
                        }
                        k += 1;
                    }
                    segments.clear();
                    j = k + 1;
                    break;
                }
                let (next, e) = ident_at(s, j);
                if next.is_empty() {
                    break;
                }
                segments.push(next);
                j = e;
            }
            if !segments.is_empty() {
                out.push((segments, inside(i)));
            }
            i = j.max(i + 1);
        } else {
            i = end;
        }
    }
    out
}

/// `path` as seen from `module`, resolved to a path from the crate root.
pub fn resolve(module: &[String], path: &[String]) -> Vec<String> {
    let mut base: Vec<String> = Vec::new();
    let mut rest = path;
    if rest.first().map(String::as_str) == Some("crate") {
        rest = &rest[1..];
    } else {
        base = module.to_vec();
        while rest.first().map(String::as_str) == Some("super") {
            base.pop();
            rest = &rest[1..];
        }
    }
    base.extend(rest.iter().cloned());
    base
}

/// Items `lib.rs` re-exports at the crate root (`crate::Error`), by the module they are from.
pub fn root_exports(lib: &str) -> HashMap<String, String> {
    let mut map = HashMap::new();
    for (path, _) in paths_in(&code_only(lib).replace("pub use ", "pub use crate::")) {
        if let [_, module, item] = &path[..] {
            map.insert(item.clone(), module.clone());
        }
    }
    map
}

pub fn sources(dir: &Path, root: &Path, out: &mut Vec<(PathBuf, String)>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            sources(&p, root, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            let text = std::fs::read_to_string(&p).unwrap();
            out.push((p.strip_prefix(root).unwrap().to_path_buf(), text));
        }
    }
}

/// The source files of `src` (a crate's folder), as paths from it and their text, sorted.
pub fn crate_sources(src: &Path) -> Vec<(PathBuf, String)> {
    let mut files = Vec::new();
    sources(src, src, &mut files);
    files
}

/// Which files each file imports, as module paths (`["io", "gltf"]` for `io/gltf.rs`; `[]`
/// for `lib.rs`): every `crate::` and `super::` path of its code, resolved, names the file
/// that is its longest prefix (an item re-exported by `lib.rs` names the file it is from).
/// A module's paths into the modules under it are not imports: that is how a module is
/// made of its parts (`io` dispatching to `io::gltf`, `runtime` opening its backends), so a
/// part may use its parent's items (`io::Scene`) without closing a circle.
pub fn file_imports(
    files: &[(PathBuf, String)],
    exports: &HashMap<String, String>,
) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let modules: BTreeSet<Vec<String>> = files.iter().map(|(rel, _)| module_of(rel)).collect();
    let mut graph = BTreeMap::new();
    for (rel, text) in files {
        let module = module_of(rel);
        let mut named = BTreeSet::new();
        for (path, inline) in paths_in(&code_only(text)) {
            let mut within = module.clone();
            within.extend(inline);
            let mut target = resolve(&within, &path);
            if let Some(m) = target.first().and_then(|item| exports.get(item)) {
                target.insert(0, m.clone());
            }
            let file = (0..=target.len())
                .rev()
                .map(|n| target[..n].to_vec())
                .find(|prefix| modules.contains(prefix));
            if let Some(file) = file.filter(|f| !f.starts_with(&module)) {
                named.insert(file);
            }
        }
        graph.insert(module, named);
    }
    graph
}

/// The circles of `graph`: each set of two or more files that import each other, through
/// any number of steps (its strongly connected components, by Tarjan's algorithm), sorted.
pub fn circles(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<Vec<String>>> {
    struct Walk<'g> {
        graph: &'g BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: HashMap<&'g [String], (usize, usize)>, // (order, lowest order reached)
        stack: Vec<&'g [String]>,
        found: Vec<Vec<Vec<String>>>,
    }
    impl<'g> Walk<'g> {
        fn visit(&mut self, node: &'g [String]) -> usize {
            let order = self.index.len();
            self.index.insert(node, (order, order));
            self.stack.push(node);
            let mut low = order;
            for next in self.graph.get(node).into_iter().flatten() {
                let reached = match self.index.get(next.as_slice()) {
                    None => self.visit(next),
                    Some(_) if !self.stack.contains(&next.as_slice()) => continue,
                    Some(&(o, _)) => o,
                };
                low = low.min(reached);
            }
            self.index.insert(node, (order, low));
            if low == order {
                let at = self.stack.iter().rposition(|n| *n == node).unwrap_or(0);
                let mut part: Vec<Vec<String>> =
                    self.stack.drain(at..).map(<[String]>::to_vec).collect();
                if part.len() > 1 {
                    part.sort();
                    self.found.push(part);
                }
            }
            low
        }
    }
    let mut walk = Walk {
        graph,
        index: HashMap::new(),
        stack: Vec::new(),
        found: Vec::new(),
    };
    for node in graph.keys() {
        if !walk.index.contains_key(node.as_slice()) {
            walk.visit(node);
        }
    }
    walk.found.sort();
    walk.found
}

/// A circle's files as text: `backend, error`.
pub fn shown(circle: &[Vec<String>]) -> String {
    circle
        .iter()
        .map(|m| {
            if m.is_empty() {
                "lib".to_string()
            } else {
                m.join("::")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}
