//! No import circles: in no crate does a module import a module that imports it back, directly
//! or through others.
//!
//! Each crate's module graph is read from its sources (`src/**/*.rs`, from the crate root
//! `lib.rs`, or `main.rs` for the firmware, along its `mod` declarations): a file is a module,
//! and there is an edge A -> B when A's code names B, in a `use` item or an inline path, as
//! `crate::b::...`, as `super::...` resolving to B, or as `self::...` or a child's name. A path
//! stops at its last segment that is a module file, so `super::Shape` is an edge to the parent
//! and `crate::nn::kernels::Store` one to `nn::kernels`. Left out:
//!
//! - test code: items under `#[cfg(test)]` (and `#[cfg(all(test, ...))]`), so the test modules
//!   and the files only they declare;
//! - a module naming its own descendants: its `mod` declarations and what goes through them,
//!   the re-exports (`pub use child::Item`) and calls of the children (`evaluate::run(..)` in
//!   the command line's dispatch). A module is made of its children; counted, every parent
//!   that re-exports a child's item and whose child uses the parent's error type would be a
//!   circle, and no layering is broken by it. A child naming its parent's items
//!   (`super::NnError`) does count, so a circle through a parent and a module outside it is
//!   found.
//!
//! Comments (and so doc links) and string literals are not code. Paths inside inline modules
//! (`mod field { .. }`) resolve from the inline module, as the compiler does. The check fails
//! on a `#[path]` attribute, which this reader does not follow.
//!
//! The test lists every circle it finds: the strongly connected components of the graph, each
//! with the edges inside it and where each edge's first path is written.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The crates checked, relative to the repository root.
const CRATES: [&str; 6] = ["core", "export", "ffi", "host-train", "models", "firmware-demo"];

/// A module: its path of names below the crate root (empty for the root).
type Module = Vec<String>;

#[derive(Clone, Debug, PartialEq, Eq)]
enum Tok {
    Ident(String),
    /// `::`.
    PathSep,
    Punct(char),
}

/// A token and the line it starts on.
#[derive(Clone, Debug)]
struct Token {
    tok: Tok,
    line: usize,
}

impl Token {
    fn is(&self, c: char) -> bool {
        self.tok == Tok::Punct(c)
    }

    fn ident(&self) -> Option<&str> {
        match &self.tok {
            Tok::Ident(s) => Some(s),
            _ => None,
        }
    }
}

