//! Shape metrics: the paper's voxel accuracy and the IoU of the occupied voxels, per true object, of
//! the slot the household matching assigns to it (the matching of [`crate::metrics::score`]: the J most
//! confident slots, several objects may share one).
//!
//! Beside the head's numbers, two references from the true class alone: the class template (the share
//! of the class's training meshes occupying each voxel, turned by the true yaw, occupied from 1/2) is
//! what knowing the class and the pose scores, and the same template averaged over every yaw
//! ("any pose") what knowing the class only scores. A head above the first has learnt something about
//! the instance; a head at the second has learnt the class and no more.

use std::collections::{BTreeMap, HashMap};
use std::sync::OnceLock;

use candle_core::{DType, Device, Result, Tensor};
use obm_world::episode::{Episode, TruthEntry};
use obm_world::object::{MeshId, ObjectClass};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::clouds::CloudMemory;
use super::local::Hit;
use super::target::{aligned_occupancy, class_template, turn};
use super::{ShapeHead, ShapeHeadConfig};
use crate::estimator::argmax;
use crate::features::EpisodeBatch;
use crate::learned::estimator::step_of;
use crate::learned::{BatchTensors, SlotFilter, StepOutput};
use crate::metrics::score;

/// One true object after some observations and the slot matched to it.
#[derive(Debug, Clone)]
pub struct SlotMatch {
    /// Index of the episode in the slice given.
    pub episode: usize,
    /// Observations so far (the step count of the household reports).
    pub observations: usize,
    pub object: u32,
    pub class: ObjectClass,
    pub mesh: MeshId,
    pub yaw: f64,
    pub slot: usize,
    /// The slot's most likely class.
    pub slot_class: Option<ObjectClass>,
    /// What the head is conditioned on: the slot's feature (and its cloud memory, for heads that read it).
    pub feature: Vec<f32>,
    /// The slot's fine hits, for heads that read local evidence ([`super::local`]; empty otherwise).
    pub hits: Vec<Hit>,
}

/// What of a slot's cloud memory ([`CloudMemory`], which needs the filter's slot attention) the
/// matches carry beside the slot's feature: what a head reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoryReading {
    /// The coarse cloud memory, appended to the feature.
    pub clouds: bool,
    /// The fine hits ([`SlotMatch::hits`]).
    pub local: bool,
}

impl MemoryReading {
    /// The slot's feature alone.
    pub const NONE: MemoryReading = MemoryReading { clouds: false, local: false };
    /// The feature and the coarse cloud memory.
    pub const CLOUDS: MemoryReading = MemoryReading { clouds: true, local: false };

    /// What `head` reads.
    pub fn of(head: &ShapeHeadConfig) -> Self {
        MemoryReading { clouds: head.clouds, local: head.local }
    }

    fn any(self) -> bool {
        self.clouds || self.local
    }
}

/// Which slot each true object is paired with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pairing {
    /// The slot the household matching gives it: what the shape metrics score.
    #[default]
    Matched,
    /// The slot that holds it: the most attended slot of its last detection, as long as no other
    /// object's detection has gone there since; objects without such a slot are left out. Training
    /// pairs for a head that should draw what a slot holds: a matched slot holds another object
    /// about a quarter of the time (lab/NOTEBOOK.md, Shapes), and a head trained on those pairs hedges
    /// towards the other classes' shapes. Needs slot attention (OBM-Net).
    Holding,
}

obm_world::named_enum!(Pairing, "pairing", { Matched => "matched", Holding => "holding" });

