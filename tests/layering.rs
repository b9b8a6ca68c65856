//! README, "Layout": arrows point down, and there is no import cycle between `src/` files.
//!
//! This test reads every `src/**/*.rs` file (no build, no external crate), builds the graph of
//! which file uses which, and fails naming each cycle with the names that tie it. A file `A`
//! uses a file `B` when `A` names an item that `B` defines: a `use` (`crate::…`, `super::…`,
//! `self::…`, a child module, `vs3d::…` from the binary, or from the library, which names itself `vs3d`) or a path in the code. A path is
//! followed through `pub use` re-exports to the file that defines the item (so `control/mod.rs`
//! re-exporting `law.rs` does not make every user of `crate::control::Twist` a user of
//! `mod.rs`); a glob (`use super::*`) or an item not found uses the module's own file. `mod x;`
//! lines place files in the module tree; they are not uses. Comments and string literals are
//! not read; `#[cfg]` is ignored (every file counts, whatever the features).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

// ---------------------------------------------------------------------------------------------
// Tokens

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    /// `::`
    Path,
    Punct(char),
}

/// The tokens of a Rust file that matter for paths: identifiers, `::` and punctuation, with
/// comments, strings, chars, lifetimes and numbers left out.
fn tokens(src: &str) -> Vec<Tok> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let at = |k: usize| c.get(k).copied().unwrap_or('\0');
    while i < c.len() {
        let ch = c[i];
        if ch == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if ch == '"' {
            i = skip_string(&c, i + 1);
        } else if (ch == 'r' || ch == 'b') && is_raw_or_byte_string(&c, i) {
            let mut k = i + 1;
            let mut raw = ch == 'r';
            if ch == 'b' && at(k) == 'r' {
                raw = true;
                k += 1;
            }
            if !raw {
                i = skip_string(&c, k + 1);
            } else {
                let mut hashes = 0;
                while at(k) == '#' {
                    hashes += 1;
                    k += 1;
                }
                // at(k) is the opening quote.
                k += 1;
                while k < c.len() {
                    if c[k] == '"' && (0..hashes).all(|h| at(k + 1 + h) == '#') {
                        k += 1 + hashes;
                        break;
                    }
                    k += 1;
                }
                i = k;
            }
        } else if ch == '\'' {
            // A char literal ('a', '\n', '\u{1F600}') or a lifetime ('a).
            if at(i + 1) == '\\' {
                let mut k = i + 2;
                while k < c.len() && c[k] != '\'' {
                    k += 1;
                }
                i = k + 1;
            } else if at(i + 2) == '\'' {
                i += 3;
            } else {
                i += 1;
                while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
            }
        } else if ch.is_alphabetic() || ch == '_' {
            let s = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            let word: String = c[s..i].iter().collect();
            // r#ident
            if word == "r" && at(i) == '#' && (at(i + 1).is_alphabetic() || at(i + 1) == '_') {
                continue;
            }
            out.push(Tok::Ident(word));
        } else if ch.is_ascii_digit() {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.') {
                // `0..n`: stop at a range.
                if c[i] == '.' && at(i + 1) == '.' {
                    break;
                }
                i += 1;
            }
        } else if ch == ':' && at(i + 1) == ':' {
            out.push(Tok::Path);
            i += 2;
        } else {
            if !ch.is_whitespace() {
                out.push(Tok::Punct(ch));
            }
            i += 1;
        }
    }
    out
}

fn is_raw_or_byte_string(c: &[char], i: usize) -> bool {
    // Not part of a longer identifier.
    if i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_') {
        return false;
    }
    let at = |k: usize| c.get(k).copied().unwrap_or('\0');
    let mut k = i + 1;
    if c[i] == 'b' {
        if at(k) == '"' {
            return true;
        }
        if at(k) != 'r' {
            return false;
        }
        k += 1;
    }
    while at(k) == '#' {
        k += 1;
    }
    at(k) == '"'
}

/// Past the closing quote of a "…" string that starts at `i` (after its opening quote).
fn skip_string(c: &[char], mut i: usize) -> usize {
    while i < c.len() {
        match c[i] {
            '\\' => i += 2,
            '"' => return i + 1,
            _ => i += 1,
        }
    }
    i
}

// ---------------------------------------------------------------------------------------------
// The module tree and what each module defines, imports and re-exports

