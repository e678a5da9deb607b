//! Prints what OBM-Net does on one test episode, step by step: relevance, confidences, the matched
//! truth, and the table each slot shows (`*` marks the slot the observation went to most), how far
//! that slot's offset lands from the detected one, and the mean position error of the matched truth.
//! `cargo run --release -p obm-lab --example inspect -- WEIGHTS [EPISODE] [CONFIG]`.

mod common;

use obm_models::Estimator;
use obm_models::learned::ObmEstimator;
use obm_models::metrics::score;
use obm_models::shape::ShapeSource;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: String = args.next_or("weights", "models/weights/household-a.safetensors".into())?;
    let index: u64 = args.next_or("index", 0)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let mut est = ObmEstimator::from_checkpoint(std::path::Path::new(&weights))?;
    let sim = household::generate(&HouseholdConfig::new(configuration), Split::Test, 1, index);
    for (t, step) in sim.episode.steps.iter().enumerate() {
        let out = est.observe(&step.obs).expect("a simulated observation fits the model");
        let conf: Vec<String> = out.hypotheses.iter().map(|h| format!("{:.2}", h.confidence)).collect();
        let scores = score(&out.hypotheses, &step.truth);
        let right = scores.iter().filter(|s| s.correct_table).count();
        let att: Vec<String> = out.attention.iter().map(|a| format!("{a:.2}")).collect();
        let most = (0..out.attention.len()).max_by(|&a, &b| out.attention[a].total_cmp(&out.attention[b]));
        // How far the slot the detection went to most now puts it: what the update kept of the offset.
        let what = match (&step.obs, step.observed) {
            (obm_world::Observation::Detection { detection, .. }, Some(o)) => {
                let kept = most
                    .and_then(|m| out.hypotheses.iter().find(|h| h.slot == m))
                    .map_or(f64::NAN, |h| (h.offset[0] - detection.offset[0]).hypot(h.offset[1] - detection.offset[1]));
                format!("obj {o:>2} on table {} (slot off by {kept:.3})", detection.table)
            }
            _ => "empty".into(),
        };
        let position_error = scores.iter().map(|s| s.position_error).sum::<f64>() / scores.len().max(1) as f64;
        let tables: Vec<String> = out
            .hypotheses
            .iter()
            .map(|h| format!("{}{}", h.table(), if Some(h.slot) == most { "*" } else { "" }))
            .collect();
        // The largest entry of any slot's state (the features' first entries; the class
        // probabilities follow them): a growing state is what makes the recurrence's gradients explode.
        let width = est.net().config.slot_dim;
        let state_max = est.slot_readings().map_or(0.0, |r| {
            r.features.iter().flat_map(|s| &s[..width.min(s.len())]).fold(0f32, |m, x| m.max(x.abs()))
        });
        println!(
            "t={t:>2} {what:<38} r={:.2} tables right {right}/{} pos err {position_error:.3} conf [{}] att [{}] slot tables [{}] |s|max {state_max:.2}",
            out.relevance,
            scores.len(),
            conf.join(" "),
            att.join(" "),
            tables.join(" ")
        );
    }
    Ok(())
}
