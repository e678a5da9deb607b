//! Where a memory recording goes (a file, a live viewer, or both) and the layout it opens with.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{Error, Result};
use obm_models::OnFile;
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial3DView, Tabs, TextDocumentView,
    TextLogView, TimeSeriesView, Vertical,
};
use rerun::external::re_log_types::{BlueprintActivationCommand, LogMsg, StoreKind};
use rerun::sink::{FileSink, GrpcSink};
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::simulation::APPLICATION_ID;

/// The sinks of one recording.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// An .rrd file, readable while it grows and finalised (footer) when the recording closes.
    pub file: Option<PathBuf>,
    /// A live viewer's gRPC proxy, e.g. `rerun+http://127.0.0.1:9876/proxy`. A viewer that is not
    /// there never blocks or fails the run: its data is dropped, the file still gets everything.
    pub connect: Option<String>,
}

/// The URL `rerun` listens on by default.
pub const DEFAULT_VIEWER_URL: &str = rerun::DEFAULT_CONNECT_URL;

/// A blueprint turned into the messages that carry it (an entity per view and container) and the
/// command that activates it, once. Building them opens a recording stream of its own (threads, a
/// batcher), which cost more than the blueprint's share of the file (docs/BENCHMARKS.md): a process
/// that opens many recordings with one layout (the server, a session each) encodes it once and
/// sends copies (cheap: the rows are shared).
#[derive(Clone)]
pub struct EncodedBlueprint {
    messages: Vec<LogMsg>,
    activation: BlueprintActivationCommand,
}

impl EncodedBlueprint {
    /// Encodes `blueprint` as the active and default layout of [`APPLICATION_ID`] recordings.
    pub fn new(blueprint: &Blueprint) -> Result<Self> {
        let (rec, storage) = RecordingStreamBuilder::new(APPLICATION_ID).memory()?;
        blueprint.send(&rec, BlueprintActivation { make_active: true, make_default: true })?;
        let mut messages = vec![];
        let mut activation = None;
        // The memory stream's own recording announces itself too: keep the blueprint store only.
        for msg in storage.take() {
            match msg {
                LogMsg::BlueprintActivationCommand(cmd) => activation = Some(cmd),
                msg if msg.store_id().kind() == StoreKind::Blueprint => messages.push(msg),
                _ => {}
            }
        }
        let activation =
            activation.ok_or_else(|| Error::Invalid("rerun sent no activation command with the blueprint".into()))?;
        Ok(EncodedBlueprint { messages, activation })
    }

    /// The messages that carry the blueprint: its store's announcements and the rows of its views and
    /// containers (what [`open`] sends before the activation command).
    pub fn messages(&self) -> &[LogMsg] {
        &self.messages
    }
}

/// [`memory_blueprint`] for `roots`, encoded on first use and shared after.
pub fn memory_layout(roots: &[&str]) -> Result<Arc<EncodedBlueprint>> {
    static LAYOUTS: OnceLock<Mutex<HashMap<Vec<String>, Arc<EncodedBlueprint>>>> = OnceLock::new();
    let key: Vec<String> = roots.iter().map(|r| r.to_string()).collect();
    let mut layouts = LAYOUTS.get_or_init(Default::default).lock().unwrap_or_else(|e| e.into_inner());
    if let Some(layout) = layouts.get(&key) {
        return Ok(layout.clone());
    }
    let layout = Arc::new(EncodedBlueprint::new(&memory_blueprint(roots))?);
    layouts.insert(key, layout.clone());
    Ok(layout)
}

