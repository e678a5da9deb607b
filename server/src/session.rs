//! One household's live memory: its house, its estimator (OBM-Net by default, or one of the paper's
//! learned baselines, behind the [`Estimator`] seam), its log position and its recording.
//!
//! A batch of observations is checked against the house first (bad input changes nothing), stepped
//! on a *copy* of the memory, written to the durable log, and only then does the copy replace the
//! memory: a failure anywhere before the commit leaves the session exactly as it was, and nothing
//! acknowledged is ever missing from the log.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::time::Instant;

use obm_models::OnFile;
use obm_models::estimator::{Estimator, Hypothesis, MemorySnapshot, Step};
use obm_models::fetch::{self, FetchPlan};
use obm_models::learned::LearnedNet;
use obm_viewer::recording::{self, Sinks};
use obm_viewer::{MemoryRecorder, memory_layout};
use obm_world::sim::{Configuration, HouseholdConfig};
use obm_world::{House, ObjectClass, Observation};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::metrics::{Metrics, Phase};
use crate::store::Store;

/// At most this many points per cloud (fewer than the model's 64 are resampled).
pub const MAX_POINTS: usize = 4096;
/// How far beyond a table's edge an offset may lie (detections at the very edge are fine).
pub const TABLE_MARGIN: f64 = 0.1;
/// By default a memory snapshot every this many observations bounds the replay on restart
/// ([`crate::ServerConfig::snapshot_every`]).
pub const SNAPSHOT_EVERY: u64 = 256;

/// What a session was created with (stored, so that a restart rebuilds the same session).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub model: String,
    pub config: Configuration,
    pub house: House,
}

/// Why a session refused a batch (nothing changed), in the domain's terms: the routes turn each
/// into its HTTP answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SessionError {
    /// Observation `at` (within a batch of several) is not one this session can take.
    #[error("{}{message}", at.map(|i| format!("observation {i}: ")).unwrap_or_default())]
    Invalid { code: &'static str, message: String, at: Option<usize> },
    /// Observation `at` comes before the session's last one.
    #[error("{}{message}", at.map(|i| format!("observation {i}: ")).unwrap_or_default())]
    TimeWentBackwards { message: String, at: Option<usize> },
    /// The model, the log or the recording failed: our fault, and the session is unchanged.
    #[error("{0}")]
    Internal(String),
}

impl SessionError {
    fn invalid(code: &'static str, message: String, at: Option<usize>) -> Self {
        SessionError::Invalid { code, message, at }
    }
}

/// The stored form of a snapshot: the memory and the time of the last observation it covers.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StoredSnapshot {
    memory: MemorySnapshot,
    last_t: Option<u64>,
}

pub struct Session {
    pub id: String,
    pub spec: SessionSpec,
    memory: Box<dyn Estimator>,
    last_t: Option<u64>,
    /// Observations accepted so far (the next one's sequence number in the log).
    accepted: u64,
    recorder: Option<MemoryRecorder>,
    recording_path: Option<PathBuf>,
    /// A snapshot of the memory is stored each time `accepted` passes a multiple of this.
    snapshot_every: u64,
}

impl Session {
    /// A new, empty session. `recording` is the .rrd file its steps go to, if any.
    pub fn new(id: String, spec: SessionSpec, net: &LearnedNet, recording: Option<PathBuf>) -> Result<Session> {
        let tables = net.dims().tables;
        if spec.house.tables.iter().any(|t| t.id as usize >= tables) {
            return Err(Error::Invalid(format!("the model knows tables 0..{tables}")));
        }
        let memory = net.estimator()?;
        let recorder = match &recording {
            Some(path) => {
                let sinks = Sinks { file: Some(path.clone()), connect: None };
                let layout = memory_layout(&[""])?;
                let rec = recording::open(&format!("session-{id}"), &sinks, &layout)?;
                // Sessions send their buffered steps at different steps (the phase comes from the id).
                let phase = id.bytes().fold(0usize, |h, b| h.wrapping_mul(31).wrapping_add(usize::from(b)));
                Some(MemoryRecorder::new(rec, &spec.house)?.with_flush_phase(phase))
            }
            None => None,
        };
        Ok(Session {
            id,
            spec,
            memory,
            last_t: None,
            accepted: 0,
            recorder,
            recording_path: recording,
            snapshot_every: SNAPSHOT_EVERY,
        })
    }

