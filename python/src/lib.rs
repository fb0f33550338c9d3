//! The native half of the Python package `ringswarm` (`ringswarm._ringswarm`): scenarios from
//! Python objects, the in-process engine with the interpreter detached, sweeps, and run
//! directories read back, every series as a NumPy array. The Python half
//! (`python/ringswarm/__init__.py`) wraps these dictionaries in result objects and runs the
//! `processes` engine through the `ringswarm` binary.
//!
//! A scenario reaches the library as the CLI's does: a file (`Scenario::from_sources`' file) or
//! nothing, then `KEY=VALUE` overrides in order, then one validation; so a bad key or value
//! raises `ValueError` with the library's own message (the key and its allowed range), and the
//! same keys give the same run, bit for bit, as `ringswarm run --engine inprocess --set …`.
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use ringswarm::engine::{density_of, run_inprocess};
use ringswarm::report::{Progress, RunRecord};
use ringswarm::sweep::spec::{Spec, SpecError};
use ringswarm::sweep::{self, Runner, METRICS};
use ringswarm_coordinator::coordinator::Observation;
use ringswarm_model::grid::Grid;
use ringswarm_proto::scenario::{parse_angle, Engine, Scenario, ScenarioError, SyncMode};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;

/// The library's scenario errors as Python exceptions: a file that cannot be read is an
/// `OSError` (`FileNotFoundError` when it is missing), everything else a `ValueError` carrying
/// the library's message.
fn scenario_err(e: ScenarioError) -> PyErr {
    match &e {
        ScenarioError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        ScenarioError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn spec_err(e: SpecError) -> PyErr {
    let missing = |s: &std::io::Error| s.kind() == std::io::ErrorKind::NotFound;
    match &e {
        SpecError::Io { source, .. } if missing(source) => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        SpecError::Scenario {
            source: ScenarioError::Io { source, .. },
            ..
        } if missing(source) => PyFileNotFoundError::new_err(e.to_string()),
        SpecError::Io { .. }
        | SpecError::Scenario {
            source: ScenarioError::Io { .. },
            ..
        } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// Anything else that failed inside the library, with its whole chain of causes.
fn runtime_err(e: anyhow::Error) -> PyErr {
    PyRuntimeError::new_err(format!("{e:#}"))
}

/// A Python value as a TOML value, for the key `key` (named in the error).
fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    let type_err = || {
        let ty = v
            .get_type()
            .name()
            .map_or_else(|_| "?".to_string(), |n| n.to_string());
        PyTypeError::new_err(format!(
            "{key}: a value of type {ty} is not a scenario value; use a bool, int, float, str, \
             or a list of them"
        ))
    };
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "{key} = {v}: out of range, allowed a 64-bit integer"
            ))
        })?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(toml::Value::String(s.extract::<String>()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, item) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err(format!("{key}: keys must be str")))?;
            let sub = format!("{key}.{k}");
            t.insert(k, to_toml(&sub, &item)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            out.push(to_toml(&format!("{key}[{i}]"), &item?)?);
        }
        return Ok(toml::Value::Array(out));
    }
    // NumPy scalars and arrays: integers by the index protocol, then `tolist()`, then floats
    if v.hasattr("__index__")? {
        if let Ok(i) = v.extract::<i64>() {
            return Ok(toml::Value::Integer(i));
        }
    }
    if v.hasattr("tolist")? {
        let plain = v.call_method0("tolist")?;
        if !plain.is(v) {
            return to_toml(key, &plain);
        }
    }
    if v.hasattr("__float__")? {
        if let Ok(f) = v.extract::<f64>() {
            return Ok(toml::Value::Float(f));
        }
    }
    Err(type_err())
}

/// The dotted keys and values of a nested table (`{"control": {"kp": 1}}` and
/// `{"control.kp": 1}` alike give `control.kp`).
fn leaves(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(inner) => leaves(&key, inner, out),
            other => out.push(format!("{key}={other}")),
        }
    }
}

/// A Python mapping as a TOML table (its keys must be str).
fn dict_table(d: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("scenario keys must be str"))?;
        let value = to_toml(&k, &v)?;
        t.insert(k, value);
    }
    Ok(t)
}

/// What a `str` argument is: TOML text when it has a newline or a `=` (or is empty), a path
/// otherwise.
fn is_toml_text(s: &str) -> bool {
    s.trim().is_empty() || s.contains('\n') || s.contains('=')
}

