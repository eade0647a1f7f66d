//! The rules of ARCHITECTURE.md's "Rules a test checks", checked against the
//! tree: the crate graph from `cargo metadata`, the rest from the sources
//! with their comments removed. A change that breaks one must change the code
//! or the rule, in the same commit.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use sac_e2e::workspace;

/// Each workspace crate and the workspace crates it may depend on.
const ALLOWED: &[(&str, &[&str])] = &[
    ("sac-core", &[]),
    ("sac-models", &["sac-core"]),
    ("sac-modelfile", &["sac-core", "sac-models"]),
    ("sac-cases", &["sac-core", "sac-models", "sac-modelfile"]),
    ("sac-proto", &[]),
    ("sac-record", &["sac-proto"]),
    ("sac-client", &["sac-proto"]),
    (
        "sac-server",
        &["sac-core", "sac-models", "sac-modelfile", "sac-proto", "sac-record"],
    ),
    (
        "sac-sim",
        &["sac-core", "sac-models", "sac-modelfile", "sac-cases", "sac-client"],
    ),
    (
        "sac-cli",
        &[
            "sac-modelfile",
            "sac-cases",
            "sac-proto",
            "sac-record",
            "sac-client",
            "sac-server",
        ],
    ),
    (
        "sac-python",
        &[
            "sac-core",
            "sac-models",
            "sac-modelfile",
            "sac-proto",
            "sac-client",
            "sac-record",
        ],
    ),
    (
        "sac-e2e",
        &[
            "sac-core",
            "sac-models",
            "sac-modelfile",
            "sac-cases",
            "sac-proto",
            "sac-record",
            "sac-client",
        ],
    ),
    ("sac-bench", &["sac-cases", "sac-proto", "sac-client", "sac-e2e"]),
];

struct Package {
    name: String,
    /// Normal dependencies.
    deps: BTreeSet<String>,
    /// Dev- and build-dependencies.
    other: BTreeSet<String>,
}

/// `cargo metadata --no-deps` of the workspace.
fn metadata() -> serde_json::Value {
    let out = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(["metadata", "--no-deps", "--format-version", "1", "--offline"])
        .current_dir(workspace())
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn packages() -> Vec<Package> {
    let v = metadata();
    v["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let mut pkg = Package {
                name: p["name"].as_str().unwrap().to_string(),
                deps: BTreeSet::new(),
                other: BTreeSet::new(),
            };
            for d in p["dependencies"].as_array().unwrap() {
                let name = d["name"].as_str().unwrap().to_string();
                if d["kind"].is_null() {
                    pkg.deps.insert(name);
                } else {
                    pkg.other.insert(name);
                }
            }
            pkg
        })
        .collect()
}

#[test]
fn crates_depend_only_on_what_their_row_allows() {
    let allowed: BTreeMap<&str, BTreeSet<&str>> =
        ALLOWED.iter().map(|(c, d)| (*c, d.iter().copied().collect())).collect();
    let pkgs = packages();
    let members: BTreeSet<&str> = pkgs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        members,
        allowed.keys().copied().collect(),
        "the workspace's crates and the rule's rows differ"
    );
    for p in &pkgs {
        let ours: BTreeSet<&str> = p
            .deps
            .iter()
            .map(String::as_str)
            .filter(|d| members.contains(d))
            .collect();
        let extra: Vec<_> = ours.difference(&allowed[p.name.as_str()]).collect();
        assert!(
            extra.is_empty(),
            "{} depends on {extra:?}, which its row does not allow",
            p.name
        );
        let dev: Vec<_> = p.other.iter().filter(|d| members.contains(d.as_str())).collect();
        assert!(
            dev.is_empty(),
            "{} has workspace crates among its dev/build dependencies: {dev:?}",
            p.name
        );
    }
}

