//! OBM-Net: shapes, the pieces of the step, gradients, training, checkpoints, and the agreement of the
//! batched training path with the single-session inference path.

use candle_core::{D, DType, Device, Tensor};
use obm_models::Estimator;
use obm_models::features::{EpisodeBatch, FeatureDims, observation_features};
use obm_models::learned::DetectionPlace;
use obm_models::learned::obm_net::{GEOMETRY_SCALE, VECTOR_GEOMETRY_SCALE, build, suppress};
use obm_models::learned::train::load_warm_start;
use obm_models::learned::{
    BatchTensors, EncodedStep, ObmConfig, ObmEstimator, ObmNet, SlotFilter, checkpoint, parameter_count,
};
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

fn small_config() -> ObmConfig {
    let mut c = ObmConfig::default();
    c.dims.points = 16;
    c
}

/// [`small_config`] with the geometric attention term.
fn geometry_config() -> ObmConfig {
    ObmConfig { attend_geometry: true, ..small_config() }
}

/// 40 AdamW steps on one fixed batch must cut the loss by at least 20%.
fn assert_training_lowers_the_loss(net: &obm_models::learned::ObmNet, varmap: &candle_nn::VarMap, b: &BatchTensors) {
    let mut opt = AdamW::new(varmap, 3e-3, 0.0).unwrap();
    let before = mean_loss(net, b).to_scalar::<f32>().unwrap();
    for _ in 0..40 {
        let mut grads = mean_loss(net, b).backward().unwrap();
        opt.clip(&mut grads, 1.0).unwrap();
        opt.apply(&grads).unwrap();
    }
    let after = mean_loss(net, b).to_scalar::<f32>().unwrap();
    assert!(after < 0.8 * before, "loss {before} -> {after}");
}

#[test]
fn the_default_model_has_about_fifty_thousand_parameters() {
    let (_, varmap) = build(ObmConfig::default(), 0, &Device::Cpu).unwrap();
    let n = parameter_count(&varmap);
    println!("OBM-Net parameters: {n}");
    assert!((40_000..=60_000).contains(&n), "{n}");
}

#[test]
fn suppress_keeps_exactly_m_weights_summing_to_one() {
    let w = candle_nn::ops::softmax(&Tensor::randn(0f32, 1.0, (16, 10), &Device::Cpu).unwrap(), D::Minus1).unwrap();
    for m in [1, 3, 5] {
        let a = suppress(&w, m).unwrap().to_vec2::<f32>().unwrap();
        let raw = w.to_vec2::<f32>().unwrap();
        for (row, raw) in a.iter().zip(&raw) {
            assert_eq!(row.iter().filter(|&&x| x > 0.0).count(), m);
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            // The kept ones are the largest.
            let mut sorted = raw.clone();
            sorted.sort_by(|a, b| b.total_cmp(a));
            for (x, r) in row.iter().zip(raw) {
                assert_eq!(*x > 0.0, *r >= sorted[m - 1]);
            }
        }
    }
}

#[test]
fn confidences_sum_to_one_and_outputs_have_their_shapes() {
    let c = small_config();
    let (net, _) = build(c, 1, &Device::Cpu).unwrap();
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&episodes(3, 8), &c.dims).unwrap(), &Device::Cpu).unwrap();
    let outputs = net.unroll(&b, |_| None).unwrap();
    assert_eq!(outputs.len(), 8);
    for out in &outputs {
        assert_eq!(out.table_logits.dims(), [3, 10, 8]);
        assert_eq!(out.offset.dims(), [3, 10, 2]);
        assert_eq!(out.class_logits.dims(), [3, 10, 7]);
        for row in out.confidence.to_vec2::<f32>().unwrap() {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }
}

