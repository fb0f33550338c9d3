//! The crate layering of docs/ARCHITECTURE.md ("Crate map"), read from every `Cargo.toml`: each
//! crate imports only the workspace crates its row allows, iceoryx2 is linked by the transport
//! and the measuring tools only (the bridge relays the services through the transport's ends),
//! Zenoh by the bridge and its probe only, and the mathematics depends on no IPC, file or
//! process crate at all.
use std::collections::BTreeSet;
use std::path::Path;

/// The `[dependencies]` of crate directory `dir` (normal dependencies only: dev-dependencies
/// are tests' and benches' business), by package name.
fn deps(dir: &str) -> BTreeSet<String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(dir)
        .join("Cargo.toml");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut in_deps = false;
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if !in_deps || line.is_empty() || line.starts_with('#') {
            continue;
        }
        let name = line
            .split(['=', '.'])
            .next()
            .unwrap_or_default()
            .trim()
            .to_string();
        out.insert(name);
    }
    assert!(!out.is_empty(), "{dir}: no dependencies read");
    out
}

fn workspace(d: &BTreeSet<String>) -> BTreeSet<String> {
    d.iter()
        .filter(|n| n.starts_with("ringswarm"))
        .cloned()
        .collect()
}

fn set(names: &[&str]) -> BTreeSet<String> {
    names.iter().map(|s| s.to_string()).collect()
}

/// (crate directory, the workspace crates it may import).
const ALLOWED: &[(&str, &[&str])] = &[
    ("model", &[]),
    ("proto", &["ringswarm-model"]),
    ("rt", &[]),
    ("transport", &["ringswarm-model", "ringswarm-proto"]),
    (
        "agent",
        &[
            "ringswarm-model",
            "ringswarm-proto",
            "ringswarm-rt",
            "ringswarm-transport",
        ],
    ),
    (
        "coordinator",
        &[
            "ringswarm-model",
            "ringswarm-proto",
            "ringswarm-rt",
            "ringswarm-transport",
        ],
    ),
    (
        "ringswarm",
        &[
            "ringswarm-model",
            "ringswarm-proto",
            "ringswarm-rt",
            "ringswarm-transport",
            "ringswarm-agent",
            "ringswarm-coordinator",
        ],
    ),
    (
        "launch",
        &[
            "ringswarm",
            "ringswarm-dev",
            "ringswarm-model",
            "ringswarm-proto",
            "ringswarm-rt",
            "ringswarm-transport",
            "ringswarm-agent",
            "ringswarm-coordinator",
            // the run's certificates: the launcher makes each remote host's CA and bundle
            // with the bridge's own `pki` and `creds` (one implementation of the link's TLS)
            "ringswarm-bridge",
        ],
    ),
    (
        "bridge",
        &["ringswarm-proto", "ringswarm-rt", "ringswarm-transport"],
    ),
    (
        "dev",
        &[
            "ringswarm",
            "ringswarm-proto",
            "ringswarm-rt",
            "ringswarm-transport",
            "ringswarm-bridge",
        ],
    ),
    (
        "python",
        &[
            "ringswarm",
            "ringswarm-model",
            "ringswarm-proto",
            "ringswarm-coordinator",
        ],
    ),
];

#[test]
fn every_crate_imports_only_what_its_layer_allows() {
    for (dir, allowed) in ALLOWED {
        let got = workspace(&deps(dir));
        let allowed = set(allowed);
        let extra: Vec<_> = got.difference(&allowed).collect();
        assert!(extra.is_empty(), "{dir} imports {extra:?} beyond its layer");
    }
}

#[test]
fn the_coordinator_cannot_reach_the_law() {
    // the coordinator never computes u_i: the law's crate is not among its dependencies
    assert!(!deps("coordinator").contains("ringswarm-agent"));
}