/// Runs `net` over `episodes` (in batches, as validation does) and pairs every true object with a slot
/// after each observation count `at` accepts, by `pairing`, each match carrying what `reading` names
/// of its slot's cloud memory.
pub fn slot_matches<M: SlotFilter>(
    net: &M,
    episodes: &[Episode],
    at: impl Fn(usize) -> bool,
    reading: MemoryReading,
    pairing: Pairing,
    device: &Device,
) -> crate::Result<Vec<SlotMatch>> {
    let mut matches = Vec::new();
    for (c, chunk) in episodes.chunks(64).enumerate() {
        let batch = EpisodeBatch::from_episodes(chunk, &net.dims())?;
        let tensors = BatchTensors::new(&batch, device)?;
        let outputs = net.unroll(&tensors, |_| None)?;
        // Each step's update weights, read once for the whole batch, when the clouds or the pairing need them.
        let weights =
            if reading.any() || pairing == Pairing::Holding { Some(update_weights::<M>(&outputs)?) } else { None };
        for (b, episode) in chunk.iter().enumerate() {
            let mut memory = CloudMemory::new(net.slots());
            // Holding: each object's slot, and each slot's last object.
            let (mut written_to, mut last_writer) = (HashMap::new(), HashMap::new());
            for (t, (out, step)) in outputs.iter().zip(&episode.steps).enumerate() {
                if let Some(weights) = &weights {
                    if reading.any() {
                        memory.update(&step.obs, &weights[t].attention[b], weights[t].relevance[b]);
                    }
                    if let Some(object) = step.observed {
                        let slot = argmax(&weights[t].attention[b]);
                        written_to.insert(object, slot);
                        last_writer.insert(slot, object);
                    }
                }
                let observations = t + 1;
                if !at(observations) || step.truth.is_empty() {
                    continue;
                }
                let hypotheses = step_of(out, b)?.hypotheses;
                let features = out.slot_features.get(b)?.to_vec2::<f32>()?;
                let objects = step.truth.iter().filter_map(|e| match e {
                    TruthEntry::Object { object, class, mesh, yaw, .. } => Some((*object, *class, *mesh, *yaw)),
                    TruthEntry::Vector { .. } => None,
                });
                let pairs: Vec<_> = match pairing {
                    Pairing::Matched => {
                        score(&hypotheses, &step.truth).into_iter().zip(objects).map(|(s, o)| (s.slot, o)).collect()
                    }
                    Pairing::Holding => objects
                        .filter_map(|o| {
                            let slot = *written_to.get(&o.0)?;
                            (last_writer.get(&slot) == Some(&o.0)).then_some((slot, o))
                        })
                        .collect(),
                };
                for (slot, (object, class, mesh, yaw)) in pairs {
                    let mut feature = features[slot].clone();
                    if reading.clouds {
                        feature.extend_from_slice(&memory.slots()[slot]);
                    }
                    let hits = if reading.local { memory.hits()[slot].clone() } else { Vec::new() };
                    matches.push(SlotMatch {
                        episode: c * 64 + b,
                        observations,
                        object,
                        class,
                        mesh,
                        yaw,
                        slot,
                        slot_class: hypotheses[slot].class(),
                        feature,
                        hits,
                    });
                }
            }
        }
    }
    Ok(matches)
}

/// One step's weights of the gated update for a batch, what the cloud memory is gathered with (as
/// [`step_of`] reads them for one session).
struct UpdateWeights {
    /// [B][K], after suppression.
    attention: Vec<Vec<f64>>,
    /// [B].
    relevance: Vec<f64>,
}

/// Each step's [`UpdateWeights`]; an error for a filter without slot attention.
fn update_weights<M: SlotFilter>(outputs: &[StepOutput]) -> crate::Result<Vec<UpdateWeights>> {
    outputs
        .iter()
        .map(|out| {
            let attention = out.attention.as_ref().ok_or_else(|| {
                crate::Error::Unsupported(format!(
                    "the {} has no slot attention to gather its slots' clouds with",
                    M::KIND.title()
                ))
            })?;
            Ok(UpdateWeights {
                attention: attention.to_dtype(DType::F64)?.to_vec2::<f64>()?,
                relevance: out.relevance.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?,
            })
        })
        .collect()
}