#[test]
fn an_empty_look_leaves_the_memory_unchanged_but_for_time() {
    let c = small_config();
    let (net, _) = build(c, 2, &Device::Cpu).unwrap();
    let state = net.initial_state(1).unwrap();
    let invalid = Tensor::zeros((1, 1), DType::F32, &Device::Cpu).unwrap();
    let run = |seed: f64| {
        let e = (Tensor::ones((1, c.hidden), DType::F32, &Device::Cpu).unwrap() * seed).unwrap();
        net.step(&state, &EncodedStep { e, valid: invalid.clone(), place: None }, None).unwrap()
    };
    let (next_a, out_a) = run(0.3);
    let (next_b, out_b) = run(-2.0);
    assert_eq!(out_a.relevance.to_vec2::<f32>().unwrap(), vec![vec![0.0]]);
    // Relevance 0: whatever the encoding, slots, counts and outputs are the same.
    assert_eq!(next_a.s.to_vec3::<f32>().unwrap(), next_b.s.to_vec3::<f32>().unwrap());
    assert_eq!(next_a.n.to_vec2::<f32>().unwrap(), state.n.to_vec2::<f32>().unwrap());
    assert_eq!(out_a.offset.to_vec3::<f32>().unwrap(), out_b.offset.to_vec3::<f32>().unwrap());
    assert_eq!(out_a.confidence.to_vec2::<f32>().unwrap(), out_b.confidence.to_vec2::<f32>().unwrap());
}

#[test]
fn gradients_reach_every_module() {
    for c in [small_config(), geometry_config()] {
        let (net, varmap) = build(c, 3, &Device::Cpu).unwrap();
        let b =
            BatchTensors::new(&EpisodeBatch::from_episodes(&episodes(4, 10), &c.dims).unwrap(), &Device::Cpu).unwrap();
        let grads = mean_loss(&net, &b).backward().unwrap();
        let data = varmap.data().lock().unwrap();
        let mut names: Vec<_> = data.keys().cloned().collect();
        names.sort();
        assert_eq!(names.iter().any(|n| n.starts_with("attend_geometry")), c.attend_geometry);
        for name in names {
            let g = grads.get(data[&name].as_tensor()).unwrap_or_else(|| panic!("{name} gets no gradient"));
            let norm = g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(norm > 0.0 && norm.is_finite(), "{name}: gradient norm {norm}");
        }
    }
}

#[test]
fn a_tiny_training_run_lowers_the_loss() {
    let c = small_config();
    let (net, varmap) = build(c, 4, &Device::Cpu).unwrap();
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&episodes(6, 12), &c.dims).unwrap(), &Device::Cpu).unwrap();
    assert_training_lowers_the_loss(&net, &varmap, &b);
}

/// A freshly built `c` saved as a checkpoint in a temporary directory (kept alive by the guard).
fn saved_checkpoint(c: ObmConfig) -> (tempfile::TempDir, std::path::PathBuf, ObmNet, checkpoint::CheckpointMeta) {
    let (net, varmap) = build(c, 5, &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    let meta = checkpoint::CheckpointMeta::new::<ObmNet>(&c, serde_json::json!({"seed": 5})).unwrap();
    checkpoint::save(&varmap, &meta, &path).unwrap();
    (dir, path, net, meta)
}

#[test]
fn a_checkpoint_round_trip_gives_identical_outputs() {
    let c = small_config();
    let (_dir, path, net, meta) = saved_checkpoint(c);
    let (loaded, _, loaded_meta) = checkpoint::load::<ObmNet>(&path, &Device::Cpu).unwrap();
    assert_eq!(loaded_meta, meta);
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&episodes(2, 6), &c.dims).unwrap(), &Device::Cpu).unwrap();
    let (x, y) = (net.unroll(&b, |_| None).unwrap(), loaded.unroll(&b, |_| None).unwrap());
    for (x, y) in x.iter().zip(&y) {
        assert_eq!(x.offset.to_vec3::<f32>().unwrap(), y.offset.to_vec3::<f32>().unwrap());
        assert_eq!(x.confidence.to_vec2::<f32>().unwrap(), y.confidence.to_vec2::<f32>().unwrap());
    }
}

