//! The memory's own view: every step of an [`Estimator`](obm_models::Estimator) in a recording.
//!
//! Entity tree (timelines: `step`, and `time` in seconds of the observation's clock). `{root}` is empty
//! for a single estimator and the estimator's name when several share a recording (`obm replay
//! --compare`), so that each one's memory sits under its own root beside the shared world:
//! ```text
//! world/house/rooms/{id}, world/house/tables/{id}   the house (static)
//! world/observations                        the input point cloud, placed on its table (per step)
//! world/truth                               ground truth of simulated sessions, labelled (per step)
//! {root}/world/slots                        instance k is slot k: radius by confidence, colour by
//!                                           class, a label "3: plant p=0.41, table 5" ("*" marks
//!                                           the updated slot)
//! {root}/world/slots/{k}/mesh               slot k's reconstructed shape, when the session has a
//!                                           shape head (logged when it changed, see [`crate::shapes`])
//! {root}/world/errors                       lines from each true object to its matched slot
//! {root}/memory/attention                   bar chart over K slots, after top-M suppression
//! {root}/memory/attention_raw               the same before suppression
//! {root}/memory/confidence                  bar chart of the slots' confidences
//! {root}/memory/relevance                   time series
//! {root}/memory/confidence_by_slot          time series of each slot's confidence ("slot k")
//! {root}/memory/updates                     a text log: which slot took the observation, and how much
//! {root}/plans/fetch/{class}                a fetch plan's way through the house, with `visits`:
//!                                           a markdown list of the places to look
//! ```
//! The slot positions are the hypotheses' own numbers (most likely table, offset on it), so a test
//! can read them back and compare them with the [`Step`] that produced them. Slots and truth are one
//! entity each with an instance per slot or object rather than an entity each: logging costs per
//! call, and a third as many calls keeps recording cheap beside the model (docs/BENCHMARKS.md).

use crate::error::{Error, Result};
use obm_models::estimator::{Hypothesis, Step};
use obm_models::fetch::FetchPlan;
use obm_models::metrics::ObjectScore;
use obm_world::episode::TruthEntry;
use obm_world::{House, ObjectClass, Observation};
use rerun::RecordingStream;

use crate::shapes::SlotMeshes;
use crate::simulation::log_house;
use obm_models::shape::{ShapeHead, SlotReadings};

/// Slots below this confidence are drawn grey and small: memory the filter has not used (yet).
const UNUSED_CONFIDENCE: f64 = 0.02;
/// Height of slot markers above the table top, so that they do not hide in it.
const SLOT_HEIGHT: f64 = 0.03;

/// Where a slot's belief lies in the world: on its most likely table, at its offset.
pub fn slot_position(house: &House, h: &Hypothesis) -> Option<[f32; 3]> {
    let table = house.table(h.table())?;
    Some(table.to_world([h.offset[0], h.offset[1], SLOT_HEIGHT]).map(|v| v as f32))
}

/// The radius of a slot's marker: its area grows with confidence.
pub fn slot_radius(confidence: f64) -> f32 {
    (0.008 + 0.06 * confidence.max(0.0).sqrt()) as f32
}

/// The label of a slot: "3: plant p=0.41, table 5".
pub fn slot_label(h: &Hypothesis, updated: bool) -> String {
    let class = h.class().map(|c| c.name()).unwrap_or("object");
    let mark = if updated { "*" } else { "" };
    format!("{mark}{}: {class} p={:.2}, table {}", h.slot, h.confidence, h.table())
}

fn class_color(class: Option<ObjectClass>) -> rerun::Color {
    let [r, g, b] = class.map(|c| c.color()).unwrap_or([120, 144, 156]);
    rerun::Color::from_rgb(r, g, b)
}

/// The entity path of `path` under an estimator's root.
fn under(root: &str, path: &str) -> String {
    if root.is_empty() { path.to_string() } else { format!("{root}/{path}") }
}

/// The rows of one entity waiting to be sent as columns.
enum Rows {
    Points {
        lens: Vec<usize>,
        positions: Vec<[f32; 3]>,
        radii: Vec<f32>,
        colors: Vec<rerun::Color>,
        labels: Vec<String>,
    },
    Strips {
        lens: Vec<usize>,
        strips: Vec<Vec<[f32; 3]>>,
        colors: Vec<rerun::Color>,
    },
    Bars(Vec<Vec<f64>>),
    Scalars {
        lens: Vec<usize>,
        values: Vec<f64>,
    },
    Text(Vec<String>),
}

