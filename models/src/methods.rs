//! Every household method of the comparison by name, and how each is built for an episode.
//!
//! One place decides what a method is given: OBM-Net and the learned baselines their weights; the oracle the simulation trace (true
//! identities and velocities); the clustering baseline the true number of objects seen so far; the
//! data-association filters the true household models (class dynamics, teleport law, offset noise,
//! objects per table); STRANDS and DS-SLAM only the observations.

use std::path::Path;

use crate::error::{Result, fail};
use obm_world::episode::{Episode, TruthEntry};
use obm_world::sim::HouseholdConfig;
use obm_world::sim::household::Frame;
use obm_world::{House, MAX_OBJECTS_SEEN};
use serde::{Deserialize, Serialize};

use crate::clustering::Clustering;
use crate::ds_slam::{DsSlam, DsSlamParams};
use crate::estimator::Estimator;
use crate::learned::{LearnedKind, LearnedNet};
use crate::oracle::Oracle;
use crate::strands::{Strands, StrandsParams};
use crate::tracker::{Association, Tracker, TrackerParams};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    Clustering,
    Strands,
    DsSlam,
    Daf,
    Jpda,
    SetTransformer,
    Lstm,
    Obm,
    Oracle,
}

// `Method::ALL` is in the order of the paper's table, oracle last: the order reports list them in.
obm_world::named_enum!(Method, "method", {
    Clustering => "clustering",
    Strands => "strands",
    DsSlam => "ds-slam",
    Daf => "daf",
    Jpda => "jpda",
    SetTransformer => "set-transformer",
    Lstm => "lstm",
    Obm => "obm",
    Oracle => "oracle",
});

impl Method {
    /// The learned model behind the method, if it is one (it needs weights).
    pub fn learned(self) -> Option<LearnedKind> {
        match self {
            Method::Obm => Some(LearnedKind::Obm),
            Method::Lstm => Some(LearnedKind::Lstm),
            Method::SetTransformer => Some(LearnedKind::SetTransformer),
            _ => None,
        }
    }
}

/// A simulated household episode and what the simulator knows about it.
pub struct SimulatedContext<'a> {
    pub episode: &'a Episode,
    pub config: &'a HouseholdConfig,
    /// The simulation trace (the oracle's identities and velocities).
    pub frames: &'a [Frame],
}

/// The number of distinct objects shown after each step of an episode.
pub fn object_counts(episode: &Episode) -> Vec<usize> {
    episode.steps.iter().map(|s| s.truth.iter().filter(|t| matches!(t, TruthEntry::Object { .. })).count()).collect()
}

/// The learned models' weights, loaded once and shared by every episode's fresh memory.
#[derive(Debug, Clone, Default)]
pub struct LearnedWeights {
    nets: Vec<LearnedNet>,
}

impl LearnedWeights {
    /// Loads the checkpoint of a `kind` model (in place of one loaded before).
    pub fn load(&mut self, kind: LearnedKind, weights: &Path) -> Result<()> {
        let net = LearnedNet::load(kind, weights)?;
        self.nets.retain(|n| n.kind() != kind);
        self.nets.push(net);
        Ok(())
    }

    /// A fresh memory over the loaded weights of `kind`.
    pub fn estimator(&self, kind: LearnedKind) -> Result<Box<dyn Estimator>> {
        let Some(net) = self.nets.iter().find(|n| n.kind() == kind) else {
            fail!(Unsupported, "{} needs weights", kind.title())
        };
        net.estimator()
    }
}

/// Builds `method` for one simulated household episode; learned methods take their (shared) weights
/// from `weights`.
pub fn household_estimator(
    method: Method,
    sim: &SimulatedContext<'_>,
    weights: &LearnedWeights,
) -> Result<Box<dyn Estimator>> {
    let house =
        sim.episode.house.as_ref().ok_or_else(|| crate::Error::Invalid("a household episode has a house".into()))?;
    Ok(match method {
        Method::Oracle => Box::new(Oracle::new(sim.episode, sim.frames, sim.config.dynamics, MAX_OBJECTS_SEEN)),
        Method::Clustering => Box::new(Clustering::new(house, object_counts(sim.episode), MAX_OBJECTS_SEEN)),
        _ => untraced_household_estimator(method, house, sim.config, weights)?,
    })
}

/// Builds `method` for household observations without a simulation behind them (the hand-made
/// episodes of [`crate::known_answer`]): every method but the oracle, which needs the objects'
/// identities, and clustering, which needs their number at each step.
pub fn untraced_household_estimator(
    method: Method,
    house: &House,
    config: &HouseholdConfig,
    weights: &LearnedWeights,
) -> Result<Box<dyn Estimator>> {
    let tracker = |association| {
        Box::new(Tracker::household(association, house, config, TrackerParams::default(), MAX_OBJECTS_SEEN))
    };
    Ok(match method {
        Method::Daf => tracker(Association::MaximumLikelihood),
        Method::Jpda => tracker(Association::JointProbabilistic),
        Method::Oracle | Method::Clustering => {
            fail!(Unsupported, "{method} needs the simulation behind an episode (the objects' identities or number)")
        }
        _ => from_observations(method, house, weights)?,
    })
}

/// Builds one of the methods that need nothing but the house and the observations (and their weights
/// when learned): OBM-Net, the LSTM, the Set Transformer, STRANDS and DS-SLAM.
fn from_observations(method: Method, house: &House, weights: &LearnedWeights) -> Result<Box<dyn Estimator>> {
    let slots = MAX_OBJECTS_SEEN;
    Ok(match method {
        Method::Obm | Method::Lstm | Method::SetTransformer => {
            weights.estimator(method.learned().expect("a learned method"))?
        }
        Method::Strands => Box::new(Strands::new(house, StrandsParams::default(), slots)),
        Method::DsSlam => Box::new(DsSlam::new(house, DsSlamParams::default(), slots)),
        Method::Oracle | Method::Clustering | Method::Daf | Method::Jpda => {
            fail!(Unsupported, "{method} needs more than the house and the observations")
        }
    })
}

/// Builds `method` for a kitchen episode (no household simulation behind it: the methods that need the
/// true household models or the simulation trace do not run here).
pub fn kitchen_estimator(method: Method, episode: &Episode, weights: &LearnedWeights) -> Result<Box<dyn Estimator>> {
    let house = episode.house.as_ref().ok_or_else(|| crate::Error::Invalid("a kitchen episode has a house".into()))?;
    Ok(match method {
        Method::Clustering => Box::new(Clustering::new(house, object_counts(episode), MAX_OBJECTS_SEEN)),
        Method::Daf | Method::Jpda | Method::Oracle => {
            fail!(
                Unsupported,
                "{method} needs the household simulator's models and trace, which the kitchen does not have"
            )
        }
        _ => from_observations(method, house, weights)?,
    })
}