/// A file, or TOML text, or a table.
enum Given {
    Nothing,
    File(PathBuf),
    Text(String),
    Table(toml::Table),
}

fn given(obj: Option<&Bound<'_, PyAny>>, what: &str) -> PyResult<Given> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Given::Nothing);
    };
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(Given::Table(dict_table(d)?));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        let s: String = s.extract()?;
        return Ok(if is_toml_text(&s) {
            Given::Text(s)
        } else {
            Given::File(PathBuf::from(s))
        });
    }
    if obj.hasattr("__fspath__")? {
        return Ok(Given::File(obj.call_method0("__fspath__")?.extract()?));
    }
    Err(PyTypeError::new_err(format!(
        "{what}: a dict, a TOML string or a path (str or os.PathLike)"
    )))
}

/// The scenario of `scenario` with `overrides` ((dotted key, value) pairs, applied in order
/// after it) and, when given, `runtime.engine`.
fn scenario_of(
    scenario: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyAny>>,
    engine: Option<&str>,
) -> PyResult<Scenario> {
    let mut sets = Vec::new();
    let mut file = None;
    match given(scenario, "scenario")? {
        Given::Nothing => {}
        Given::File(p) => file = Some(p),
        Given::Text(text) => {
            let t: toml::Table = text.parse().map_err(|e| {
                scenario_err(ScenarioError::Parse {
                    message: format!("invalid scenario TOML: {e}"),
                })
            })?;
            leaves("", &t, &mut sets);
        }
        Given::Table(t) => leaves("", &t, &mut sets),
    }
    if let Some(o) = overrides.filter(|o| !o.is_none()) {
        for pair in o.try_iter()? {
            let (key, value): (String, Bound<'_, PyAny>) = pair?.extract()?;
            let mut t = toml::Table::new();
            t.insert(key.clone(), to_toml(&key, &value)?);
            leaves("", &t, &mut sets);
        }
    }
    if let Some(e) = engine {
        sets.push(format!("runtime.engine={e}"));
    }
    Scenario::from_sources(file.as_deref(), &sets).map_err(scenario_err)
}

/// What the in-process engine cannot run, refused as the CLI refuses it (the same messages).
fn check_inprocess(s: &Scenario) -> PyResult<()> {
    let usage = |what: &str| {
        scenario_err(ScenarioError::Invalid {
            key: "runtime.engine".into(),
            reason: format!("inprocess: {what} needs --engine processes"),
        })
    };
    if s.runtime.sync == SyncMode::Free {
        return Err(usage(
            "--sync free (the in-process engine is lock-step by construction)",
        ));
    }
    if s.swarm.late_join > 0 {
        return Err(usage(
            "swarm.late_join (late joiners are processes started later)",
        ));
    }
    Ok(())
}

/// The series of a run, from the engine or from its files.
#[derive(Default)]
struct Series {
    tick: Vec<u64>,
    t: Vec<f64>,
    kl: Vec<f64>,
    l2: Vec<f64>,
    w1: Vec<f64>,
    min_gap: Vec<f64>,
    mass_coord_error: Vec<i64>,
    mass_coord_error_window: Vec<i64>,
    agents_live: Vec<i64>,
    /// Times of the position frames and the frames (rows × agents, NaN where not live).
    positions_t: Vec<f64>,
    positions: Vec<Vec<f64>>,
    grid_x: Vec<f64>,
    rho: Vec<f64>,
    rho_d: Vec<f64>,
    /// `summary.json`'s text.
    summary_json: String,
}

impl Series {
    fn of_timeseries(obs: &[Observation]) -> Self {
        Series {
            tick: obs.iter().map(|o| o.tick).collect(),
            t: obs.iter().map(|o| o.t).collect(),
            kl: obs.iter().map(|o| o.kl).collect(),
            l2: obs.iter().map(|o| o.l2).collect(),
            w1: obs.iter().map(|o| o.w1).collect(),
            min_gap: obs.iter().map(|o| o.min_gap).collect(),
            mass_coord_error: obs.iter().map(|o| o.mass_err).collect(),
            mass_coord_error_window: obs.iter().map(|o| o.mass_err_window).collect(),
            agents_live: obs.iter().map(|o| i64::from(o.n_live)).collect(),
            ..Series::default()
        }
    }

    fn of_record(rec: &RunRecord) -> anyhow::Result<Self> {
        let mut out = Series::of_timeseries(&rec.timeseries);
        out.positions_t = rec.frames.iter().map(|f| f.t).collect();
        out.positions = rec.frames.iter().map(|f| f.xs.clone()).collect();
        out.grid_x = Grid::new(rec.summary.params.runtime.grid).points();
        out.rho = rec.rho.clone();
        out.rho_d = rec.rho_d.clone();
        out.summary_json = serde_json::to_string_pretty(&rec.summary)?;
        Ok(out)
    }

    fn into_dict<'py>(self, py: Python<'py>, out: Option<&Path>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let f = |v: Vec<f64>| v.into_pyarray(py);
        d.set_item("tick", self.tick.into_pyarray(py))?;
        d.set_item("t", f(self.t))?;
        d.set_item("kl", f(self.kl))?;
        d.set_item("l2", f(self.l2))?;
        d.set_item("w1", f(self.w1))?;
        d.set_item("min_gap", f(self.min_gap))?;
        d.set_item("mass_coord_error", self.mass_coord_error.into_pyarray(py))?;
        d.set_item(
            "mass_coord_error_window",
            self.mass_coord_error_window.into_pyarray(py),
        )?;
        d.set_item("agents_live", self.agents_live.into_pyarray(py))?;
        d.set_item("positions_t", f(self.positions_t))?;
        d.set_item("positions", matrix(py, &self.positions)?)?;
        d.set_item("grid_x", f(self.grid_x))?;
        d.set_item("rho", f(self.rho))?;
        d.set_item("rho_d", f(self.rho_d))?;
        d.set_item("summary_json", self.summary_json)?;
        d.set_item("out", out.map(|p| p.display().to_string()))?;
        Ok(d)
    }
}

