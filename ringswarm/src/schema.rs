//! JSON Schemas of the output contract, generated from the serde types that write it:
//! `summary.json` ([`crate::report::Summary`]) and `results.json`
//! ([`crate::experiment::Results`]). `docs/guide/schema/` holds them, checked against these
//! functions by `launch/tests/docs.rs`.

/// The schema of a run's `summary.json`, pretty-printed.
pub fn summary() -> String {
    render(schemars::schema_for!(crate::report::Summary))
}

/// The schema of an experiment's `results.json`, pretty-printed.
pub fn results() -> String {
    render(schemars::schema_for!(crate::experiment::Results))
}

fn render(schema: schemars::Schema) -> String {
    let mut text = serde_json::to_string_pretty(&schema).unwrap_or_default();
    text.push('\n');
    text
}