struct Pending {
    steps: Vec<i64>,
    seconds: Vec<f64>,
    rows: Rows,
}

/// Logs the steps of one session: the house once, then the observation, the truth and each
/// estimator's memory per step.
///
/// Steps are buffered and sent as columns (`send_columns`: one call per entity per flush rather than
/// one per entity per step, a fraction of the cost, docs/BENCHMARKS.md) every [`FLUSH_EVERY`] steps,
/// on [`MemoryRecorder::flush`] and on [`MemoryRecorder::finish`].
pub struct MemoryRecorder {
    rec: RecordingStream,
    house: House,
    /// Steps begun so far.
    steps: u64,
    /// The step being logged: its index and its time in seconds.
    now: (i64, f64),
    pending: std::collections::BTreeMap<String, Pending>,
    buffered_steps: usize,
    flush_every: usize,
    /// Roots whose confidence series have their names logged.
    series_named: std::collections::HashSet<String>,
    /// Per root, the shape head and the meshes logged of its slots.
    meshes: std::collections::HashMap<String, SlotMeshes>,
}

/// Steps buffered before they are sent (a live viewer sees the memory this many steps late at most;
/// [`MemoryRecorder::with_flush_every`] changes it).
pub const FLUSH_EVERY: usize = 32;

impl MemoryRecorder {
    /// Logs `house` (static) into `rec` and returns a recorder for its sessions.
    pub fn new(rec: RecordingStream, house: &House) -> Result<Self> {
        log_house(&rec, house)?;
        Ok(MemoryRecorder {
            rec,
            house: house.clone(),
            steps: 0,
            now: (0, 0.0),
            pending: Default::default(),
            buffered_steps: 0,
            flush_every: FLUSH_EVERY,
            series_named: Default::default(),
            meshes: Default::default(),
        })
    }

    /// Sends every `n` steps (1: every step, for watching live).
    pub fn with_flush_every(mut self, n: usize) -> Self {
        self.flush_every = n.max(1);
        self
    }

    /// Sends the first buffer `phase` steps early (modulo the flush period), the later ones every
    /// period after it. A server's sessions started together would otherwise all send at the same
    /// step, and one request of each pays for a whole buffer at once: with 32 sessions that burst
    /// was the server's latency tail (docs/BENCHMARKS.md).
    pub fn with_flush_phase(mut self, phase: usize) -> Self {
        self.buffered_steps = phase % self.flush_every;
        self
    }

    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// Steps logged so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Starts step `index`, whose observation happened `seconds` into the session. Completes the
    /// previous step, and sends the buffer when it holds [`FLUSH_EVERY`] steps.
    pub fn begin_step(&mut self, index: u64, seconds: f64) {
        if self.steps > 0 {
            self.buffered_steps += 1;
            if self.buffered_steps >= self.flush_every
                && let Err(e) = self.send_pending()
            {
                eprintln!("warning: recording steps failed: {e:#}");
            }
        }
        self.now = (index as i64, seconds);
        self.steps = self.steps.max(index + 1);
    }

    fn push(&mut self, entity: String, empty: impl FnOnce() -> Rows, add: impl FnOnce(&mut Rows)) {
        let (step, seconds) = self.now;
        let p = self.pending.entry(entity).or_insert_with(|| Pending { steps: vec![], seconds: vec![], rows: empty() });
        p.steps.push(step);
        p.seconds.push(seconds);
        add(&mut p.rows);
    }

    fn push_points(
        &mut self,
        entity: String,
        positions: Vec<[f32; 3]>,
        radii: Vec<f32>,
        colors: Vec<rerun::Color>,
        labels: Vec<String>,
    ) {
        let empty = || Rows::Points { lens: vec![], positions: vec![], radii: vec![], colors: vec![], labels: vec![] };
        self.push(entity, empty, |rows| {
            if let Rows::Points { lens, positions: p, radii: r, colors: c, labels: l } = rows {
                lens.push(positions.len());
                p.extend(positions);
                r.extend(radii);
                c.extend(colors);
                l.extend(labels);
            }
        });
    }

