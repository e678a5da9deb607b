//! The oracle: near-perfect where the dynamics are deterministic, and the metrics' recovery curve.

use obm_models::metrics::evaluate_household;
use obm_models::oracle::Oracle;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, TeleportSchedule, household};

fn oracle_report(teleport: TeleportSchedule, n: u64) -> obm_models::metrics::HouseholdReport {
    let mut c = HouseholdConfig::new(Configuration::A);
    c.dynamics.teleport = teleport;
    (0..n)
        .map(|i| {
            let sim = household::generate(&c, Split::Test, 9, i);
            evaluate_household(std::slice::from_ref(&sim.episode), |ep| Oracle::new(ep, &sim.frames, c.dynamics, 10))
                .expect("the oracle takes every household observation")
        })
        .fold(obm_models::metrics::HouseholdReport::new(), |a, b| a.merge(&b))
}

#[test]
fn the_oracle_is_near_perfect_when_the_dynamics_are_deterministic() {
    for schedule in [TeleportSchedule::Never, TeleportSchedule::Every { period: 10 }] {
        let report = oracle_report(schedule, 100);
        for (steps, tally) in &report.at {
            assert!(tally.objects > 100);
            assert!(tally.table_accuracy() > 0.99, "{schedule:?} at {steps}: {}", tally.table_accuracy());
        }
    }
}

#[test]
fn random_teleports_cost_the_oracle_table_accuracy() {
    let report = oracle_report(TeleportSchedule::Random { probability: 0.05 }, 100);
    let at50 = report.tally(50).unwrap().table_accuracy();
    assert!(at50 < 0.99 && at50 > 0.85, "{at50}");
}

#[test]
fn the_recovery_curve_counts_the_same_matches_as_the_table() {
    let report = oracle_report(TeleportSchedule::Random { probability: 0.05 }, 30);
    // Freshly seen objects are recovered (the oracle believes the observation itself).
    assert!(report.recovery[0].table_accuracy() > 0.99, "{:?}", report.recovery[0]);
    let total: usize = report.recovery.iter().map(|t| t.objects).sum();
    // Every step of every episode scores every seen object once; the report steps are among them.
    let at: usize = report.at.iter().map(|(_, t)| t.objects).sum();
    assert!(total > at);
    // Long-unseen teleporters are where the oracle loses.
    let late = report.recovery.iter().skip(20).fold(obm_models::metrics::Tally::default(), |mut a, t| {
        a.merge(t);
        a
    });
    assert!(late.table_accuracy() < report.recovery[0].table_accuracy());
}