#[test]
fn batched_training_step_and_single_session_inference_agree() {
    for c in [small_config(), geometry_config()] {
        batched_and_single_session_agree(c);
    }
}

fn batched_and_single_session_agree(c: ObmConfig) {
    let (net, _) = build(c, 6, &Device::Cpu).unwrap();
    let eps = episodes(3, 10);
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&eps, &c.dims).unwrap(), &Device::Cpu).unwrap();
    let batched = net.unroll(&b, |_| None).unwrap();
    for (i, ep) in eps.iter().enumerate() {
        let mut single = ObmEstimator::new(net.clone(), Device::Cpu).unwrap();
        for (t, step) in ep.steps.iter().enumerate() {
            let s = single.observe(&step.obs).unwrap();
            let expected = obm_models::learned::estimator::step_of(&batched[t], i).unwrap();
            assert!((s.relevance - expected.relevance).abs() < 1e-5);
            for (h, e) in s.hypotheses.iter().zip(&expected.hypotheses) {
                assert!((h.confidence - e.confidence).abs() < 1e-5, "episode {i} step {t}");
                assert!((h.offset[0] - e.offset[0]).abs() < 1e-5 && (h.offset[1] - e.offset[1]).abs() < 1e-5);
                for (p, q) in h.table_probs.iter().zip(&e.table_probs) {
                    assert!((p - q).abs() < 1e-5);
                }
            }
        }
    }
}

#[test]
fn vector_tasks_train_through_the_same_step() {
    use obm_models::features::FeatureDims;
    use obm_world::sim::{ClusteringConfig, ClusteringVariant, TaskSpec};
    let c = ObmConfig { dims: FeatureDims::vector(2, 10), ..Default::default() };
    let (net, varmap) = build(c, 7, &Device::Cpu).unwrap();
    let spec = TaskSpec::Clustering(ClusteringConfig::new(ClusteringVariant::Normal));
    let eps = spec.generate_range(Split::Train, 3, 0..16);
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&eps, &c.dims).unwrap(), &Device::Cpu).unwrap();
    let outputs = net.unroll(&b, |_| None).unwrap();
    assert_eq!(outputs[0].table_logits.dims(), [16, 10, 0], "vector tasks have no tables");
    assert_training_lowers_the_loss(&net, &varmap, &b);
    // And the single-session estimator takes vector observations.
    let mut est = ObmEstimator::new(net, Device::Cpu).unwrap();
    let step = est.observe(&eps[0].steps[0].obs).unwrap();
    assert!(step.hypotheses.iter().all(|h| h.table_probs.is_empty()));
}

