//! Unit tests of the scenario schema: defaults, round trips, angles, `--set`, key and range errors.

use std::f64::consts::PI;

use super::*;

/// Dotted paths of the table's leaves (values that are not section tables).
fn collect_leaves(table: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => collect_leaves(sub, &path, out),
            _ => out.push(path),
        }
    }
}

fn sets(items: &[&str]) -> Vec<String> {
    items.iter().map(|s| s.to_string()).collect()
}

fn err_with_sets(items: &[&str]) -> ScenarioError {
    match Scenario::from_sources(None, &sets(items)) {
        Ok(s) => panic!("expected an error for {items:?}, got {s:?}"),
        Err(e) => e,
    }
}

#[test]
fn defaults_validate() {
    let s = Scenario::default();
    s.validate().expect("defaults are valid");
    assert_eq!(s.name, "default");
    assert_eq!(s.swarm.agents, 100);
    assert_eq!(s.control.delta, PI);
    assert_eq!(s.runtime.engine, Engine::Processes);
    assert_eq!(s.w(), 1.0);
    assert!((s.kappa() - 100.0).abs() < 1e-9);
    assert!((s.sensing_radius() - (PI + 0.4)).abs() < 1e-12);
    // Empty document and no sources give the defaults too.
    assert_eq!(Scenario::from_toml_str("").expect("empty"), s);
    assert_eq!(Scenario::from_sources(None, &[]).expect("none"), s);
}

#[test]
fn every_key_is_settable_and_serialized() {
    // the model kernel is written only where it is given (else it follows the plant's)
    let mut s = Scenario::default();
    s.control.model_kernel = ModelKernel::explicit(KernelParams::default());
    let text = s.to_toml_string();
    let table: toml::Table = text.parse().expect("toml");
    let mut leaves = Vec::new();
    collect_leaves(&table, "", &mut leaves);
    let mut got = leaves;
    // written only when set: the positions file and what was read from it
    let unset = ["swarm.file", "swarm.positions", "plant.v_max"];
    let mut want: Vec<String> = Scenario::KEYS
        .iter()
        .filter(|k| !unset.contains(k))
        .map(|s| s.to_string())
        .collect();
    got.sort();
    want.sort();
    assert_eq!(got, want);
}

#[test]
fn round_trip() {
    let mut s = Scenario {
        name: "round-trip".into(),
        ..Scenario::default()
    };
    s.swarm.scale = Scale::MeanField;
    s.plant.dt = 1e-4;
    s.target.kind = TargetKind::MultiVonMises;
    s.target.modes = vec![[-PI / 2.0, 4.0, 1.0], [0.7 * PI, 8.5, 2.0]];
    s.control.delta = 0.1 * PI;
    s.control.ki = 0.1;
    s.control.model_kernel = ModelKernel::explicit(KernelParams { g: 0.9, l: 0.9 });
    s.disturbance.amplitude = 1.5 * PI;
    s.runtime.seed = 12345;
    s.runtime.sync = SyncMode::Free;
    s.runtime.engine = Engine::Processes;
    let text = s.to_toml_string();
    let back = Scenario::from_toml_str(&text).expect("round trip parses");
    assert_eq!(back, s, "{text}");
    let d = Scenario::default();
    assert_eq!(
        Scenario::from_toml_str(&d.to_toml_string()).expect("defaults"),
        d
    );
}