/// The tokens of `src` that matter for paths: identifiers, `::` and punctuation. Comments,
/// string, byte-string, raw-string and character literals, lifetimes and numbers are dropped.
fn tokenize(src: &str) -> Vec<Token> {
    let b = src.as_bytes();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    let ident_start = |c: u8| c.is_ascii_alphabetic() || c == b'_';
    let ident_char = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    // Skips a quoted literal whose opening `"` is at `i`; returns the index after it.
    let skip_string = |mut i: usize, line: &mut usize| {
        i += 1;
        while i < b.len() && b[i] != b'"' {
            if b[i] == b'\\' {
                i += 1;
            }
            if i < b.len() && b[i] == b'\n' {
                *line += 1;
            }
            i += 1;
        }
        i + 1
    };
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied().unwrap_or(0);
        if c == b'\n' {
            line += 1;
            i += 1;
        } else if c.is_ascii_whitespace() {
            i += 1;
        } else if c == b'/' && next == b'/' {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'/' && next == b'*' {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if b[i] == b'\n' {
                        line += 1;
                    }
                    i += 1;
                }
            }
        } else if c == b'"' {
            i = skip_string(i, &mut line);
        } else if c == b'\'' {
            // A character literal ('x', '\n', '\u{..}') or a lifetime ('a).
            if next == b'\\' {
                // The escaped character, then up to the closing quote ('\'', '\u{..}').
                i += 3;
                while i < b.len() && b[i] != b'\'' {
                    i += 1;
                }
                i += 1;
            } else if b.get(i + 2) == Some(&b'\'') || !ident_start(next) {
                // 'x' (or a multi-byte character: skip to the closing quote).
                let close = src[i + 1..].find('\'').map_or(b.len(), |k| i + 1 + k);
                i = close + 1;
            } else {
                i += 1;
                while i < b.len() && ident_char(b[i]) {
                    i += 1;
                }
            }
        } else if c.is_ascii_digit() {
            while i < b.len() && (ident_char(b[i]) || (b[i] == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit))) {
                i += 1;
            }
        } else if ident_start(c) {
            let start = i;
            while i < b.len() && ident_char(b[i]) {
                i += 1;
            }
            let word = &src[start..i];
            let at = b.get(i).copied().unwrap_or(0);
            // String prefixes (b"", r"", r#""#, br"", c"", cr"") and raw identifiers (r#name).
            if matches!(word, "r" | "br" | "cr") && (at == b'"' || at == b'#') {
                let mut hashes = 0;
                while b.get(i + hashes) == Some(&b'#') {
                    hashes += 1;
                }
                if b.get(i + hashes) == Some(&b'"') {
                    let close = format!("\"{}", "#".repeat(hashes));
                    let body = i + hashes + 1;
                    let end = src[body..].find(&close).map_or(b.len(), |k| body + k);
                    line += src[i..end].matches('\n').count();
                    i = end + close.len();
                    continue;
                }
                if word == "r" && hashes == 1 && b.get(i + 1).copied().is_some_and(ident_start) {
                    let s = i + 1;
                    i = s;
                    while i < b.len() && ident_char(b[i]) {
                        i += 1;
                    }
                    out.push(Token {
                        tok: Tok::Ident(src[s..i].to_owned()),
                        line,
                    });
                    continue;
                }
            }
            if matches!(word, "b" | "c") && at == b'"' {
                i = skip_string(i, &mut line);
                continue;
            }
            if word == "b" && at == b'\'' {
                i += 1;
                if b.get(i + 1) == Some(&b'\\') {
                    i += 2;
                }
                let close = src[i + 1..].find('\'').map_or(b.len(), |k| i + 1 + k);
                i = close + 1;
                continue;
            }
            out.push(Token {
                tok: Tok::Ident(word.to_owned()),
                line,
            });
        } else if c == b':' && next == b':' {
            out.push(Token {
                tok: Tok::PathSep,
                line,
            });
            i += 2;
        } else {
            // Not ASCII: part of an identifier or a symbol in code is not possible outside
            // literals and comments, so any other byte is punctuation.
            let ch = src[i..].chars().next().unwrap_or('?');
            out.push(Token {
                tok: Tok::Punct(ch),
                line,
            });
            i += ch.len_utf8();
        }
    }
    out
}

/// Whether a `cfg` predicate (its tokens) holds only in test builds: `test`, or `all(..)` with
/// such a predicate among its arguments.
fn test_only(pred: &[Token]) -> bool {
    match pred {
        [t] => t.ident() == Some("test"),
        [all, open, args @ .., close] if all.ident() == Some("all") && open.is('(') && close.is(')') => {
            split_args(args).iter().any(|a| test_only(a))
        }
        _ => false,
    }
}

/// The comma-separated arguments of a bracketed list (its inside), split at depth 0.
fn split_args(tokens: &[Token]) -> Vec<&[Token]> {
    let (mut out, mut depth, mut start) = (Vec::new(), 0i32, 0);
    for (k, t) in tokens.iter().enumerate() {
        match t.tok {
            Tok::Punct('(' | '[' | '{') => depth += 1,
            Tok::Punct(')' | ']' | '}') => depth -= 1,
            Tok::Punct(',') if depth == 0 => {
                out.push(&tokens[start..k]);
                start = k + 1;
            }
            _ => {}
        }
    }
    if start < tokens.len() {
        out.push(&tokens[start..]);
    }
    out
}

/// The index after the bracketed group that opens at `i` (`(`, `[` or `{`).
fn group_end(t: &[Token], i: usize) -> usize {
    let mut depth = 0i32;
    for (k, tok) in t.iter().enumerate().skip(i) {
        match tok.tok {
            Tok::Punct('(' | '[' | '{') => depth += 1,
            Tok::Punct(')' | ']' | '}') => {
                depth -= 1;
                if depth == 0 {
                    return k + 1;
                }
            }
            _ => {}
        }
    }
    t.len()
}