    /// Rebuilds a stored session: its latest snapshot, then its log from there, through the same filter.
    /// The recording restarts at the snapshot's step; the file of the previous run is kept beside it.
    pub fn restore(
        id: String,
        spec: SessionSpec,
        net: &LearnedNet,
        store: &Store,
        recording: Option<PathBuf>,
    ) -> Result<Session> {
        let snapshot = store.snapshot(&id)?;
        if let (Some(path), Some((seq, _))) = (&recording, &snapshot)
            && path.exists()
        {
            let kept = path.with_extension(format!("until-{seq}.rrd"));
            std::fs::rename(path, &kept).on_file("keep", path)?;
        }
        let mut session = Session::new(id, spec, net, recording)?;
        if let Some((seq, json)) = snapshot {
            let stored: StoredSnapshot = serde_json::from_str(&json)
                .map_err(|e| Error::Corrupt(format!("a stored snapshot does not parse: {e}")))?;
            session.memory.restore(&stored.memory)?;
            session.last_t = stored.last_t;
            session.accepted = seq;
        }
        for json in store.observations(&session.id, session.accepted)? {
            let obs: Observation = serde_json::from_str(&json)
                .map_err(|e| Error::Corrupt(format!("a logged observation does not parse: {e}")))?;
            let (memory, steps) = session
                .step_copy(std::slice::from_ref(&obs))
                .map_err(|e| Error::Corrupt(format!("the memory refuses a logged observation: {e}")))?;
            session.commit_in_memory(memory, std::slice::from_ref(&obs), &steps);
        }
        Ok(session)
    }

    /// Stores a snapshot every `n` accepted observations (at least 1) instead of [`SNAPSHOT_EVERY`].
    pub fn with_snapshot_every(mut self, n: u64) -> Session {
        self.snapshot_every = n.max(1);
        self
    }

    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    pub fn last_t(&self) -> Option<u64> {
        self.last_t
    }

    pub fn hypotheses(&self) -> &[Hypothesis] {
        self.memory.hypotheses()
    }

    pub fn recording_path(&self) -> Option<&PathBuf> {
        self.recording_path.as_ref()
    }

    /// Checks a batch against the house, the model and the session's clock, without changing anything.
    pub fn check(&self, batch: &[Observation]) -> Result<(), SessionError> {
        let mut last = self.last_t;
        for (i, obs) in batch.iter().enumerate() {
            let at = (batch.len() > 1).then_some(i);
            if let Some(prev) = last
                && obs.t() < prev
            {
                let message = format!("t = {} comes before the session's last observation (t = {prev})", obs.t());
                return Err(SessionError::TimeWentBackwards { message, at });
            }
            last = Some(obs.t());
            self.check_one(obs).map_err(|(code, message)| SessionError::invalid(code, message, at))?;
        }
        Ok(())
    }

    /// Whether this house and model take `obs`: the error's code and message if not.
    fn check_one(&self, obs: &Observation) -> Result<(), (&'static str, String)> {
        match obs {
            Observation::Empty { .. } => {}
            Observation::Vector { .. } => {
                return Err(("wrong_kind", "a household session takes detections or empty looks".into()));
            }
            Observation::Detection { detection: d, .. } => {
                let Some(table) = self.spec.house.table(d.table) else {
                    let known: Vec<String> = self.spec.house.tables.iter().map(|t| t.id.to_string()).collect();
                    return Err((
                        "unknown_table",
                        format!("table {} is not in this house (tables: {})", d.table, known.join(", ")),
                    ));
                };
                if !table.contains_offset(d.offset, TABLE_MARGIN) {
                    let [hx, hy] = table.half_size();
                    return Err((
                        "offset_off_table",
                        format!(
                            "offset [{}, {}] is off table {} (half size {hx} x {hy} m, {TABLE_MARGIN} m margin)",
                            d.offset[0], d.offset[1], d.table
                        ),
                    ));
                }
                match &d.points {
                    None => return Err(("missing_points", "the model needs the detection's point cloud".into())),
                    Some(p) if p.len() > MAX_POINTS => {
                        return Err((
                            "too_many_points",
                            format!("{} points; at most {MAX_POINTS} per detection", p.len()),
                        ));
                    }
                    Some(_) => {}
                }
            }
        }
        self.memory.check(obs).map_err(|e| ("model_input", e.to_string()))
    }

