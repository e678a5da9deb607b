//! The shipped OBM-Net against an implementation in PyTorch: lab/torch/obm_reference.py loaded the
//! same safetensors, stepped one recorded test episode and wrote what it found, step by step, into
//! tests/fixtures/obm-household-a-torch.json (the script's docstring has the commands). Here the
//! project's estimator steps the same observations from the same start and must report the same
//! numbers to 1e-5 over the whole episode: attention before and after suppression, relevance, and
//! each slot's confidence, table and class probabilities and offset.
//!
//! The comparison is of the trajectory, not of single steps: an error anywhere in the step, the
//! encoder or the features reaches every later step through the memory.

use obm_models::Estimator;
use obm_models::learned::checkpoint::shipped_weights_dir;
use obm_models::learned::{LearnedKind, LearnedNet};
use obm_world::Observation;
use serde::Deserialize;

const TOLERANCE: f64 = 1e-5;

#[derive(Deserialize)]
struct Fixture {
    weights: String,
    observations: Vec<Observation>,
    steps: Vec<TorchStep>,
}

/// One step as the PyTorch reference wrote it; per-slot figures are indexed by slot.
#[derive(Deserialize)]
struct TorchStep {
    attention_raw: Vec<f64>,
    attention: Vec<f64>,
    relevance: f64,
    confidence: Vec<f64>,
    table_probs: Vec<Vec<f64>>,
    offset: Vec<Vec<f64>>,
    class_probs: Vec<Vec<f64>>,
}

#[track_caller]
fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: {} numbers, the reference has {}", got.len(), want.len());
    let worst = got.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0.0, f64::max);
    assert!(worst < TOLERANCE, "{what}: off by {worst:e}\n ours  {got:?}\n torch {want:?}");
}

#[test]
fn the_shipped_obm_net_steps_an_episode_as_the_pytorch_reference_does() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/obm-household-a-torch.json");
    let fixture: Fixture = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(fixture.observations.len(), 50);
    assert_eq!(fixture.steps.len(), fixture.observations.len());
    assert!(fixture.observations.iter().any(|o| matches!(o, Observation::Detection { .. })));
    assert!(fixture.observations.iter().any(|o| matches!(o, Observation::Empty { .. })));

    let net = LearnedNet::load(LearnedKind::Obm, &shipped_weights_dir().join(&fixture.weights)).unwrap();
    let mut memory = net.estimator().unwrap();
    for (t, (obs, want)) in fixture.observations.iter().zip(&fixture.steps).enumerate() {
        let step = memory.observe(obs).unwrap();
        assert_close(&format!("step {t}: attention before suppression"), &step.attention_raw, &want.attention_raw);
        assert_close(&format!("step {t}: attention"), &step.attention, &want.attention);
        assert_close(&format!("step {t}: relevance"), &[step.relevance], &[want.relevance]);
        let slots = &step.hypotheses;
        assert_eq!(slots.len(), want.confidence.len(), "step {t}: slots");
        let confidence: Vec<f64> = slots.iter().map(|h| h.confidence).collect();
        assert_close(&format!("step {t}: confidence"), &confidence, &want.confidence);
        for (k, h) in slots.iter().enumerate() {
            assert_eq!(h.slot, k);
            assert_close(&format!("step {t}, slot {k}: table probabilities"), &h.table_probs, &want.table_probs[k]);
            assert_close(&format!("step {t}, slot {k}: class probabilities"), &h.class_probs, &want.class_probs[k]);
            assert_close(&format!("step {t}, slot {k}: offset"), &h.offset, &want.offset[k]);
        }
    }
}
