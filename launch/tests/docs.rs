//! The generated parts of the user guide, checked against their single sources: the CLI
//! reference (`docs/guide/cli.md`) against clap's command tree, the scenario-key table in
//! `docs/guide/scenario.md` against the scenario schema and its validator, and the JSON Schemas
//! of `summary.json` and `results.json` (`docs/guide/schema/`) against the serde types.
//! `RINGSWARM_UPDATE_DOCS=1 cargo test --release -p ringswarm-launch --test docs` rewrites them.
use clap::ArgAction;
use std::path::{Path, PathBuf};

const HOW: &str = "RINGSWARM_UPDATE_DOCS=1 cargo test --release -p ringswarm-launch --test docs";
const BEGIN: &str = "<!-- BEGIN generated: scenario keys -->";
const END: &str = "<!-- END generated: scenario keys -->";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_path_buf()
}

/// Compare `path` with `want`; rewrite it instead under RINGSWARM_UPDATE_DOCS=1.
fn check(path: &Path, want: &str) {
    if std::env::var_os("RINGSWARM_UPDATE_DOCS").is_some() {
        std::fs::create_dir_all(path.parent().expect("a parent")).expect("mkdir");
        std::fs::write(path, want).expect("write");
        return;
    }
    let have = std::fs::read_to_string(path).unwrap_or_default();
    if have != want {
        let line = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        panic!(
            "{} is out of date (first difference at line {}); regenerate it with `{HOW}`",
            path.display(),
            line + 1
        );
    }
}

/// One table cell: on one line, `|` escaped, and `<`/`>` outside code spans escaped so that
/// Markdown does not take `<timestamp>` for an HTML tag.
fn cell(text: &str) -> String {
    let one_line = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut out = String::new();
    let mut in_code = false;
    for c in one_line.chars() {
        match c {
            '`' => {
                in_code = !in_code;
                out.push(c);
            }
            '|' => out.push_str("\\|"),
            '<' if !in_code => out.push_str("&lt;"),
            '>' if !in_code => out.push_str("&gt;"),
            _ => out.push(c),
        }
    }
    out
}

fn render_command(out: &mut String, cmd: &clap::Command, path: &str) {
    let name = if path.is_empty() {
        cmd.get_name().to_string()
    } else {
        format!("{path} {}", cmd.get_name())
    };
    let depth = name.split(' ').count().min(4);
    out.push_str(&format!("{} `{name}`\n\n", "#".repeat(depth + 1)));
    if let Some(about) = cmd.get_long_about().or(cmd.get_about()) {
        out.push_str(&format!("{}\n\n", cell(&about.to_string())));
    }
    let usage = cmd.clone().render_usage().to_string();
    let usage = usage.trim_start_matches("Usage: ").trim();
    out.push_str(&format!("```text\n{usage}\n```\n\n"));
    let args: Vec<&clap::Arg> = cmd
        .get_arguments()
        .filter(|a| !matches!(a.get_id().as_str(), "help" | "version"))
        .collect();
    if !args.is_empty() {
        out.push_str("| argument | value | default | meaning |\n|---|---|---|---|\n");
        for a in args {
            let flag = match (a.get_long(), a.is_positional()) {
                (Some(l), _) => format!("`--{l}`"),
                (None, _) => format!(
                    "`{}`",
                    a.get_value_names()
                        .and_then(|v| v.first())
                        .map(|v| v.to_string())
                        .unwrap_or_else(|| a.get_id().as_str().to_uppercase())
                ),
            };
            let takes_value = !matches!(
                a.get_action(),
                ArgAction::SetTrue | ArgAction::SetFalse | ArgAction::Count
            );
            let possible: Vec<String> = a
                .get_possible_values()
                .iter()
                .filter(|p| !p.is_hide_set())
                .map(|p| p.get_name().to_string())
                .collect();
            let value = if !takes_value || a.is_positional() {
                if possible.is_empty() {
                    String::new()
                } else {
                    format!("`{}`", possible.join("\\|"))
                }
            } else if !possible.is_empty() {
                format!("`{}`", possible.join("\\|"))
            } else {
                a.get_value_names()
                    .map(|v| format!("`{}`", cell(&v.join(" "))))
                    .unwrap_or_else(|| format!("`{}`", a.get_id().as_str().to_uppercase()))
            };
            let default: Vec<String> = a
                .get_default_values()
                .iter()
                .map(|v| v.to_string_lossy().into_owned())
                .collect();
            let default = if default.is_empty() {
                String::new()
            } else {
                format!("`{}`", default.join(","))
            };
            let mut help = a
                .get_long_help()
                .or(a.get_help())
                .map(|h| cell(&h.to_string()))
                .unwrap_or_default();
            if matches!(a.get_action(), ArgAction::Append) && !help.contains("repeatable") {
                help.push_str(" (repeatable)");
            }
            if a.is_required_set() {
                help.push_str(" (required)");
            }
            out.push_str(&format!(
                "| {flag} | {value} | {default} | {} |\n",
                help.trim()
            ));
        }
        out.push('\n');
    }
    for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
        render_command(out, sub, &name);
    }
}