/// The index after the item that starts at `i`: its `;` or its first brace group at depth 0.
fn item_end(t: &[Token], i: usize) -> usize {
    let mut k = i;
    while k < t.len() {
        match t[k].tok {
            Tok::Punct(';') => return k + 1,
            Tok::Punct('{') => return group_end(t, k),
            Tok::Punct('(' | '[') => k = group_end(t, k),
            _ => k += 1,
        }
    }
    t.len()
}

/// `tokens` without the items under a test-only `cfg` attribute.
fn without_test_items(t: Vec<Token>) -> Vec<Token> {
    let mut out = Vec::with_capacity(t.len());
    let mut i = 0;
    while i < t.len() {
        if t[i].is('#') && t.get(i + 1).is_some_and(|x| x.is('[')) {
            let end = group_end(&t, i + 1);
            let attr = &t[i + 2..end.saturating_sub(1).max(i + 2)];
            let is_test = matches!(attr, [cfg, open, pred @ .., close]
                if cfg.ident() == Some("cfg") && open.is('(') && close.is(')') && test_only(pred));
            if is_test {
                i = item_end(&t, end);
                continue;
            }
            out.extend_from_slice(&t[i..end]);
            i = end;
        } else {
            out.push(t[i].clone());
            i += 1;
        }
    }
    out
}

/// One file's code: its tokens without test items, and the `mod name;` declarations it makes
/// outside inline modules.
struct Source {
    tokens: Vec<Token>,
    children: Vec<String>,
}

fn parse(src: &str, file: &Path) -> Source {
    let tokens = without_test_items(tokenize(src));
    let mut children = Vec::new();
    let mut depth = 0i32;
    for (k, t) in tokens.iter().enumerate() {
        match t.tok {
            Tok::Punct('{') => depth += 1,
            Tok::Punct('}') => depth -= 1,
            _ => {}
        }
        if t.ident() == Some("path") && k >= 2 && tokens[k - 1].is('[') && tokens[k - 2].is('#') {
            panic!(
                "{}:{}: a #[path] attribute, which this check does not follow",
                file.display(),
                t.line
            );
        }
        if depth == 0
            && t.ident() == Some("mod")
            && let (Some(name), Some(end)) = (tokens.get(k + 1).and_then(Token::ident), tokens.get(k + 2))
            && end.is(';')
        {
            children.push(name.to_owned());
        }
    }
    Source { tokens, children }
}

/// The paths of a `use` tree starting at `t[*i]`, with `prefix` before them; `*i` ends on the
/// token after the tree (a `,`, `}` or `;`).
fn use_tree(t: &[Token], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
    let mut path = prefix.to_vec();
    if *i < t.len() && t[*i].tok == Tok::PathSep {
        // `::name`: an extern crate.
        while *i < t.len() && !matches!(t[*i].tok, Tok::Punct(',' | '}' | ';')) {
            *i += 1;
        }
        return;
    }
    while *i < t.len() {
        match &t[*i].tok {
            Tok::Ident(s) if s == "as" => {
                *i += 2;
                break;
            }
            Tok::Ident(s) if s == "self" && !path.is_empty() => *i += 1,
            Tok::Ident(s) => {
                path.push(s.clone());
                *i += 1;
            }
            Tok::PathSep => *i += 1,
            Tok::Punct('{') => {
                *i += 1;
                while *i < t.len() && !t[*i].is('}') {
                    use_tree(t, i, &path, out);
                    if *i < t.len() && t[*i].is(',') {
                        *i += 1;
                    }
                }
                *i += 1;
                return;
            }
            Tok::Punct('*') => *i += 1,
            _ => break,
        }
    }
    out.push(path);
}

/// A crate's module graph: each module's file and the modules it names, with where.
struct Graph {
    files: BTreeMap<Module, PathBuf>,
    /// `edges[a][b]`: the first `file:line` where `a` names `b`.
    edges: BTreeMap<Module, BTreeMap<Module, String>>,
}

