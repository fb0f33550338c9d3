//! The several-hosts tests' set-up (`host_support::script_up`): skipped only when not root; as
//! root a failed namespace script fails the test with its stderr, and `down` runs all the same.
//! A stand-in script records how it was called, so these tests need neither root nor namespaces.
mod host_support;

use host_support::{script_up, TwoHosts, NOT_ROOT};
use std::path::{Path, PathBuf};

/// A stand-in namespace script in a fresh directory: it appends its arguments to `calls` and,
/// on `up`, fails with `boom` on stderr (`fail`) or prints its last argument (the tag).
fn stand_in(name: &str, fail: bool) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("ringswarm-setup-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let calls = dir.join("calls");
    let on_up = if fail {
        "echo 'boom: cannot add netns' >&2; exit 1"
    } else {
        "echo \"${@: -1}\""
    };
    let script = dir.join("ns.sh");
    std::fs::write(
        &script,
        format!(
            "echo \"$*\" >> '{}'\ncase $1 in up) {on_up} ;; esac\n",
            calls.display()
        ),
    )
    .expect("write the stand-in");
    (script, calls)
}

fn calls(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .map(str::to_string)
        .collect()
}

fn guard(tag: String, script: PathBuf) -> TwoHosts {
    TwoHosts { tag, script }
}

#[test]
fn a_failed_set_up_as_root_panics_with_the_scripts_stderr_and_still_tears_down() {
    let (script, log) = stand_in("fail", true);
    let r = std::panic::catch_unwind(|| script_up(true, "t", &script, &["up"], guard));
    let msg = match r {
        Ok(g) => panic!("a failed set-up returned {:?}", g.map(|g| g.tag.clone())),
        Err(p) => p
            .downcast_ref::<String>()
            .cloned()
            .unwrap_or_else(|| "(not a String)".into()),
    };
    assert!(
        msg.contains("boom: cannot add netns"),
        "panic message: {msg}"
    );
    let c = calls(&log);
    assert_eq!(c.len(), 2, "{c:?}");
    let tag = c[0].strip_prefix("up ").expect("up first");
    assert!(
        tag.len() == 8
            && tag
                .bytes()
                .all(|b| b.is_ascii_digit() || b.is_ascii_lowercase()),
        "tag {tag:?}"
    );
    assert_eq!(c[1], format!("down {tag}"), "tear-down after the failure");
    let _ = std::fs::remove_dir_all(script.parent().expect("dir"));
}

#[test]
fn not_root_skips_without_running_the_script() {
    let (script, log) = stand_in("noroot", false);
    let r = script_up(false, "t", &script, &["up"], guard).map(|g| g.tag.clone());
    assert_eq!(r, Err(NOT_ROOT));
    assert!(calls(&log).is_empty(), "{:?}", calls(&log));
    let _ = std::fs::remove_dir_all(script.parent().expect("dir"));
}

#[test]
fn a_set_up_that_works_is_torn_down_on_drop_with_its_tag() {
    let (script, log) = stand_in("ok", false);
    let g = script_up(true, "t", &script, &["up", "3"], guard).expect("as root");
    let tag = g.tag.clone();
    assert_eq!(calls(&log), vec![format!("up 3 {tag}")]);
    drop(g);
    assert_eq!(
        calls(&log),
        vec![format!("up 3 {tag}"), format!("down {tag}")]
    );
    // every set-up gets its own tag
    let g2 = script_up(true, "t", &script, &["up"], guard).expect("as root");
    assert_ne!(g2.tag, tag);
    drop(g2);
    let _ = std::fs::remove_dir_all(script.parent().expect("dir"));
}
