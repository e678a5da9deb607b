//! The predictor: the true class dynamics of the simulated household, applied to a track's modes.
//!
//! Each mode moves at its class's velocity and bounces off its table's edges exactly as the simulator
//! moves objects (the footprint radius is the class's mean over the training meshes); its variance
//! grows by the process noise per dynamics step, which stands for what the model leaves out
//! (collisions stop objects, radii differ). A teleporting class's mode splits over the tables it may
//! have jumped to: j jumps in n dynamics steps with the binomial law of the simulator's per-step
//! probability, landing at the same offset.

use obm_world::House;
use obm_world::sim::shapes::ShapeLibrary;
use obm_world::sim::{HouseholdConfig, TeleportSchedule};

use super::{Mode, TrackerParams};

/// What the tracker knows of one class of the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassModel {
    /// Speed along each table axis (units/s, unsigned).
    pub speed: [f64; 2],
    pub teleports: bool,
    /// Mean footprint radius of the class's training meshes.
    pub radius: f64,
    /// Prior probability that a new object is of this class.
    pub prior: f64,
}

/// The household's transition model.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionModel {
    pub classes: Vec<ClassModel>,
    /// Half extents of every table, in house order.
    half_sizes: Vec<[f64; 2]>,
    /// Dynamics steps per observation.
    substeps: u64,
    /// Seconds per dynamics step times the speed scale: the travel per step at unit speed.
    step_travel: f64,
    /// Probability that a teleporting object jumps at one dynamics step.
    teleport_probability: f64,
    params: TrackerParams,
}

impl MotionModel {
    pub fn household(house: &House, config: &HouseholdConfig, params: TrackerParams) -> MotionModel {
        let lib = ShapeLibrary::standard();
        let classes = config.configuration.classes();
        let classes = classes
            .iter()
            .map(|d| {
                let meshes = lib.split(d.class, false);
                let radius = meshes.iter().map(|m| f64::from(m.footprint_radius)).sum::<f64>() / meshes.len() as f64;
                ClassModel {
                    speed: d.motion.speed(),
                    teleports: d.teleports,
                    radius,
                    prior: 1.0 / classes.len() as f64,
                }
            })
            .collect();
        let dynamics = config.dynamics;
        let teleport_probability = match dynamics.teleport {
            TeleportSchedule::Random { probability } => probability,
            TeleportSchedule::Every { period } if period > 0 => 1.0 / period as f64,
            _ => 0.0,
        };
        MotionModel {
            classes,
            half_sizes: house.tables.iter().map(|t| t.half_size()).collect(),
            substeps: u64::from(dynamics.substeps),
            step_travel: dynamics.dt * dynamics.speed_scale,
            teleport_probability,
            params,
        }
    }

    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    pub fn tables(&self) -> usize {
        self.half_sizes.len()
    }

    /// The modes `observations` observation intervals later.
    pub fn predict(&self, modes: &[Mode], observations: u64) -> Vec<Mode> {
        if observations == 0 {
            return modes.to_vec();
        }
        let n = observations * self.substeps;
        let tables = self.tables();
        let mut out = Vec::with_capacity(modes.len());
        for mode in modes {
            let class = &self.classes[mode.class];
            let half = self.half_sizes[mode.table];
            let mut moved = *mode;
            for (a, half) in half.iter().enumerate() {
                let lim = (half - class.radius).max(0.0);
                let travel = mode.velocity[a] * self.step_travel * n as f64;
                let (x, flipped) = bounce(mode.mean[a] + travel, lim);
                moved.mean[a] = x;
                if flipped {
                    moved.velocity[a] = -mode.velocity[a];
                }
            }
            moved.var = mode.var + self.params.process_noise * n as f64;
            if class.teleports && self.teleport_probability > 0.0 {
                for (jumps, p) in binomial(n, self.teleport_probability, 1e-6) {
                    out.push(Mode { weight: mode.weight * p, table: (mode.table + jumps as usize) % tables, ..moved });
                }
            } else {
                out.push(moved);
            }
        }
        merge(&mut out);
        out
    }
}