#[test]
fn iceoryx2_and_zenoh_stay_where_they_belong() {
    for (dir, _) in ALLOWED {
        let d = deps(dir);
        // iceoryx2 itself and any of its own crates (`iceoryx2-*`); proto's derive of the
        // zero-copy marker (`iceoryx2-bb-derive-macros`, `iceoryx2-bb-elementary-traits`) is the
        // one use of those that links no iceoryx2
        let marker = ["iceoryx2-bb-derive-macros", "iceoryx2-bb-elementary-traits"];
        let iox: Vec<_> = d
            .iter()
            .filter(|n| n.as_str() == "iceoryx2" || n.starts_with("iceoryx2-"))
            .filter(|n| !(*dir == "proto" && marker.contains(&n.as_str())))
            .collect();
        assert_eq!(
            !iox.is_empty(),
            matches!(*dir, "transport" | "dev"),
            "{dir}: links iceoryx2 crates {iox:?}"
        );
        let zenoh = d.contains("zenoh");
        assert_eq!(
            zenoh,
            matches!(*dir, "bridge" | "dev"),
            "{dir}: links zenoh = {zenoh}"
        );
    }
}

#[test]
fn the_mathematics_depends_on_no_ipc_files_or_processes() {
    let d = deps("model");
    for banned in [
        "iceoryx2",
        "tokio",
        "nix",
        "rustix",
        "memmap2",
        "zenoh",
        "tracing-subscriber",
        "ringswarm-proto",
    ] {
        assert!(!d.contains(banned), "model depends on {banned}");
    }
}

#[test]
fn every_workspace_member_has_a_layer() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let text = std::fs::read_to_string(&root).expect("workspace Cargo.toml");
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("members"))
        .expect("a members line");
    let members: BTreeSet<String> = line
        .split('"')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect();
    let mut layered: BTreeSet<String> = ALLOWED.iter().map(|(d, _)| d.to_string()).collect();
    layered.insert("tests".into());
    assert_eq!(
        members, layered,
        "a workspace member without a layer, or a layer without a crate"
    );
}

/// The lines of every `.rs` file under `dir` (the binaries included), comment lines dropped and,
/// with `skip_tests`, every `#[cfg(test)] mod …` block left out.
fn code_lines(dir: &Path, skip_tests: bool) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
        for e in entries {
            let p = e.expect("directory entry").path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if p.extension().is_none_or(|x| x != "rs") {
                continue;
            }
            let text =
                std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let lines: Vec<&str> = text.lines().collect();
            let mut i = 0;
            while i < lines.len() {
                let t = lines[i].trim();
                let next = lines.get(i + 1).map(|l| l.trim()).unwrap_or_default();
                if skip_tests && t == "#[cfg(test)]" && next.starts_with("mod ") {
                    // skip the module: up to the brace that closes the one it opens
                    let mut depth = 0i64;
                    i += 1;
                    loop {
                        let l = lines.get(i).copied().unwrap_or_default();
                        depth += l.matches('{').count() as i64 - l.matches('}').count() as i64;
                        i += 1;
                        let closed = depth <= 0 && l.contains('}');
                        let file_module = depth == 0 && l.trim_end().ends_with(';');
                        if closed || file_module || i >= lines.len() {
                            break;
                        }
                    }
                    continue;
                }
                if !t.starts_with("//") {
                    out.push((p.display().to_string(), t.to_string()));
                }
                i += 1;
            }
        }
    }
    out
}

/// Whether `line` names `word` as a whole identifier.
fn names(line: &str, word: &str) -> bool {
    line.match_indices(word).any(|(at, _)| {
        let before = line[..at].chars().next_back();
        let after = line[at + word.len()..].chars().next();
        let ident = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
        !ident(before) && !ident(after)
    })
}

#[test]
fn the_agent_is_handed_its_config_never_the_scenario() {
    // the agent process (library and binary) is told an AgentConfig: the world's kernel, the
    // disturbance schedule and the target exist in types it never names; its tests may build
    // configs from scenarios
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../agent/src");
    let banned = [
        "Scenario",
        "Plant",
        "Disturbance",
        "TargetSpec",
        "Control",
        "Runtime",
    ];
    let code = code_lines(&dir, true);
    assert!(
        code.len() > 1000,
        "read only {} lines of agent/src",
        code.len()
    );
    let hits: Vec<_> = code
        .iter()
        .filter(|(_, l)| banned.iter().any(|w| names(l, w)))
        .collect();
    assert!(hits.is_empty(), "the agent names the scenario: {hits:#?}");
    // and the scan sees what it bans where it is allowed (the agent's unit tests)
    let all = code_lines(&dir, false);
    assert!(
        all.iter().any(|(_, l)| names(l, "Scenario")),
        "the scan found no Scenario even in the agent's tests"
    );
}
