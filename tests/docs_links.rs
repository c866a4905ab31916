//! Every relative link of the project's documentation resolves: the README, the pages of the
//! book under docs/ (mdBook's layout: docs/book.toml, docs/SUMMARY.md), ARCHITECTURE.md,
//! BENCHMARKS.md and PROTOCOL.md. A link's file must exist; a `#anchor` must name a heading
//! of the file it points into, by the slug rule GitHub and mdBook share (lower case, letters,
//! digits, `-` and `_` kept, spaces to `-`, everything else dropped; a repeated heading gets
//! `-1`, `-2`, ...). Links to other sites (`https:`, `mailto:`) are not followed. Std only: a
//! small scanner for inline links `[text](target)`, images and reference definitions
//! `[name]: target`, skipping code spans and fenced blocks, where nothing is a link.

use std::collections::{BTreeSet, HashMap};
use std::fs;
use std::path::{Component, Path, PathBuf};

fn workspace_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The files whose links are checked, relative to the workspace root.
fn checked_files(root: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> =
        ["README.md", "ARCHITECTURE.md", "BENCHMARKS.md", "PROTOCOL.md"].iter().map(PathBuf::from).collect();
    let mut pages = Vec::new();
    markdown_under(root, Path::new("docs"), &mut pages);
    pages.sort();
    files.extend(pages);
    files
}

/// Every `.md` file under `dir` (relative to `root`), recursively; mdBook's output folder
/// (`book/`, if someone built it in place) is not source.
fn markdown_under(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(root.join(dir)) else { return };
    for entry in entries.flatten() {
        let rel = dir.join(entry.file_name());
        let kind = entry.file_type().unwrap();
        if kind.is_dir() && entry.file_name() != "book" {
            markdown_under(root, &rel, out);
        } else if kind.is_file() && rel.extension().is_some_and(|e| e == "md") {
            out.push(rel);
        }
    }
}

/// One line of a Markdown file outside fenced code blocks, with its code spans blanked (so
/// that a bracket in code is never read as a link). `None` for the lines of a fence.
struct Prose {
    in_fence: Option<String>,
}

impl Prose {
    fn line(&mut self, line: &str) -> Option<String> {
        let trimmed = line.trim_start();
        let fence: String = trimmed.chars().take_while(|&c| c == '`' || c == '~').collect();
        if fence.len() >= 3 && fence.chars().all(|c| c == fence.chars().next().unwrap()) {
            match &self.in_fence {
                None => self.in_fence = Some(fence),
                Some(open) if fence.starts_with(open.as_str()) && trimmed.trim() == fence => self.in_fence = None,
                Some(_) => {}
            }
            return None;
        }
        if self.in_fence.is_some() {
            return None;
        }
        Some(blank_code_spans(line))
    }
}

/// The line with every code span's content (backticks included) replaced by spaces.
fn blank_code_spans(line: &str) -> String {
    let chars: Vec<char> = line.chars().collect();
    let mut out = chars.clone();
    let mut i = 0;
    while i < chars.len() {
        if chars[i] != '`' {
            i += 1;
            continue;
        }
        let run = chars[i..].iter().take_while(|&&c| c == '`').count();
        // The closing run of exactly as many backticks.
        let mut j = i + run;
        let mut close = None;
        while j < chars.len() {
            if chars[j] == '`' {
                let r = chars[j..].iter().take_while(|&&c| c == '`').count();
                if r == run {
                    close = Some(j + r);
                    break;
                }
                j += r;
            } else {
                j += 1;
            }
        }
        match close {
            Some(end) => {
                out[i..end].iter_mut().for_each(|c| *c = ' ');
                i = end;
            }
            None => i += run,
        }
    }
    out.into_iter().collect()
}

