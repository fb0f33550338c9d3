//! The crate layering of docs/ARCHITECTURE.md ("Crate map"), read from every `Cargo.toml`: each
//! crate imports only the workspace crates its row allows, iceoryx2 is linked by the transport,
//! the bridge (which relays its services) and the measuring tools only, Zenoh by the bridge and
//! its probe only, and the mathematics depends on no IPC, file or process crate at all.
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
        let iox = d.contains("iceoryx2");
        assert_eq!(
            iox,
            matches!(*dir, "transport" | "bridge" | "dev"),
            "{dir}: links iceoryx2 = {iox}"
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
