//! The controller's model kernel f̃ follows the plant's f unless the scenario gives it
//! (ARCHITECTURE.md: model kernel), and `summary.json` records the f̃ used.
use ringswarm::engine::run_inprocess;
use ringswarm::report::RunRecord;
use ringswarm_proto::scenario::{KernelParams, Scenario};

fn run(sets: &[&str]) -> RunRecord {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let s = Scenario::from_sources(None, &sets).expect("valid scenario");
    run_inprocess(&s, &mut |_| {}).expect("run")
}

fn bits(r: &RunRecord) -> Vec<(u32, u64)> {
    r.summary
        .final_positions
        .iter()
        .map(|&(i, x)| (i, x.to_bits()))
        .collect()
}

/// Only the plant's kernel changed (G = L = 0.9, the default scenario otherwise: K_p = 10,
/// Δ = π): the controller models that kernel, so the law cancels the interaction and the
/// swarm converges as with the default kernels, bit for bit the run that sets f̃ = f by hand.
/// A model kernel given explicitly still wins: f̃ at the old default G = L = 0.5 compensates
/// interactions the plant no longer has and ends far from the target.
#[test]
fn a_new_plant_kernel_gets_a_controller_that_models_it() {
    let plant = ["plant.kernel.g=0.9", "plant.kernel.l=0.9"];
    let follows = run(&plant);
    let by_hand = run(&[
        plant[0],
        plant[1],
        "control.model_kernel.g=0.9",
        "control.model_kernel.l=0.9",
    ]);
    let stale = run(&[
        plant[0],
        plant[1],
        "control.model_kernel.g=0.5",
        "control.model_kernel.l=0.5",
    ]);
    let (kl, kl_stale) = (follows.summary.final_kl, stale.summary.final_kl);
    eprintln!("plant G = L = 0.9: f̃ = f final KL {kl}, f̃ at G = L = 0.5 {kl_stale}");
    assert_eq!(bits(&follows), bits(&by_hand));
    assert!(kl < 0.02, "f̃ = f: final KL {kl}");
    assert!(kl_stale > 10.0 * kl, "f̃ ≠ f: final KL {kl_stale} vs {kl}");

    // what summary.json says it used
    assert_eq!(
        follows.summary.model_kernel,
        KernelParams { g: 0.9, l: 0.9 }
    );
    assert_eq!(stale.summary.model_kernel, KernelParams { g: 0.5, l: 0.5 });
    let json = serde_json::to_value(&follows.summary).expect("summary json");
    assert_eq!(json["model_kernel"]["g"], 0.9);
    assert_eq!(json["model_kernel"]["l"], 0.9);
}
