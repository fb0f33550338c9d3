//! Faults with real processes and real signals (ARCHITECTURE.md, "Faults and recovery"): one test per fault kind,
//! each asserting what the coordinator noticed, what the swarm did after, and that the run left
//! no process and no iceoryx2 file behind; plus a soak test with 20 random faults.
use ringswarm::engine::run_inprocess;
use ringswarm::fault::{random_specs, FaultSpec};
use ringswarm::report::RunRecord;
use ringswarm_launch::processes::{run_processes_with, Binaries};
use ringswarm_proto::scenario::Scenario;
use ringswarm_transport::iox::RunNamespace;
use std::path::PathBuf;

fn scenario(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::from_sources(None, &sets).expect("scenario")
}

fn out_dir(name: &str) -> PathBuf {
    ringswarm_tests::fresh_dir("faults", name)
}

fn run(s: &Scenario, faults: &[&str], name: &str) -> RunRecord {
    let specs: Vec<FaultSpec> = faults.iter().map(|f| f.parse().expect("spec")).collect();
    let bins = Binaries::locate().expect("binaries built (cargo build --release)");
    let out = out_dir(name);
    let rec = run_processes_with(s, &out, &bins, &specs, &mut |_| {}).expect("run");
    // nothing lost: the outputs are written whatever happened
    ringswarm::output::write_run(&out, &rec, s.runtime.grid).expect("outputs");
    for f in ["summary.json", "timeseries.csv", "kl.png", "kl.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert_clean(&rec.summary.run_id);
    let _ = std::fs::remove_dir_all(&out);
    rec
}

/// No iceoryx2 file of the run and no process naming it is left.
fn assert_clean(run_id: &str) {
    let ns = RunNamespace::new(run_id).expect("ns");
    assert!(ns.leftovers().is_empty(), "leftovers: {:?}", ns.leftovers());
    let mut alive = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains("ringswarm-") && cmd.contains(&format!("--run {run_id} ")) {
            alive.push(cmd);
        }
    }
    assert!(alive.is_empty(), "processes left: {alive:?}");
}

/// max |x_a − x_b| (wrapped) over agents, in id order.
fn max_dx(a: &[(u32, f64)], b: &[(u32, f64)]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| ringswarm_model::ring::wrap(a.1 - b.1).abs())
        .fold(0.0, f64::max)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// Item 2: SIGKILL of 8 of 40 agents at t = 2, with limited sensing (Δ = 0.2π, K_p = 100) so
/// the relay's mass coordinates are at stake: with Δ = π every agent sees the cut and counts
/// directly. The coordinator notices at that tick's deadline, N_live drops to 32 (ρ^d
/// rescaled), the relay repairs the mass coordinates, and the survivors re-converge. Bound: with
/// σ = 0.1 the KDE of fewer agents is rougher, so the floor a converged swarm reaches rises as N
/// falls (measured: 0.0159 for 40 agents, 0.0199 for 32 at t = 4). The survivors start from a
/// swarm that matched the old target, so by t = 4 they must be within 20 % of what a fault-free
/// 32-agent swarm reaches (measured in-process, the oracle); measured: equal to 3 digits.
#[test]
fn agent_death_is_detected_rescaled_and_survivors_reconverge() {
    let law = ["control.kp=100", "control.delta=0.2pi"];
    let s = scenario(&["swarm.agents=40", "plant.t_final=4", law[0], law[1]]);
    let rec = run(&s, &["kill:agents=8@2.0"], "death");
    let sm = &rec.summary;
    assert!(sm.complete);
    let f = &sm.faults[0];
    assert_eq!(f.applied_at, Some(2.0));
    assert_eq!(f.effect.agents.len(), 8);
    assert_eq!(f.effect.detected_as, "dead");
    assert!(close(f.effect.detected_at.expect("detected"), 2.0, 1e-9));
    let ms = f.effect.detection_ms.expect("ms");
    // one deadline (runtime.deadline_ms = 200) plus the liveness check
    assert!((150.0..2000.0).contains(&ms), "detection took {ms} ms");
    assert_eq!(f.effect.live_after, Some(32));
    assert_eq!(sm.agents_live, 32);
    assert_eq!(sm.final_positions.len(), 32);
    for o in &rec.timeseries {
        assert_eq!(
            o.n_live,
            if o.t <= 2.0 + 1e-9 { 40 } else { 32 },
            "t={}",
            o.t
        );
    }
    let s32 = scenario(&["swarm.agents=32", "plant.t_final=4", law[0], law[1]]);
    let clean = run_inprocess(&s32, &mut |_| {})
        .expect("clean")
        .summary
        .final_kl;
    let after = sm.final_kl;
    assert!(
        after < 1.2 * clean,
        "KL {after} vs a clean 32-agent swarm {clean}"
    );
    assert!(f.effect.kl_peak.expect("peak") > f.effect.kl_before.expect("before"));
    assert!(f.effect.reconverged_at.is_some());
    // the survivors' counts were wrong right after the deaths, and the relay repaired them
    assert!(f.effect.mass_err_peak > 0, "{:?}", f.effect);
    let repaired = f.effect.mass_repaired_at.expect("repaired");
    assert!(
        repaired <= 2.5,
        "mass coordinates repaired only at t = {repaired}"
    );
    assert_eq!(rec.timeseries.last().map(|o| o.mass_err_window), Some(0));
}

