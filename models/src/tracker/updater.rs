//! The updater: a Kalman update of every motion mode of a track by one detection.
//!
//! The offset of each mode is a Gaussian with an isotropic variance and the observation model is the
//! identity plus the simulator's offset noise, so the Kalman gain is the same scalar on both axes. The
//! detection also says the table: modes on other tables are ruled out, and the remaining modes are
//! reweighted by how well they predicted the offset, which is how a track learns its class motion and
//! direction from its first few detections.

use super::predictor::merge;
use super::{Measurement, Mode};

/// The track's modes after detection `m` (offset variance `obs_var` per coordinate).
pub fn update(modes: &[Mode], m: &Measurement, obs_var: f64) -> Vec<Mode> {
    let mut out: Vec<Mode> = modes
        .iter()
        .filter(|mode| mode.table == m.table)
        .map(|mode| {
            let s = mode.var + obs_var;
            let d2 = ((m.offset[0] - mode.mean[0]).powi(2) + (m.offset[1] - mode.mean[1]).powi(2)) / s;
            let gain = mode.var / s;
            Mode {
                weight: mode.weight * (-0.5 * d2).exp() / s,
                mean: [
                    mode.mean[0] + gain * (m.offset[0] - mode.mean[0]),
                    mode.mean[1] + gain * (m.offset[1] - mode.mean[1]),
                ],
                var: (1.0 - gain) * mode.var,
                ..*mode
            }
        })
        .collect();
    let total: f64 = out.iter().map(|mode| mode.weight).sum();
    if total > 0.0 {
        for mode in &mut out {
            mode.weight /= total;
        }
        out
    } else {
        // Every mode was too far to have a weight left in floating point: keep the modes on the
        // table, moved to the detection, at their prior weights.
        let mut kept: Vec<Mode> = modes
            .iter()
            .filter(|mode| mode.table == m.table)
            .map(|mode| Mode { mean: m.offset, var: obs_var, ..*mode })
            .collect();
        super::predictor::prune(&mut kept, 0.0);
        kept
    }
}

/// JPDA's update: the detection explains the track with `probability`; otherwise the prediction stands.
pub fn mix(predicted: &[Mode], updated: &[Mode], probability: f64) -> Vec<Mode> {
    let mut out: Vec<Mode> = updated
        .iter()
        .map(|m| Mode { weight: m.weight * probability, ..*m })
        .chain(predicted.iter().map(|m| Mode { weight: m.weight * (1.0 - probability), ..*m }))
        .filter(|m| m.weight > 0.0)
        .collect();
    merge(&mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_detection_pulls_the_mean_and_picks_the_direction() {
        let base = Mode { weight: 0.5, class: 0, table: 2, mean: [0.05, 0.0], var: 1e-4, velocity: [0.6, 0.0] };
        let modes = vec![base, Mode { mean: [-0.05, 0.0], velocity: [-0.6, 0.0], ..base }];
        let out = update(&modes, &Measurement { table: 2, offset: [0.04, 0.0] }, 2.5e-5);
        assert!(out[0].weight > 0.99, "{out:?}");
        assert!(out[0].mean[0] > 0.04 && out[0].mean[0] < 0.05 && out[0].var < 1e-4);
        assert!(update(&modes, &Measurement { table: 3, offset: [0.0; 2] }, 2.5e-5).is_empty());
    }
}