fn cli_md() -> String {
    let mut cmd = ringswarm_launch::cli::command();
    cmd.build();
    let mut out = format!(
        "# CLI reference\n\n<!-- generated from the clap command tree (launch/src/cli.rs) by \
         launch/tests/docs.rs; regenerate with `{HOW}` -->\n\nEvery subcommand and flag of \
         `ringswarm`, as `ringswarm --help` prints them. How to use them: \
         [the guide](index.md).\n\n"
    );
    if let Some(after) = cmd.get_after_help() {
        for para in after.to_string().split("\n\n") {
            out.push_str(&format!("{}\n\n", cell(para)));
        }
    }
    let subs: Vec<clap::Command> = cmd
        .get_subcommands()
        .filter(|s| s.get_name() != "help")
        .cloned()
        .collect();
    for sub in &subs {
        render_command(&mut out, sub, "ringswarm");
    }
    out.trim_end().to_string() + "\n"
}

fn keys_table() -> String {
    let mut out = format!(
        "{BEGIN}\n<!-- generated from the scenario schema and its validator \
         (proto/src/scenario/reference.rs) by launch/tests/docs.rs; regenerate with `{HOW}` \
         -->\n\n| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n"
    );
    for k in ringswarm_proto::scenario::reference::keys() {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} |\n",
            k.key,
            k.kind,
            cell(&k.default),
            cell(&k.allowed),
            cell(k.meaning)
        ));
    }
    out.push_str(END);
    out
}

#[test]
fn cli_reference_matches_the_command_tree() {
    let text = cli_md();
    // every subcommand is there
    for sub in [
        "run",
        "experiment",
        "sweep",
        "bench",
        "host",
        "bench scaling",
    ] {
        assert!(
            text.contains(&format!("`ringswarm {sub}`")),
            "{sub} missing"
        );
    }
    check(&repo().join("docs/guide/cli.md"), &text);
}

#[test]
fn scenario_key_table_matches_the_schema() {
    let path = repo().join("docs/guide/scenario.md");
    let have = std::fs::read_to_string(&path).expect("docs/guide/scenario.md");
    let (Some(b), Some(e)) = (have.find(BEGIN), have.find(END)) else {
        panic!("{} has no `{BEGIN}` … `{END}` block", path.display());
    };
    let want = format!("{}{}{}", &have[..b], keys_table(), &have[e + END.len()..]);
    check(&path, &want);
}

#[test]
fn output_schemas_match_the_serde_types() {
    let dir = repo().join("docs/guide/schema");
    let summary = ringswarm::schema::summary();
    let results = ringswarm::schema::results();
    for field in ["final_kl", "faults", "params", "timing"] {
        assert!(
            summary.contains(&format!("\"{field}\"")),
            "summary: {field}"
        );
    }
    assert!(results.contains("\"kl_at_3\""));
    check(&dir.join("summary.schema.json"), &summary);
    check(&dir.join("results.schema.json"), &results);
}