/// Item 3: SIGSTOP of one agent for half a time unit. Lock-step goes on after one deadline with
/// its stale state (≈ 500 stale agent-ticks); SIGCONT brings it back; nothing deadlocks.
#[test]
fn straggler_is_reused_then_rejoins() {
    let s = scenario(&["swarm.agents=20", "plant.t_final=2"]);
    let t0 = std::time::Instant::now();
    let rec = run(&s, &["stop:agent=3@0.5..1.0"], "straggler");
    let sm = &rec.summary;
    assert!(sm.complete);
    assert!(t0.elapsed().as_secs() < 60, "took {:?}", t0.elapsed());
    let e = &sm.faults[0].effect;
    assert_eq!(e.detected_as, "straggler");
    assert_eq!(e.live_after, Some(20));
    assert!(close(e.detected_at.expect("detected"), 0.5, 1e-9));
    assert!(close(e.rejoined_at.expect("rejoined"), 1.0, 0.01), "{e:?}");
    assert!(
        (450..=560).contains(&sm.stale_agent_ticks),
        "stale agent-ticks {}",
        sm.stale_agent_ticks
    );
    assert_eq!(sm.agents_live, 20);
}

/// Item 4: a restarted agent (its process lost everything; it takes its position from the
/// world's snapshot and re-estimates its mass coordinate from its neighbours), and 4 agents
/// that join at t = 1.
#[test]
fn restart_and_late_join_rejoin_the_swarm() {
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=2.5",
        "swarm.late_join=4",
        "swarm.late_join_at=1.0",
    ]);
    let rec = run(&s, &["restart:agent=5@0.5"], "restart");
    let sm = &rec.summary;
    assert!(sm.complete);
    let e = &sm.faults[0].effect;
    // a new process for id 5 is alive by the deadline (or even answered within it)
    assert!(
        matches!(e.detected_as.as_str(), "restarted" | "none"),
        "{e:?}"
    );
    let back = e.rejoined_at.expect("rejoined");
    assert!((0.5..0.6).contains(&back), "rejoined at {back}");
    for o in &rec.timeseries {
        let want = if o.t <= 1.0 + 1e-9 { 16 } else { 20 };
        assert_eq!(o.n_live, want, "t={}", o.t);
    }
    assert_eq!(sm.agents_live, 20);
    // the joiners' guesses and the restarted agent's estimate are repaired by the relay
    assert_eq!(rec.timeseries.last().map(|o| o.mass_err), Some(0));
    assert!(sm.final_kl < 0.1, "final KL {}", sm.final_kl);
}

