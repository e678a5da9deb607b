//! GOSPA (generalised optimal sub-pattern assignment) between the J most confident slots and the
//! true objects.

use obm_world::episode::TruthEntry;

use super::WRONG_TABLE_PENALTY;
use super::matching::Scene;
use crate::estimator::Hypothesis;

/// GOSPA's cut-off: an object further than this from every slot (or on another table) counts as
/// missed. Half a table, the paper's wrong-table penalty.
pub const GOSPA_CUTOFF: f64 = WRONG_TABLE_PENALTY;
/// GOSPA's order p (1: errors add up in metres, like the paper's position error).
pub const GOSPA_ORDER: f64 = 1.0;
/// GOSPA's alpha = 2: the version that splits into localisation, missed and false-object costs.
pub const GOSPA_ALPHA: f64 = 2.0;

/// The GOSPA distance (Rahmathullah, Garcia-Fernandez and Svensson, 2017) between the true objects and
/// the slots the paper's matching uses (the J most confident, J = the number of true objects), with
/// the base distance "offset distance on the same table, the cut-off on another table". Unlike the
/// paper's matching, GOSPA assigns one-to-one: a slot that stands for two objects pays for one.
pub fn gospa(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> f64 {
    Scene::new(hypotheses, truth).gospa()
}