/// f̃ follows f (ARCHITECTURE.md, "The model"): a scenario that changes only the plant's kernel gets a
/// controller that models that kernel; a model parameter given (`--set` or file) wins, one
/// not given stays the plant's; the default writes nothing, so f̃ still follows f read back.
#[test]
fn the_model_kernel_follows_the_plant_unless_given() {
    let plant = ["plant.kernel.g=0.3", "plant.kernel.l=0.7"];
    let s = Scenario::from_sources(None, &sets(&plant)).expect("plant only");
    assert_eq!(s.model_kernel(), KernelParams { g: 0.3, l: 0.7 });
    assert_eq!(s.control.model_kernel, ModelKernel::default());
    // read back from its own TOML (what the coordinator and agent processes get), still f
    let text = s.to_toml_string();
    let back = Scenario::from_toml_str(&text).expect("round trip");
    assert_eq!(back, s, "{text}");
    assert_eq!(back.model_kernel(), KernelParams { g: 0.3, l: 0.7 });

    // one given: that one wins, the other follows the plant
    let mut items = plant.to_vec();
    items.push("control.model_kernel.g=0.9");
    let s = Scenario::from_sources(None, &sets(&items)).expect("g given");
    assert_eq!(s.model_kernel(), KernelParams { g: 0.9, l: 0.7 });
    // both given (the kernel experiments): the plant does not matter
    items.push("control.model_kernel.l=0.1");
    let s = Scenario::from_sources(None, &sets(&items)).expect("both given");
    assert_eq!(s.model_kernel(), KernelParams { g: 0.9, l: 0.1 });
    let back = Scenario::from_toml_str(&s.to_toml_string()).expect("round trip");
    assert_eq!(back.model_kernel(), KernelParams { g: 0.9, l: 0.1 });

    // the same from a file: a model kernel equal to the default is still given
    let s = Scenario::from_toml_str(
        "[plant.kernel]\ng = 0.9\nl = 0.9\n[control.model_kernel]\ng = 0.5\nl = 0.5\n",
    )
    .expect("file");
    assert_eq!(s.model_kernel(), KernelParams { g: 0.5, l: 0.5 });
    assert_eq!(s.plant.kernel, KernelParams { g: 0.9, l: 0.9 });
    let s = Scenario::from_toml_str("[plant.kernel]\ng = 0.9\n").expect("file, plant only");
    assert_eq!(s.model_kernel(), KernelParams { g: 0.9, l: 0.5 });

    // a bad given value names the model's key, a bad plant value the plant's
    assert_rejects(
        &["plant.kernel.g=0.3", "control.model_kernel.l=0"],
        "control.model_kernel.l",
    );
    let msg = err_with_sets(&["plant.kernel.g=11"]).to_string();
    assert!(msg.starts_with("plant.kernel.g"), "{msg}");
    let msg = err_with_sets(&["control.model_kernel.g=\"x\""]).to_string();
    assert!(msg.contains("control.model_kernel.g"), "{msg}");
}

/// `control.integral_limit`: λ in (0, inf], inf (no anti-windup) accepted from `--set` and
/// files and written back; the error names the key and the range.
#[test]
fn the_integral_limit_is_validated() {
    assert_eq!(
        Scenario::default().control.integral_limit,
        DEFAULT_INTEGRAL_LIMIT
    );
    for bad in ["0", "-1", "nan", "-inf"] {
        let set = format!("control.integral_limit={bad}");
        let msg = err_with_sets(&[set.as_str()]).to_string();
        assert!(
            msg.starts_with("control.integral_limit = ") && msg.contains("allowed (0, inf]"),
            "{bad}: {msg}"
        );
    }
    let s = Scenario::from_sources(None, &sets(&["control.integral_limit=0.25"])).expect("0.25");
    assert_eq!(s.control.integral_limit, 0.25);
    let s = Scenario::from_sources(None, &sets(&["control.integral_limit=inf"])).expect("inf");
    assert_eq!(s.control.integral_limit, f64::INFINITY);
    let back = Scenario::from_toml_str(&s.to_toml_string()).expect("round trip");
    assert_eq!(back, s);
    let msg = Scenario::from_toml_str("[control]\nintegral_limit = \"big\"\n")
        .expect_err("a string")
        .to_string();
    assert!(msg.contains("control.integral_limit"), "{msg}");
}

#[test]
fn angle_strings() {
    let cases: &[(&str, f64)] = &[
        ("pi", PI),
        ("-pi", -PI),
        ("0.4pi", 0.4 * PI),
        ("0.4*pi", 0.4 * PI),
        ("3pi/2", 1.5 * PI),
        ("pi/2", PI / 2.0),
        ("1.5 pi", 1.5 * PI),
        ("-3pi/2", -1.5 * PI),
        ("2*pi/3", 2.0 * PI / 3.0),
        ("π", PI),
        ("1.25", 1.25),
    ];
    for &(text, want) in cases {
        let got = parse_angle(text).unwrap_or_else(|| panic!("{text} should parse"));
        assert!((got - want).abs() < 1e-12, "{text}: {got} vs {want}");
    }
    for bad in ["", "pie", "2pi3", "pi/0", "x pi", "pi/", "*pi", "0.4pipi"] {
        assert!(parse_angle(bad).is_none(), "{bad:?} should be rejected");
    }
}