fn name(m: &Module) -> String {
    if m.is_empty() { "crate".to_owned() } else { m.join("::") }
}

/// Reads the module tree from `root` (a crate root file) through `read`, and its edges.
fn graph(root: &Path, read: &dyn Fn(&Path) -> Option<String>) -> Graph {
    let mut sources: BTreeMap<Module, (PathBuf, Source)> = BTreeMap::new();
    let mut todo = vec![(Vec::<String>::new(), root.to_path_buf())];
    while let Some((m, file)) = todo.pop() {
        let text = read(&file).unwrap_or_else(|| panic!("{}: cannot read it", file.display()));
        let src = parse(&text, &file);
        // Children of `lib.rs`, `main.rs` and `mod.rs` sit beside them; of `a.rs`, in `a/`.
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let parent = file.parent().unwrap_or(Path::new(""));
        let dir = if m.is_empty() || stem == "mod" {
            parent.to_path_buf()
        } else {
            parent.join(stem)
        };
        for child in &src.children {
            let flat = dir.join(format!("{child}.rs"));
            let nested = dir.join(child).join("mod.rs");
            let path = if read(&flat).is_some() { flat } else { nested };
            let mut cm = m.clone();
            cm.push(child.clone());
            todo.push((cm, path));
        }
        sources.insert(m, (file, src));
    }
    let modules: BTreeSet<Module> = sources.keys().cloned().collect();
    let mut edges: BTreeMap<Module, BTreeMap<Module, String>> = BTreeMap::new();
    for (m, (file, src)) in &sources {
        let out = edges.entry(m.clone()).or_default();
        for (path, line, inline) in paths(&src.tokens) {
            let Some(target) = resolve(m, inline, &path, &modules) else {
                continue;
            };
            // Itself and its own descendants (module docs) are not imports.
            if target.starts_with(m) {
                continue;
            }
            out.entry(target)
                .or_insert_with(|| format!("{}:{line}", file.display()));
        }
    }
    let files = sources.into_iter().map(|(m, (f, _))| (m, f)).collect();
    Graph { files, edges }
}

/// Every path of `tokens` that may name a module: `use` trees and inline paths of at least
/// two segments, each with its line and the depth of inline modules it sits in.
fn paths(t: &[Token]) -> Vec<(Vec<String>, usize, usize)> {
    let mut out = Vec::new();
    // Brace depths at which the inline modules now open began.
    let mut inline: Vec<i32> = Vec::new();
    let mut depth = 0i32;
    let mut i = 0;
    while i < t.len() {
        match &t[i].tok {
            Tok::Punct('{') => {
                depth += 1;
                i += 1;
            }
            Tok::Punct('}') => {
                if inline.last() == Some(&depth) {
                    inline.pop();
                }
                depth -= 1;
                i += 1;
            }
            Tok::Ident(s) if s == "mod" && t.get(i + 2).is_some_and(|x| x.is('{')) => {
                inline.push(depth + 1);
                i += 2;
            }
            Tok::Ident(s) if s == "use" => {
                let line = t[i].line;
                i += 1;
                let mut trees = Vec::new();
                use_tree(t, &mut i, &[], &mut trees);
                out.extend(trees.into_iter().map(|p| (p, line, inline.len())));
            }
            Tok::Ident(first) if t.get(i + 1).is_some_and(|x| x.tok == Tok::PathSep) => {
                let after_sep = i > 0 && t[i - 1].tok == Tok::PathSep;
                let mut path = vec![first.clone()];
                let line = t[i].line;
                let mut k = i + 1;
                while k + 1 < t.len()
                    && t[k].tok == Tok::PathSep
                    && let Some(seg) = t[k + 1].ident()
                {
                    path.push(seg.to_owned());
                    k += 2;
                }
                if !after_sep {
                    out.push((path, line, inline.len()));
                }
                i = k;
            }
            _ => i += 1,
        }
    }
    out
}