#[test]
fn the_pure_crates_have_the_external_dependencies_the_rule_names() {
    let pkgs = packages();
    let deps = |name: &str| -> BTreeSet<&str> {
        pkgs.iter()
            .find(|p| p.name == name)
            .unwrap()
            .deps
            .iter()
            .map(String::as_str)
            .collect()
    };
    let set = |v: &[&'static str]| v.iter().copied().collect::<BTreeSet<&str>>();
    assert_eq!(deps("sac-core"), set(&["nalgebra", "thiserror"]));
    assert_eq!(deps("sac-models"), set(&["sac-core", "thiserror"]));
    assert_eq!(
        deps("sac-proto"),
        set(&["bincode", "ring", "serde", "serde_json", "thiserror"])
    );
    for p in &pkgs {
        let n = p.name.as_str();
        if p.deps.contains("zenoh") {
            assert!(
                ["sac-server", "sac-client", "sac-cli", "sac-e2e", "sac-bench"].contains(&n),
                "{n} depends on zenoh"
            );
        }
        if p.deps.contains("tokio") {
            assert!(
                [
                    "sac-server",
                    "sac-client",
                    "sac-cli",
                    "sac-e2e",
                    "sac-bench",
                    "sac-sim",
                    "sac-python"
                ]
                .contains(&n),
                "{n} depends on tokio"
            );
        }
        if p.deps.contains("bincode") {
            assert_eq!(n, "sac-proto", "{n} depends on bincode");
        }
    }
}

/// Every `.rs` file of the repository outside `target/` and hidden folders,
/// relative to the root.
fn sources() -> Vec<(String, String)> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<(String, String)>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with('.') || name == "target" {
                continue;
            }
            if path.is_dir() {
                walk(&path, root, out);
            } else if name.ends_with(".rs") {
                let rel = path.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/");
                // This file names what it looks for in its strings.
                if rel != "tests/tests/architecture.rs" {
                    out.push((rel, strip_comments(&std::fs::read_to_string(&path).unwrap())));
                }
            }
        }
    }
    let root: PathBuf = workspace();
    let mut out = Vec::new();
    walk(&root, &root, &mut out);
    out.sort();
    assert!(out.len() > 100, "found only {} sources", out.len());
    out
}

