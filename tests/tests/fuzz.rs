//! Property tests on every decoder and parser that takes input from a user or another process:
//! whatever comes in, they return a value or an error, never panic, and a value they accept is
//! within its documented range. Each property runs `CASES` random inputs per `cargo test` (new
//! ones every run; no failure file is persisted, a failure prints its minimal input).
use proptest::prelude::*;
use ringswarm::fault::FaultSpec;
use ringswarm_agent::sensing::Sensor;
use ringswarm_proto::config::AgentConfig;
use ringswarm_proto::msg::{MissionFields, SectorEntry};
use ringswarm_proto::scenario::Scenario;
use std::f64::consts::PI;

const CASES: u32 = 5000;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: CASES,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Keys, some valid, some not, and values of every shape.
fn set_strategy() -> impl Strategy<Value = String> {
    let key = prop_oneof![
        proptest::sample::select(Scenario::KEYS.to_vec()).prop_map(str::to_string),
        "[a-z_.]{0,20}",
    ];
    let value = prop_oneof![
        any::<f64>().prop_map(|v| v.to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        "[-+0-9.eEpi/\"\\[\\], a-z]{0,16}",
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("\"0.4pi\"".to_string()),
        Just("[[0, 4, 1]]".to_string()),
    ];
    (key, value).prop_map(|(k, v)| format!("{k}={v}"))
}

proptest! {
    #![proptest_config(config())]

    /// `--set` and scenario files: an accepted scenario is valid (validation is idempotent).
    #[test]
    fn scenario_overrides_never_panic(sets in proptest::collection::vec(set_strategy(), 0..4)) {
        if let Ok(s) = Scenario::from_sources(None, &sets) {
            prop_assert!(s.validate().is_ok());
            prop_assert!(s.plant.dt > 0.0 && s.plant.t_final / s.plant.dt <= 1e8 + 1.0);
            prop_assert!(s.control.kp * s.plant.dt < 2.0);
        }
    }

    /// Arbitrary TOML text.
    #[test]
    fn scenario_text_never_panics(text in "[\\[\\]a-z_.=\"0-9 \\n-]{0,120}") {
        let _ = Scenario::from_toml_str(&text);
    }

    /// The fault grammar, then the plan against a scenario.
    #[test]
    fn fault_specs_never_panic(spec in "[a-z:=@.0-9-]{0,30}", n in 1usize..200, t in 0.1f64..10.0) {
        if let Ok(f) = spec.parse::<FaultSpec>() {
            let _ = ringswarm::fault::plan(&[f], n, t, 7);
        }
    }

    /// Well-formed-looking fault specs (so the checks, not only the lexer, are exercised).
    #[test]
    fn plausible_fault_specs_never_panic(
        action in proptest::sample::select(vec!["kill", "stop", "restart", "explode"]),
        target in prop_oneof![
            (0u64..300).prop_map(|i| format!("agent={i}")),
            (0u64..300).prop_map(|c| format!("agents={c}")),
            Just("coordinator".to_string()),
        ],
        at in -1.0f64..12.0,
        until in proptest::option::of(-1.0f64..12.0),
    ) {
        let text = match until {
            Some(u) => format!("{action}:{target}@{at}..{u}"),
            None => format!("{action}:{target}@{at}"),
        };
        if let Ok(f) = text.parse::<FaultSpec>() {
            if let Ok(p) = ringswarm::fault::plan(&[f], 100, 6.0, 1) {
                prop_assert!(!p.is_empty());
            }
        }
    }

    /// The mission-parameter blob as it arrives (any bytes).
    #[test]
    fn parameter_blobs_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        // decodes and validates, or refuses: never a panic, never an unchecked value
        if let Ok(c) = AgentConfig::decode(&bytes) {
            prop_assert!(c.validate().is_ok());
            let _ = ringswarm_agent::agent::Agent::new(&c, 0, 0.0, 0);
        }
    }

    /// uds frames, as bodies and as a byte stream cut anywhere.
    #[test]
    fn frames_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512), cut in 0usize..512) {
        let _ = ringswarm_proto::frame::decode(&bytes);
        let mut buf = ringswarm_proto::frame::FrameBuf::new();
        let cut = cut.min(bytes.len());
        for part in [&bytes[..cut], &bytes[cut..]] {
            let spare = buf.spare();
            let n = part.len().min(spare.len());
            spare[..n].copy_from_slice(&part[..n]);
            buf.filled(n);
            while let Ok(Some(_)) = buf.next_frame() {}
        }
    }

    /// Mission fields: an accepted sample has the grid's size, finite values, a cut on the ring.
    #[test]
    fn fields_validation_is_sound(
        vd in proptest::collection::vec(any::<f64>(), 0..20),
        x_c in any::<f64>(),
        version in any::<u64>(),
        applied in proptest::option::of(any::<u64>()),
    ) {
        let g = vd.len();
        let f = MissionFields {
            version,
            x_c,
            vd: vd.clone(),
            fhat_rhod: vd.clone(),
            pd: vd.clone(),
            jd: vd,
            ..Default::default()
        };
        if f.validate(g, applied).is_ok() {
            prop_assert!(f.vd.iter().all(|v| v.is_finite()));
            prop_assert!((-PI..PI).contains(&f.x_c));
            prop_assert!(applied.is_none_or(|a| version > a));
        }
    }

    /// Sector entries (and their world velocity) through the sensor: whatever the world sends,
    /// the neighbourhood holds only sound entries within r_s, and the own entry is sound.
    #[test]
    fn sensed_entries_are_sound(
        raw in proptest::collection::vec((0u32..12, any::<f64>(), any::<i64>(), any::<f64>()), 0..40),
        x_i in -PI..PI,
        radius in 0.01f64..3.5,
    ) {
        let entries: Vec<SectorEntry> = raw
            .iter()
            .map(|&(id, x, mass, v)| SectorEntry { id, flags: 0, x, mass, v_world: v })
            .collect();
        let mut s = Sensor::new(0, radius, 10);
        if let Some(own) = s.own(&entries) {
            prop_assert!(own.v_world.is_finite() && own.x.is_finite());
        }
        let n = s.neighbours(x_i, &entries);
        for nb in n.iter() {
            prop_assert!(nb.id != 0);
            prop_assert!(nb.d.abs() <= radius);
            prop_assert!((-PI..PI).contains(&nb.x));
            prop_assert!((0..=10).contains(&nb.mass));
        }
        // the relay's answer stays on the swarm whatever the neighbours claim
        let m = ringswarm_agent::mass::relay(i64::MAX, x_i, 0.5, 10, &n);
        prop_assert!((0..10).contains(&m));
    }
}