/// The module `path`, named in module `m` inside `inline` levels of inline modules, reaches:
/// the deepest module file along it, or `None` for a path that starts outside the crate.
fn resolve(m: &Module, inline: usize, path: &[String], modules: &BTreeSet<Module>) -> Option<Module> {
    let mut cur = m.clone();
    let mut rest = path;
    match path.first().map(String::as_str) {
        Some("crate") => {
            cur.clear();
            rest = &path[1..];
        }
        Some("super") => {
            let mut levels = inline;
            while let Some(seg) = rest.first()
                && seg == "super"
            {
                if levels > 0 {
                    levels -= 1;
                } else {
                    cur.pop()?;
                }
                rest = &rest[1..];
            }
        }
        Some("self") => rest = &path[1..],
        Some(first) if inline == 0 => {
            let mut child = cur.clone();
            child.push(first.to_owned());
            if !modules.contains(&child) {
                return None;
            }
        }
        _ => return None,
    }
    for seg in rest {
        let mut next = cur.clone();
        next.push(seg.clone());
        if !modules.contains(&next) {
            break;
        }
        cur = next;
    }
    Some(cur)
}

/// The strongly connected components of more than one module (Tarjan's algorithm).
fn circles(g: &Graph) -> Vec<Vec<Module>> {
    struct State<'g> {
        g: &'g Graph,
        index: BTreeMap<&'g Module, usize>,
        low: BTreeMap<&'g Module, usize>,
        stack: Vec<&'g Module>,
        on_stack: BTreeSet<&'g Module>,
        out: Vec<Vec<Module>>,
    }
    fn visit<'g>(s: &mut State<'g>, v: &'g Module) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on_stack.insert(v);
        for w in s.g.edges.get(v).into_iter().flat_map(|e| e.keys()) {
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(lw);
            } else if s.on_stack.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                comp.push(w.clone());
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
    let mut s = State {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in g.files.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out.sort();
    s.out
}

