//! A Rerun recording of a training run's scalars (losses, gradient norm, throughput, validation
//! accuracy) on an `iteration` timeline: open it beside the checkpoint to see how training went.

use std::path::Path;

use crate::error::{Error, Result};
use obm_models::OnFile;
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::simulation::APPLICATION_ID;

pub struct TrainingRecorder {
    rec: RecordingStream,
}

impl TrainingRecorder {
    pub fn create(path: &Path, run: &str) -> Result<Self> {
        let rec = RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_id(format!("train-{run}"))
            .send_properties(true)
            .save(path)
            .on_file("write the training recording", path)?;
        Ok(TrainingRecorder { rec })
    }

    /// Logs named scalars at `iteration`.
    pub fn log(&self, iteration: u64, scalars: &[(&str, f64)]) -> Result<()> {
        self.rec.set_time_sequence("iteration", iteration as i64);
        for (name, value) in scalars {
            self.rec.log(format!("train/{name}"), &rerun::Scalars::single(*value))?;
        }
        Ok(())
    }

    /// Flushes and finalises the file.
    pub fn finish(self) -> Result<()> {
        self.rec.flush_blocking().map_err(|e| Error::Flush(e.to_string()))?;
        Ok(())
    }
}