/// A module: `crate` index and path from that crate's root.
type ModPath = (usize, Vec<String>);

#[derive(Debug, Default)]
struct Module {
    file: String,
    children: BTreeSet<String>,
    /// Items defined here (fn, struct, enum, trait, type, const, static, union, macro_rules!).
    defined: BTreeSet<String>,
    /// `use` leaves: the name they bind → the absolute path, and whether `pub`.
    named: Vec<(String, Vec<String>, bool)>,
    /// `use …::*`: the path before `*`, and whether `pub`.
    globs: Vec<(Vec<String>, bool)>,
}

/// A reference from a file: the path as written (first segment `crate`, `super`, `self`,
/// `vs3d`, or a name), the module it was written in.
#[derive(Debug, Clone)]
struct Reference {
    module: ModPath,
    path: Vec<String>,
    /// `use …::*`
    glob: bool,
    /// `pub use` (a re-export)
    reexport: bool,
}

struct Tree {
    /// Crate roots' files, by crate index (0 = the library `vs3d`, 1.. = binaries).
    lib: usize,
    modules: HashMap<ModPath, Module>,
    refs: Vec<Reference>,
}

const ITEM_KEYWORDS: [&str; 8] = [
    "fn", "struct", "enum", "trait", "type", "const", "static", "union",
];