/// Voxel accuracy and IoU of one predicted grid (probabilities, occupied from `threshold`) against the
/// truth.
pub fn grid_scores(predicted: &[f32], truth: &[bool], threshold: f32) -> (f64, f64) {
    let (mut right, mut both, mut either) = (0usize, 0usize, 0usize);
    for (&p, &t) in predicted.iter().zip(truth) {
        let occupied = p >= threshold;
        right += usize::from(occupied == t);
        both += usize::from(occupied && t);
        either += usize::from(occupied || t);
    }
    let iou = if either == 0 { 1.0 } else { both as f64 / either as f64 };
    (right as f64 / truth.len() as f64, iou)
}

/// Sums over scored objects.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ShapeTally {
    pub objects: usize,
    pub accuracy_sum: f64,
    pub iou_sum: f64,
    pub template_accuracy_sum: f64,
    pub template_iou_sum: f64,
    #[serde(default)]
    pub any_pose_accuracy_sum: f64,
    #[serde(default)]
    pub any_pose_iou_sum: f64,
    /// Objects whose matched slot's most likely class is theirs.
    #[serde(default)]
    pub right_class: usize,
    /// The IoU summed over those objects only: the head on slots that hold the object (the rest is
    /// what the filter's association costs).
    #[serde(default)]
    pub right_class_iou_sum: f64,
}

impl ShapeTally {
    fn add(&mut self, head: (f64, f64), template: (f64, f64), any_pose: (f64, f64), right_class: bool) {
        self.objects += 1;
        self.right_class += usize::from(right_class);
        if right_class {
            self.right_class_iou_sum += head.1;
        }
        self.accuracy_sum += head.0;
        self.iou_sum += head.1;
        self.template_accuracy_sum += template.0;
        self.template_iou_sum += template.1;
        self.any_pose_accuracy_sum += any_pose.0;
        self.any_pose_iou_sum += any_pose.1;
    }

    fn mean(&self, sum: f64) -> f64 {
        if self.objects == 0 { f64::NAN } else { sum / self.objects as f64 }
    }

    pub fn accuracy(&self) -> f64 {
        self.mean(self.accuracy_sum)
    }

    pub fn iou(&self) -> f64 {
        self.mean(self.iou_sum)
    }

    pub fn template_accuracy(&self) -> f64 {
        self.mean(self.template_accuracy_sum)
    }

    pub fn template_iou(&self) -> f64 {
        self.mean(self.template_iou_sum)
    }

    pub fn any_pose_accuracy(&self) -> f64 {
        self.mean(self.any_pose_accuracy_sum)
    }

    pub fn any_pose_iou(&self) -> f64 {
        self.mean(self.any_pose_iou_sum)
    }

    /// The share of objects whose matched slot has their class (the head decodes that slot).
    pub fn class_accuracy(&self) -> f64 {
        self.mean(self.right_class as f64)
    }

    /// The mean IoU of the objects whose matched slot has their class.
    pub fn right_class_iou(&self) -> f64 {
        if self.right_class == 0 { f64::NAN } else { self.right_class_iou_sum / self.right_class as f64 }
    }

    fn figures(&self) -> ShapeFigures {
        ShapeFigures {
            objects: self.objects,
            voxel_accuracy: self.accuracy(),
            iou: self.iou(),
            class_template_voxel_accuracy: self.template_accuracy(),
            class_template_iou: self.template_iou(),
            class_template_any_pose_voxel_accuracy: self.any_pose_accuracy(),
            class_template_any_pose_iou: self.any_pose_iou(),
            matched_slot_class_accuracy: self.class_accuracy(),
            iou_where_the_slot_class_is_right: self.right_class_iou(),
        }
    }
}

/// Shape scores by observation count, and per class at the last count.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShapeReport {
    pub episodes: usize,
    pub at: BTreeMap<usize, ShapeTally>,
    pub per_class: BTreeMap<&'static str, ShapeTally>,
}

impl ShapeReport {
    /// The tally at the largest observation count.
    pub fn last(&self) -> ShapeTally {
        self.at.values().next_back().cloned().unwrap_or_default()
    }