#[test]
fn angle_strings_in_toml() {
    let s = Scenario::from_toml_str(
        "[control]\ndelta = \"0.4pi\"\n[disturbance]\namplitude = \"3pi/2\"\n\
             [target]\nmu = \"pi\"\nomega = 1\n",
    )
    .expect("parses");
    assert!((s.control.delta - 0.4 * PI).abs() < 1e-12);
    assert!((s.disturbance.amplitude - 1.5 * PI).abs() < 1e-12);
    assert!((s.target.mu - PI).abs() < 1e-12);
    assert_eq!(s.target.omega, 1.0);
    // Serialized as plain numbers.
    let text = s.to_toml_string();
    assert!(!text.contains("pi"), "{text}");
}

#[test]
fn bad_angle_names_key_and_forms() {
    let e = Scenario::from_toml_str("[control]\ndelta = \"half pi\"\n").expect_err("bad");
    let msg = e.to_string();
    assert!(msg.contains("control.delta"), "{msg}");
    assert!(msg.contains("0.4pi"), "{msg}");
    let e = err_with_sets(&["target.modes=[[\"bogus\", 4, 1]]"]);
    let msg = e.to_string();
    assert!(msg.contains("target.modes"), "{msg}");
    assert!(msg.contains("mu"), "{msg}");
}

#[test]
fn set_overrides() {
    let s = Scenario::from_sources(
        None,
        &sets(&[
            "plant.dt=1e-4",
            "control.kp=100",
            "swarm.agents=250",
            "target.kind=moving",
            "control.delta=0.4pi",
            "swarm.scale=\"mean-field\"",
            "runtime.sync=free",
            "name=my-case",
            "control.model_kernel.g=0.9",
        ]),
    )
    .expect("overrides apply");
    assert_eq!(s.plant.dt, 1e-4);
    assert_eq!(s.control.kp, 100.0);
    assert_eq!(s.swarm.agents, 250);
    assert_eq!(s.target.kind, TargetKind::Moving);
    assert!((s.control.delta - 0.4 * PI).abs() < 1e-12);
    assert_eq!(s.swarm.scale, Scale::MeanField);
    assert_eq!(s.runtime.sync, SyncMode::Free);
    assert_eq!(s.name, "my-case");
    assert_eq!(s.control.model_kernel.g, Some(0.9));
    assert_eq!(s.control.model_kernel.l, None);
    assert_eq!(s.model_kernel(), KernelParams { g: 0.9, l: 0.5 });
    assert!((s.w() - 1.0 / 250.0).abs() < 1e-15);

    let s = Scenario::from_sources(
        None,
        &sets(&[
            "target.kind=multi-von-mises",
            "target.modes=[[0,4,1],[3,4,1],[\"-pi/2\", 2.5, 0.5]]",
        ]),
    )
    .expect("modes");
    assert_eq!(
        s.target.modes,
        vec![[0.0, 4.0, 1.0], [3.0, 4.0, 1.0], [-PI / 2.0, 2.5, 0.5]]
    );
}

