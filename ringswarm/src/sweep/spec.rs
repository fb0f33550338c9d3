//! The sweep file: a base scenario, fixed overrides, a grid of values per key and the seeds.
//!
//! ```toml
//! name = "kp-delta"          # the output directory's name
//! scenario = "base.toml"     # optional, relative to this file
//! seeds = 10                 # runs per case: runtime.seed = first_seed + 0..seeds
//! first_seed = 0             # optional
//! [set]                      # every case
//! "plant.t_final" = 3
//! [grid]                     # the cases: the cartesian product of these lists
//! "control.kp" = [10, 100]
//! "control.delta" = ["0.1pi", "pi"]
//! ```
//! Keys are the scenario's (`ringswarm run --set` keys), quoted or as nested tables. The axes
//! come in the keys' alphabetical order, the last varying fastest; the first is the plots' x.
use ringswarm_proto::scenario::{Scenario, ScenarioError};
use std::path::{Path, PathBuf};

/// Why a sweep file is refused: every variant names the key.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("cannot read sweep file `{}`: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("sweep file: {0}")]
    Parse(String),
    #[error("sweep file: {key}: {reason}")]
    Invalid { key: String, reason: String },
    #[error("sweep case {case}: {source}")]
    Scenario {
        case: String,
        #[source]
        source: ScenarioError,
    },
}

/// One swept key and its values (as `--set` text).
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<String>,
}

/// A parsed and checked sweep.
#[derive(Debug, Clone)]
pub struct Spec {
    pub name: String,
    pub base: Option<PathBuf>,
    pub seeds: u64,
    pub first_seed: u64,
    /// `KEY=VALUE` applied to every case, before the grid's.
    pub set: Vec<String>,
    pub grid: Vec<Axis>,
    /// The file's text, kept with the outputs.
    pub text: String,
}

/// One case: a point of the grid.
#[derive(Debug, Clone)]
pub struct Case {
    pub index: usize,
    /// (key, value) of each axis.
    pub point: Vec<(String, String)>,
    /// `key=value,…`, the case's name in every output.
    pub label: String,
    /// The case's scenario with `runtime.seed` = `first_seed`.
    pub scenario: Scenario,
}

/// Most runs one sweep may hold.
pub const MAX_RUNS: u64 = 1_000_000;