fn child_file(
    files: &BTreeMap<String, String>,
    parent_file: &str,
    inline: &[String],
    name: &str,
) -> Option<String> {
    let p = Path::new(parent_file);
    let dir = p
        .parent()
        .map(|d| d.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut base = if ["lib", "main", "mod"].contains(&stem.as_str()) {
        dir
    } else {
        format!("{dir}/{stem}")
    };
    for m in inline {
        base = format!("{base}/{m}");
    }
    [format!("{base}/{name}.rs"), format!("{base}/{name}/mod.rs")]
        .into_iter()
        .find(|f| files.contains_key(f))
}

impl Tree {
    /// Read the crates whose roots are `roots` (the first is the library) out of `files`
    /// (path → source).
    fn read(files: &BTreeMap<String, String>, roots: &[&str]) -> Tree {
        let mut t = Tree {
            lib: 0,
            modules: HashMap::new(),
            refs: Vec::new(),
        };
        for (ci, root) in roots.iter().enumerate() {
            let mut todo = vec![((ci, Vec::new()), root.to_string())];
            let mut seen = BTreeSet::new();
            while let Some((mp, file)) = todo.pop() {
                if !seen.insert(file.clone()) {
                    continue;
                }
                let Some(src) = files.get(&file) else {
                    continue;
                };
                for (child, child_file) in t.read_file(files, &file, mp.clone(), src) {
                    todo.push((child, child_file));
                }
            }
        }
        t
    }

    /// Read one file that holds module `mp`; returns its out-of-line child modules' files.
    fn read_file(
        &mut self,
        files: &BTreeMap<String, String>,
        file: &str,
        mp: ModPath,
        src: &str,
    ) -> Vec<(ModPath, String)> {
        let toks = tokens(src);
        let mut out = Vec::new();
        // The brace stack: Some(module path) for a module's braces, None for any other.
        let mut stack: Vec<Option<ModPath>> = Vec::new();
        self.modules.entry(mp.clone()).or_default().file = file.to_string();
        let current = |stack: &Vec<Option<ModPath>>| -> ModPath {
            stack
                .iter()
                .rev()
                .find_map(|s| s.clone())
                .unwrap_or_else(|| mp.clone())
        };
        let at_module_scope =
            |stack: &Vec<Option<ModPath>>| stack.last().is_none_or(|s| s.is_some());
        let ident = |k: usize| match toks.get(k) {
            Some(Tok::Ident(s)) => Some(s.as_str()),
            _ => None,
        };
        let mut pending_mod: Option<ModPath> = None;
        let mut i = 0;
        while i < toks.len() {
            match &toks[i] {
                Tok::Punct('{') => {
                    stack.push(pending_mod.take());
                }
                Tok::Punct('}') => {
                    stack.pop();
                }
                Tok::Ident(w) if w == "mod" && at_module_scope(&stack) => {
                    if let Some(name) = ident(i + 1) {
                        let here = current(&stack);
                        let mut child = here.1.clone();
                        child.push(name.to_string());
                        let child = (here.0, child);
                        self.modules
                            .entry(here.clone())
                            .or_default()
                            .children
                            .insert(name.to_string());
                        match toks.get(i + 2) {
                            Some(Tok::Punct('{')) => {
                                self.modules.entry(child.clone()).or_default().file =
                                    file.to_string();
                                pending_mod = Some(child);
                            }
                            _ => {
                                let inline: Vec<String> = here.1[mp.1.len()..].to_vec();
                                if let Some(f) = child_file(files, file, &inline, name) {
                                    out.push((child, f));
                                }
                            }
                        }
                        i += 2;
                        continue;
                    }
                }
                Tok::Ident(w) if w == "use" => {
                    let is_pub = is_pub_before(&toks, i);
                    let mut k = i + 1;
                    let mut leaves = Vec::new();
                    use_tree(&toks, &mut k, Vec::new(), &mut leaves);
                    let here = current(&stack);
                    for (path, bind) in leaves {
                        self.refs.push(Reference {
                            module: here.clone(),
                            path: path.clone(),
                            glob: bind.is_none(),
                            reexport: is_pub,
                        });
                        let m = self.modules.entry(here.clone()).or_default();
                        match bind {
                            Some(name) => m.named.push((name, path, is_pub)),
                            None => m.globs.push((path, is_pub)),
                        }
                    }
                    i = k;
                    continue;
                }
                Tok::Ident(w) if at_module_scope(&stack) && is_item_start(&toks, i, w) => {
                    // `macro_rules! name` or `fn name`, `struct name`, …
                    let at = if w == "macro_rules" { i + 2 } else { i + 1 };
                    if let Some(name) = ident(at) {
                        let here = current(&stack);
                        let m = self.modules.entry(here).or_default();
                        m.defined.insert(name.to_string());
                    }
                }
                Tok::Ident(w) => {
                    // A path in the code: `a::b::c` not preceded by `::` or `.`.
                    let starts = !matches!(
                        i.checked_sub(1).and_then(|p| toks.get(p)),
                        Some(Tok::Path) | Some(Tok::Punct('.'))
                    );
                    if starts && toks.get(i + 1) == Some(&Tok::Path) && w != "Self" {
                        let mut path = vec![w.clone()];
                        let mut k = i + 1;
                        while toks.get(k) == Some(&Tok::Path) {
                            match ident(k + 1) {
                                Some(s) => {
                                    path.push(s.to_string());
                                    k += 2;
                                }
                                None => break,
                            }
                        }
                        self.refs.push(Reference {
                            module: current(&stack),
                            path,
                            glob: false,
                            reexport: false,
                        });
                        i = k;
                        continue;
                    }
                }
                _ => {}
            }
            i += 1;
        }
        out
    }

    fn file_of(&self, m: &ModPath) -> Option<&str> {
        self.modules.get(m).map(|m| m.file.as_str())
    }

    /// The absolute form of `path` written in module `here`: `None` for another crate (std,
    /// nalgebra, …).
    fn absolute(&self, here: &ModPath, path: &[String]) -> Option<(ModPath, Vec<String>)> {
        let first = path.first()?;
        let mut base = here.clone();
        let mut rest = &path[1..];
        match first.as_str() {
            "crate" => base.1.clear(),
            // The binary's name for the library, and the library's own (`extern crate self as
            // vs3d` in src/lib.rs, so that `cli` reads the same in either crate).
            "vs3d" => base = (self.lib, Vec::new()),
            "self" => {}
            "super" => {
                base.1.pop();
                while rest.first().map(String::as_str) == Some("super") {
                    base.1.pop();
                    rest = &rest[1..];
                }
            }
            name => {
                let m = self.modules.get(here)?;
                if m.children.contains(name) {
                    rest = path;
                } else if let Some((_, target, _)) = m
                    .named
                    .iter()
                    .find(|(n, t, _)| n == name && t.first() != Some(&name.to_string()))
                {
                    // An alias bound by a `use` here (e.g. `use super::replay;` then
                    // `replay::run`).
                    let (b, r) = self.absolute(here, target)?;
                    let mut full = r;
                    full.extend_from_slice(&path[1..]);
                    return Some((b, full));
                } else {
                    return None;
                }
            }
        }
        Some((
            (base.0, Vec::new()),
            base.1.iter().cloned().chain(rest.iter().cloned()).collect(),
        ))
    }

    /// The file that defines what the absolute `path` names (of crate `krate`), and whether it
    /// was found there (an item defined, or a module) rather than assumed (the module's file).
    fn resolve(&self, krate: usize, path: &[String], depth: usize) -> Option<(String, bool)> {
        // The longest prefix that is a module.
        let mut m: ModPath = (krate, Vec::new());
        let mut k = 0;
        while k < path.len() {
            let mut next = m.1.clone();
            next.push(path[k].clone());
            if self.modules.contains_key(&(krate, next.clone())) {
                m = (krate, next);
                k += 1;
            } else {
                break;
            }
        }
        let module = self.modules.get(&m)?;
        if k == path.len() {
            return Some((module.file.clone(), true));
        }
        let name = &path[k];
        if module.defined.contains(name) {
            return Some((module.file.clone(), true));
        }
        if depth < 8 {
            // Imported or re-exported here under this name.
            if let Some((_, target, _)) = module.named.iter().find(|(n, _, _)| n == name) {
                if let Some((b, mut full)) = self.absolute(&m, target) {
                    full.extend_from_slice(&path[k + 1..]);
                    if let Some(found) = self.resolve(b.0, &full, depth + 1) {
                        return Some(found);
                    }
                }
            }
            for (g, is_pub) in &module.globs {
                if !is_pub {
                    continue;
                }
                if let Some((b, mut full)) = self.absolute(&m, g) {
                    full.extend_from_slice(&path[k..]);
                    if let Some((f, true)) = self.resolve(b.0, &full, depth + 1) {
                        return Some((f, true));
                    }
                }
            }
        }
        Some((module.file.clone(), false))
    }

    /// file → file → the names used.
    fn graph(&self) -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
        let mut g: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
        for m in self.modules.values() {
            g.entry(m.file.clone()).or_default();
        }
        for r in &self.refs {
            let Some(from) = self.file_of(&r.module) else {
                continue;
            };
            let Some((base, abs)) = self.absolute(&r.module, &r.path) else {
                continue;
            };
            // A module re-exporting its own children's items (`pub use law::*` in
            // control/mod.rs) shows what it holds, like its `mod` lines: no use.
            if r.reexport
                && base.0 == r.module.0
                && abs.len() > r.module.1.len()
                && abs.starts_with(&r.module.1)
            {
                continue;
            }
            let Some((to, _)) = self.resolve(base.0, &abs, 0) else {
                continue;
            };
            g.entry(from.to_string()).or_default();
            if to != from {
                let last = abs.last().cloned().unwrap_or_default();
                let name = if r.glob { format!("{last}::*") } else { last };
                g.entry(from.to_string())
                    .or_default()
                    .entry(to)
                    .or_default()
                    .insert(name);
            }
        }
        g
    }
}