    /// Sends the buffered steps as columns, one chunk per entity. An entity that fails does not keep
    /// the others from being sent; the first error is returned.
    fn send_pending(&mut self) -> Result<()> {
        let mut first_error = None;
        for (entity, p) in std::mem::take(&mut self.pending) {
            if let Err(e) = self.send_entity(&entity, p) {
                first_error.get_or_insert(Error::Entity { entity, cause: Box::new(e) });
            }
        }
        self.buffered_steps = 0;
        first_error.map_or(Ok(()), Err)
    }

    fn send_entity(&self, entity: &str, p: Pending) -> Result<()> {
        use rerun::TimeColumn;
        let times = [TimeColumn::new_sequence("step", p.steps), TimeColumn::new_duration_secs("time", p.seconds)];
        // Every component of an archetype is partitioned by the same row lengths.
        let columns: Vec<rerun::SerializedComponentColumn> = match p.rows {
            Rows::Points { lens, positions, radii, colors, labels } => {
                let mut points =
                    rerun::Points3D::update_fields().with_positions(positions).with_radii(radii).with_colors(colors);
                if !labels.is_empty() {
                    points = points.with_labels(labels);
                }
                points.columns(lens)?.collect()
            }
            Rows::Strips { lens, strips, colors } => {
                rerun::LineStrips3D::update_fields().with_strips(strips).with_colors(colors).columns(lens)?.collect()
            }
            Rows::Bars(values) => rerun::BarChart::update_fields()
                .with_many_values(values.into_iter().map(rerun::components::TensorData::from))
                .columns_of_unit_batches()?
                .collect(),
            Rows::Scalars { lens, values } => {
                rerun::Scalars::update_fields().with_scalars(values).columns(lens)?.collect()
            }
            Rows::Text(texts) => {
                rerun::TextLog::update_fields().with_many_text(texts).columns_of_unit_batches()?.collect()
            }
        };
        self.rec.send_columns(entity, times, columns)?;
        Ok(())
    }

    /// Sends every buffered step to the sinks and flushes them (a missing live viewer does not fail it).
    pub fn flush(&mut self) -> Result<()> {
        self.send_pending()?;
        if let Err(e) = self.rec.flush_with_timeout(std::time::Duration::from_secs(2)) {
            eprintln!("warning: the recording could not be flushed to every sink: {e}");
        }
        Ok(())
    }

    /// The input: the point cloud placed on its table in world coordinates (no points for empty looks).
    pub fn log_observation(&mut self, obs: &Observation) -> Result<()> {
        let cloud = obs.detection().and_then(|d| {
            let table = self.house.table(d.table)?;
            let points = d.points.as_ref()?;
            let world: Vec<[f32; 3]> = points
                .iter()
                .map(|p| table.to_world([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]).map(|v| v as f32))
                .collect();
            Some((world, d.class))
        });
        let (world, class) = cloud.unwrap_or_default();
        let n = world.len();
        self.push_points("world/observations".into(), world, vec![0.002; n], vec![class_color(class); n], vec![]);
        Ok(())
    }

    /// Ground truth (simulated sessions): every object seen so far, where it is now.
    pub fn log_truth(&mut self, truth: &[TruthEntry]) -> Result<()> {
        let (mut positions, mut labels) = (vec![], vec![]);
        for entry in truth {
            let TruthEntry::Object { object, class, table, offset, mesh, .. } = entry else { continue };
            let table =
                self.house.table(*table).ok_or_else(|| Error::Invalid("the truth names an unknown table".into()))?;
            positions.push(table.to_world([offset[0], offset[1], SLOT_HEIGHT]).map(|v| v as f32));
            labels.push(format!("true {object}: {class} {mesh}"));
        }
        let n = positions.len();
        self.push_points(
            "world/truth".into(),
            positions,
            vec![0.012; n],
            vec![rerun::Color::from_rgb(255, 255, 255); n],
            labels,
        );
        Ok(())
    }

