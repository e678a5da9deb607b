//! The paper's learned baselines (LSTM, online Set Transformer): their size, their outputs, that they
//! learn, and that they run through the same training and inference paths as OBM-Net.

use candle_core::{DType, Device, Tensor};
use obm_models::Estimator;
use obm_models::features::{EpisodeBatch, FeatureDims};
use obm_models::learned::{
    BatchTensors, EncodedStep, LstmConfig, LstmNet, SetTransformerConfig, SetTransformerNet, SlotFilter, build,
    parameter_count,
};
use obm_models::learned::{LearnedEstimator, ObmNet, checkpoint};
use obm_models::optim::AdamW;
use obm_world::Episode;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};

mod common;
use common::mean_loss;

fn episodes(n: u64, steps: usize) -> Vec<Episode> {
    let mut c = HouseholdConfig::new(Configuration::A);
    c.steps = steps;
    (0..n).map(|i| household::generate(&c, Split::Train, 42, i).episode).collect()
}

fn small_dims() -> FeatureDims {
    FeatureDims { points: 16, ..FeatureDims::default() }
}

fn lstm_config() -> LstmConfig {
    LstmConfig { dims: small_dims(), ..LstmConfig::default() }
}

fn set_transformer_config() -> SetTransformerConfig {
    SetTransformerConfig { dims: small_dims(), ..SetTransformerConfig::default() }
}

fn batch(eps: &[Episode], dims: &FeatureDims) -> BatchTensors {
    BatchTensors::new(&EpisodeBatch::from_episodes(eps, dims).unwrap(), &Device::Cpu).unwrap()
}

fn assert_about_fifty_thousand_parameters<M: SlotFilter>(config: M::Config) {
    let (_, varmap) = build::<M>(config, 0, &Device::Cpu).unwrap();
    let n = parameter_count(&varmap);
    println!("{} parameters: {n}", M::KIND);
    assert!((40_000..=60_000).contains(&n), "{}: {n} parameters, not within 20% of 50,000", M::KIND);
}

#[test]
fn both_baselines_have_about_fifty_thousand_parameters_like_obm_net() {
    assert_about_fifty_thousand_parameters::<LstmNet>(LstmConfig::default());
    assert_about_fifty_thousand_parameters::<SetTransformerNet>(SetTransformerConfig::default());
}

fn assert_outputs_have_their_shapes<M: SlotFilter>(config: M::Config) {
    let (net, _) = build::<M>(config, 1, &Device::Cpu).unwrap();
    let b = batch(&episodes(3, 8), &net.dims());
    let outputs = net.unroll(&b, |_| None).unwrap();
    assert_eq!(outputs.len(), 8);
    for out in &outputs {
        assert_eq!(out.table_logits.dims(), [3, 10, 8]);
        assert_eq!(out.offset.dims(), [3, 10, 2]);
        assert_eq!(out.class_logits.dims(), [3, 10, 7]);
        assert!(out.attention.is_none(), "the baselines have no slot attention to show");
        for row in out.confidence.to_vec2::<f32>().unwrap() {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{}: confidences {row:?}", M::KIND);
        }
    }
}

#[test]
fn outputs_have_their_shapes_and_confidences_sum_to_one() {
    assert_outputs_have_their_shapes::<LstmNet>(lstm_config());
    assert_outputs_have_their_shapes::<SetTransformerNet>(set_transformer_config());
}

fn assert_gradients_reach_every_variable<M: SlotFilter>(config: M::Config) {
    let (net, varmap) = build::<M>(config, 3, &Device::Cpu).unwrap();
    let b = batch(&episodes(4, 10), &net.dims());
    let grads = mean_loss(&net, &b).backward().unwrap();
    let data = varmap.data().lock().unwrap();
    let mut names: Vec<_> = data.keys().cloned().collect();
    names.sort();
    for name in names {
        let g = grads.get(data[&name].as_tensor()).unwrap_or_else(|| panic!("{}: {name} gets no gradient", M::KIND));
        let norm = g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(norm > 0.0 && norm.is_finite(), "{}: {name}: gradient norm {norm}", M::KIND);
    }
}

#[test]
fn gradients_reach_every_variable() {
    assert_gradients_reach_every_variable::<LstmNet>(lstm_config());
    assert_gradients_reach_every_variable::<SetTransformerNet>(set_transformer_config());
}

/// 40 AdamW steps on one fixed batch must cut the loss by at least 20%.
fn assert_training_lowers_the_loss<M: SlotFilter>(config: M::Config) {
    let (net, varmap) = build::<M>(config, 4, &Device::Cpu).unwrap();
    let b = batch(&episodes(6, 12), &net.dims());
    let mut opt = AdamW::new(&varmap, 3e-3, 0.0).unwrap();
    let before = mean_loss(&net, &b).to_scalar::<f32>().unwrap();
    for _ in 0..40 {
        let mut grads = mean_loss(&net, &b).backward().unwrap();
        opt.clip(&mut grads, 1.0).unwrap();
        opt.apply(&grads).unwrap();
    }
    let after = mean_loss(&net, &b).to_scalar::<f32>().unwrap();
    assert!(after < 0.8 * before, "{}: loss {before} -> {after}", M::KIND);
}