/// The link targets of one prose line: `[..](target)`, `![..](target)` (an optional title
/// after a space dropped, `<...>` unwrapped) and a reference definition `[name]: target`.
fn link_targets(line: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let trimmed = line.trim_start();
    if trimmed.starts_with('[') {
        if let Some(close) = trimmed.find("]:") {
            let target = trimmed[close + 2..].split_whitespace().next().unwrap_or("");
            if !target.is_empty() {
                targets.push(target.trim_start_matches('<').trim_end_matches('>').to_string());
            }
        }
    }
    let bytes = line.as_bytes();
    let mut i = 0;
    while let Some(at) = line[i..].find("](") {
        let start = i + at + 2;
        // The target runs to the `)` that closes the opening `(` (balanced parentheses).
        let mut depth = 1;
        let mut end = start;
        while end < bytes.len() {
            match bytes[end] {
                b'(' => depth += 1,
                b')' => {
                    depth -= 1;
                    if depth == 0 {
                        break;
                    }
                }
                _ => {}
            }
            end += 1;
        }
        let inner = line[start..end.min(bytes.len())].trim();
        let target = if let Some(rest) = inner.strip_prefix('<') {
            rest.split('>').next().unwrap_or("")
        } else {
            inner.split_whitespace().next().unwrap_or("")
        };
        targets.push(target.to_string());
        i = end.min(bytes.len());
    }
    targets
}

/// The anchor GitHub and mdBook give a heading's text.
fn slug(heading: &str) -> String {
    let text = plain_heading_text(heading);
    text.trim()
        .chars()
        .filter_map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                Some(c.to_lowercase().collect::<String>())
            } else if c.is_whitespace() {
                Some("-".to_string())
            } else {
                None
            }
        })
        .collect()
}

/// A heading's text as rendered: link text kept, link targets, backticks and emphasis
/// asterisks dropped.
fn plain_heading_text(heading: &str) -> String {
    let mut out = String::new();
    let mut rest = heading;
    while let Some(open) = rest.find("](") {
        let close = rest[open..].find(')').map(|c| open + c + 1).unwrap_or(rest.len());
        out.push_str(&rest[..open]);
        rest = &rest[close..];
    }
    out.push_str(rest);
    out.chars().filter(|&c| c != '`' && c != '*' && c != '[' && c != ']').collect()
}

/// The anchors of a Markdown file's ATX headings (`# ...` to `###### ...`, outside fences).
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut anchors = BTreeSet::new();
    let mut prose = Prose { in_fence: None };
    for line in text.lines() {
        if prose.line(line).is_none() {
            continue;
        }
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if !(1..=6).contains(&hashes) || !line[hashes..].starts_with(' ') {
            continue;
        }
        let heading = line[hashes..].trim().trim_end_matches('#').trim_end();
        let base = slug(heading);
        let n = seen.entry(base.clone()).or_insert(0);
        anchors.insert(if *n == 0 { base.clone() } else { format!("{base}-{n}") });
        *n += 1;
    }
    anchors
}