#[test]
fn the_per_detection_class_loss_reaches_the_point_mlp_and_counts_only_detections() {
    use obm_models::learned::loss::detection_class_loss;
    let c = small_config();
    let (net, varmap) = build(c, 6, &Device::Cpu).unwrap();
    let eps = episodes(3, 10);
    let batch = EpisodeBatch::from_episodes(&eps, &c.dims).unwrap();
    let detections = eps.iter().flat_map(|e| &e.steps).filter(|s| s.observed.is_some()).count();
    let one_hots: f32 = batch.obs_class.iter().sum();
    assert_eq!(one_hots as usize, detections, "one class per detection, none for empty looks");
    let b = BatchTensors::new(&batch, &Device::Cpu).unwrap();
    let loss = detection_class_loss(&net.unroll(&b, |_| None).unwrap(), &b).unwrap();
    let value = loss.to_scalar::<f32>().unwrap();
    assert!(value > 0.0 && value.is_finite(), "{value}");
    let grads = loss.backward().unwrap();
    let data = varmap.data().lock().unwrap();
    let point_mlp = data.iter().find(|(name, _)| name.starts_with("point_mlp")).expect("a point MLP").1;
    let g = grads.get(point_mlp.as_tensor()).expect("the class signal reaches the clouds' encoder");
    assert!(g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
}

#[test]
fn the_per_detection_place_loss_trains_the_slots_and_ignores_empty_looks() {
    use obm_models::learned::loss::{PlaceTarget, detection_place_loss};
    let c = small_config();
    let (net, varmap) = build(c, 6, &Device::Cpu).unwrap();
    let eps = episodes(3, 10);
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&eps, &c.dims).unwrap(), &Device::Cpu).unwrap();
    let loss = detection_place_loss(&net.unroll(&b, |_| None).unwrap(), &b, PlaceTarget::Attended).unwrap();
    let value = loss.to_scalar::<f32>().unwrap();
    assert!(value > 0.0 && value.is_finite(), "{value}");
    let grads = loss.backward().unwrap();
    let data = varmap.data().lock().unwrap();
    let reached = data.iter().filter(|(_, v)| grads.get(v.as_tensor()).is_some()).count();
    assert!(reached * 2 > data.len(), "the place signal reaches most parameters ({reached} of {})", data.len());
    drop(data);

    // The same episodes with every detection turned into an empty look: nothing to place.
    let mut looks = eps.clone();
    for step in looks.iter_mut().flat_map(|e| e.steps.iter_mut()) {
        step.obs = obm_world::Observation::Empty { t: step.obs.t() };
        step.observed = None;
    }
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&looks, &c.dims).unwrap(), &Device::Cpu).unwrap();
    let loss = detection_place_loss(&net.unroll(&b, |_| None).unwrap(), &b, PlaceTarget::Attended).unwrap();
    assert_eq!(loss.to_scalar::<f32>().unwrap(), 0.0);
}

#[test]
fn the_place_loss_on_the_most_attended_slot_is_that_slots_table_cross_entropy_and_offset_distance() {
    use obm_models::learned::loss::{PlaceTarget, detection_place_loss};
    let c = small_config();
    let (net, _) = build(c, 7, &Device::Cpu).unwrap();
    let eps = episodes(3, 10);
    let batch = EpisodeBatch::from_episodes(&eps, &c.dims).unwrap();
    let b = BatchTensors::new(&batch, &Device::Cpu).unwrap();
    let outputs = net.unroll(&b, |_| None).unwrap();
    let loss = detection_place_loss(&outputs, &b, PlaceTarget::MostAttended).unwrap().to_scalar::<f32>().unwrap();

    // By hand: at every detection, -log p(detected table) + |offset - detected offset| of the one slot
    // with the largest attention, averaged over the step's detections and summed over steps.
    let tables = batch.dims.tables;
    let mut expected = 0.0f64;
    for (t, out) in outputs.iter().enumerate() {
        let attention = out.attention.as_ref().unwrap().to_vec2::<f32>().unwrap();
        let logits = out.table_logits.to_vec3::<f32>().unwrap();
        let offsets = out.offset.to_vec3::<f32>().unwrap();
        let (mut sum, mut detections) = (0.0f64, 0usize);
        for e in 0..batch.batch {
            let i = e * batch.steps + t;
            if batch.obs_valid[i] == 0.0 {
                continue;
            }
            detections += 1;
            let k = (0..attention[e].len()).max_by(|&a, &b| attention[e][a].total_cmp(&attention[e][b])).unwrap();
            let table = (0..tables).find(|&j| batch.obs_table[i * tables + j] == 1.0).unwrap();
            let row = &logits[e][k];
            let max = row.iter().cloned().fold(f32::MIN, f32::max);
            let log_sum = max + row.iter().map(|l| (l - max).exp()).sum::<f32>().ln();
            let (dx, dy) = (offsets[e][k][0] - batch.obs_offset[2 * i], offsets[e][k][1] - batch.obs_offset[2 * i + 1]);
            sum += f64::from(log_sum - row[table]) + f64::from((dx * dx + dy * dy).sqrt());
        }
        if detections > 0 {
            expected += sum / detections as f64;
        }
    }
    assert!(expected > 0.0);
    assert!((f64::from(loss) - expected).abs() < 1e-4 * expected, "{loss} against {expected}");
    let attended = detection_place_loss(&outputs, &b, PlaceTarget::Attended).unwrap().to_scalar::<f32>().unwrap();
    assert!((attended - loss).abs() > 1e-6, "spread attention gives another loss ({attended} and {loss})");
}