/// Opens a recording on `sinks`, with `blueprint` as its active layout (sent first, before any data).
pub fn open(recording_id: &str, sinks: &Sinks, blueprint: &EncodedBlueprint) -> Result<RecordingStream> {
    let builder = RecordingStreamBuilder::new(APPLICATION_ID).recording_id(recording_id).send_properties(true);
    let grpc = |url: &str| -> Result<GrpcSink> {
        let uri = url.parse().map_err(|e| {
            Error::Invalid(format!("{url:?} is not a Rerun viewer URL (try {DEFAULT_VIEWER_URL}): {e}"))
        })?;
        Ok(GrpcSink::new(uri))
    };
    let file = |path: &PathBuf| {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).on_file("create", dir)?;
        }
        FileSink::new(path).on_file("write the recording", path)
    };
    let rec = match (&sinks.file, &sinks.connect) {
        // The URL first: a bad one must not leave an empty file behind.
        (Some(path), Some(url)) => {
            let viewer = grpc(url)?;
            builder.set_sinks((file(path)?, viewer))?
        }
        (Some(path), None) => builder.set_sinks((file(path)?,))?,
        (None, Some(url)) => builder.set_sinks((grpc(url)?,))?,
        (None, None) => return Err(Error::Invalid("a recording needs a file or a viewer to go to".into())),
    };
    rec.send_blueprint(blueprint.messages.clone(), blueprint.activation.clone());
    Ok(rec)
}

/// The default layout of a memory recording: the 3D world on the left; per estimator root, the
/// attention (after and before suppression) and confidence bar charts, the relevance and confidence
/// series, the update log and the fetch plans on the right (one tab per root when several are compared).
pub fn memory_blueprint(roots: &[&str]) -> Blueprint {
    let prefix = |root: &str| if root.is_empty() { String::new() } else { format!("/{root}") };
    let mut world_contents = vec!["/world/**".to_string(), "/plans/**".to_string()];
    for r in roots.iter().filter(|r| !r.is_empty()) {
        world_contents.extend([format!("/{r}/world/**"), format!("/{r}/plans/**")]);
    }
    let world = Spatial3DView::new("world").with_origin("/").with_contents(world_contents);

    let panel = |root: &str| -> ContainerLike {
        let p = prefix(root);
        let title = |what: &str| if root.is_empty() { what.to_string() } else { format!("{root}: {what}") };
        Vertical::new([
            Horizontal::new([
                BarChartView::new(title("attention (after suppress)"))
                    .with_origin(format!("{p}/memory/attention"))
                    .into(),
                BarChartView::new(title("attention (before)")).with_origin(format!("{p}/memory/attention_raw")).into(),
                BarChartView::new(title("confidence")).with_origin(format!("{p}/memory/confidence")).into(),
            ])
            .into(),
            TimeSeriesView::new(title("relevance")).with_origin(format!("{p}/memory/relevance")).into(),
            TimeSeriesView::new(title("confidence per slot"))
                .with_origin(format!("{p}/memory/confidence_by_slot"))
                .into(),
            Horizontal::new([
                TextLogView::new(title("updates")).with_origin(format!("{p}/memory/updates")).into(),
                TextDocumentView::new(title("fetch plans")).with_origin(format!("{p}/plans")).into(),
            ])
            .into(),
        ])
        .with_row_shares([1.0, 1.0, 1.0, 0.8])
        .into()
    };
    let charts: ContainerLike = match roots {
        [single] => panel(single),
        _ => Tabs::new(roots.iter().map(|r| panel(r))).into(),
    };
    Blueprint::new(Horizontal::new([world.into(), charts]).with_column_shares([1.4, 1.0]))
}

/// A finalised copy of a recording that is still being written: the file's messages so far, re-encoded
/// with the footer (and chunk manifest) that its sink only writes on close, so that every tool opens
/// it (`rerun rrd verify` passes). Flush the stream first so that the file holds every logged step.
pub fn finalised_copy(path: &std::path::Path) -> Result<Vec<u8>> {
    use rerun::external::re_log_encoding::{DecoderApp, Encoder};
    let file = std::fs::File::open(path).on_file("read", path)?;
    let messages = DecoderApp::decode_lazy(std::io::BufReader::new(file))
        .collect::<Result<Vec<_>, _>>()
        .on_file("decode", path)?;
    Ok(Encoder::encode(messages.iter().map(Ok)).on_file("re-encode", path)?)
}