    /// The figures a run's JSON holds: the scores by observation count, and by class at the last.
    pub fn figures(&self) -> ShapeReportFigures {
        ShapeReportFigures {
            episodes: self.episodes,
            at: self.at.iter().map(|(k, v)| (*k, v.figures())).collect(),
            per_class: self.per_class.iter().map(|(k, v)| (*k, v.figures())).collect(),
        }
    }
}

/// What `obm eval --task shape --json` writes as a head's report: [`ShapeTally`]'s scores by
/// observation count (`at`) and by class at the last count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShapeReportFigures {
    pub episodes: usize,
    pub at: BTreeMap<usize, ShapeFigures>,
    pub per_class: BTreeMap<&'static str, ShapeFigures>,
}

/// The shape scores of one set of matched objects (see [`ShapeTally`]'s methods).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShapeFigures {
    pub objects: usize,
    pub voxel_accuracy: f64,
    pub iou: f64,
    pub class_template_voxel_accuracy: f64,
    pub class_template_iou: f64,
    pub class_template_any_pose_voxel_accuracy: f64,
    pub class_template_any_pose_iou: f64,
    pub matched_slot_class_accuracy: f64,
    pub iou_where_the_slot_class_is_right: f64,
}

/// Scores `head` over `net`'s slots on `episodes` after each of `steps` observations; `progress` is
/// told the episodes done. The grids and scores are computed in parallel and summed in episode order,
/// so the report does not depend on the thread count.
pub fn evaluate_shapes<M: SlotFilter>(
    net: &M,
    head: &ShapeHead,
    episodes: &[Episode],
    steps: &[usize],
    device: &Device,
    progress: impl FnMut(usize),
) -> crate::Result<ShapeReport> {
    let last = steps.iter().copied().max().unwrap_or(0);
    let mut report = ShapeReport { episodes: episodes.len(), ..ShapeReport::default() };
    // Each class's template and its any-pose average, made the first time the class is met.
    let templates: [OnceLock<(Vec<f32>, Vec<f32>)>; ObjectClass::ALL.len()] = Default::default();
    let threshold = head.config().threshold;
    let scored = map_matched(
        net,
        head,
        episodes,
        steps,
        device,
        |m, grid| {
            let truth = aligned_occupancy(m.mesh, m.yaw);
            let (template, any_pose) = templates[m.class.index()].get_or_init(|| {
                let template = class_template(m.class);
                let any_pose = any_pose_template(&template);
                (template, any_pose)
            });
            let head_scores = grid_scores(grid, &truth, threshold);
            let template_scores = grid_scores(&turn(template, m.yaw, 0.0), &truth, 0.5);
            let any_pose_scores = grid_scores(any_pose, &truth, 0.5);
            (m.observations, m.class, head_scores, template_scores, any_pose_scores, m.slot_class == Some(m.class))
        },
        progress,
    )?;
    for (observations, class, head_scores, template_scores, any_pose_scores, right) in scored {
        report.at.entry(observations).or_default().add(head_scores, template_scores, any_pose_scores, right);
        if observations == last {
            report.per_class.entry(class.name()).or_default().add(head_scores, template_scores, any_pose_scores, right);
        }
    }
    Ok(report)
}

/// A template averaged over 32 evenly spaced yaws: the shape of a class whose pose is unknown.
pub fn any_pose_template(template: &[f32]) -> Vec<f32> {
    const YAWS: usize = 32;
    let mut mean = vec![0f32; template.len()];
    for i in 0..YAWS {
        let yaw = i as f64 * std::f64::consts::TAU / YAWS as f64;
        for (m, v) in mean.iter_mut().zip(turn(template, yaw, 0.0)) {
            *m += v / YAWS as f32;
        }
    }
    mean
}

/// The thresholds training chooses among.
pub const THRESHOLD_CANDIDATES: [f32; 9] = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5];