/// Item 5: SIGKILL of the coordinator at t = 1 and a new one 0.2 time units (0.2 s) later. The
/// agents hold; the new coordinator resumes from their latest samples at the same tick; lock-step
/// time did not move while nobody kept it, so the run ends exactly where the in-process oracle
/// does.
#[test]
fn coordinator_restart_resumes_where_it_died() {
    // a deadline no loaded machine misses: an agent marked a straggler (its last state reused
    // for a tick) would move the run off the oracle for a reason that is not the restart
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=2",
        "runtime.deadline_ms=2000",
    ]);
    let rec = run(&s, &["kill:coordinator@1.0..1.2"], "coord-restart");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    let e = &sm.faults[0].effect;
    assert_eq!(e.detected_as, "resumed");
    assert!(close(e.detected_at.expect("resumed"), 1.0, 1e-9));
    let oracle = run_inprocess(&s, &mut |_| {}).expect("oracle");
    assert_eq!(sm.final_positions.len(), 20);
    let dx = max_dx(&sm.final_positions, &oracle.summary.final_positions);
    assert!(
        dx < 1e-9,
        "max |dx| = {dx}; stale agent-ticks {}, fields behind {}, sectors missing {}, faults {:?}",
        sm.stale_agent_ticks,
        sm.fields_behind,
        sm.sectors_missing,
        sm.faults
    );
}

/// `runtime.wakeup = "shm"` (the futex page instead of the event services) keeps what
/// lock-step needs: a SIGKILLed agent is found dead, a SIGSTOPped one is named a straggler and
/// rejoins, and a restarted coordinator resumes on the same page to the oracle; each run leaves
/// nothing (`run` checks).
#[test]
fn the_shm_wakeup_detects_death_stragglers_and_resumes() {
    let shm = "runtime.wakeup=shm";
    let s = scenario(&["swarm.agents=20", "plant.t_final=1.5", shm]);
    let rec = run(&s, &["kill:agents=4@0.5"], "shm-death");
    let e = &rec.summary.faults[0].effect;
    assert!(rec.summary.complete);
    assert_eq!(e.detected_as, "dead", "{e:?}");
    assert_eq!(e.live_after, Some(16));
    let ms = e.detection_ms.expect("ms");
    assert!((150.0..2000.0).contains(&ms), "detection took {ms} ms");

    let rec = run(&s, &["stop:agent=3@0.5..1.0"], "shm-straggler");
    let sm = &rec.summary;
    let e = &sm.faults[0].effect;
    assert!(sm.complete);
    assert_eq!(e.detected_as, "straggler", "{e:?}");
    assert!(close(e.detected_at.expect("detected"), 0.5, 1e-9));
    assert!(close(e.rejoined_at.expect("rejoined"), 1.0, 0.01), "{e:?}");
    assert!(
        (450..=560).contains(&sm.stale_agent_ticks),
        "stale agent-ticks {}",
        sm.stale_agent_ticks
    );

    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=1.5",
        "runtime.deadline_ms=2000",
        shm,
    ]);
    let rec = run(&s, &["kill:coordinator@0.7..0.9"], "shm-coord-restart");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    assert_eq!(sm.faults[0].effect.detected_as, "resumed");
    let oracle = run_inprocess(&s, &mut |_| {}).expect("oracle");
    let dx = max_dx(&sm.final_positions, &oracle.summary.final_positions);
    assert!(dx < 1e-9, "max |dx| = {dx}; faults {:?}", sm.faults);
}

/// Item 5, SIGSTOP variant: nobody can notice a frozen coordinator but the agents, who hold;
/// after SIGCONT the lock-step goes on from the same tick, so the run equals the oracle.
#[test]
fn a_stopped_coordinator_is_held_and_lock_step_resumes_exactly() {
    // as above: no straggler for a reason other than the stop
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=2",
        "runtime.deadline_ms=2000",
    ]);
    let rec = run(&s, &["stop:coordinator@0.5..0.8"], "coord-stop");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    assert_eq!(sm.faults[0].effect.detected_as, "held");
    let oracle = run_inprocess(&s, &mut |_| {}).expect("oracle");
    let dx = max_dx(&sm.final_positions, &oracle.summary.final_positions);
    assert!(
        dx < 1e-9,
        "max |dx| = {dx}; stale agent-ticks {}, fields behind {}, sectors missing {}, faults {:?}",
        sm.stale_agent_ticks,
        sm.fields_behind,
        sm.sectors_missing,
        sm.faults
    );
}