/// Whether the word `w` at `i` starts an item that names something: `macro_rules!`, or an item
/// keyword followed by a name (not `const fn`, not `const _`).
fn is_item_start(toks: &[Tok], i: usize, w: &str) -> bool {
    if w == "macro_rules" {
        return toks.get(i + 1) == Some(&Tok::Punct('!'));
    }
    ITEM_KEYWORDS.contains(&w)
        && matches!(toks.get(i + 1), Some(Tok::Ident(n)) if !ITEM_KEYWORDS.contains(&n.as_str()) && n != "_")
}

/// Whether the `use` at `i` is `pub` (`pub use`, `pub(crate) use`, …).
fn is_pub_before(toks: &[Tok], i: usize) -> bool {
    match i.checked_sub(1).map(|p| &toks[p]) {
        Some(Tok::Ident(w)) => w == "pub",
        Some(Tok::Punct(')')) => {
            let mut k = i - 1;
            while k > 0 && toks[k] != Tok::Punct('(') {
                k -= 1;
            }
            k > 0 && toks[k - 1] == Tok::Ident("pub".into())
        }
        _ => false,
    }
}

/// Parse a use tree from `k` to its `;` into leaves: (path, the name bound; `None` for a glob).
fn use_tree(
    toks: &[Tok],
    k: &mut usize,
    prefix: Vec<String>,
    leaves: &mut Vec<(Vec<String>, Option<String>)>,
) {
    let mut path = prefix;
    if toks.get(*k) == Some(&Tok::Path) {
        *k += 1;
    }
    loop {
        match toks.get(*k) {
            Some(Tok::Ident(w)) if w == "as" => {
                *k += 1;
                if let Some(Tok::Ident(alias)) = toks.get(*k) {
                    let bind = (alias != "_").then(|| alias.clone());
                    if let Some(b) = bind {
                        leaves.push((path.clone(), Some(b)));
                    } else {
                        leaves.push((path.clone(), Some(String::new())));
                    }
                    *k += 1;
                }
                return;
            }
            Some(Tok::Ident(w)) => {
                path.push(w.clone());
                *k += 1;
                if toks.get(*k) == Some(&Tok::Path) {
                    *k += 1;
                    continue;
                }
                // A leaf; `a::b::self` binds `b`.
                if path.last().map(String::as_str) == Some("self") {
                    path.pop();
                }
                let bind = path.last().cloned();
                if toks.get(*k) == Some(&Tok::Ident("as".into())) {
                    continue;
                }
                leaves.push((path, bind));
                finish_leaf(toks, k);
                return;
            }
            Some(Tok::Punct('*')) => {
                leaves.push((path, None));
                *k += 1;
                finish_leaf(toks, k);
                return;
            }
            Some(Tok::Punct('{')) => {
                *k += 1;
                loop {
                    match toks.get(*k) {
                        Some(Tok::Punct('}')) => {
                            *k += 1;
                            break;
                        }
                        Some(Tok::Punct(',')) => *k += 1,
                        None => return,
                        _ => use_tree(toks, k, path.clone(), leaves),
                    }
                }
                if toks.get(*k) == Some(&Tok::Punct(';')) {
                    *k += 1;
                }
                return;
            }
            _ => {
                *k += 1;
                return;
            }
        }
    }
}