#[test]
fn set_overrides_file_in_order() {
    let dir = std::env::temp_dir().join(format!("ringswarm-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let path = dir.join("case.toml");
    std::fs::write(
        &path,
        "name = \"file\"\n[control]\nkp = 100\ndelta = \"0.1pi\"\n",
    )
    .expect("write");
    let loaded = Scenario::load(&path).expect("load");
    assert_eq!(loaded.control.kp, 100.0);
    assert_eq!(loaded.name, "file");
    let s = Scenario::from_sources(Some(&path), &sets(&["control.kp=1000", "control.kp=10"]))
        .expect("file + sets");
    assert_eq!(s.control.kp, 10.0);
    assert!((s.control.delta - 0.1 * PI).abs() < 1e-12);

    // I/O and parse errors name the file.
    let missing = dir.join("missing.toml");
    let e = Scenario::load(&missing).expect_err("missing");
    assert!(matches!(e, ScenarioError::Io { .. }));
    assert!(e.to_string().contains("missing.toml"), "{e}");
    std::fs::write(&path, "[control\nkp = 1\n").expect("write");
    let e = Scenario::load(&path).expect_err("syntax");
    assert!(matches!(e, ScenarioError::Parse { .. }));
    assert!(e.to_string().contains("case.toml"), "{e}");
    assert!(e.to_string().contains("line 1"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_key_in_set() {
    let e = err_with_sets(&["control.kq=1"]);
    match &e {
        ScenarioError::UnknownKey { key, allowed } => {
            assert_eq!(key, "control.kq");
            assert!(allowed.contains("control.kp"));
        }
        other => panic!("wrong error {other:?}"),
    }
    assert!(e.to_string().contains("control.kq"));
    let e = err_with_sets(&["control=1"]);
    assert!(matches!(e, ScenarioError::UnknownKey { .. }), "{e:?}");
    let e = err_with_sets(&["control.kp"]);
    assert!(matches!(e, ScenarioError::Invalid { .. }), "{e:?}");
}

#[test]
fn unknown_key_in_file() {
    for (text, key) in [
        ("[control]\nkp = 10\ngain = 3\n", "control.gain"),
        ("[plant.kernel]\ng = 0.5\nh = 1\n", "plant.kernel.h"),
        ("[bogus]\nx = 1\n", "bogus"),
        ("title = \"x\"\n", "title"),
    ] {
        let e = Scenario::from_toml_str(text).expect_err(text);
        match &e {
            ScenarioError::UnknownKey { key: k, .. } => assert_eq!(k, key),
            other => panic!("wrong error {other:?}"),
        }
        assert!(e.to_string().contains(key), "{e}");
    }
}

#[test]
fn type_errors_name_the_key() {
    let e = err_with_sets(&["control.kp=fast"]);
    assert!(matches!(e, ScenarioError::Invalid { .. }), "{e:?}");
    assert!(e.to_string().contains("control.kp"), "{e}");
    let e = err_with_sets(&["target.kind=gaussian"]);
    assert!(e.to_string().contains("target.kind"), "{e}");
    assert!(e.to_string().contains("von-mises"), "{e}");
    let e = Scenario::from_toml_str("[plant]\nkernel = 3\n").expect_err("kernel");
    assert!(e.to_string().contains("plant.kernel"), "{e}");
    let e = err_with_sets(&["swarm.agents=-5"]);
    assert!(e.to_string().contains("swarm.agents"), "{e}");
    let e = err_with_sets(&["target.modes=[[0, 4]]"]);
    assert!(e.to_string().contains("target.modes"), "{e}");
}

fn assert_rejects(items: &[&str], key: &str) {
    let e = err_with_sets(items);
    let msg = e.to_string();
    assert!(msg.contains(key), "{items:?}: {msg}");
    assert!(msg.contains("allowed"), "{items:?}: {msg}");
}

#[test]
fn out_of_range_values() {
    let e = err_with_sets(&["control.kp=-1"]);
    assert_eq!(
        e.to_string(),
        "control.kp = -1: out of range, allowed (0, inf) and plant.dt*control.kp < 2 \
             (plant.dt = 0.001, so control.kp < 2000)"
    );
    let e = err_with_sets(&["control.kp=2000"]);
    let msg = e.to_string();
    assert!(
        msg.contains("control.kp") && msg.contains("plant.dt"),
        "{msg}"
    );
    assert_rejects(&["plant.dt=0.01", "control.kp=250"], "control.kp");
    assert!(Scenario::from_sources(None, &sets(&["plant.dt=0.01", "control.kp=150"])).is_ok());
    assert_rejects(&["control.sensing_margin=-1"], "control.sensing_margin");
    assert_rejects(&["swarm.agents=0"], "swarm.agents");
    assert_rejects(&["swarm.agents=10001"], "swarm.agents");
    assert_rejects(&["control.delta=4"], "control.delta");
    assert_rejects(&["control.delta=0"], "control.delta");
    assert_rejects(&["control.sigma=nan"], "control.sigma");
    assert_rejects(&["control.sigma=0.01"], "control.sigma");
    assert_rejects(&["plant.dt=0"], "plant.dt");
    // 6e12 ticks: refused before anything is sized from it
    assert_rejects(&["plant.dt=1e-12"], "plant.dt");
    assert!(Scenario::from_sources(None, &sets(&["plant.t_final=1e5"])).is_ok());
    assert_rejects(&["plant.t_final=inf"], "plant.t_final");
    assert_rejects(&["plant.kernel.l=0"], "plant.kernel.l");
    assert_rejects(&["control.model_kernel.g=11"], "control.model_kernel.g");
    assert_rejects(&["target.mu=nan"], "target.mu");
    assert_rejects(&["target.k=701"], "target.k");
    assert_rejects(&["target.omega=1001"], "target.omega");
    assert_rejects(&["control.ki=-0.1"], "control.ki");
    assert_rejects(&["disturbance.amplitude=-inf"], "disturbance.amplitude");
    assert_rejects(&["disturbance.t_on=-1"], "disturbance.t_on");
    assert_rejects(&["runtime.grid=8"], "runtime.grid");
    assert_rejects(&["runtime.rate_hz=0"], "runtime.rate_hz");
    assert_rejects(&["network.delay=10001"], "network.delay");
    assert_rejects(&["network.jitter=1001"], "network.jitter");
    assert_rejects(&["network.loss=1"], "network.loss");
    assert_rejects(&["network.loss=-0.1"], "network.loss");
    assert_rejects(&["network.fields_delay=10001"], "network.fields_delay");
    assert!(Scenario::from_sources(
        None,
        &sets(&["network.delay=5", "network.jitter=2", "network.loss=0.3"])
    )
    .is_ok());
    assert_rejects(&["target.modes=[[0, 4, 0]]"], "target.modes[0].weight");
    assert_rejects(&["target.modes=[[0, -1, 1]]"], "target.modes[0].k");
    let e = err_with_sets(&["target.kind=multi-von-mises"]);
    assert!(e.to_string().contains("target.modes"), "{e}");
    let e = err_with_sets(&["name=\"\""]);
    assert!(e.to_string().contains("name"), "{e}");
    let mut s = Scenario::default();
    s.runtime.seed = u64::MAX;
    assert!(s.validate().is_err());
}

#[test]
fn errors_inside_modes_name_the_entry_and_slot() {
    for (set, key) in [
        ("target.modes=[[0,4,1],[0,\"x\",1]]", "target.modes[1].k"),
        (
            "target.modes=[[0,4,1],[0,4,true]]",
            "target.modes[1].weight",
        ),
        ("target.modes=[[\"pie\",4,1]]", "target.modes[0].mu"),
        ("target.modes=[[0,4,1],[0,4]]", "target.modes[1]"),
        ("target.modes=[[0,4,1,1]]", "target.modes[0]"),
        ("target.modes=7", "target.modes"),
    ] {
        match err_with_sets(&[set]) {
            ScenarioError::Invalid { key: k, .. } => assert_eq!(k, key, "{set}"),
            other => panic!("{set}: wrong error {other:?}"),
        }
    }
}

#[test]
fn unknown_keys_and_type_errors_in_every_section() {
    // deny_unknown_fields on each section, the dotted path from serde_path_to_error
    for (text, key) in [
        ("[network]\nbogus = 1\n", "network.bogus"),
        ("[control.model_kernel]\nm = 1\n", "control.model_kernel.m"),
        ("[runtime]\ngrid = 1\nspeed = 2\n", "runtime.speed"),
    ] {
        match Scenario::from_toml_str(text).expect_err(text) {
            ScenarioError::UnknownKey { key: k, allowed } => {
                assert_eq!(k, key);
                assert!(allowed.contains("network.fields_delay"), "{allowed}");
            }
            other => panic!("{text}: wrong error {other:?}"),
        }
    }
    let e = Scenario::from_toml_str("[network]\nloss = \"x\"\n").expect_err("type");
    assert_eq!(
        e.to_string(),
        "network.loss: invalid type: string \"x\", expected f64"
    );
}

#[test]
fn angle_newtype_reads_numbers_and_strings_writes_numbers() {
    #[derive(Debug, Deserialize, Serialize)]
    struct W {
        a: Angle,
    }
    let w: W = toml::from_str("a = \"-pi/2\"").expect("string");
    assert!((w.a.0 + PI / 2.0).abs() < 1e-15);
    let w: W = toml::from_str("a = 2").expect("integer");
    assert_eq!(w.a, Angle(2.0));
    assert_eq!(toml::to_string(&w).expect("ser").trim(), "a = 2.0");
    assert!(toml::from_str::<W>("a = \"2pi3\"").is_err());
    assert!(toml::from_str::<W>("a = true").is_err());
}

#[test]
fn enums_display_kebab_case() {
    assert_eq!(Scale::MeanField.to_string(), "mean-field");
    assert_eq!(TargetKind::MultiVonMises.to_string(), "multi-von-mises");
    assert_eq!(ControllerKind::PaperGrid.to_string(), "paper-grid");
    assert_eq!(MassCoordinate::Oracle.to_string(), "oracle");
    assert_eq!(CutKind::TargetMin.to_string(), "target-min");
    assert_eq!(Engine::Inprocess.to_string(), "inprocess");
    assert_eq!(SyncMode::Lockstep.to_string(), "lockstep");
    for k in TargetKind::ALL {
        assert_eq!(k.to_string().parse::<TargetKind>(), Ok(*k));
    }
    assert!("nope".parse::<Engine>().is_err());
}

#[test]
fn scheduling_keys_are_validated() {
    assert_rejects(&["runtime.agent_nice=20"], "runtime.agent_nice");
    let msg = err_with_sets(&["runtime.wakeup=futex"]).to_string();
    assert!(
        msg.contains("runtime.wakeup") && msg.contains("`shm`"),
        "{msg}"
    );
    let msg = err_with_sets(&["runtime.wakeup=shm", "runtime.transport=uds"]).to_string();
    assert!(
        msg.contains("runtime.wakeup") && msg.contains("uds"),
        "{msg}"
    );
    let msg = err_with_sets(&["runtime.world_sched=rt"]).to_string();
    assert!(
        msg.contains("runtime.world_sched") && msg.contains("`fifo`"),
        "{msg}"
    );
    let sets = [
        "runtime.agent_nice=0".to_string(),
        "runtime.world_sched=fifo".to_string(),
    ];
    let s = Scenario::from_sources(None, &sets).expect("valid");
    assert_eq!(s.runtime.agent_nice, 0);
    assert_eq!(s.runtime.world_sched, WorldSched::Fifo);
    assert_eq!(s.runtime.wakeup, Wakeup::Socket);
}

#[test]
fn sectors_are_chosen_from_n_and_r_s_unless_given() {
    let s = |items: &[&str]| Scenario::from_sources(None, &sets(items)).expect("valid");
    // Δ = 0.1π, m·σ = 0.4: r_s ≈ 0.71 allows 8 sectors; 300 agents fill only one
    let small = s(&["control.delta=0.1pi", "swarm.agents=300"]);
    assert_eq!(small.runtime.sectors, 0);
    assert_eq!(small.sectors().count(), 1);
    assert_eq!(small.agent_config().sectors, 1);
    let large = s(&["control.delta=0.1pi", "swarm.agents=5000"]);
    assert_eq!(large.sectors().count(), 8);
    // given: exactly that many, into the agents' blob too
    let forced = s(&["control.delta=0.1pi", "swarm.agents=4", "runtime.sectors=8"]);
    assert_eq!(forced.sectors().count(), 8);
    assert_eq!(forced.agent_config().sectors, 8);
    assert!(forced.agent_config().validate().is_ok());
    // narrower than r_s: refused, naming the key and the most the radius allows
    let msg = err_with_sets(&["control.delta=0.1pi", "runtime.sectors=9"]).to_string();
    assert!(
        msg.contains("runtime.sectors") && msg.contains("1..=8"),
        "{msg}"
    );
    let msg = err_with_sets(&["runtime.sectors=2"]).to_string(); // Δ = π: one sector only
    assert!(
        msg.contains("runtime.sectors") && msg.contains("1..=1"),
        "{msg}"
    );
    // a blob whose count the agent's radius does not allow is refused too
    let mut c = forced.agent_config();
    c.sectors = 9;
    assert!(c
        .validate()
        .expect_err("too many")
        .to_string()
        .contains("runtime.sectors"));
}

#[test]
fn initial_layouts_are_keys_and_reproducible() {
    let s = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|x| x.to_string()).collect();
        Scenario::from_sources(None, &sets).expect("valid")
    };
    let even = s(&["swarm.agents=10"]);
    assert_eq!(even.swarm.initial, InitialKind::Even);
    assert_eq!(
        even.initial_positions(),
        ringswarm_model::ring::evenly_spaced(10)
    );
    let a = s(&[
        "swarm.agents=10",
        "swarm.initial=random-uniform",
        "runtime.seed=3",
    ]);
    let b = s(&[
        "swarm.agents=10",
        "swarm.initial=random-uniform",
        "runtime.seed=4",
    ]);
    assert_ne!(a.initial_positions(), b.initial_positions());
    // the resolved scenario, written and read back, starts the same swarm
    let back = Scenario::from_toml_str(&a.to_toml_string()).expect("round trip");
    assert_eq!(back.initial_positions(), a.initial_positions());
    let c = s(&[
        "swarm.initial=clustered",
        "swarm.cluster_mu=0.5pi",
        "swarm.cluster_k=8",
    ]);
    assert_eq!(c.swarm.cluster_mu, std::f64::consts::FRAC_PI_2);
    assert_rejects(&["swarm.jitter=1.5"], "swarm.jitter");
    assert_rejects(&["swarm.cluster_k=-1"], "swarm.cluster_k");
    let e = err_with_sets(&["swarm.initial=spiral"]).to_string();
    assert!(
        e.contains("swarm.initial") && e.contains("random-uniform"),
        "{e}"
    );
    let e = err_with_sets(&["swarm.positions=[0.1, 0.2]"]).to_string();
    assert!(
        e.contains("swarm.positions") && e.contains("\"file\""),
        "{e}"
    );
}

#[test]
fn a_positions_file_is_read_into_the_resolved_scenario() {
    let dir = std::env::temp_dir().join(format!("ringswarm-layout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::write(
        dir.join("xs.csv"),
        "id,x\n0,0.5\n1,-1.25\n# a comment\n\n2,3.0\n",
    )
    .expect("csv");
    let file = dir.join("sc.toml");
    std::fs::write(
        &file,
        "[swarm]\nagents = 3\ninitial = \"file\"\nfile = \"xs.csv\"\n",
    )
    .expect("toml");
    let s = Scenario::load(&file).expect("valid");
    assert_eq!(s.swarm.positions, vec![0.5, -1.25, 3.0]);
    assert_eq!(s.initial_positions(), vec![0.5, -1.25, 3.0]);
    let back = Scenario::from_toml_str(&s.to_toml_string()).expect("round trip");
    assert_eq!(back.swarm.positions, s.swarm.positions);
    // one short: the error names the key and the count
    std::fs::write(dir.join("xs.csv"), "0.5\n1.0\n").expect("csv");
    let e = Scenario::load(&file)
        .expect_err("two for three")
        .to_string();
    assert!(
        e.contains("swarm.positions") && e.contains("2 positions"),
        "{e}"
    );
    std::fs::write(dir.join("xs.csv"), "0.5\nabc\n1\n").expect("csv");
    let e = Scenario::load(&file).expect_err("garbage").to_string();
    assert!(e.contains("swarm.file") && e.contains(":2:"), "{e}");
    std::fs::remove_file(dir.join("xs.csv")).expect("rm");
    let e = Scenario::load(&file).expect_err("missing").to_string();
    assert!(e.contains("xs.csv"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