    /// One estimator's memory after the step, under `root` ("" for a single estimator). With the truth
    /// and its matching to the slots ([`obm_models::metrics::score`] of this step), each true object's
    /// error is drawn as a line from it to its slot.
    pub fn log_memory(
        &mut self,
        root: &str,
        step: &Step,
        matched: Option<(&[TruthEntry], &[ObjectScore])>,
    ) -> Result<()> {
        let k = step.hypotheses.len();
        if self.series_named.insert(root.to_string()) {
            let names: Vec<String> = (0..k).map(|s| format!("slot {s}")).collect();
            self.rec
                .log_static(under(root, "memory/confidence_by_slot"), &rerun::SeriesLines::new().with_names(names))?;
        }

        // Instance k of the slots entity is slot k, at every step: select it to follow one slot.
        let updated = updated_slot(step);
        let (mut positions, mut radii, mut colors, mut labels) = (vec![], vec![], vec![], vec![]);
        for h in &step.hypotheses {
            // A slot whose most likely table is not in the house (a model trained on more tables)
            // is drawn at the origin, grey.
            let p = slot_position(&self.house, h);
            let used = h.confidence >= UNUSED_CONFIDENCE && p.is_some();
            positions.push(p.unwrap_or([0.0; 3]));
            radii.push(slot_radius(h.confidence));
            colors.push(if used { class_color(h.class()) } else { rerun::Color::from_rgb(170, 170, 170) });
            labels.push(if used { slot_label(h, updated == Some(h.slot)) } else { String::new() });
        }
        self.push_points(under(root, "world/slots"), positions, radii, colors, labels);

        if let Some((truth, scores)) = matched {
            let lines: Vec<Vec<[f32; 3]>> = scores
                .iter()
                .filter_map(|s| {
                    let TruthEntry::Object { table, offset, .. } = truth.iter().find(|e| e.object() == s.object)?
                    else {
                        return None;
                    };
                    let from = self.house.table(*table)?.to_world([offset[0], offset[1], SLOT_HEIGHT]);
                    let to = slot_position(&self.house, step.hypotheses.iter().find(|h| h.slot == s.slot)?)?;
                    Some(vec![from.map(|v| v as f32), to])
                })
                .collect();
            let red = rerun::Color::from_rgb(229, 57, 53);
            self.push(
                under(root, "world/errors"),
                || Rows::Strips { lens: vec![], strips: vec![], colors: vec![] },
                |rows| {
                    if let Rows::Strips { lens, strips, colors } = rows {
                        lens.push(lines.len());
                        colors.extend(std::iter::repeat_n(red, lines.len()));
                        strips.extend(lines);
                    }
                },
            );
        }

        let confidence: Vec<f64> = step.hypotheses.iter().map(|h| h.confidence).collect();
        let bars = |v: Vec<f64>| {
            move |rows: &mut Rows| {
                if let Rows::Bars(all) = rows {
                    all.push(v);
                }
            }
        };
        self.push(under(root, "memory/confidence"), || Rows::Bars(vec![]), bars(confidence.clone()));
        self.push(
            under(root, "memory/confidence_by_slot"),
            || Rows::Scalars { lens: vec![], values: vec![] },
            |rows| {
                if let Rows::Scalars { lens, values } = rows {
                    lens.push(confidence.len());
                    values.extend(&confidence);
                }
            },
        );
        if !step.attention.is_empty() {
            self.push(under(root, "memory/attention"), || Rows::Bars(vec![]), bars(step.attention.clone()));
        }
        if !step.attention_raw.is_empty() {
            self.push(under(root, "memory/attention_raw"), || Rows::Bars(vec![]), bars(step.attention_raw.clone()));
        }
        let relevance = step.relevance;
        self.push(
            under(root, "memory/relevance"),
            || Rows::Scalars { lens: vec![], values: vec![] },
            |rows| {
                if let Rows::Scalars { lens, values } = rows {
                    lens.push(1);
                    values.push(relevance);
                }
            },
        );
        let line = update_line(step, updated);
        self.push(
            under(root, "memory/updates"),
            || Rows::Text(vec![]),
            |rows| {
                if let Rows::Text(all) = rows {
                    all.push(line);
                }
            },
        );
        Ok(())
    }

    /// Draws the slots of `root` as meshes from now on, decoded by `head` (see [`crate::shapes`]).
    pub fn set_shape_head(&mut self, root: &str, head: ShapeHead) {
        self.meshes.insert(root.to_string(), SlotMeshes::new(head));
    }

    /// Meshes logged so far, over every root.
    pub fn meshes_logged(&self) -> usize {
        self.meshes.values().map(|m| m.meshes_logged).sum()
    }

    /// The slots' meshes of `root` after the step, from the estimator's slot features and, for heads
    /// that read it, its cloud memory (nothing without a shape head for the root).
    pub fn log_shapes(&mut self, root: &str, step: &Step, slots: SlotReadings) -> Result<()> {
        let Some(meshes) = self.meshes.get_mut(root) else { return Ok(()) };
        self.rec.set_time_sequence("step", self.now.0);
        self.rec.set_duration_secs("time", self.now.1);
        meshes.log(&self.rec, &self.house, |p| under(root, p), step, slots)
    }