/// The text without `//` and `/* */` comments (nested), keeping string and
/// character literals (which may contain `//`).
fn strip_comments(src: &str) -> String {
    let b: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == '/' && b.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == '*' && b.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == 'r' && (next == Some('"') || next == Some('#')) && !prev_is_ident(&b, i) {
            // A raw string: r"..." or r#"..."#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            let close: Vec<char> = std::iter::once('"').chain(std::iter::repeat_n('#', hashes)).collect();
            while j < b.len() && b[j..].iter().take(close.len()).ne(close.iter()) {
                j += 1;
            }
            let end = (j + close.len()).min(b.len());
            out.extend(&b[i..end]);
            i = end;
        } else if c == '"' {
            let start = i;
            i += 1;
            while i < b.len() && b[i] != '"' {
                i += if b[i] == '\\' { 2 } else { 1 };
            }
            i = (i + 1).min(b.len());
            out.extend(&b[start..i]);
        } else if c == '\'' && b.get(i + 2) == Some(&'\'') {
            out.extend(&b[i..i + 3]);
            i += 3;
        } else if c == '\'' && next == Some('\\') {
            let start = i;
            i += 2;
            while i < b.len() && b[i] != '\'' {
                i += 1;
            }
            i = (i + 1).min(b.len());
            out.extend(&b[start..i]);
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn prev_is_ident(b: &[char], i: usize) -> bool {
    i > 0 && (b[i - 1].is_alphanumeric() || b[i - 1] == '_')
}

#[test]
fn the_comment_stripper_keeps_code_and_strings() {
    let s = strip_comments("a // sac_core\nb /* x /* y */ sac_core */ c \"// kept\" r#\"/* kept */\"# '/' d");
    assert_eq!(s, "a \nb  c \"// kept\" r#\"/* kept */\"# '/' d");
}

#[test]
fn only_the_named_files_speak_both_the_algorithm_and_the_wire() {
    let both: BTreeSet<String> = sources()
        .into_iter()
        .filter(|(_, text)| {
            text.contains("sac_core") && (text.contains("sac_proto") || text.contains("sac_client::proto"))
        })
        .map(|(path, _)| path)
        .collect();
    let expected: BTreeSet<String> = [
        "server/src/convert.rs",
        "server/src/request.rs",
        "server/src/session.rs",
        "server/src/replay.rs",
        "sim/src/lib.rs",
        "python/src/action.rs",
        "python/src/errors.rs",
        "tests/src/lib.rs",
        "tests/tests/e2e/ownership.rs",
        "tests/tests/e2e/wire_lockstep.rs",
        "tests/tests/e2e/batch.rs",
        "tests/tests/e2e/mesh.rs",
    ]
    .into_iter()
    .map(String::from)
    .collect();
    assert_eq!(
        both, expected,
        "files naming both sac_core and the wire differ from ARCHITECTURE.md's list"
    );
}

/// Whether a derive lists `Serialize` (not just `Deserialize`) or a
/// `Serialize` impl is written by hand.
fn serializes(text: &str) -> bool {
    text.lines()
        .filter(|l| l.contains("derive("))
        .any(|l| l.replace("Deserialize", "").contains("Serialize"))
        || text.replace("Deserialize", "").contains("Serialize for")
}

#[test]
fn serializable_types_live_where_the_rule_says() {
    let serializable = |t: &str| {
        t.lines()
            .any(|l| l.contains("derive(") && (l.contains("Serialize") || l.contains("Deserialize")))
            || t.contains("Serialize for")
            || t.contains("Deserialize<'de> for")
    };
    let mut offenders = Vec::new();
    for (path, text) in sources() {
        if !serializable(&text) {
            continue;
        }
        let ok = path.starts_with("proto/")
            || path.starts_with("cases/")
            || path == "record/src/schema.rs"
            || path == "server/src/config.rs"
            || (path == "modelfile/src/format.rs" && !serializes(&text));
        if !ok {
            offenders.push(path);
        }
    }
    assert!(
        offenders.is_empty(),
        "serializable types outside their homes: {offenders:?}"
    );
}

#[test]
fn only_the_codec_calls_bincode_and_serde_json_in_the_wire_crate() {
    let calls: Vec<String> = sources()
        .into_iter()
        .filter(|(p, _)| p.starts_with("proto/src/") && !p.starts_with("proto/src/tests/"))
        .filter(|(_, t)| t.contains("bincode::") || t.contains("serde_json::"))
        .map(|(p, _)| p)
        .collect();
    assert_eq!(calls, vec!["proto/src/codec.rs".to_string()]);
}

/// The crates a package names in its manifest but whose sources never use
/// (`[package.metadata.cargo-machete] ignored` lists deliberate ones, such as
/// feature pins), and the `[workspace.dependencies]` no member uses.
#[test]
fn every_dependency_is_used() {
    let v = metadata();
    let root = workspace();
    let sources = sources();
    let mut unused = Vec::new();
    let mut used_anywhere = BTreeSet::new();
    for p in v["packages"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let manifest = Path::new(p["manifest_path"].as_str().unwrap());
        let dir = manifest.parent().unwrap().strip_prefix(&root).unwrap();
        let prefix = format!("{}/", dir.to_string_lossy().replace('\\', "/"));
        let ignored: BTreeSet<&str> = p["metadata"]["cargo-machete"]["ignored"]
            .as_array()
            .map(|a| a.iter().filter_map(|x| x.as_str()).collect())
            .unwrap_or_default();
        // No member sits inside another, so its sources are those under its folder.
        let text: String = sources
            .iter()
            .filter(|(path, _)| path.starts_with(&prefix))
            .map(|(_, t)| t.as_str())
            .collect::<Vec<_>>()
            .join("\n");
        for d in p["dependencies"].as_array().unwrap() {
            let dep = d["name"].as_str().unwrap();
            used_anywhere.insert(dep.to_string());
            let ident = d["rename"].as_str().unwrap_or(dep).replace('-', "_");
            let used = [
                format!("{ident}::"),
                format!("use {ident}"),
                format!("{ident}!"),
                format!("extern crate {ident}"),
            ]
            .iter()
            .any(|pat| text.contains(pat.as_str()));
            if !used && !ignored.contains(dep) {
                unused.push(format!("{name} -> {dep}"));
            }
        }
    }
    assert!(unused.is_empty(), "dependencies no source uses: {unused:?}");

    let manifest = std::fs::read_to_string(workspace().join("Cargo.toml")).unwrap();
    let section = manifest
        .split("[workspace.dependencies]")
        .nth(1)
        .expect("a [workspace.dependencies] table");
    let section = section.split("\n[").next().unwrap();
    let declared: Vec<&str> = section
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split(['=', '.', ' ']).next())
        .filter(|n| !n.is_empty())
        .collect();
    let orphans: Vec<_> = declared.iter().filter(|d| !used_anywhere.contains(**d)).collect();
    assert!(
        orphans.is_empty(),
        "[workspace.dependencies] no member uses: {orphans:?}"
    );
}

/// The algorithm side (`sac-cases`) cannot use the wire side's percentile, so
/// it has its own copy of the one definition: they must agree everywhere.
#[test]
fn the_two_sides_rank_percentiles_alike() {
    for n in 1..=300 {
        for p in [0.0, 1.0, 7.0, 10.0, 25.0, 50.0, 90.0, 99.0, 99.9, 100.0, 33.3] {
            assert_eq!(
                sac_cases::trace::nearest_rank(p, n),
                sac_proto::stats::rank(p, n),
                "p{p} of {n}"
            );
        }
    }
    assert_eq!(sac_cases::trace::nearest_rank(50.0, 10), 5);
}