/// The circles of `g` as text: each component's modules and the edges between them.
fn report(g: &Graph, circles: &[Vec<Module>]) -> String {
    let mut text = String::new();
    for comp in circles {
        let members: Vec<String> = comp.iter().map(name).collect();
        let _ = writeln!(text, "  circle: {}", members.join(", "));
        for a in comp {
            for (b, at) in g.edges.get(a).into_iter().flatten() {
                if comp.contains(b) {
                    let _ = writeln!(text, "    {} -> {} ({at})", name(a), name(b));
                }
            }
        }
    }
    text
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The graph of the crate in `dir`, with its files named relative to the repository root.
fn crate_graph(dir: &str) -> Graph {
    let repo = repo_root();
    let read = |p: &Path| std::fs::read_to_string(repo.join(p)).ok();
    let lib = Path::new(dir).join("src/lib.rs");
    let root = if read(&lib).is_some() {
        lib
    } else {
        Path::new(dir).join("src/main.rs")
    };
    graph(&root, &read)
}

#[test]
fn no_crate_has_an_import_circle() {
    let mut failures = String::new();
    for dir in CRATES {
        let g = crate_graph(dir);
        let found = circles(&g);
        if !found.is_empty() {
            let _ = write!(failures, "{dir}:\n{}", report(&g, &found));
        }
    }
    assert!(failures.is_empty(), "import circles:\n{failures}");
}

/// The reader sees the real code: modules from `mod` declarations, edges from `use` items and
/// inline paths, and test modules left out.
#[test]
fn the_graph_of_traj_core_has_its_modules_and_edges() {
    let g = crate_graph("core");
    let m = |s: &str| -> Module { s.split("::").map(str::to_owned).collect() };
    for module in [
        "arch",
        "nn::ncsnv2",
        "nn::engine",
        "nn::batch::winograd",
        "weights::format",
    ] {
        assert!(g.files.contains_key(&m(module)), "no module {module}");
    }
    assert!(
        !g.files.contains_key(&m("weights::tests")),
        "test files are not modules here"
    );
    let edge = |a: &str, b: &str| g.edges.get(&m(a)).is_some_and(|e| e.contains_key(&m(b)));
    assert!(edge("nn::ncsnv2", "arch"), "a `use crate::arch::..` item");
    assert!(edge("nn::ncsnv2", "nn::engine"), "a `use super::engine::..` item");
    assert!(edge("nn::kernels::norm", "nn"), "a `use super::super::..` item");
    assert!(edge("nn::batch::kernels", "arch"), "an inline `crate::arch::..` path");
    assert!(!edge("nn", "nn::ncsnv2"), "a parent's re-export is not an import");
}

/// A crate in memory: file path -> text.
fn memory_graph(files: &[(&str, &str)]) -> Graph {
    let files: BTreeMap<PathBuf, String> = files.iter().map(|(p, t)| (PathBuf::from(p), (*t).to_owned())).collect();
    graph(Path::new("src/lib.rs"), &|p: &Path| files.get(p).cloned())
}

fn circle_names(g: &Graph) -> Vec<Vec<String>> {
    circles(g).iter().map(|c| c.iter().map(name).collect()).collect()
}

#[test]
fn a_circle_between_siblings_is_found_and_listed() {
    let g = memory_graph(&[
        ("src/lib.rs", "mod a;\npub mod b;\nmod c;\n"),
        ("src/a.rs", "use crate::b::inner::Thing;\n"),
        ("src/b/mod.rs", "pub mod inner;\npub struct Other;\n"),
        (
            "src/b/inner.rs",
            "pub struct Thing;\nfn f() { super::super::a::g(); }\nfn h(_: super::Other) {}\n",
        ),
        (
            "src/c.rs",
            "use super::a;\nfn k(_: '\\'', _: &'static str) { a::g(); }\n",
        ),
    ]);
    assert_eq!(circle_names(&g), [["a", "b::inner"]]);
    let text = report(&g, &circles(&g));
    assert!(text.contains("a -> b::inner (src/a.rs:1)"), "{text}");
    assert!(text.contains("b::inner -> a (src/b/inner.rs:2)"), "{text}");
    // Outside the circle: b::inner -> b, c -> a.
    assert!(!text.contains("-> b ("), "{text}");
    assert!(g.edges[&vec!["c".to_owned()]].contains_key(&vec!["a".to_owned()]));
}

#[test]
fn parents_tests_comments_strings_and_extern_paths_make_no_circle() {
    let g = memory_graph(&[
        (
            "src/lib.rs",
            "pub mod a;\nmod b;\npub use a::Item;\nfn run() { b::go(); }\n#[derive(Debug)]\npub struct Error;\n",
        ),
        ("src/a.rs", "use super::Error;\npub struct Item;\n"),
        (
            "src/b.rs",
            "use crate::Error;\n// crate::a::Item in a comment\n/* nested /* crate::a */ */\n\
             const S: &str = \"crate::a::Item\";\nconst R: &str = r#\"super::a\"#;\n\
             fn f<'a>(x: &'a str) -> char { let _ = ::std::mem::size_of::<u8>(); 'x' }\n\
             #[cfg(test)]\nmod tests { use crate::a::Item; }\n\
             #[cfg(all(test, feature = \"x\"))]\nfn only_in_tests() { crate::a::f(); }\n",
        ),
    ]);
    assert!(circles(&g).is_empty(), "{}", report(&g, &circles(&g)));
    let b = &g.edges[&vec!["b".to_owned()]];
    assert_eq!(
        b.keys().map(name).collect::<Vec<_>>(),
        ["crate"],
        "b names only the root"
    );
}

#[test]
fn non_test_cfg_items_count_and_inline_modules_resolve_from_themselves() {
    let g = memory_graph(&[
        ("src/lib.rs", "mod a;\nmod b;\n"),
        (
            "src/a.rs",
            "#[cfg(not(test))]\nuse crate::b::X;\nmod inner {\n    use super::super::b::Y;\n    fn f() { super::g(); }\n}\n",
        ),
        ("src/b.rs", "#[cfg(any(test, feature = \"f\"))]\nuse super::a::Z;\n"),
    ]);
    assert_eq!(circle_names(&g), [["a", "b"]]);
    let a = &g.edges[&vec!["a".to_owned()]];
    // `super::g` inside `a::inner` is `a` itself: no edge to the root.
    assert_eq!(a.keys().map(name).collect::<Vec<_>>(), ["b"]);
}