/// `a/b/../c` as `a/c`, without touching the file system (a missing file stays comparable).
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for part in path.components() {
        match part {
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

/// What is wrong with one link of `file` (relative to `root`), if anything.
fn check_link(root: &Path, file: &Path, target: &str) -> Option<String> {
    if target.is_empty() {
        return Some("an empty link".into());
    }
    let scheme = target.split(['/', '#']).next().unwrap_or("");
    if scheme.contains(':') {
        return None; // https:, mailto:, ...: another site
    }
    let (path_part, anchor) = match target.split_once('#') {
        Some((p, a)) => (p, Some(a)),
        None => (target, None),
    };
    let linked = if path_part.is_empty() {
        file.to_path_buf()
    } else if let Some(from_root) = path_part.strip_prefix('/') {
        PathBuf::from(from_root)
    } else {
        normalize(&file.parent().unwrap_or(Path::new("")).join(path_part))
    };
    if linked.starts_with("..") {
        return Some(format!("{target}: leaves the repository"));
    }
    let on_disk = root.join(&linked);
    if !on_disk.exists() {
        return Some(format!("{target}: no file {}", linked.display()));
    }
    let anchor = anchor?;
    if on_disk.is_dir() || on_disk.extension().is_none_or(|e| e != "md") {
        return Some(format!("{target}: an anchor into {}, which is not a Markdown file", linked.display()));
    }
    let text = fs::read_to_string(&on_disk).unwrap();
    if anchors(&text).contains(anchor) {
        None
    } else {
        Some(format!("{target}: {} has no heading with the anchor #{anchor}", linked.display()))
    }
}

/// How many links the checked files hold, and every broken relative one as `file:line: what`.
fn broken_links(root: &Path) -> (usize, Vec<String>) {
    let mut links = 0;
    let mut broken = Vec::new();
    for file in checked_files(root) {
        let text = fs::read_to_string(root.join(&file)).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let mut prose = Prose { in_fence: None };
        for (n, line) in text.lines().enumerate() {
            let Some(line) = prose.line(line) else { continue };
            for target in link_targets(&line) {
                links += 1;
                if let Some(what) = check_link(root, &file, &target) {
                    broken.push(format!("{}:{}: {what}", file.display(), n + 1));
                }
            }
        }
    }
    (links, broken)
}

#[test]
fn every_relative_link_of_the_docs_resolves() {
    let (links, broken) = broken_links(&workspace_dir());
    // The README and the book link to each other and to their figures: a scanner that found
    // almost nothing would pass vacuously.
    assert!(links >= 50, "only {links} links found: is the scanner broken?");
    assert!(broken.is_empty(), "{} broken links:\n{}", broken.len(), broken.join("\n"));
}

/// mdBook renders only the pages SUMMARY.md lists: every page under docs/ is in it.
#[test]
fn every_page_of_the_book_is_in_its_summary() {
    let root = workspace_dir();
    let book = fs::read_to_string(root.join("docs/book.toml")).expect("docs/book.toml");
    assert!(book.contains("[book]"), "docs/book.toml has no [book] table");
    let summary = fs::read_to_string(root.join("docs/SUMMARY.md")).expect("docs/SUMMARY.md");
    let mut prose = Prose { in_fence: None };
    let listed: BTreeSet<PathBuf> = summary
        .lines()
        .filter_map(|l| prose.line(l))
        .flat_map(|l| link_targets(&l))
        .map(|t| normalize(&Path::new("docs").join(t.split('#').next().unwrap())))
        .collect();
    let mut pages = Vec::new();
    markdown_under(&root, Path::new("docs"), &mut pages);
    let missing: Vec<String> = pages
        .iter()
        .filter(|p| p.as_path() != Path::new("docs/SUMMARY.md") && !listed.contains(*p))
        .map(|p| p.display().to_string())
        .collect();
    assert!(missing.is_empty(), "pages under docs/ that docs/SUMMARY.md does not list: {missing:?}");
}

/// The scanner itself: it finds what it must and nothing in code.
#[test]
fn the_scanner_reads_links_anchors_and_skips_code() {
    assert_eq!(link_targets("see [a](x.md#b) and ![i](d/i.png \"t\")"), ["x.md#b", "d/i.png"]);
    assert_eq!(link_targets("[ref]: ../PROTOCOL.md"), ["../PROTOCOL.md"]);
    assert!(link_targets(&blank_code_spans("`[a](nowhere.md)` is code")).is_empty());
    assert_eq!(slug("`flock fly`: the flock as separate processes"), "flock-fly-the-flock-as-separate-processes");
    assert_eq!(slug("4. Why the CACER family trails DDPG, measured"), "4-why-the-cacer-family-trails-ddpg-measured");
    assert_eq!(slug("Recordings (MCAP, for Foxglove)"), "recordings-mcap-for-foxglove");
    let text = "# A\n```\n# not a heading\n```\n## A\n";
    assert_eq!(anchors(text).into_iter().collect::<Vec<_>>(), ["a", "a-1"]);
    let mut prose = Prose { in_fence: None };
    let lines: Vec<Option<String>> = "x\n```sh\n[a](b)\n```\ny".lines().map(|l| prose.line(l)).collect();
    assert_eq!(lines.iter().flatten().count(), 2);
}