#[test]
fn the_commitment_loss_is_minus_log_the_share_the_most_attended_slot_takes_and_trains_where_it_goes() {
    use obm_models::learned::loss::detection_commit_loss;
    let c = small_config();
    let (net, varmap) = build(c, 8, &Device::Cpu).unwrap();
    let eps = episodes(3, 10);
    let batch = EpisodeBatch::from_episodes(&eps, &c.dims).unwrap();
    let b = BatchTensors::new(&batch, &Device::Cpu).unwrap();
    let outputs = net.unroll(&b, |_| None).unwrap();
    let loss = detection_commit_loss(&outputs, &b).unwrap();

    // By hand: at every detection, -ln(r max_k a_k), averaged over the step's detections and summed
    // over steps; empty looks count for nothing.
    let mut expected = 0.0f64;
    for (t, out) in outputs.iter().enumerate() {
        let attention = out.attention.as_ref().unwrap().to_vec2::<f32>().unwrap();
        let relevance = out.relevance.to_vec2::<f32>().unwrap();
        let (mut sum, mut detections) = (0.0f64, 0usize);
        for e in 0..batch.batch {
            if batch.obs_valid[e * batch.steps + t] == 0.0 {
                continue;
            }
            detections += 1;
            let top = attention[e].iter().cloned().fold(0.0f32, f32::max);
            sum -= f64::from(relevance[e][0] * top).ln();
        }
        if detections > 0 {
            expected += sum / detections as f64;
        }
    }
    let value = f64::from(loss.to_scalar::<f32>().unwrap());
    assert!(expected > 0.0);
    assert!((value - expected).abs() < 1e-4 * expected, "{value} against {expected}");

    // It trains the attention and the relevance, which decide where a detection goes, and not the
    // decoder, which reads the slots.
    let grads = loss.backward().unwrap();
    let reaches = |prefix: &str| gradient_reaches(&varmap, &grads, prefix);
    assert!(reaches("attend") && reaches("relevance_in") && reaches("relevance_out"));
    assert!(!reaches("decoder"), "the decoder does not decide where a detection goes");
}

/// Whether `grads` holds a nonzero gradient for some variable whose name starts with `prefix`.
fn gradient_reaches(varmap: &candle_nn::VarMap, grads: &candle_core::backprop::GradStore, prefix: &str) -> bool {
    let data = varmap.data().lock().unwrap();
    data.iter().filter(|(name, _)| name.starts_with(prefix)).any(|(_, v)| {
        grads.get(v.as_tensor()).is_some_and(|g| g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0)
    })
}

/// A step's outputs with the given attention (before and after suppression alike) over K slots, for
/// one session; the other outputs are zeros (the association loss reads the attention alone).
fn attention_only(weights: &[f32]) -> obm_models::learned::StepOutput {
    let k = weights.len();
    let zeros = |shape: &[usize]| Tensor::zeros(shape, DType::F32, &Device::Cpu).unwrap();
    let attention = Tensor::from_slice(weights, (1, k), &Device::Cpu).unwrap();
    obm_models::learned::StepOutput {
        table_logits: zeros(&[1, k, 8]),
        offset: zeros(&[1, k, 2]),
        class_logits: zeros(&[1, k, 7]),
        confidence: zeros(&[1, k]),
        attention_raw: Some(attention.clone()),
        attention: Some(attention),
        relevance: zeros(&[1, 1]),
        slot_features: zeros(&[1, k, 1]),
    }
}