/// Rows of equal length as a 2-D array (rows × columns); shorter rows padded with NaN.
fn matrix<'py>(py: Python<'py>, rows: &[Vec<f64>]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let width = rows.iter().map(Vec::len).max().unwrap_or(0);
    let mut flat = Vec::with_capacity(rows.len() * width);
    for r in rows {
        flat.extend_from_slice(r);
        flat.extend(std::iter::repeat_n(f64::NAN, width - r.len()));
    }
    let a = Array2::from_shape_vec((rows.len(), width), flat)
        .map_err(|e| PyRuntimeError::new_err(format!("positions: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// The resolved scenario as TOML (what `ringswarm run SCENARIO.toml` reads back unchanged).
#[pyfunction]
#[pyo3(signature = (scenario=None, overrides=None, engine=None))]
fn resolve(
    scenario: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyAny>>,
    engine: Option<&str>,
) -> PyResult<String> {
    Ok(scenario_of(scenario, overrides, engine)?.to_toml_string())
}

/// Runs a scenario on the in-process engine, the interpreter detached while it runs; writes
/// the CLI's outputs into `out` when given. `progress(t, t_final, kl, agents_live)` is called
/// every 0.1 time units.
#[pyfunction]
#[pyo3(signature = (scenario=None, overrides=None, out=None, progress=None))]
fn run<'py>(
    py: Python<'py>,
    scenario: Option<&Bound<'py, PyAny>>,
    overrides: Option<&Bound<'py, PyAny>>,
    out: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = scenario_of(scenario, overrides, Some(Engine::Inprocess.as_str()))?;
    check_inprocess(&s)?;
    let mut failed: Option<PyErr> = None;
    let result = py.detach(|| {
        let mut on_progress = |p: Progress| {
            if let (Some(f), None) = (&progress, &failed) {
                Python::attach(|py| {
                    if let Err(e) = f.call1(py, (p.t, p.t_final, p.kl, p.n_live)) {
                        failed = Some(e);
                    }
                });
            }
        };
        let rec = run_inprocess(&s, &mut on_progress)?;
        if let Some(dir) = &out {
            ringswarm::output::write_run(dir, &rec, s.runtime.grid)?;
        }
        Series::of_record(&rec)
    });
    if let Some(e) = failed {
        return Err(e);
    }
    result.map_err(runtime_err)?.into_dict(py, out.as_deref())
}

fn read(path: &Path) -> PyResult<String> {
    std::fs::read_to_string(path).map_err(|e| {
        let msg = format!("cannot read `{}`: {e}", path.display());
        if e.kind() == std::io::ErrorKind::NotFound {
            PyFileNotFoundError::new_err(msg)
        } else {
            PyOSError::new_err(msg)
        }
    })
}

/// A CSV with a header: its column names and its rows of cells.
fn csv(path: &Path) -> PyResult<(Vec<String>, Vec<Vec<String>>)> {
    let text = read(path)?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| PyValueError::new_err(format!("{}: empty, no header", path.display())))?
        .split(',')
        .map(|c| c.trim().to_string())
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|c| c.trim().to_string()).collect())
        .collect();
    Ok((header, rows))
}