/// The mean voxel accuracy and IoU of grids at each of a list of candidate thresholds, added one
/// grid at a time (no grid is kept), to choose the threshold with the best mean IoU.
#[derive(Debug, Clone)]
pub struct ThresholdSearch<'a> {
    candidates: &'a [f32],
    /// (accuracy, IoU) sums per candidate.
    sums: Vec<(f64, f64)>,
    grids: usize,
}

impl<'a> ThresholdSearch<'a> {
    pub fn new(candidates: &'a [f32]) -> Self {
        ThresholdSearch { candidates, sums: vec![(0.0, 0.0); candidates.len()], grids: 0 }
    }

    /// Scores one predicted grid against its truth at every candidate.
    pub fn add(&mut self, predicted: &[f32], truth: &[bool]) {
        for (sum, &t) in self.sums.iter_mut().zip(self.candidates) {
            let (accuracy, iou) = grid_scores(predicted, truth, t);
            sum.0 += accuracy;
            sum.1 += iou;
        }
        self.grids += 1;
    }

    /// The candidate with the best mean IoU, with its mean voxel accuracy and IoU.
    pub fn best(&self) -> crate::Result<(f32, f64, f64)> {
        let (best, sum) = self
            .candidates
            .iter()
            .zip(&self.sums)
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
            .ok_or_else(|| crate::Error::Invalid("no candidate thresholds".into()))?;
        let n = self.grids.max(1) as f64;
        Ok((*best, sum.0 / n, sum.1 / n))
    }
}

/// The threshold among `candidates` that maximises the mean IoU of `head` on `episodes` after `steps`,
/// with the voxel accuracy and IoU it gives.
pub fn best_threshold<M: SlotFilter>(
    net: &M,
    head: &ShapeHead,
    episodes: &[Episode],
    steps: &[usize],
    candidates: &[f32],
    device: &Device,
) -> crate::Result<(f32, f64, f64)> {
    let mut search = ThresholdSearch::new(candidates);
    predict_matched(net, head, episodes, steps, device, |m, grid| search.add(grid, &aligned_occupancy(m.mesh, m.yaw)))?;
    search.best()
}

/// Episodes per filter batch of the shape metrics (as validation batches them).
const CHUNK: usize = 64;

/// One batch of episodes' matches and the head's grid of every matched slot.
struct ChunkGrids {
    matches: Vec<SlotMatch>,
    /// Each distinct (episode, step, slot), sorted: several objects may share a slot.
    keys: Vec<(usize, usize, usize)>,
    grids: Vec<Vec<f32>>,
}

impl ChunkGrids {
    fn new<M: SlotFilter>(
        net: &M,
        head: &ShapeHead,
        chunk: &[Episode],
        steps: &[usize],
        device: &Device,
    ) -> crate::Result<Self> {
        let reading = MemoryReading::of(head.config());
        let matches = slot_matches(net, chunk, |t| steps.contains(&t), reading, Pairing::Matched, device)?;
        let mut keys: Vec<(usize, usize, usize)> =
            matches.iter().map(|m| (m.episode, m.observations, m.slot)).collect();
        keys.sort_unstable();
        keys.dedup();
        let mut grids = Vec::with_capacity(keys.len());
        for part in keys.chunks(16) {
            let firsts: Vec<&SlotMatch> = part
                .iter()
                .map(|key| {
                    matches.iter().find(|m| (m.episode, m.observations, m.slot) == *key).expect("a match per key")
                })
                .collect();
            grids.extend(match_grids(head, &firsts, device)?);
        }
        Ok(ChunkGrids { matches, keys, grids })
    }

    fn grid_of(&self, m: &SlotMatch) -> &[f32] {
        &self.grids[self.keys.binary_search(&(m.episode, m.observations, m.slot)).expect("a grid per key")]
    }
}