    /// Steps a copy of the memory through `batch`; a panic in the model is caught and reported.
    fn step_copy(&self, batch: &[Observation]) -> Result<(Box<dyn Estimator>, Vec<Step>), SessionError> {
        let mut copy = self.memory.clone();
        let stepped =
            catch_unwind(AssertUnwindSafe(|| batch.iter().map(|obs| copy.observe(obs)).collect::<Result<Vec<_>, _>>()));
        match stepped {
            Ok(Ok(steps)) => Ok((copy, steps)),
            Ok(Err(e)) => Err(SessionError::Internal(format!("the model refused the batch: {e}"))),
            Err(_) => Err(SessionError::Internal("the model panicked; the session is unchanged".into())),
        }
    }

    /// Makes a stepped copy the session's memory and records the steps.
    fn commit_in_memory(&mut self, memory: Box<dyn Estimator>, batch: &[Observation], steps: &[Step]) {
        self.memory = memory;
        for (obs, step) in batch.iter().zip(steps) {
            if let Some(rec) = &mut self.recorder {
                // `t` counts the simulator's observation steps (docs/dataset.md); recordings show seconds.
                let seconds = HouseholdConfig::new(self.spec.config).dynamics.seconds_per_observation();
                rec.begin_step(self.accepted, obs.t() as f64 * seconds);
                // A recording that cannot be written never costs an observation.
                let logged = rec.log_observation(obs).and_then(|_| rec.log_memory("", step, None));
                if let Err(e) = logged {
                    tracing::warn!(session = %self.id, step = self.accepted, "recording a step failed: {e:#}");
                }
            }
            self.accepted += 1;
            self.last_t = Some(obs.t());
        }
    }

    /// Takes a batch: checked, stepped, logged durably, then applied. On any error nothing changes.
    /// The time of each phase goes to `metrics`.
    pub fn observe(
        &mut self,
        batch: &[Observation],
        store: &Store,
        metrics: &Metrics,
    ) -> Result<Vec<Step>, SessionError> {
        self.check(batch)?;
        let started = Instant::now();
        let (memory, steps) = self.step_copy(batch)?;
        let stepped = Instant::now();
        metrics.observe_phase(Phase::Step, (stepped - started).as_secs_f64());
        let lines = batch
            .iter()
            .map(serde_json::to_string)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| SessionError::Internal(e.to_string()))?;
        store
            .append(&self.id, self.accepted, &lines)
            .map_err(|e| SessionError::Internal(format!("the log refused the batch: {e:#}")))?;
        let logged = Instant::now();
        metrics.observe_phase(Phase::Log, (logged - stepped).as_secs_f64());
        let before = self.accepted;
        self.commit_in_memory(memory, batch, &steps);
        if self.recorder.is_some() {
            metrics.observe_phase(Phase::Record, logged.elapsed().as_secs_f64());
        }
        if self.accepted / self.snapshot_every > before / self.snapshot_every {
            self.save_snapshot(store);
        }
        Ok(steps)
    }

    /// A snapshot failure is not an error of the request: the log still holds everything.
    fn save_snapshot(&self, store: &Store) {
        let saved = self.memory.snapshot().map_err(Error::from).and_then(|memory| {
            let Some(memory) = memory else { return Ok(()) };
            let json = serde_json::to_string(&StoredSnapshot { memory, last_t: self.last_t })
                .map_err(|e| Error::Corrupt(format!("a snapshot does not serialise: {e}")))?;
            store.save_snapshot(&self.id, self.accepted, &json)
        });
        if let Err(e) = saved {
            tracing::warn!(session = %self.id, "a snapshot failed (the log still holds everything): {e:#}");
        }
    }

    /// Where to look for an object of `class` (logged to the recording too).
    pub fn fetch(&self, class: ObjectClass, start: [f64; 2]) -> FetchPlan {
        let plan = fetch::plan_class(self.hypotheses(), &self.spec.house, class, start);
        if let Some(rec) = &self.recorder
            && let Err(e) = rec.log_fetch_plan("", &plan)
        {
            tracing::warn!(session = %self.id, "recording a fetch plan failed: {e:#}");
        }
        plan
    }

    /// Pushes everything logged so far to the recording's file.
    pub fn flush_recording(&mut self) {
        if let Some(rec) = &mut self.recorder
            && let Err(e) = rec.flush()
        {
            tracing::warn!(session = %self.id, "flushing the recording failed: {e:#}");
        }
    }

    /// Finalises the recording (its footer); the session is gone afterwards.
    pub fn close(self) {
        if let Some(rec) = self.recorder {
            rec.finish();
        }
    }
}