/// A cell as a number: empty is NaN (an agent that was not live).
fn cell(path: &Path, line: usize, col: &str, text: &str) -> PyResult<f64> {
    if text.is_empty() {
        return Ok(f64::NAN);
    }
    text.parse().map_err(|_| {
        PyValueError::new_err(format!(
            "{}:{line}: {col} = `{text}` is not a number",
            path.display()
        ))
    })
}

/// The scenario a run directory was run with: its `scenario.toml` (processes), else
/// `provenance.json`'s `scenario_toml` (every run the CLI or [`run`] writes), else
/// `summary.json`'s `params`.
fn scenario_of_dir(dir: &Path, summary: &serde_json::Value) -> Option<Scenario> {
    if let Ok(text) = std::fs::read_to_string(dir.join("scenario.toml")) {
        if let Ok(s) = Scenario::from_toml_str(&text) {
            return Some(s);
        }
    }
    let from_provenance = || -> Option<Scenario> {
        let text = std::fs::read_to_string(dir.join("provenance.json")).ok()?;
        let prov: serde_json::Value = serde_json::from_str(&text).ok()?;
        Scenario::from_toml_str(prov.get("scenario_toml")?.as_str()?).ok()
    };
    from_provenance().or_else(|| {
        summary
            .get("params")
            .and_then(|p| serde_json::from_value::<Scenario>(p.clone()).ok())
    })
}

/// Reads a run directory's `summary.json`, `timeseries.csv` and `positions.csv` (every engine
/// writes them alike); the final density and target are rebuilt from `final_positions`, as
/// the coordinator computes them. `final_positions` are `summary.json`'s (id, x), parsed by
/// the caller (Python's JSON reader gives every f64 back to the last bit).
#[pyfunction]
#[pyo3(signature = (run_dir, final_positions))]
fn load<'py>(
    py: Python<'py>,
    run_dir: PathBuf,
    final_positions: Vec<(u32, f64)>,
) -> PyResult<Bound<'py, PyDict>> {
    let summary_path = run_dir.join("summary.json");
    let summary_json = read(&summary_path)?;
    let summary: serde_json::Value = serde_json::from_str(&summary_json)
        .map_err(|e| PyValueError::new_err(format!("{}: not JSON: {e}", summary_path.display())))?;
    let ts_path = run_dir.join("timeseries.csv");
    let (header, rows) = csv(&ts_path)?;
    let mut cols: Vec<Vec<f64>> = vec![Vec::with_capacity(rows.len()); header.len()];
    for (i, r) in rows.iter().enumerate() {
        for (j, name) in header.iter().enumerate() {
            let text = r.get(j).map_or("", String::as_str);
            cols[j].push(cell(&ts_path, i + 2, name, text)?);
        }
    }
    let col = |name: &str| -> Vec<f64> {
        header
            .iter()
            .position(|h| h == name)
            .map_or_else(|| vec![f64::NAN; rows.len()], |j| cols[j].clone())
    };
    let int = |name: &str| -> Vec<i64> { col(name).iter().map(|&x| x as i64).collect() };
    let mut out = Series {
        tick: col("tick").iter().map(|&x| x as u64).collect(),
        t: col("t"),
        kl: col("kl"),
        l2: col("l2"),
        w1: col("w1"),
        min_gap: col("min_gap"),
        mass_coord_error: int("mass_coord_error"),
        mass_coord_error_window: int("mass_coord_error_window"),
        agents_live: int("agents_live"),
        ..Series::default()
    };
    let pos_path = run_dir.join("positions.csv");
    if pos_path.exists() {
        let (header, rows) = csv(&pos_path)?;
        let n = header.len().saturating_sub(2);
        for (i, r) in rows.iter().enumerate() {
            let t = cell(&pos_path, i + 2, "t", r.get(1).map_or("", String::as_str))?;
            let mut xs = Vec::with_capacity(n);
            for (j, name) in header.iter().enumerate().skip(2) {
                xs.push(cell(
                    &pos_path,
                    i + 2,
                    name,
                    r.get(j).map_or("", String::as_str),
                )?);
            }
            out.positions_t.push(t);
            out.positions.push(xs);
        }
    }
    if let Some(s) = scenario_of_dir(&run_dir, &summary) {
        let ticks = summary
            .get("ticks")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0);
        let (rho, rho_d) = py.detach(|| density_of(&s, &final_positions, ticks));
        out.grid_x = Grid::new(s.runtime.grid).points();
        out.rho = rho;
        out.rho_d = rho_d;
    }
    // the caller reads summary.json itself (to the last bit)
    out.into_dict(py, Some(&run_dir))
}