/// After a leaf: step over a `;` (a nested leaf stops before its `,` or `}`).
fn finish_leaf(toks: &[Tok], k: &mut usize) {
    if toks.get(*k) == Some(&Tok::Punct(';')) {
        *k += 1;
    }
}

// ---------------------------------------------------------------------------------------------
// Cycles

/// The strongly connected components of more than one file (Tarjan), each sorted.
fn cycles(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct S<'a> {
        g: &'a BTreeMap<String, BTreeSet<String>>,
        index: HashMap<&'a str, usize>,
        low: HashMap<&'a str, usize>,
        on: BTreeSet<&'a str>,
        stack: Vec<&'a str>,
        next: usize,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(s: &mut S<'a>, v: &'a str) {
        s.index.insert(v, s.next);
        s.low.insert(v, s.next);
        s.next += 1;
        s.stack.push(v);
        s.on.insert(v);
        if let Some(ws) = s.g.get(v) {
            for w in ws {
                let w = w.as_str();
                if !s.index.contains_key(w) {
                    visit(s, w);
                    let l = s.low[w].min(s.low[v]);
                    s.low.insert(v, l);
                } else if s.on.contains(w) {
                    let l = s.index[w].min(s.low[v]);
                    s.low.insert(v, l);
                }
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on.remove(w);
                comp.push(w.to_string());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                s.out.push(comp);
            }
        }
    }
    let mut s = S {
        g,
        index: HashMap::new(),
        low: HashMap::new(),
        on: BTreeSet::new(),
        stack: Vec::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in g.keys() {
        if !s.index.contains_key(v.as_str()) {
            visit(&mut s, v);
        }
    }
    s.out
}

/// One loop through a component, for the message: `a -> b -> … -> a`.
fn a_loop(g: &BTreeMap<String, BTreeSet<String>>, comp: &[String]) -> Vec<String> {
    let inside: BTreeSet<&str> = comp.iter().map(String::as_str).collect();
    let start = comp[0].as_str();
    // Breadth-first from start back to start, inside the component.
    let mut prev: HashMap<&str, &str> = HashMap::new();
    let mut queue = std::collections::VecDeque::from([start]);
    while let Some(v) = queue.pop_front() {
        for w in g.get(v).into_iter().flatten() {
            let w = w.as_str();
            if !inside.contains(w) {
                continue;
            }
            if w == start {
                let mut back = vec![v.to_string()];
                let mut x = v;
                while x != start {
                    x = prev[x];
                    back.push(x.to_string());
                }
                back.reverse();
                back.push(start.to_string());
                return back;
            }
            if !prev.contains_key(w) && w != start {
                prev.insert(w, v);
                queue.push_back(w);
            }
        }
    }
    comp.to_vec()
}

fn report(named: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>) -> Vec<String> {
    let g: BTreeMap<String, BTreeSet<String>> = named
        .iter()
        .map(|(k, v)| (k.clone(), v.keys().cloned().collect()))
        .collect();
    cycles(&g)
        .iter()
        .map(|comp| {
            let l = a_loop(&g, comp);
            let steps: Vec<String> = l
                .windows(2)
                .map(|w| {
                    let names: Vec<&str> = named[&w[0]][&w[1]].iter().map(String::as_str).collect();
                    format!("{} -> {} ({})", w[0], w[1], names.join(", "))
                })
                .collect();
            format!(
                "cycle of {} files [{}]: {}",
                comp.len(),
                comp.join(", "),
                steps.join("; ")
            )
        })
        .collect()
}

fn read_src(dir: &Path, out: &mut BTreeMap<String, String>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            read_src(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            let rel = p
                .strip_prefix(env!("CARGO_MANIFEST_DIR"))
                .unwrap()
                .to_string_lossy()
                .into_owned();
            out.insert(rel, std::fs::read_to_string(&p).unwrap());
        }
    }
}

