//! The shape head: its outputs, its scores, that its second-stage training learns on a frozen filter,
//! and its checkpoints.

use candle_core::{Device, Tensor};
use obm_models::features::FeatureDims;
use obm_models::learned::{LearnedKind, SlotFilter, build as build_filter};
use obm_models::learned::{ObmConfig, ObmNet, checkpoint};
use obm_models::shape::eval::{MemoryReading, Pairing, evaluate_shapes, grid_scores, slot_matches};
use obm_models::shape::local::LOCAL_WIDTH;
use obm_models::shape::target::{CELLS, aligned_occupancy};
use obm_models::shape::train::{ShapeTrainConfig, train_shape_head};
use obm_models::shape::{self, ShapeHeadConfig};
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, TaskSpec};

fn small_filter() -> (ObmNet, candle_nn::VarMap) {
    let config = ObmConfig { dims: FeatureDims { points: 16, ..FeatureDims::default() }, ..ObmConfig::default() };
    build_filter::<ObmNet>(config, 3, &Device::Cpu).unwrap()
}

fn short_episodes(n: u64, steps: usize, split: Split) -> Vec<obm_world::Episode> {
    let mut c = HouseholdConfig::new(Configuration::A);
    c.steps = steps;
    TaskSpec::Household(c).generate_range(split, 11, 0..n)
}

