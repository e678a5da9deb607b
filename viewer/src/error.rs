//! The viewer crate's one error type: what can go wrong writing a recording or a plot. Like the models
//! crate's, each message is whole on one line (a wrapped cause after a colon).

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The recording stream refused a message or a sink.
    #[error(transparent)]
    Recording(#[from] rerun::RecordingStreamError),
    /// A row that Rerun cannot serialise (a bug in what the recorder built).
    #[error(transparent)]
    Serialization(#[from] rerun::SerializationError),
    /// A sink that could not write what was logged to it.
    #[error("cannot flush the recording: {0}")]
    Flush(String),
    /// A file (a recording, a plot) that cannot be read, written or decoded.
    #[error(transparent)]
    File(#[from] obm_models::FileError),
    /// What was asked to be drawn does not fit: a table the house does not have, an episode without a
    /// house, a bad viewer URL, no sink at all.
    #[error("{0}")]
    Invalid(String),
    /// The models crate failed (a shape head decoding a mesh).
    #[error(transparent)]
    Models(#[from] obm_models::Error),
    /// One entity of a memory recording failed to send; the others were sent.
    #[error("entity {entity}: {cause}")]
    Entity { entity: String, cause: Box<Error> },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