#[test]
fn the_association_loss_sends_an_object_back_to_its_slot_and_a_new_one_to_a_free_slot() {
    use obm_models::learned::loss::{association_targets, detection_association_loss};
    // One session of six steps over three slots: objects A, B, A, (empty look), C, B, written to the
    // slots the attention below peaks at: 0, 0 (B over A's slot), 1, -, 2, 0.
    let c = small_config();
    let mut batch = EpisodeBatch::from_episodes(&episodes(1, 6), &c.dims).unwrap();
    let (a, b, c_) = (Some(4), Some(7), Some(9));
    batch.observed = vec![a, b, a, None, c_, b];
    let tensors = BatchTensors::new(&batch, &Device::Cpu).unwrap();
    let attention =
        [[0.6, 0.3, 0.1], [0.5, 0.2, 0.3], [0.2, 0.7, 0.1], [0.4, 0.3, 0.3], [0.1, 0.2, 0.7], [0.8, 0.1, 0.1]];
    let outputs: Vec<_> = attention.iter().map(|w| attention_only(w)).collect();
    let targets = association_targets(&outputs, &tensors).unwrap();
    let mask = |t: usize| targets[t][0].clone();
    // A, new: any slot. B, new: a slot A does not hold. A again, its slot now B's: a slot no other
    // object holds. The empty look: none. C, new: neither B's slot nor A's. B again: its own slot.
    assert_eq!(mask(0), Some(vec![1.0, 1.0, 1.0]));
    assert_eq!(mask(1), Some(vec![0.0, 1.0, 1.0]));
    assert_eq!(mask(2), Some(vec![0.0, 1.0, 1.0]));
    assert_eq!(mask(3), None);
    assert_eq!(mask(4), Some(vec![0.0, 0.0, 1.0]));
    assert_eq!(mask(5), Some(vec![1.0, 0.0, 0.0]));
    // The loss: -ln of the attention on the target, one detection per step, summed over the steps.
    let expected: f32 = [1.0f32, 0.5, 0.8, 0.7, 0.8].iter().map(|p| -p.ln()).sum();
    let loss = detection_association_loss(&outputs, &tensors).unwrap().to_scalar::<f32>().unwrap();
    assert!((loss - expected).abs() < 1e-4, "{loss} against {expected}");
}

#[test]
fn the_association_loss_trains_the_attention_of_the_filter() {
    use obm_models::learned::loss::detection_association_loss;
    let c = small_config();
    let (net, varmap) = build(c, 9, &Device::Cpu).unwrap();
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&episodes(3, 10), &c.dims).unwrap(), &Device::Cpu).unwrap();
    let loss = detection_association_loss(&net.unroll(&b, |_| None).unwrap(), &b).unwrap();
    assert!(loss.to_scalar::<f32>().unwrap() > 0.0);
    let grads = loss.backward().unwrap();
    let reaches = |prefix: &str| gradient_reaches(&varmap, &grads, prefix);
    assert!(reaches("attend") && reaches("encoder"), "where a detection goes");
    assert!(!reaches("decoder"), "not what the slots show");
}

#[test]
fn the_place_warm_up_fades_to_zero_at_its_share_and_a_constant_weight_stays() {
    use obm_models::learned::train::TrainConfig;
    let mut c = TrainConfig::household(Configuration::B);
    c.iterations = 1000;
    c.detection_place_weight = 0.3;
    assert_eq!(c.detection_place_weight_at(0), 0.3);
    assert_eq!(c.detection_place_weight_at(999), 0.3, "without a share the weight is constant");
    c.detection_place_until = Some(0.2);
    assert_eq!(c.detection_place_weight_at(0), 0.3);
    assert!((c.detection_place_weight_at(100) - 0.15).abs() < 1e-12, "half way down at half the share");
    assert_eq!(c.detection_place_weight_at(200), 0.0);
    assert_eq!(c.detection_place_weight_at(700), 0.0);
}