    /// A fetch plan: the way on the floor (at knee height, so that it clears the tables' legs in the
    /// view) and a markdown list of the visits, under `plans/fetch/{class}` (or `plans/slot/{k}`).
    pub fn log_fetch_plan(&self, root: &str, plan: &FetchPlan) -> Result<()> {
        // At the current step (time is per thread: set it on the thread that logs).
        self.rec.set_time_sequence("step", self.now.0);
        self.rec.set_duration_secs("time", self.now.1);
        let name = match (plan.class, plan.visits.first()) {
            (Some(c), _) => format!("plans/fetch/{}", c.name()),
            (None, Some(v)) => format!("plans/slot/{}", v.slot),
            (None, None) => return Ok(()),
        };
        let knee = |p: &[f64; 2]| [p[0] as f32, p[1] as f32, 0.3];
        let way: Vec<[f32; 3]> = plan.path.iter().map(knee).collect();
        // The search after the visits, thinner and grey: from the last visit through every table it looks at.
        let search_way: Vec<[f32; 3]> = plan.search_path.iter().map(knee).collect();
        let cyan = rerun::Color::from_rgb(0, 172, 193);
        let strips = if plan.search.is_empty() {
            rerun::LineStrips3D::new([way]).with_colors([cyan]).with_radii([0.01])
        } else {
            rerun::LineStrips3D::new([way, search_way])
                .with_colors([cyan, rerun::Color::from_rgb(158, 158, 158)])
                .with_radii([0.01, 0.004])
        };
        self.rec.log(under(root, &name), &strips)?;
        let mut text = match plan.class {
            Some(c) => format!("## Fetch a {c}\n\n"),
            None => "## Go to a slot\n\n".to_string(),
        };
        if plan.visits.is_empty() {
            text += "No slot holds an object of this class: nowhere to look yet.\n";
        }
        for (i, v) in plan.visits.iter().enumerate() {
            text += &format!(
                "{}. slot {} on table {} (confidence {:.2}{}), {:.2} m on\n",
                i + 1,
                v.slot,
                v.table,
                v.confidence,
                v.class_probability.map(|p| format!(", class {p:.2}")).unwrap_or_default(),
                v.distance
            );
        }
        if !plan.search.is_empty() {
            let tables: Vec<String> = plan.search.iter().map(|l| l.table.to_string()).collect();
            text += &format!("\nIf none holds one, search tables {} (nearest first).\n", tables.join(", "));
        }
        text += &format!("\nTotal way: {:.2} m (the visits).\n", plan.length);
        self.rec.log(under(root, &format!("{name}/visits")), &rerun::TextDocument::from_markdown(text))?;
        Ok(())
    }

    /// Flushes and closes the recording: the file sink writes its footer when the stream goes.
    /// A live viewer that is missing or slow never fails this (in rerun 0.36: a gRPC sink to nowhere
    /// makes flushing fail after a few seconds).
    pub fn finish(mut self) {
        if let Err(e) = self.flush() {
            eprintln!("warning: recording the last steps failed: {e:#}");
        }
    }
}

/// The slot the step's observation went to: the largest attention weight, if the observation counted.
pub fn updated_slot(step: &Step) -> Option<usize> {
    if step.relevance <= 0.0 || step.attention.is_empty() {
        return None;
    }
    let k = obm_models::estimator::argmax(&step.attention);
    (step.attention[k] > 0.0).then_some(k)
}

fn update_line(step: &Step, updated: Option<usize>) -> String {
    match updated {
        None if step.relevance <= 0.0 => "empty look: no slot changes, time passes".into(),
        None => format!("relevance {:.2}, no attention", step.relevance),
        Some(k) => {
            let mut shares: Vec<(usize, f64)> =
                step.attention.iter().copied().enumerate().filter(|(_, a)| *a > 0.0).collect();
            shares.sort_by(|a, b| b.1.total_cmp(&a.1));
            let list: Vec<String> = shares.iter().map(|(i, a)| format!("slot {i} {a:.2}")).collect();
            format!("to slot {k} (relevance {:.2}; attention {})", step.relevance, list.join(", "))
        }
    }
}