/// Folds a coordinate into [-lim, lim] as bounces off both edges would, and says whether the
/// direction ends up reversed (an odd number of bounces).
pub fn bounce(x: f64, lim: f64) -> (f64, bool) {
    if lim <= 0.0 {
        return (0.0, false);
    }
    if x.abs() <= lim {
        return (x, false);
    }
    let y = (x + lim).rem_euclid(4.0 * lim);
    if y <= 2.0 * lim { (y - lim, false) } else { (3.0 * lim - y, true) }
}

/// The binomial law of `n` trials of probability `p`, from 0 successes on, until the remaining tail
/// is below `tail` (renormalised).
fn binomial(n: u64, p: f64, tail: f64) -> Vec<(u64, f64)> {
    let mut out = Vec::new();
    let mut term = (1.0 - p).powf(n as f64);
    let mut total = 0.0;
    for k in 0..=n {
        out.push((k, term));
        total += term;
        if 1.0 - total < tail {
            break;
        }
        term *= (n - k) as f64 / (k + 1) as f64 * p / (1.0 - p);
    }
    out.iter().map(|&(k, w)| (k, w / total)).collect()
}

/// Merges modes that agree on class, table and direction (moment matching), so mixtures stay small.
pub fn merge(modes: &mut Vec<Mode>) {
    let mut merged: Vec<Mode> = Vec::with_capacity(modes.len());
    let key = |m: &Mode| (m.class, m.table, m.velocity[0] > 0.0, m.velocity[1] > 0.0);
    for m in modes.drain(..) {
        match merged.iter_mut().find(|x| key(x) == key(&m)) {
            Some(x) => {
                let w = x.weight + m.weight;
                if w <= 0.0 {
                    continue;
                }
                let mean = [
                    (x.weight * x.mean[0] + m.weight * m.mean[0]) / w,
                    (x.weight * x.mean[1] + m.weight * m.mean[1]) / w,
                ];
                let spread = |y: &Mode| y.var + ((y.mean[0] - mean[0]).powi(2) + (y.mean[1] - mean[1]).powi(2)) / 2.0;
                x.var = (x.weight * spread(x) + m.weight * spread(&m)) / w;
                x.mean = mean;
                x.weight = w;
            }
            None => merged.push(m),
        }
    }
    *modes = merged;
}

/// Drops modes far lighter than the heaviest and renormalises.
pub fn prune(modes: &mut Vec<Mode>, relative: f64) {
    let top = modes.iter().map(|m| m.weight).fold(0.0, f64::max);
    modes.retain(|m| m.weight >= top * relative);
    let total: f64 = modes.iter().map(|m| m.weight).sum();
    if total > 0.0 {
        for m in modes.iter_mut() {
            m.weight /= total;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounces_fold_into_the_table_and_flip_the_direction() {
        assert_eq!(bounce(0.05, 0.1), (0.05, false));
        let (x, flipped) = bounce(0.12, 0.1);
        assert!((x - 0.08).abs() < 1e-12 && flipped);
        let (x, flipped) = bounce(0.45, 0.1);
        assert!((x - 0.05).abs() < 1e-12 && !flipped);
        // The oracle's predictions use the same fold.
        assert!((bounce(-0.13, 0.1).0 + 0.07).abs() < 1e-12);
        assert!((bounce(0.25, 0.1).0 + 0.05).abs() < 1e-12);
    }

    #[test]
    fn the_binomial_law_sums_to_one() {
        let law = binomial(20, 0.05, 1e-9);
        assert!((law.iter().map(|(_, p)| p).sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((law[0].1 - 0.95f64.powi(20)).abs() < 1e-6);
        assert_eq!(binomial(0, 0.3, 1e-6), vec![(0, 1.0)]);
    }

    #[test]
    fn merging_keeps_the_weight_and_the_mean() {
        let m = Mode { weight: 0.25, class: 0, table: 1, mean: [0.0, 0.0], var: 1e-4, velocity: [0.6, 0.0] };
        let mut modes = vec![m, Mode { weight: 0.75, mean: [0.04, 0.0], ..m }];
        merge(&mut modes);
        assert_eq!(modes.len(), 1);
        assert!((modes[0].weight - 1.0).abs() < 1e-12);
        assert!((modes[0].mean[0] - 0.03).abs() < 1e-12);
        assert!(modes[0].var > 1e-4);
    }
}