#[test]
fn no_import_cycle_between_src_files() {
    let mut files = BTreeMap::new();
    read_src(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("src"),
        &mut files,
    );
    let tree = Tree::read(&files, &["src/lib.rs", "src/main.rs"]);
    let g = tree.graph();
    // The graph is really read: every file is in the module tree, and known arrows are there.
    let placed: BTreeSet<&str> = tree.modules.values().map(|m| m.file.as_str()).collect();
    let missed: Vec<&String> = files
        .keys()
        .filter(|f| !placed.contains(f.as_str()))
        .collect();
    assert!(
        missed.is_empty(),
        "files not placed in the module tree: {missed:?}"
    );
    for (from, to) in [
        ("src/runner/mod.rs", "src/step.rs"),
        ("src/fov/recovery.rs", "src/fov/mod.rs"),
        ("src/robot/mod.rs", "src/control/twist.rs"),
        ("src/cli/replay.rs", "src/dataset/replay.rs"),
        ("src/sim/tests.rs", "src/sim/mod.rs"),
    ] {
        assert!(
            g.get(from).is_some_and(|t| t.contains_key(to)),
            "{from} -> {to} not seen"
        );
    }
    let found = report(&g);
    let new: Vec<&String> = found
        .iter()
        .filter(|c| !KNOWN.iter().any(|(files, _)| c.contains(files)))
        .collect();
    assert!(
        new.is_empty(),
        "import cycles between src/ files (break each: move what both sides need below them):\n{}",
        new.iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
    for (files, why) in KNOWN {
        assert!(
            found.iter().any(|c| c.contains(files)),
            "the known cycle [{files}] ({why}) is gone: take it off KNOWN"
        );
    }
}

/// Cycles known and left for now, each with its reason; the test fails when one disappears
/// (take it off) as when a new one appears.
/// (None today: the last, `frontend/tracker/{mod,reacquire}.rs`, went when the matched pairs
/// and the background worker moved below both, to `tracker/worker.rs`.)
const KNOWN: &[(&str, &str)] = &[];

// ---------------------------------------------------------------------------------------------
// The checker on made-up code

fn made_up(files: &[(&str, &str)]) -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let files: BTreeMap<String, String> = files
        .iter()
        .map(|(p, s)| (p.to_string(), s.to_string()))
        .collect();
    Tree::read(&files, &["src/lib.rs", "src/main.rs"]).graph()
}

#[test]
fn the_cycle_finder_finds_a_made_up_cycle_and_only_it() {
    let g: BTreeMap<String, BTreeSet<String>> = [
        ("a", vec!["b"]),
        ("b", vec!["c"]),
        ("c", vec!["a", "d"]),
        ("d", vec!["e"]),
        ("e", vec![]),
        ("x", vec!["x"]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.into_iter().map(String::from).collect()))
    .collect();
    assert_eq!(
        cycles(&g),
        vec![vec!["a".to_string(), "b".into(), "c".into()]]
    );
    assert_eq!(
        a_loop(&g, &["a".into(), "b".into(), "c".into()]),
        ["a", "b", "c", "a"]
    );
}