/// The dotted keys of a nested table and their values, in the table's order:
/// `{"control": {"kp": 1}}` and `{"control.kp": 1}` both give `("control.kp", 1)`. A sweep
/// file's `[set]` and `[grid]` and the Python API's scenario dicts are read through it.
pub fn dotted_leaves(t: &toml::Table) -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(inner) => walk(&key, inner, out),
                other => out.push((key, other.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk("", t, &mut out);
    out
}

fn invalid(key: &str, reason: impl Into<String>) -> SpecError {
    SpecError::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

fn scenario_key(key: &str) -> Result<(), SpecError> {
    if key == "runtime.seed" {
        return Err(invalid(key, "set by `seeds` and `first_seed`"));
    }
    if !Scenario::KEYS.contains(&key) {
        return Err(invalid(
            key,
            format!("not a scenario key; allowed: {}", Scenario::KEYS.join(", ")),
        ));
    }
    Ok(())
}

impl Spec {
    /// Reads and checks the sweep file at `path` (every case's scenario is built and
    /// validated: a bad value fails here, before anything runs).
    pub fn load(path: &Path) -> Result<Self, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path.parent())
    }

    /// [`Spec::load`] from text; a relative `scenario` is taken from `dir`.
    pub fn parse(text: &str, dir: Option<&Path>) -> Result<Self, SpecError> {
        let mut t: toml::Table = text
            .parse()
            .map_err(|e| SpecError::Parse(format!("invalid TOML: {e}")))?;
        let name = match t.remove("name") {
            Some(toml::Value::String(s)) if !s.is_empty() && !s.contains(['/', '\\']) => s,
            None => "sweep".into(),
            Some(v) => {
                return Err(invalid(
                    "name",
                    format!("{v}: a non-empty string without `/`"),
                ))
            }
        };
        let int =
            |t: &mut toml::Table, key: &str, default: i64, lo: i64, hi: i64| match t.remove(key) {
                None => Ok(default),
                Some(toml::Value::Integer(i)) if (lo..=hi).contains(&i) => Ok(i),
                Some(v) => Err(invalid(
                    key,
                    format!("{v}: out of range, allowed {lo}..={hi}"),
                )),
            };
        let seeds = int(&mut t, "seeds", 1, 1, 10_000)? as u64;
        let first_seed = int(&mut t, "first_seed", 0, 0, i64::MAX - 10_000)? as u64;
        let base = match t.remove("scenario") {
            None => None,
            Some(toml::Value::String(s)) => Some(match dir {
                Some(d) if Path::new(&s).is_relative() => d.join(s),
                _ => PathBuf::from(s),
            }),
            Some(v) => return Err(invalid("scenario", format!("{v}: a path"))),
        };
        let table = |t: &mut toml::Table, key: &str| match t.remove(key) {
            None => Ok(toml::Table::new()),
            Some(toml::Value::Table(x)) => Ok(x),
            Some(v) => Err(invalid(key, format!("{v}: a table of scenario keys"))),
        };
        let (set_t, grid_t) = (table(&mut t, "set")?, table(&mut t, "grid")?);
        if let Some(k) = t.keys().next() {
            return Err(invalid(
                k,
                "unknown; allowed: name, scenario, seeds, first_seed, [set], [grid]",
            ));
        }
        let mut set = Vec::new();
        for (k, v) in dotted_leaves(&set_t) {
            scenario_key(&k)?;
            set.push(format!("{k}={v}"));
        }
        let mut grid = Vec::new();
        let mut runs = seeds;
        for (k, v) in dotted_leaves(&grid_t) {
            scenario_key(&k)?;
            let toml::Value::Array(vs) = v else {
                return Err(invalid(&k, format!("{v}: a list of values")));
            };
            if vs.is_empty() {
                return Err(invalid(&k, "an empty list: no case"));
            }
            runs = runs.saturating_mul(vs.len() as u64);
            grid.push(Axis {
                key: k,
                values: vs.iter().map(|v| v.to_string()).collect(),
            });
        }
        if runs > MAX_RUNS {
            return Err(invalid(
                "grid",
                format!("{runs} runs (cases × seeds): allowed at most {MAX_RUNS}"),
            ));
        }
        let spec = Spec {
            name,
            base,
            seeds,
            first_seed,
            set,
            grid,
            text: text.to_string(),
        };
        spec.cases()?;
        Ok(spec)
    }

    /// The cases, in the grid's order (axes alphabetical by key, the last fastest).
    pub fn cases(&self) -> Result<Vec<Case>, SpecError> {
        let mut points: Vec<Vec<(String, String)>> = vec![Vec::new()];
        for axis in &self.grid {
            points = points
                .into_iter()
                .flat_map(|p| {
                    axis.values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.push((axis.key.clone(), v.clone()));
                        q
                    })
                })
                .collect();
        }
        points
            .into_iter()
            .enumerate()
            .map(|(index, point)| {
                let label = if point.is_empty() {
                    "base".to_string()
                } else {
                    point
                        .iter()
                        .map(|(k, v)| format!("{k}={}", v.trim_matches('"')))
                        .collect::<Vec<_>>()
                        .join(",")
                };
                let scenario = self.scenario(&point, self.first_seed).map_err(|source| {
                    SpecError::Scenario {
                        case: label.clone(),
                        source,
                    }
                })?;
                Ok(Case {
                    index,
                    point,
                    label,
                    scenario,
                })
            })
            .collect()
    }

    /// The scenario of grid point `point` with `runtime.seed = seed`.
    pub fn scenario(
        &self,
        point: &[(String, String)],
        seed: u64,
    ) -> Result<Scenario, ScenarioError> {
        let mut sets = self.set.clone();
        sets.extend(point.iter().map(|(k, v)| format!("{k}={v}")));
        sets.push(format!("runtime.seed={seed}"));
        Scenario::from_sources(self.base.as_deref(), &sets)
    }

    /// The seeds of every case.
    pub fn seed_list(&self) -> impl Iterator<Item = u64> + '_ {
        (0..self.seeds).map(|k| self.first_seed + k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nested and dotted spellings of a key give the same leaf; values are kept as TOML.
    #[test]
    fn dotted_leaves_flatten_nested_and_dotted_keys_alike() {
        let t: toml::Table = "a = 1\n[control]\nkp = 10\n[x.y]\nz = \"w\"\n"
            .parse()
            .expect("the test's TOML");
        let got: Vec<String> = dotted_leaves(&t)
            .into_iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        assert_eq!(got, ["a=1", "control.kp=10", "x.y.z=\"w\""]);
    }

    #[test]
    fn the_grid_is_a_cartesian_product_of_checked_cases() {
        let s = Spec::parse(
            "seeds = 3\n[set]\n\"plant.t_final\" = 1\n[grid]\n\"control.kp\" = [10, 100]\n\
             control.delta = [\"0.1pi\", \"pi\", 1.0]\n",
            None,
        )
        .expect("valid");
        let cases = s.cases().expect("cases");
        assert_eq!(cases.len(), 6);
        // axes in the keys' order (alphabetical), the last fastest
        assert_eq!(cases[1].label, "control.delta=0.1pi,control.kp=100");
        assert_eq!(cases[5].scenario.control.kp, 100.0);
        assert_eq!(cases[5].scenario.control.delta, 1.0);
        assert_eq!(cases[0].scenario.plant.t_final, 1.0);
        assert_eq!(s.seed_list().collect::<Vec<_>>(), vec![0, 1, 2]);
    }

    #[test]
    fn bad_sweeps_name_the_key() {
        let e = |t: &str| Spec::parse(t, None).expect_err(t).to_string();
        assert!(e("[grid]\n\"control.kq\" = [1]").contains("control.kq"));
        assert!(e("[grid]\n\"control.kp\" = 1").contains("a list"));
        assert!(e("[grid]\n\"control.kp\" = []").contains("empty"));
        assert!(e("seeds = 0").contains("seeds"));
        assert!(e("[set]\n\"runtime.seed\" = 3").contains("runtime.seed"));
        assert!(e("colour = 1").contains("colour"));
        // a value out of its key's range fails before anything runs, naming the case
        let m = e("[grid]\n\"control.kp\" = [10, -1]");
        assert!(m.contains("control.kp=-1") && m.contains("allowed"), "{m}");
    }
}