/// A sweep file from a dict, TOML text or a path.
fn spec_of(spec: &Bound<'_, PyAny>) -> PyResult<Spec> {
    match given(Some(spec), "spec")? {
        Given::Nothing => Spec::parse("", None).map_err(spec_err),
        Given::File(p) => Spec::load(&p).map_err(spec_err),
        Given::Text(text) => Spec::parse(&text, None).map_err(spec_err),
        Given::Table(t) => {
            let text = toml::to_string(&t)
                .map_err(|e| PyValueError::new_err(format!("sweep spec: {e}")))?;
            Spec::parse(&text, None).map_err(spec_err)
        }
    }
}

/// One column of the sweep's table: numbers, or strings when a value is not a number.
fn column<'py>(py: Python<'py>, values: Vec<String>) -> PyResult<Bound<'py, PyAny>> {
    let nums: Option<Vec<f64>> = values
        .iter()
        .map(|v| parse_angle(v.trim_matches('"')))
        .collect();
    Ok(match nums {
        Some(v) => v.into_pyarray(py).into_any(),
        None => {
            let plain: Vec<String> = values
                .iter()
                .map(|v| v.trim_matches('"').to_string())
                .collect();
            PyList::new(py, plain)?.into_any()
        }
    })
}

/// Runs a sweep in-process on `jobs` threads into `out` (default `runs/sweep-<name>`, as the
/// CLI's), resumable as the CLI's; returns the per-(case, seed) table, the per-case
/// statistics of `summary.csv`, and KL(t) of every run.
#[pyfunction]
#[pyo3(signature = (spec, out=None, jobs=None, force=false, progress=None))]
fn run_sweep<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    out: Option<PathBuf>,
    jobs: Option<i64>,
    force: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = spec_of(spec)?;
    let jobs = match jobs {
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        Some(j) if (1..=256).contains(&j) => j as usize,
        Some(j) => {
            return Err(PyValueError::new_err(format!(
                "jobs = {j}: out of range, allowed 1..=256"
            )))
        }
    };
    let dir = out.unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{}", spec.name)));
    let stop = AtomicBool::new(false);
    let failed: Mutex<Option<PyErr>> = Mutex::new(None);
    let result = py.detach(|| {
        let on_progress = |done: usize, total: usize| {
            if let Some(f) = &progress {
                Python::attach(|py| {
                    if let Err(e) = f.call1(py, (done, total)) {
                        if let Ok(mut slot) = failed.lock() {
                            slot.get_or_insert(e);
                        }
                    }
                });
            }
        };
        let o = sweep::run(
            &spec,
            &dir,
            Runner::InProcess { jobs },
            force,
            &stop,
            &on_progress,
        )?;
        let cases = spec.cases()?;
        let rows = sweep::load_rows(&spec, &cases, &dir);
        anyhow::Ok((o, cases, rows))
    });
    if let Some(e) = failed.into_inner().ok().flatten() {
        return Err(e);
    }
    let (o, cases, rows) = result.map_err(runtime_err)?;
    let d = PyDict::new(py);
    d.set_item("out", dir.display().to_string())?;
    d.set_item("runs", o.runs)?;
    d.set_item("ran", o.ran)?;
    d.set_item("kept", o.kept)?;
    d.set_item("missing", o.missing)?;
    // the per-(case, seed) table, in runs.csv's column order
    let table = PyList::empty(py);
    let push = |name: &str, v: Bound<'py, PyAny>| table.append((name, v));
    push(
        "case",
        rows.iter()
            .map(|r| r.case as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any(),
    )?;
    push(
        "label",
        PyList::new(py, rows.iter().map(|r| r.label.clone()))?.into_any(),
    )?;
    push(
        "seed",
        rows.iter()
            .map(|r| r.seed)
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any(),
    )?;
    for (k, axis) in spec.grid.iter().enumerate() {
        let values = rows
            .iter()
            .map(|r| r.point.get(k).map_or_else(String::new, |p| p.1.clone()))
            .collect();
        push(&axis.key, column(py, values)?)?;
    }
    for m in METRICS {
        let v: Vec<f64> = rows.iter().map(|r| r.metric(m)).collect();
        push(m, v.into_pyarray(py).into_any())?;
    }
    push(
        "wall_s",
        rows.iter()
            .map(|r| r.wall_s)
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any(),
    )?;
    d.set_item("table", table)?;
    // KL(t) of every run (rows in the table's order), on the first run's sample times
    let kl_t: Vec<f64> = rows
        .first()
        .map(|r| r.kl.iter().map(|p| p[0]).collect())
        .unwrap_or_default();
    let kl: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r.kl.iter().map(|p| p[1]).collect())
        .collect();
    d.set_item("kl_t", kl_t.into_pyarray(py))?;
    d.set_item("kl", matrix(py, &kl)?)?;
    // the per-case statistics, as summary.csv has them
    let per_case = PyList::empty(py);
    let present: Vec<&ringswarm::sweep::spec::Case> = cases
        .iter()
        .filter(|c| rows.iter().any(|r| r.case == c.index))
        .collect();
    per_case.append((
        "case",
        present
            .iter()
            .map(|c| c.index as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    ))?;
    per_case.append((
        "label",
        PyList::new(py, present.iter().map(|c| c.label.clone()))?,
    ))?;
    for (k, axis) in spec.grid.iter().enumerate() {
        let values = present
            .iter()
            .map(|c| c.point.get(k).map_or_else(String::new, |p| p.1.clone()))
            .collect();
        per_case.append((axis.key.as_str(), column(py, values)?))?;
    }
    for m in METRICS {
        let st: Vec<Option<sweep::stats::Stats>> = present
            .iter()
            .map(|c| {
                let v: Vec<f64> = rows
                    .iter()
                    .filter(|r| r.case == c.index)
                    .map(|r| r.metric(m))
                    .collect();
                sweep::stats::stats(&v, c.index as u64)
            })
            .collect();
        let get = |f: fn(&sweep::stats::Stats) -> f64| -> Vec<f64> {
            st.iter().map(|s| s.as_ref().map_or(f64::NAN, f)).collect()
        };
        let n: Vec<i64> = st.iter().map(|s| s.map_or(0, |s| s.n as i64)).collect();
        per_case.append((format!("{m}_n"), n.into_pyarray(py)))?;
        per_case.append((format!("{m}_mean"), get(|s| s.mean).into_pyarray(py)))?;
        per_case.append((format!("{m}_sd"), get(|s| s.sd).into_pyarray(py)))?;
        per_case.append((format!("{m}_ci_lo"), get(|s| s.ci_lo).into_pyarray(py)))?;
        per_case.append((format!("{m}_ci_hi"), get(|s| s.ci_hi).into_pyarray(py)))?;
    }
    d.set_item("cases", per_case)?;
    Ok(d)
}

/// The grid's points x_m = −π + m·2π/M, m = 0‥M−1 (the x of `rho` and `rho_d`).
#[pyfunction]
fn grid_points<'py>(py: Python<'py>, m: i64) -> PyResult<Bound<'py, PyArray1<f64>>> {
    if !(2..=1 << 20).contains(&m) {
        return Err(PyValueError::new_err(format!(
            "grid = {m}: out of range, allowed 2..=1048576"
        )));
    }
    Ok(Grid::new(m as usize).points().into_pyarray(py))
}

#[pymodule]
fn _ringswarm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("KEYS", Scenario::KEYS.to_vec())?;
    m.add_function(wrap_pyfunction!(resolve, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(run_sweep, m)?)?;
    m.add_function(wrap_pyfunction!(grid_points, m)?)?;
    Ok(())
}