#[test]
fn a_tiny_training_run_lowers_the_loss() {
    assert_training_lowers_the_loss::<LstmNet>(lstm_config());
    assert_training_lowers_the_loss::<SetTransformerNet>(set_transformer_config());
}

fn assert_batched_and_single_session_agree<M: SlotFilter>(config: M::Config) {
    let (net, _) = build::<M>(config, 6, &Device::Cpu).unwrap();
    let eps = episodes(3, 10);
    let batched = net.unroll(&batch(&eps, &net.dims()), |_| None).unwrap();
    for (i, ep) in eps.iter().enumerate() {
        let mut single = LearnedEstimator::new(net.clone(), Device::Cpu).unwrap();
        assert_eq!(single.name(), M::KIND.name());
        for (t, step) in ep.steps.iter().enumerate() {
            let s = single.observe(&step.obs).unwrap();
            let expected = obm_models::learned::estimator::step_of(&batched[t], i).unwrap();
            assert_eq!(s.relevance, if step.observed.is_some() { 1.0 } else { 0.0 });
            assert!(s.attention.is_empty());
            for (h, e) in s.hypotheses.iter().zip(&expected.hypotheses) {
                assert!((h.confidence - e.confidence).abs() < 1e-5, "{}: episode {i} step {t}", M::KIND);
                assert!((h.offset[0] - e.offset[0]).abs() < 1e-5 && (h.offset[1] - e.offset[1]).abs() < 1e-5);
                for (p, q) in h.table_probs.iter().zip(&e.table_probs) {
                    assert!((p - q).abs() < 1e-5);
                }
            }
        }
    }
}

#[test]
fn batched_training_step_and_single_session_inference_agree() {
    assert_batched_and_single_session_agree::<LstmNet>(lstm_config());
    assert_batched_and_single_session_agree::<SetTransformerNet>(set_transformer_config());
}

#[test]
fn a_checkpoint_round_trips_and_refuses_to_load_as_another_model() {
    let c = set_transformer_config();
    let (net, varmap) = build::<SetTransformerNet>(c, 5, &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("st.safetensors");
    let meta = checkpoint::CheckpointMeta::new::<SetTransformerNet>(&c, serde_json::json!({"seed": 5})).unwrap();
    assert_eq!(meta.model, "set-transformer");
    checkpoint::save(&varmap, &meta, &path).unwrap();
    let (loaded, _, _) = checkpoint::load::<SetTransformerNet>(&path, &Device::Cpu).unwrap();
    let b = batch(&episodes(2, 6), &c.dims);
    let (x, y) = (net.unroll(&b, |_| None).unwrap(), loaded.unroll(&b, |_| None).unwrap());
    for (x, y) in x.iter().zip(&y) {
        assert_eq!(x.offset.to_vec3::<f32>().unwrap(), y.offset.to_vec3::<f32>().unwrap());
        assert_eq!(x.confidence.to_vec2::<f32>().unwrap(), y.confidence.to_vec2::<f32>().unwrap());
    }
    let wrong = checkpoint::load::<ObmNet>(&path, &Device::Cpu).err().expect("a Set Transformer is not OBM-Net");
    assert!(format!("{wrong:#}").contains("holds a set-transformer model"), "{wrong:#}");
}

#[test]
fn the_set_transformer_ignores_what_an_empty_look_encodes() {
    let c = set_transformer_config();
    let (net, _) = build::<SetTransformerNet>(c, 8, &Device::Cpu).unwrap();
    let state = net.initial_state(1).unwrap();
    let run = |value: f64, valid: f32| {
        let e = (Tensor::ones((1, c.width), DType::F32, &Device::Cpu).unwrap() * value).unwrap();
        let valid = Tensor::from_slice(&[valid], (1, 1), &Device::Cpu).unwrap();
        net.step(&state, &EncodedStep { e, valid, place: None }, None).unwrap()
    };
    // An empty look's token is masked out: its encoding cannot matter.
    let ((a, _), (b, _)) = (run(0.3, 0.0), run(-2.0, 0.0));
    assert_eq!(a.to_vec3::<f32>().unwrap(), b.to_vec3::<f32>().unwrap());
    // A detection's does.
    let ((a, _), (b, _)) = (run(0.3, 1.0), run(-2.0, 1.0));
    assert_ne!(a.to_vec3::<f32>().unwrap(), b.to_vec3::<f32>().unwrap());
}
