//! The initiator: a new track at a detection, with every class motion and direction at its prior.

use super::predictor::MotionModel;
use super::{Measurement, Mode, Track};

/// A track born from detection `m`: one mode per class and direction of travel (the simulator draws
/// the direction along each moving axis uniformly), all at the detected offset.
pub fn initiate(model: &MotionModel, m: &Measurement, obs_var: f64) -> Track {
    let mut modes = Vec::new();
    for (class, c) in model.classes.iter().enumerate() {
        let signs: Vec<[f64; 2]> = [1.0, -1.0]
            .iter()
            .flat_map(|&sx| [1.0, -1.0].iter().map(move |&sy| [sx, sy]))
            .filter(|s| (c.speed[0] > 0.0 || s[0] > 0.0) && (c.speed[1] > 0.0 || s[1] > 0.0))
            .collect();
        for s in &signs {
            modes.push(Mode {
                weight: c.prior / signs.len() as f64,
                class,
                table: m.table,
                mean: m.offset,
                var: obs_var,
                velocity: [s[0] * c.speed[0], s[1] * c.speed[1]],
            });
        }
    }
    Track { modes, detections: 1.0 }
}