#[test]
fn a_bounded_update_keeps_slot_states_in_the_unit_box_where_the_linear_one_leaves_it() {
    let largest_state = |bounded_update: bool| {
        let c = ObmConfig { bounded_update, ..small_config() };
        let (net, _) = build(c, 3, &Device::Cpu).unwrap();
        let valid = Tensor::ones((1, 1), DType::F32, &Device::Cpu).unwrap();
        let mut state = net.initial_state(1).unwrap();
        let mut largest = 0f32;
        for t in 0..20 {
            // Large, varied encodings: what a trained encoder's activations can reach.
            let e = Tensor::randn(0f32, 30.0 + t as f32, (1, c.hidden), &Device::Cpu).unwrap();
            state = net.step(&state, &EncodedStep { e, valid: valid.clone(), place: None }, None).unwrap().0;
            largest = largest.max(state.s.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap());
        }
        largest
    };
    assert!(largest_state(true) <= 1.0, "{}", largest_state(true));
    assert!(largest_state(false) > 1.0, "{}", largest_state(false));
}

#[test]
fn a_checkpoint_with_an_architecture_field_this_build_does_not_know_is_refused() {
    let (_dir, path, _, _) = saved_checkpoint(small_config());
    let json = checkpoint::meta_path(&path);
    let mut text: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    text["config"]["gated_transition"] = serde_json::json!(true);
    std::fs::write(&json, text.to_string()).unwrap();
    let err = format!("{:#}", checkpoint::load::<ObmNet>(&path, &Device::Cpu).err().expect("refused"));
    assert!(err.contains("gated_transition") && err.contains("newer obm"), "{err}");
}

/// A random memory of a network built from `seed`: its geometric features for `place`, and the same
/// memory decoded (an empty look writes nothing, so its outputs decode the memory the features read).
fn geometry_features_and_decoded_memory(
    c: ObmConfig,
    seed: u64,
    place: DetectionPlace,
) -> (ObmNet, Vec<Vec<f32>>, obm_models::learned::StepOutput) {
    let device = Device::Cpu;
    let (net, _) = build(c, seed, &device).unwrap();
    let s = Tensor::randn(0f32, 0.5, (1, c.slots, c.slot_dim), &device).unwrap();
    let state =
        obm_models::learned::SlotState { s: s.clone(), n: Tensor::ones((1, c.slots), DType::F32, &device).unwrap() };
    let features = net.geometry_features(&s, &place).unwrap().to_vec2::<f32>().unwrap();
    let empty = EncodedStep {
        e: Tensor::zeros((1, c.hidden), DType::F32, &device).unwrap(),
        valid: Tensor::zeros((1, 1), DType::F32, &device).unwrap(),
        place: Some(place),
    };
    let (_, out) = net.step(&state, &empty, None).unwrap();
    (net, features, out)
}

#[test]
fn the_geometric_attention_term_reads_the_table_probability_and_offset_distance_of_each_slot() {
    let c = geometry_config();
    let device = Device::Cpu;
    let (table, offset) = (5usize, [0.04f32, -0.03]);
    let mut one_hot = vec![0f32; c.dims.tables];
    one_hot[table] = 1.0;
    let place = DetectionPlace {
        table: Some(Tensor::from_slice(&one_hot, (1, c.dims.tables), &device).unwrap()),
        offset: Tensor::from_slice(&offset, (1, 2), &device).unwrap(),
    };
    let (_, features, out) = geometry_features_and_decoded_memory(c, 13, place);
    let logits = out.table_logits.to_vec3::<f32>().unwrap();
    let offsets = out.offset.to_vec3::<f32>().unwrap();
    assert_eq!(features.len(), c.slots);
    for (k, row) in features.iter().enumerate() {
        let max = logits[0][k].iter().cloned().fold(f32::MIN, f32::max);
        let log_sum = max + logits[0][k].iter().map(|l| (l - max).exp()).sum::<f32>().ln();
        let log_p = (logits[0][k][table] - log_sum).max(-10.0);
        let distance = (offsets[0][k][0] - offset[0]).hypot(offsets[0][k][1] - offset[1]) / GEOMETRY_SCALE as f32;
        assert!((row[0] - log_p).abs() < 1e-4, "slot {k}: {} against {log_p}", row[0]);
        assert!((row[1] - distance).abs() < 1e-3, "slot {k}: {} against {distance}", row[1]);
        assert!((row[2] - distance * distance).abs() < 1e-2 * distance.max(1.0), "slot {k}");
    }
}