/// Every Markdown file of the repository, outside build output and hidden directories.
fn markdown_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') || name == "target" || name == "node_modules" {
            continue;
        }
        if path.is_dir() {
            markdown_files(&path, out);
        } else if name.ends_with(".md") {
            out.push(path);
        }
    }
}

/// The lines of a Markdown text outside fenced code blocks, with their numbers.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut fenced = false;
    let mut lines = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            lines.push((i + 1, line));
        }
    }
    lines
}

/// GitHub's anchor of a heading: lower case, letters, digits, `-` and `_` kept, spaces to
/// `-`, everything else dropped.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | ' '))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a Markdown file's headings (a repeated heading gets `-1`, `-2`, …).
fn anchors(text: &str) -> std::collections::HashSet<String> {
    let mut seen = std::collections::HashMap::<String, usize>::new();
    let mut out = std::collections::HashSet::new();
    for (_, line) in prose_lines(text) {
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if !(1..=6).contains(&hashes) || !line[hashes..].starts_with(' ') {
            continue;
        }
        let s = slug(line[hashes..].trim().trim_end_matches('#'));
        let n = seen.entry(s.clone()).or_insert(0);
        out.insert(if *n == 0 {
            s.clone()
        } else {
            format!("{s}-{n}")
        });
        *n += 1;
    }
    out
}

/// The targets of the inline links and images of one line, inline code left out.
fn link_targets(line: &str) -> Vec<String> {
    let mut prose = String::new();
    let mut in_code = false;
    for c in line.chars() {
        if c == '`' {
            in_code = !in_code;
        } else if !in_code {
            prose.push(c);
        }
    }
    let mut targets = Vec::new();
    let mut rest = prose.as_str();
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        let end = rest.find([')', ' ']).unwrap_or(rest.len());
        targets.push(rest[..end].to_string());
        rest = &rest[end..];
    }
    targets
}

#[test]
fn anchors_follow_github() {
    assert_eq!(slug("Faults (`--fault`)"), "faults---fault");
    assert_eq!(
        slug("The paper's four experiments"),
        "the-papers-four-experiments"
    );
    assert_eq!(slug("N = 1000 start-up"), "n--1000-start-up");
    let a = anchors("# A\n```\n# not a heading\n```\n## A\n#no\n");
    assert!(a.contains("a") && a.contains("a-1") && !a.contains("not-a-heading"));
    assert_eq!(
        link_targets("see [x](a.md#b) and `[y](no.md)` ![p](img.png)"),
        ["a.md#b", "img.png"]
    );
}

#[test]
fn every_relative_link_and_anchor_resolves() {
    let root = repo();
    let mut files = Vec::new();
    markdown_files(&root, &mut files);
    assert!(
        files.iter().any(|f| f.ends_with("README.md")) && files.len() > 10,
        "found only {} Markdown files under {}",
        files.len(),
        root.display()
    );
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in &files {
        let text = std::fs::read_to_string(file).expect("read a Markdown file");
        for (n, line) in prose_lines(&text) {
            for target in link_targets(line) {
                let scheme = target.split_once(':').map(|(s, _)| s);
                if scheme.is_some_and(|s| s.chars().all(|c| c.is_ascii_alphabetic())) {
                    continue; // https:, mailto:
                }
                checked += 1;
                let (path, fragment) = target.split_once('#').unwrap_or((&target, ""));
                let dest = if path.is_empty() {
                    file.clone()
                } else {
                    file.parent().expect("a parent").join(path)
                };
                let at = format!(
                    "{}:{n}: {target}",
                    file.strip_prefix(&root).unwrap_or(file).display()
                );
                if !dest.exists() {
                    broken.push(format!("{at}: no such file"));
                } else if !fragment.is_empty() && dest.extension().is_some_and(|e| e == "md") {
                    let text = std::fs::read_to_string(&dest).expect("read a link's target");
                    if !anchors(&text).contains(fragment) {
                        broken.push(format!("{at}: no heading with that anchor"));
                    }
                }
            }
        }
    }
    assert!(checked > 50, "only {checked} links checked");
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}
