//! Associators: from the hypotheses of a scan's detections to assignments.
//!
//! [`most_likely`] is the maximum-likelihood data association: the one-to-one assignment of the scan's
//! detections to tracks (or to new objects) with the largest product of likelihoods, solved as an
//! assignment problem with the Hungarian algorithm (`pathfinding::kuhn_munkres`).
//! [`joint_probabilities`] is JPDA's: every joint event (each detection to a distinct track or to a
//! new object) weighted by its likelihood, and each detection's marginal probability per target.

use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;

use super::hypothesiser::SingleHypothesis;

/// What a detection is assigned to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Track(usize),
    /// An object no track holds yet.
    New,
}

/// A detection's assignment and its probability (1 for the maximum-likelihood choice).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assignment {
    pub target: Target,
    pub probability: f64,
}

/// Log-likelihoods are scaled to integers for the Hungarian solver (micro-nats).
const SCALE: f64 = 1e6;
/// The weight of an impossible pairing: far below any real one, far from overflowing a sum.
const IMPOSSIBLE: i64 = -1_000_000_000_000;

/// The best one-to-one assignment of every detection of the scan (`hypotheses[d]` lists detection
/// d's explanations) to `tracks` tracks or new objects.
pub fn most_likely(hypotheses: &[Vec<SingleHypothesis>], tracks: usize) -> Vec<Assignment> {
    let detections = hypotheses.len();
    if detections == 0 {
        return Vec::new();
    }
    // Columns: the tracks, then one "new object" column per detection (usable only by it).
    let columns = tracks + detections;
    let mut weights = Matrix::new(detections, columns, IMPOSSIBLE);
    for (d, hyps) in hypotheses.iter().enumerate() {
        for h in hyps {
            let column = match h.target {
                Target::Track(i) => i,
                Target::New => tracks + d,
            };
            weights[(d, column)] = (h.likelihood.max(f64::MIN_POSITIVE).ln() * SCALE).round() as i64;
        }
    }
    let (_, columns_of) = kuhn_munkres(&weights);
    columns_of
        .into_iter()
        .enumerate()
        .map(|(d, column)| {
            let target = if weights[(d, column)] == IMPOSSIBLE {
                // Nothing explains the detection (every track gated out and no births left): it is
                // dropped, which the caller sees as a zero-probability new object.
                return Assignment { target: Target::New, probability: 0.0 };
            } else if column < tracks {
                Target::Track(column)
            } else {
                Target::New
            };
            Assignment { target, probability: 1.0 }
        })
        .collect()
}

/// Each detection's marginal association probabilities over the joint events of the scan.
pub fn joint_probabilities(hypotheses: &[Vec<SingleHypothesis>], tracks: usize) -> Vec<Vec<Assignment>> {
    let mut marginals: Vec<Vec<Assignment>> = hypotheses
        .iter()
        .map(|hyps| hyps.iter().map(|h| Assignment { target: h.target, probability: 0.0 }).collect())
        .collect();
    let mut taken = vec![false; tracks];
    let mut choice = vec![0usize; hypotheses.len()];
    let mut total = 0.0;
    enumerate(hypotheses, 0, 1.0, &mut taken, &mut choice, &mut marginals, &mut total);
    if total > 0.0 {
        for m in marginals.iter_mut().flatten() {
            m.probability /= total;
        }
    }
    marginals
}

/// Walks every joint event depth-first, adding its weight to the marginals of its choices.
fn enumerate(
    hypotheses: &[Vec<SingleHypothesis>],
    d: usize,
    weight: f64,
    taken: &mut [bool],
    choice: &mut [usize],
    marginals: &mut [Vec<Assignment>],
    total: &mut f64,
) {
    if d == hypotheses.len() {
        *total += weight;
        for (d, &c) in choice.iter().enumerate() {
            marginals[d][c].probability += weight;
        }
        return;
    }
    for (c, h) in hypotheses[d].iter().enumerate() {
        if let Target::Track(i) = h.target {
            if taken[i] {
                continue;
            }
            taken[i] = true;
            choice[d] = c;
            enumerate(hypotheses, d + 1, weight * h.likelihood, taken, choice, marginals, total);
            taken[i] = false;
        } else {
            choice[d] = c;
            enumerate(hypotheses, d + 1, weight * h.likelihood, taken, choice, marginals, total);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(target: Target, likelihood: f64) -> SingleHypothesis {
        SingleHypothesis { target, likelihood }
    }

    #[test]
    fn the_hungarian_assignment_resolves_a_conflict_jointly() {
        // Both detections prefer track 0, but the joint optimum gives it to detection 1.
        let scan = vec![
            vec![h(Target::Track(0), 10.0), h(Target::Track(1), 8.0), h(Target::New, 0.1)],
            vec![h(Target::Track(0), 10.0), h(Target::Track(1), 0.5), h(Target::New, 0.1)],
        ];
        let a = most_likely(&scan, 2);
        assert_eq!(a[0].target, Target::Track(1));
        assert_eq!(a[1].target, Target::Track(0));
    }

    #[test]
    fn joint_probabilities_exclude_sharing_a_track() {
        let scan = vec![vec![h(Target::Track(0), 1.0), h(Target::New, 1.0)], vec![h(Target::Track(0), 1.0)]];
        let m = joint_probabilities(&scan, 1);
        // The second detection can only be track 0, so the first must be new.
        assert!((m[0][1].probability - 1.0).abs() < 1e-12);
        assert!((m[1][0].probability - 1.0).abs() < 1e-12);
    }

    #[test]
    fn one_detection_gets_likelihood_shares() {
        let scan = vec![vec![h(Target::Track(0), 3.0), h(Target::Track(1), 1.0)]];
        let m = joint_probabilities(&scan, 2);
        assert!((m[0][0].probability - 0.75).abs() < 1e-12);
        assert_eq!(most_likely(&scan, 2)[0].target, Target::Track(0));
    }
}