#[test]
fn on_a_vector_task_the_geometric_term_reads_the_distance_from_each_slots_point() {
    let c = ObmConfig { attend_geometry: true, dims: FeatureDims::vector(2, 3), ..ObmConfig::default() };
    let device = Device::Cpu;
    let point = [0.7f32, -1.2];
    let place = DetectionPlace { table: None, offset: Tensor::from_slice(&point, (1, 2), &device).unwrap() };
    let (net, features, out) = geometry_features_and_decoded_memory(c, 15, place);
    let points = out.offset.to_vec3::<f32>().unwrap();
    for (k, row) in features.iter().enumerate() {
        let distance = (points[0][k][0] - point[0]).hypot(points[0][k][1] - point[1]) / VECTOR_GEOMETRY_SCALE as f32;
        assert_eq!(row[0], 0.0, "slot {k}: no table to fit");
        assert!((row[1] - distance).abs() < 1e-3, "slot {k}: {} against {distance}", row[1]);
        assert!((row[2] - distance * distance).abs() < 1e-2 * distance.max(1.0), "slot {k}");
    }
    // The encoder hands the term the observed point itself.
    let observation = obm_world::Observation::Vector { t: 0, value: vec![0.7, -1.2] };
    let encoded = net.encoder().encode_one(&observation_features(&observation, &c.dims).unwrap(), &device);
    let place = encoded.unwrap().place.expect("a vector observation has a place");
    assert!(place.table.is_none());
    assert_eq!(place.offset.to_vec2::<f32>().unwrap(), vec![point.to_vec()]);
}

#[test]
fn a_warm_start_adds_the_geometric_term_switched_off_and_keeps_the_checkpoints_outputs() {
    let (_dir, path, plain, _) = saved_checkpoint(small_config());
    let c = geometry_config();
    let (geometric, varmap) = build(c, 14, &Device::Cpu).unwrap();
    let zeroed = load_warm_start(&varmap, &path).unwrap();
    assert_eq!(zeroed, ["attend_geometry.bias", "attend_geometry.weight"]);
    let b = BatchTensors::new(&EpisodeBatch::from_episodes(&episodes(2, 8), &c.dims).unwrap(), &Device::Cpu).unwrap();
    let (x, y) = (plain.unroll(&b, |_| None).unwrap(), geometric.unroll(&b, |_| None).unwrap());
    for (x, y) in x.iter().zip(&y) {
        let attention = |o: &obm_models::learned::StepOutput| o.attention.as_ref().unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(attention(x), attention(y));
        assert_eq!(x.offset.to_vec3::<f32>().unwrap(), y.offset.to_vec3::<f32>().unwrap());
    }
    // A module of another size is not a warm start.
    let (_, narrow) = build(ObmConfig { slot_dim: 32, ..c }, 14, &Device::Cpu).unwrap();
    let err = load_warm_start(&narrow, &path).unwrap_err().to_string();
    assert!(err.contains("warm starts add modules, they do not resize them"), "{err}");
    // Nor is one that drops a module the checkpoint holds.
    let dir = tempfile::tempdir().unwrap();
    let with_term = dir.path().join("geometric.safetensors");
    varmap.save(&with_term).unwrap();
    let (_, without) = build(small_config(), 14, &Device::Cpu).unwrap();
    let err = load_warm_start(&without, &with_term).unwrap_err().to_string();
    assert!(err.contains("[\"attend_geometry.bias\", \"attend_geometry.weight\"]"), "{err}");
    assert!(err.contains("they do not remove them"), "{err}");
}