/// Runs [`ChunkGrids::new`] on the batches of `episodes`, as many at once as rayon has threads, and
/// hands them to `each` in episode order, with the count of episodes done so far. The order, and so
/// every sum taken over the matches, does not depend on the thread count, nor do the filter's outputs
/// on how the episodes are batched (each episode is unrolled on its own row); at most one batch per
/// thread is held (a batch of 64 episodes' grids is about 250 MB).
fn for_each_chunk<M: SlotFilter>(
    net: &M,
    head: &ShapeHead,
    episodes: &[Episode],
    steps: &[usize],
    device: &Device,
    mut each: impl FnMut(ChunkGrids, usize),
) -> crate::Result<()> {
    let threads = rayon::current_num_threads().max(1);
    // Fewer episodes than a batch per thread are split evenly, so every thread has a batch.
    let batch = CHUNK.min(episodes.len().div_ceil(threads)).max(1);
    let mut done = 0;
    for part in episodes.chunks(batch * threads) {
        let chunks: Vec<ChunkGrids> = part
            .par_chunks(batch)
            .map(|chunk| ChunkGrids::new(net, head, chunk, steps, device))
            .collect::<crate::Result<_>>()?;
        for (chunk, its_episodes) in chunks.into_iter().zip(part.chunks(batch)) {
            done += its_episodes.len();
            each(chunk, done);
        }
    }
    Ok(())
}

/// Calls `visit` with every true object's match after `steps` and the head's grid for its slot, in
/// episode order. The grids are computed in parallel ([`for_each_chunk`]), the visits one at a time.
pub fn predict_matched<M: SlotFilter>(
    net: &M,
    head: &ShapeHead,
    episodes: &[Episode],
    steps: &[usize],
    device: &Device,
    mut visit: impl FnMut(&SlotMatch, &[f32]),
) -> crate::Result<()> {
    for_each_chunk(net, head, episodes, steps, device, |chunk, _| {
        for m in &chunk.matches {
            visit(m, chunk.grid_of(m));
        }
    })
}

/// `f` of every true object's match after `steps` and the head's grid for its slot, in episode
/// order; the grids and the calls of `f` run in parallel, so the result does not depend on the
/// thread count. `progress` is told the episodes done after each batch.
pub fn map_matched<M: SlotFilter, R: Send>(
    net: &M,
    head: &ShapeHead,
    episodes: &[Episode],
    steps: &[usize],
    device: &Device,
    f: impl Fn(&SlotMatch, &[f32]) -> R + Sync,
    mut progress: impl FnMut(usize),
) -> crate::Result<Vec<R>> {
    let mut out = Vec::new();
    for_each_chunk(net, head, episodes, steps, device, |chunk, done| {
        out.extend(chunk.matches.par_iter().map(|m| f(m, chunk.grid_of(m))).collect::<Vec<R>>());
        progress(done);
    })?;
    Ok(out)
}

/// The head's grids of `matches`' slots, with their local evidence when the head reads it.
pub fn match_grids(head: &ShapeHead, matches: &[&SlotMatch], device: &Device) -> Result<Vec<Vec<f32>>> {
    let evidence: Option<Vec<Vec<f32>>> =
        head.config().local.then(|| matches.par_iter().map(|m| super::local::features(&m.hits)).collect());
    head.grids(&feature_tensor(matches, device)?, evidence.as_deref())
}

/// The head's logits at `points` [N, P, 3] of `matches`' slots, with their local evidence there when the
/// head reads it: training's path.
pub fn match_logits(head: &ShapeHead, matches: &[&SlotMatch], points: &Tensor, device: &Device) -> Result<Tensor> {
    let evidence = if head.config().local {
        let hits: Vec<&[Hit]> = matches.iter().map(|m| m.hits.as_slice()).collect();
        Some(super::local::at_points(&hits, points)?)
    } else {
        None
    };
    head.logits(&feature_tensor(matches, device)?, points, evidence.as_ref())
}

/// Features [N, F] of matches, as a tensor.
pub fn feature_tensor(matches: &[&SlotMatch], device: &Device) -> Result<Tensor> {
    let width = matches.first().map_or(0, |m| m.feature.len());
    let data: Vec<f32> = matches.iter().flat_map(|m| m.feature.iter().copied()).collect();
    Tensor::from_vec(data, (matches.len(), width), device)
}