#[test]
fn the_head_gives_one_logit_per_voxel_and_whole_grids_of_probabilities() {
    let config = ShapeHeadConfig::for_filter(LearnedKind::Obm, 48);
    let (head, _) = shape::build(config, 0, &Device::Cpu).unwrap();
    let features = Tensor::randn(0f32, 1.0, (2, 48), &Device::Cpu).unwrap();
    let points = Tensor::zeros((2, 5, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
    assert_eq!(head.logits(&features, &points, None).unwrap().dims(), &[2, 5]);
    let grids = head.grids(&features, None).unwrap();
    assert_eq!(grids.len(), 2);
    assert!(grids.iter().all(|g| g.len() == CELLS && g.iter().all(|p| (0.0..=1.0).contains(p))));
    // Different features, different shapes: the head reads its conditioning.
    assert_ne!(grids[0], grids[1]);
}

#[test]
fn the_split_input_layer_is_the_decoder_with_the_feature_copied_to_every_point_gradients_too() {
    for local in [false, true] {
        split_input_layer_matches_the_copy(local);
    }
}

fn split_input_layer_matches_the_copy(local: bool) {
    // With the cloud memory, as the shipped heads read: 48 + 512 input values; and the local evidence.
    let config = ShapeHeadConfig::for_filter(LearnedKind::Obm, 48).with_clouds(true).with_local(local);
    let (head, varmap) = shape::build(config, 3, &Device::Cpu).unwrap();
    let features = Tensor::randn(0f32, 1.0, (4, config.input_dim()), &Device::Cpu).unwrap();
    let points = (Tensor::rand(0f32, 1.0, (4, 7, 3), &Device::Cpu).unwrap() * 0.16).unwrap();
    let evidence = local.then(|| Tensor::rand(0f32, 1.0, (4, 7, LOCAL_WIDTH), &Device::Cpu).unwrap());
    let split = head.logits(&features, &points, evidence.as_ref()).unwrap();
    let copied = head.logits_by_copy(&features, &points, evidence.as_ref()).unwrap();
    let difference = (&split - &copied).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(difference < 1e-5, "logits differ by {difference}");
    // A loss that weighs every logit differently, so that no gradient is the same by symmetry.
    let weights = Tensor::randn(0f32, 1.0, (4, 7), &Device::Cpu).unwrap();
    let split_grads = (split * &weights).unwrap().sum_all().unwrap().backward().unwrap();
    let copied_grads = (copied * &weights).unwrap().sum_all().unwrap().backward().unwrap();
    let vars = varmap.data().lock().unwrap();
    assert!(!vars.is_empty());
    for (name, var) in vars.iter() {
        let (a, b) = (split_grads.get(var).unwrap(), copied_grads.get(var).unwrap());
        let scale = b.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap().max(1e-3);
        let difference = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(difference < 1e-4 * scale, "{name}: gradients differ by {difference} (largest {scale})");
    }
}

#[test]
fn whole_grids_are_the_heads_logits_at_the_voxel_centres() {
    for local in [false, true] {
        grids_match_the_logits(local);
    }
}

fn grids_match_the_logits(local: bool) {
    use obm_models::shape::local::{Hit, features as local_features};
    use obm_world::sim::occupancy::{GRID_RESOLUTION, OccupancyGrid};
    let config = ShapeHeadConfig::for_filter(LearnedKind::Obm, 48).with_local(local);
    let (head, _) = shape::build(config, 5, &Device::Cpu).unwrap();
    let features = Tensor::randn(0f32, 1.0, (3, 48), &Device::Cpu).unwrap();
    // Each grid's own hits, near some of the cells read below.
    let hits: Vec<Vec<Hit>> = (0..3u8).map(|g| vec![([5 + g, 17, 3], 1.0), ([16, 16, 12 + g], 0.5)]).collect();
    let evidence: Option<Vec<Vec<f32>>> = local.then(|| hits.iter().map(|h| local_features(h)).collect());
    let grids = head.grids(&features, evidence.as_deref()).unwrap();
    if local {
        assert!(head.grids(&features, None).is_err(), "a head that reads local evidence refuses to decode without it");
    }
    let r = GRID_RESOLUTION;
    // Cells in every slab of z, x fastest: (i, j, k) is cell (k r + j) r + i.
    let cells = [(0, 0, 0), (31, 0, 0), (5, 17, 3), (16, 16, 12), (2, 30, 20), (31, 31, 31)];
    let centres: Vec<f32> = cells
        .iter()
        .flat_map(|&(i, j, k)| {
            let c = OccupancyGrid::center_of(r, i, j, k);
            [c.x, c.y, c.z]
        })
        .collect();
    let points = Tensor::from_vec(centres, (1, cells.len(), 3), &Device::Cpu)
        .unwrap()
        .broadcast_as((3, cells.len(), 3))
        .unwrap()
        .contiguous()
        .unwrap();
    let at_cells = evidence.as_ref().map(|e| {
        let rows: Vec<f32> = e
            .iter()
            .flat_map(|grid| {
                cells.iter().flat_map(move |&(i, j, k)| {
                    let cell = (k * r + j) * r + i;
                    grid[cell * LOCAL_WIDTH..(cell + 1) * LOCAL_WIDTH].to_vec()
                })
            })
            .collect();
        Tensor::from_vec(rows, (3, cells.len(), LOCAL_WIDTH), &Device::Cpu).unwrap()
    });
    let logits = head.logits(&features, &points, at_cells.as_ref()).unwrap();
    let probs = candle_nn::ops::sigmoid(&logits).unwrap().to_vec2::<f32>().unwrap();
    for (g, grid) in grids.iter().enumerate() {
        for (c, &(i, j, k)) in cells.iter().enumerate() {
            let cell = (k * r + j) * r + i;
            assert!(
                (grid[cell] - probs[g][c]).abs() < 1e-5,
                "grid {g} cell {cell}: {} against {}",
                grid[cell],
                probs[g][c]
            );
        }
    }
}

#[test]
fn the_threshold_search_picks_the_candidate_with_the_best_mean_iou() {
    use obm_models::shape::eval::ThresholdSearch;
    let candidates = [0.15, 0.5];
    let mut search = ThresholdSearch::new(&candidates);
    // At 0.15 both grids score IoU 2/3 (accuracy .75); at 0.5 both 1/3 (accuracy .5).
    search.add(&[0.9, 0.2, 0.7, 0.1], &[true, true, false, false]);
    search.add(&[0.4, 0.6, 0.1, 0.1], &[true, true, true, false]);
    let (threshold, accuracy, iou) = search.best().unwrap();
    assert_eq!(threshold, 0.15);
    assert!((accuracy - 0.75).abs() < 1e-12 && (iou - 2.0 / 3.0).abs() < 1e-12, "{accuracy} {iou}");
    assert!(ThresholdSearch::new(&[]).best().is_err(), "no candidates, no choice");
}

#[test]
fn grid_scores_count_voxels_and_overlap() {
    let truth = [true, true, false, false];
    let (accuracy, iou) = grid_scores(&[0.9, 0.2, 0.7, 0.1], &truth, 0.5);
    assert_eq!(accuracy, 0.5);
    assert!((iou - 1.0 / 3.0).abs() < 1e-12);
    // A lower threshold counts the 0.2 voxel as occupied.
    assert_eq!(grid_scores(&[0.9, 0.2, 0.7, 0.1], &truth, 0.15), (0.75, 2.0 / 3.0));
    assert_eq!(grid_scores(&[0.0; 4], &[false; 4], 0.5), (1.0, 1.0), "two empty grids agree");
    // A voxel exactly at the threshold is occupied.
    assert_eq!(grid_scores(&[0.5, 0.0], &[true, false], 0.5), (1.0, 1.0));
}

#[test]
fn every_seen_object_gets_a_slot_and_a_feature_of_the_filters_width() {
    let (net, _) = small_filter();
    let episodes = short_episodes(2, 12, Split::Test);
    let matches =
        slot_matches(&net, &episodes, |t| t == 12, MemoryReading::NONE, Pairing::Matched, &Device::Cpu).unwrap();
    let seen: usize = episodes.iter().map(|e| e.steps[11].truth.len()).sum();
    assert_eq!(matches.len(), seen);
    assert!(matches.iter().all(|m| m.feature.len() == net.slot_feature_dim() && m.slot < 10 && m.observations == 12));
    // The truth carries the pose the target grid is turned by.
    let m = &matches[0];
    assert_eq!(aligned_occupancy(m.mesh, m.yaw).len(), CELLS);
}

/// The cloud memory gathered along a batched unroll (what the head trains and is scored on) is the
/// one the single-session estimator keeps (what recordings decode), slot for slot.
#[test]
fn the_batched_cloud_memory_is_the_one_the_estimator_keeps() {
    use obm_models::estimator::Estimator;
    use obm_models::learned::estimator::ObmEstimator;
    use obm_models::shape::clouds::CLOUD_WIDTH;
    let (net, _) = small_filter();
    let episodes = short_episodes(2, 12, Split::Test);
    let both = MemoryReading { clouds: true, local: true };
    let matches = slot_matches(&net, &episodes, |t| t == 12, both, Pairing::Matched, &Device::Cpu).unwrap();
    let f = net.slot_feature_dim();
    assert!(matches.iter().all(|m| m.feature.len() == f + CLOUD_WIDTH));
    let coarse_only =
        slot_matches(&net, &episodes, |t| t == 12, MemoryReading::CLOUDS, Pairing::Matched, &Device::Cpu).unwrap();
    assert!(coarse_only.iter().all(|m| m.hits.is_empty()), "hits only for heads that read them");
    let (mut gathered, mut fine) = (0.0, 0);
    for (e, episode) in episodes.iter().enumerate() {
        let mut est = ObmEstimator::on_cpu(net.clone()).unwrap();
        for step in &episode.steps {
            est.observe(&step.obs).unwrap();
        }
        let readings = est.shape_source().and_then(|s| s.slot_readings()).expect("OBM-Net's slots can be read");
        let clouds = readings.clouds.expect("OBM-Net keeps a cloud memory");
        let hits = readings.hits.expect("and its fine hits");
        for m in matches.iter().filter(|m| m.episode == e) {
            let batched = &m.feature[f..];
            let single = &clouds[m.slot];
            assert!(batched.iter().zip(single).all(|(a, b)| (a - b).abs() < 1e-4), "episode {e} slot {}", m.slot);
            gathered += batched.iter().sum::<f32>();
            let voxels = |h: &[obm_models::shape::local::Hit]| h.iter().map(|h| h.0).collect::<Vec<_>>();
            assert_eq!(voxels(&m.hits), voxels(&hits[m.slot]), "episode {e} slot {}", m.slot);
            assert!(m.hits.iter().zip(&hits[m.slot]).all(|(a, b)| (a.1 - b.1).abs() < 1e-4));
            fine += m.hits.len();
        }
    }
    assert!(gathered > 0.0 && fine > 0, "the matched slots have seen some cloud");
}

/// A holding pair's slot is, by the single-session estimator, the one the object's last detection went
/// to (its most attended slot), with no other object's detection written there since.
#[test]
fn a_holding_pair_is_the_slot_an_objects_last_detection_went_to_and_no_other_since() {
    use obm_models::estimator::Estimator;
    use obm_models::learned::estimator::ObmEstimator;
    let (net, _) = small_filter();
    let episodes = short_episodes(3, 12, Split::Test);
    let holding =
        slot_matches(&net, &episodes, |t| t == 12, MemoryReading::NONE, Pairing::Holding, &Device::Cpu).unwrap();
    let mut expected = Vec::new();
    for (e, episode) in episodes.iter().enumerate() {
        let mut est = ObmEstimator::on_cpu(net.clone()).unwrap();
        let (mut own, mut writer) = (std::collections::HashMap::new(), std::collections::HashMap::new());
        for step in &episode.steps {
            let out = est.observe(&step.obs).unwrap();
            if let Some(object) = step.observed {
                let slot = obm_models::estimator::argmax(&out.attention);
                own.insert(object, slot);
                writer.insert(slot, object);
            }
        }
        for (&object, &slot) in &own {
            if writer[&slot] == object {
                expected.push((e, object, slot));
            }
        }
    }
    let mut got: Vec<_> = holding.iter().map(|m| (m.episode, m.object, m.slot)).collect();
    got.sort_unstable();
    expected.sort_unstable();
    assert!(!expected.is_empty());
    assert_eq!(got, expected);
    let matched =
        slot_matches(&net, &episodes, |t| t == 12, MemoryReading::NONE, Pairing::Matched, &Device::Cpu).unwrap();
    assert!(holding.len() <= matched.len(), "holding pairs only objects whose slot is still theirs");
}

#[test]
fn a_memory_snapshot_keeps_the_cloud_memory_and_older_snapshots_restore_with_none() {
    use obm_models::estimator::Estimator;
    use obm_models::learned::estimator::ObmEstimator;
    let (net, _) = small_filter();
    let episode = &short_episodes(1, 8, Split::Test)[0];
    let mut est = ObmEstimator::on_cpu(net.clone()).unwrap();
    for step in &episode.steps {
        est.observe(&step.obs).unwrap();
    }
    let snapshot = est.snapshot().unwrap().unwrap();
    let mut restored = ObmEstimator::on_cpu(net.clone()).unwrap();
    restored.restore(&snapshot).unwrap();
    assert_eq!(restored.snapshot().unwrap().unwrap().clouds, snapshot.clouds);
    assert_eq!(restored.snapshot().unwrap().unwrap().hits, snapshot.hits);
    assert!(snapshot.clouds.iter().any(|&c| c > 0.0));
    assert!(snapshot.hits.iter().any(|h| !h.is_empty()));
    // Through JSON, as the server stores it, to the bit.
    let through_json: obm_models::learned::estimator::MemorySnapshot =
        serde_json::from_str(&serde_json::to_string(&snapshot).unwrap()).unwrap();
    assert_eq!(through_json, snapshot);

    let older =
        obm_models::learned::estimator::MemorySnapshot { clouds: Vec::new(), hits: Vec::new(), ..snapshot.clone() };
    restored.restore(&older).unwrap();
    assert!(restored.snapshot().unwrap().unwrap().clouds.iter().all(|&c| c == 0.0), "no clouds saved, none restored");
    let broken = obm_models::learned::estimator::MemorySnapshot { clouds: vec![0.5; 7], ..snapshot };
    assert!(restored.restore(&broken).is_err(), "a cloud memory of the wrong size is refused");
}

#[test]
fn a_cloud_head_refuses_filters_without_slot_attention_and_slots_without_clouds() {
    let lstm = obm_models::learned::LstmConfig {
        dims: FeatureDims { points: 16, ..FeatureDims::default() },
        ..obm_models::learned::LstmConfig::default()
    };
    let (net, _) = build_filter::<obm_models::learned::LstmNet>(lstm, 3, &Device::Cpu).unwrap();
    let episodes = short_episodes(1, 6, Split::Test);
    let error =
        slot_matches(&net, &episodes, |t| t == 6, MemoryReading::CLOUDS, Pairing::Matched, &Device::Cpu).unwrap_err();
    assert!(format!("{error:#}").contains("no slot attention"), "{error:#}");
    let error =
        slot_matches(&net, &episodes, |t| t == 6, MemoryReading::NONE, Pairing::Holding, &Device::Cpu).unwrap_err();
    assert!(format!("{error:#}").contains("no slot attention"), "{error:#}");

    let config = ShapeHeadConfig::for_filter(LearnedKind::Obm, 4).with_clouds(true);
    let (head, _) = shape::build(config, 0, &Device::Cpu).unwrap();
    let features = vec![vec![0.5f32; 4]; 2];
    assert!(head.inputs(&features, None).is_err(), "a cloud head needs the clouds");
    let clouds = vec![vec![1f32; obm_models::shape::clouds::CLOUD_WIDTH]; 2];
    let inputs = head.inputs(&features, Some(&clouds)).unwrap();
    assert!(inputs.iter().all(|i| i.len() == config.input_dim() && i[..4] == [0.5; 4] && i[4] == 1.0));
    assert!(head.inputs(&[vec![0.5; 3]], Some(&clouds[..1])).is_err(), "features of the wrong width");
}

#[test]
fn the_heads_learning_rate_is_constant_or_a_cosine_from_lr_on_the_first_step_to_lr_min_on_the_last() {
    let constant = ShapeTrainConfig { iterations: 101, lr: 1e-3, ..ShapeTrainConfig::default() };
    assert!((0..101).all(|done| constant.learning_rate(done) == 1e-3));
    let cosine = ShapeTrainConfig { lr_min: Some(1e-5), ..constant };
    assert!((cosine.learning_rate(0) - 1e-3).abs() < 1e-12);
    assert!((cosine.learning_rate(50) - (1e-5 + 1e-3) / 2.0).abs() < 1e-12, "half way is the mean");
    assert!((cosine.learning_rate(100) - 1e-5).abs() < 1e-12);
    let rates: Vec<f64> = (0..101).map(|done| cosine.learning_rate(done)).collect();
    assert!(rates.windows(2).all(|w| w[1] < w[0]), "the rate falls at every step");
}

/// A small filter saved as `dir/filter.safetensors`, the frozen first stage of the head runs below.
fn saved_small_filter(dir: &std::path::Path) -> (ObmNet, candle_nn::VarMap, std::path::PathBuf) {
    let (net, varmap) = small_filter();
    let filter_weights = dir.join("filter.safetensors");
    let meta = checkpoint::CheckpointMeta::new::<ObmNet>(net.config(), serde_json::json!({})).unwrap();
    checkpoint::save(&varmap, &meta, &filter_weights).unwrap();
    (net, varmap, filter_weights)
}

#[test]
fn second_stage_training_lowers_the_loss_and_writes_a_loadable_head() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (net, varmap, filter_weights) = saved_small_filter(dir);
    let before: Vec<f32> =
        varmap.all_vars().iter().flat_map(|v| v.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect();

    let mut config = ShapeTrainConfig {
        iterations: 60,
        episodes_per_round: 2,
        pairs: 8,
        points: 256,
        validation_episodes: 2,
        validate_every: 1000,
        seed: 5,
        ..ShapeTrainConfig::default()
    };
    config.task = obm_models::learned::TrainTask::Household(Configuration::A);
    let out = dir.join("shape.safetensors");
    let mut losses = Vec::new();
    let (trained, _) =
        train_shape_head(&net, &filter_weights, &config, &out, "test", false, |p| losses.push(p.loss)).unwrap();
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (first, last) = (mean(&losses[..10]), mean(&losses[losses.len() - 10..]));
    assert!(last < 0.8 * first, "the shape loss fell from {first:.4} to only {last:.4}");

    // The filter is frozen.
    let after: Vec<f32> =
        varmap.all_vars().iter().flat_map(|v| v.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect();
    assert_eq!(before, after);

    let (head, meta) = shape::load(&out, &Device::Cpu).unwrap();
    assert_eq!(head.config(), trained.config(), "the head returned is the head written, threshold included");
    assert_eq!(head.config().feature_dim, net.slot_feature_dim());
    assert_eq!(meta.training["iteration"], 60);
    let report =
        evaluate_shapes(&net, &head, &short_episodes(2, 12, Split::Test), &[12], &Device::Cpu, |_| ()).unwrap();
    let tally = report.last();
    assert!(tally.objects > 0 && tally.accuracy().is_finite() && tally.iou().is_finite());

    // A filter checkpoint is not a shape head.
    let err = shape::load(&filter_weights, &Device::Cpu).expect_err("a filter is refused").to_string();
    assert!(err.contains("not a shape head"), "{err}");
}

/// Every tensor of a safetensors file, by name, as raw values.
fn tensors_of(path: &std::path::Path) -> Vec<(String, Vec<f32>)> {
    let mut tensors: Vec<_> = candle_core::safetensors::load(path, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(name, t)| (name, t.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    tensors
}

#[test]
fn a_resumed_head_run_ends_where_the_uninterrupted_one_does_and_refuses_other_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (net, _, filter_weights) = saved_small_filter(dir);
    // Cut at 5, inside a round of 4 steps: the resumed run must rebuild that round's pool.
    let whole = ShapeTrainConfig {
        iterations: 12,
        episodes_per_round: 1,
        pairs: 4,
        points: 64,
        validation_episodes: 1,
        validate_every: 1000,
        checkpoint_every: 5,
        seed: 3,
        ..ShapeTrainConfig::default()
    };
    let uninterrupted = dir.join("uninterrupted.safetensors");
    train_shape_head(&net, &filter_weights, &whole, &uninterrupted, "whole", false, |_| {}).unwrap();

    let cut = dir.join("cut.safetensors");
    let first_part = ShapeTrainConfig { iterations: 5, ..whole.clone() };
    train_shape_head(&net, &filter_weights, &first_part, &cut, "first part", false, |_| {}).unwrap();
    let mut resumed_from = Vec::new();
    train_shape_head(&net, &filter_weights, &whole, &cut, "resumed", true, |p| resumed_from.push(p.iteration)).unwrap();
    assert_eq!(resumed_from, (6..=12).collect::<Vec<_>>(), "the resumed run takes the steps the first part had not");
    assert_eq!(tensors_of(&cut), tensors_of(&uninterrupted), "the resumed head is the uninterrupted head");
    let (head, meta) = shape::load(&cut, &Device::Cpu).unwrap();
    assert_eq!(meta.training["iteration"], 12);
    assert_eq!(meta.training["command"], "first part", "the command that started the run stays recorded");
    assert_eq!(head.config(), shape::load(&uninterrupted, &Device::Cpu).unwrap().0.config());

    // A finished run, or other settings, are refused and leave the checkpoint as it was.
    let before = tensors_of(&cut);
    let err = train_shape_head(&net, &filter_weights, &whole, &cut, "again", true, |_| {}).unwrap_err();
    assert!(format!("{err:#}").contains("already trained for 12 iterations"), "{err:#}");
    let other = ShapeTrainConfig { iterations: 20, pairs: 8, ..whole.clone() };
    let err = train_shape_head(&net, &filter_weights, &other, &cut, "other", true, |_| {}).unwrap_err();
    assert!(format!("{err:#}").contains("settings differ"), "{err:#}");
    assert_eq!(tensors_of(&cut), before);
}

#[test]
fn the_shape_report_does_not_depend_on_the_thread_count() {
    // Five episodes: one batch of five on one thread, batches of two, two and one on three threads; a
    // head that reads the coarse cloud memory and the local evidence.
    let (net, _) = small_filter();
    let config = ShapeHeadConfig {
        hidden: 16,
        layers: 1,
        ..ShapeHeadConfig::for_filter(LearnedKind::Obm, net.slot_feature_dim())
    }
    .with_clouds(true)
    .with_local(true);
    let (head, _) = shape::build(config, 5, &Device::Cpu).unwrap();
    let episodes = short_episodes(5, 8, Split::Test);
    let on_threads = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut progress = Vec::new();
        let report = pool
            .install(|| evaluate_shapes(&net, &head, &episodes, &[4, 8], &Device::Cpu, |done| progress.push(done)))
            .unwrap();
        (report, progress)
    };
    let (one, one_progress) = on_threads(1);
    let (three, three_progress) = on_threads(3);
    assert!(one.last().objects > 0);
    assert_eq!(one.episodes, 5, "the report counts the episodes it scored");
    assert_eq!(one, three, "the same sums, in the same order");
    assert_eq!(one_progress, vec![5]);
    assert_eq!(three_progress, vec![2, 4, 5]);
}