/// Item 3 in free mode: there is no deadline, so a stopped agent is a straggler once its newest
/// state lags the world by `runtime.max_staleness` ticks (checked every 0.1 time units), and is
/// back once it catches up after SIGCONT.
#[test]
fn free_mode_straggler_is_noticed_by_its_lag() {
    let s = scenario(&[
        "swarm.agents=20",
        "plant.t_final=2",
        "runtime.sync=free",
        "runtime.max_staleness=100",
    ]);
    let rec = run(&s, &["stop:agent=3@0.5..1.0"], "free-straggler");
    let sm = &rec.summary;
    assert!(sm.complete);
    let e = &sm.faults[0].effect;
    assert_eq!(e.detected_as, "straggler", "{e:?}");
    let at = e.detected_at.expect("detected");
    // lag 100 ticks = 0.1, plus up to one 0.1 check period (and scheduling)
    assert!(at > 0.5 && at <= 0.8 + 1e-9, "detected at {at}");
    let back = e.rejoined_at.expect("rejoined");
    assert!((1.0..=1.3).contains(&back), "back at {back}");
    assert_eq!(sm.agents_live, 20);
}

/// Items 5 and 8: the coordinator is killed for good. Lock-step agents hold and stop by
/// themselves after `runtime.coordinator_grace`; free-running ones keep moving on their last
/// data for `runtime.max_staleness` steps, then hold, then stop. The launcher still writes
/// everything measured, marked incomplete.
#[test]
fn coordinator_lost_agents_stop_by_themselves_and_results_are_kept() {
    for sync in ["lockstep", "free"] {
        let s = scenario(&[
            "swarm.agents=10",
            "plant.t_final=2",
            "runtime.coordinator_grace=1",
            "runtime.max_staleness=50",
            &format!("runtime.sync={sync}"),
        ]);
        let t0 = std::time::Instant::now();
        let rec = run(&s, &["kill:coordinator@0.5"], &format!("coord-lost-{sync}"));
        let sm = &rec.summary;
        assert!(!sm.complete, "{sync}");
        assert!(
            sm.note.as_deref().unwrap_or("").contains("coordinator"),
            "{sync}"
        );
        // within the grace (1 s) + the launcher's own grace (2 s) + start-up
        assert!(
            t0.elapsed().as_secs_f64() < 8.0,
            "{sync}: {:?}",
            t0.elapsed()
        );
        assert_eq!(
            sm.final_positions.len(),
            10,
            "{sync}: positions from the agents"
        );
        assert!(!rec.rho.is_empty() && rec.rho.iter().all(|r| r.is_finite()));
        let last = rec.timeseries.last().expect("series").t;
        assert!(close(last, 0.5, 0.11), "{sync}: last sample at {last}");
        if sync == "free" {
            let held = sm.free.expect("free stats").held_steps;
            assert!(held > 0, "free agents never held");
        }
    }
}

/// Item 9: a soak — 50 agents, 20 random kills, stops and restarts (runtime.seed picks them).
/// The run must finish, apply every fault and see each (noticed by the coordinator, or a new
/// process back within the deadline), end with every agent live again (each fault is undone
/// before the end), and leave nothing behind.
#[test]
fn soak_twenty_random_faults() {
    let s = scenario(&["swarm.agents=50", "plant.t_final=3", "runtime.seed=7"]);
    let specs = random_specs(50, 3.0, 20, 7);
    assert_eq!(specs.len(), 20);
    // to replay a failure: ringswarm run --agents 50 --set plant.t_final=3 --set runtime.seed=7 --fault …
    eprintln!("soak faults: {}", specs.join(" "));
    let refs: Vec<&str> = specs.iter().map(String::as_str).collect();
    let rec = run(&s, &refs, "soak");
    let sm = &rec.summary;
    assert!(sm.complete, "{:?}", sm.note);
    assert_eq!(sm.faults.len(), 20);
    for f in &sm.faults {
        assert!(f.applied_at.is_some(), "{} never applied", f.spec);
        // noticed, or a restart so quick that the new process answered within the deadline
        assert!(
            f.effect.detected_as != "none" || f.effect.rejoined_at.is_some(),
            "{}: {:?}",
            f.spec,
            f.effect
        );
    }
    assert_eq!(sm.agents_live, 50, "{specs:?}");
    assert!(sm.final_kl.is_finite());
}