/// The issue's first cycle, made up small: geometry → control (through control's re-export of
/// law.rs) → features → geometry. Reported with the names that tie it.
#[test]
fn a_cycle_through_a_reexport_is_found_and_named() {
    let files = [
        ("src/lib.rs", "pub mod geometry;\npub mod control;\npub mod features;\n"),
        (
            "src/geometry.rs",
            "/// Uses [`crate::features::nothing`] only in a comment.\npub fn centroid() {}\n\
             pub fn twist_in_frame(t: &crate::control::Twist) -> f64 { let _s = \"crate::features::x\"; 0.0 }\n\
             #[cfg(test)]\nmod tests {\n    use super::*;\n}\n",
        ),
        ("src/control/mod.rs", "mod law;\npub use law::*;\n"),
        (
            "src/control/law.rs",
            "use crate::features::{validate, FeatureError};\npub struct Twist;\n",
        ),
        (
            "src/features.rs",
            "use crate::geometry::centroid;\npub fn validate() {}\npub enum FeatureError {}\n",
        ),
        ("src/main.rs", "mod cli;\n"),
        ("src/cli/mod.rs", "mod a;\nmod b;\n"),
        ("src/cli/a.rs", "use vs3d::control::Twist;\npub fn f() {}\n"),
        ("src/cli/b.rs", "use super::a;\nfn g() { a::f(); }\n"),
    ];
    let g = made_up(&files);
    let names = |a: &str, b: &str| -> Vec<String> {
        g.get(a)
            .and_then(|t| t.get(b))
            .map(|n| n.iter().cloned().collect())
            .unwrap_or_default()
    };
    assert_eq!(names("src/geometry.rs", "src/control/law.rs"), ["Twist"]);
    assert_eq!(
        names("src/control/law.rs", "src/features.rs"),
        ["FeatureError", "validate"]
    );
    // A re-export of the module's own child is no use (like its `mod` line).
    assert!(names("src/control/mod.rs", "src/control/law.rs").is_empty());
    assert_eq!(names("src/cli/a.rs", "src/control/law.rs"), ["Twist"]);
    assert_eq!(names("src/cli/b.rs", "src/cli/a.rs"), ["a", "f"]);
    // Not uses: comments, strings, `mod` lines, a test module's `super::*`.
    assert!(names("src/geometry.rs", "src/features.rs").is_empty());
    assert!(!g["src/lib.rs"].contains_key("src/geometry.rs"));
    assert!(!g["src/geometry.rs"].contains_key("src/geometry.rs"));
    let found = report(&g);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(
        found[0].starts_with("cycle of 3 files [src/control/law.rs, src/features.rs, src/geometry.rs]: src/control/law.rs -> src/features.rs (FeatureError, validate); src/features.rs -> src/geometry.rs (centroid); src/geometry.rs -> src/control/law.rs (Twist)"),
        "{}",
        found[0]
    );
    // Moving the twist down breaks the cycle.
    let mut fixed = files;
    fixed[1].1 = "pub fn centroid() {}\n";
    assert!(report(&made_up(&fixed)).is_empty());
}

/// Siblings through `super::`, and a `pub(crate) use` re-export inside a folder.
#[test]
fn a_cycle_between_siblings_through_super_is_found() {
    let files = [
        ("src/lib.rs", "pub mod sim;\npub mod runner;\n"),
        (
            "src/sim/mod.rs",
            "pub mod vision;\npub(crate) fn command() {}\n",
        ),
        ("src/sim/vision.rs", "fn run() { crate::runner::run(); }\n"),
        (
            "src/runner.rs",
            "pub fn run() { let _ = crate::sim::command(); }\n",
        ),
        ("src/main.rs", ""),
    ];
    let g = made_up(&files);
    // runner uses sim/mod.rs (command), vision uses runner; mod.rs does not use vision.rs.
    assert!(report(&g).is_empty(), "{:?}", report(&g));
    let mut looped = files;
    looped[1].1 = "pub mod vision;\npub(crate) fn command() { vision::helper(); }\n";
    looped[2].1 = "pub fn helper() {}\nfn run() { crate::runner::run(); }\n";
    let found = report(&made_up(&looped));
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(
        found[0].contains("src/sim/mod.rs -> src/sim/vision.rs (helper)"),
        "{}",
        found[0]
    );
}
