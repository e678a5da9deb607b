//! What the probe examples share: their positional arguments.
//!
//! The examples are one-off measurements whose commands lab/NOTEBOOK.md quotes, so each takes a few
//! positional arguments with defaults rather than flags; this reads them with an error that names
//! the argument. Included by each example as `mod common;` (a folder, so Cargo does not take it
//! for an example of its own).

// Each example uses some of these.
#![allow(dead_code)]

use std::fmt::Display;
use std::str::FromStr;

/// The command line's positional arguments, read in order.
pub struct Positional(std::iter::Skip<std::env::Args>);

impl Positional {
    /// The arguments after the program's name.
    pub fn from_env() -> Self {
        Positional(std::env::args().skip(1))
    }

    /// The next argument parsed as `T`, or `default` where the command line ends.
    pub fn next_or<T: FromStr>(&mut self, name: &str, default: T) -> anyhow::Result<T>
    where
        T::Err: Display,
    {
        Ok(self.next(name)?.unwrap_or(default))
    }

    /// The next argument parsed as `T`, if there is one.
    pub fn next<T: FromStr>(&mut self, name: &str) -> anyhow::Result<Option<T>>
    where
        T::Err: Display,
    {
        self.0.next().map(|arg| arg.parse().map_err(|e| anyhow::anyhow!("argument {name} ({arg:?}): {e}"))).transpose()
    }
}

/// How `obm eval --task grasp` reads a head's grid by default, for an object whose slot holds
/// `slot_class` most likely: planned on every reading, ranked by agreement, placed by class.
pub fn shipped_grasp_reading(
    threshold: f32,
    slot_class: Option<obm_world::ObjectClass>,
) -> obm_models::grasp::GridReading<'static> {
    use obm_models::grasp::{AGREEMENT_LEVELS, Candidates, GridReading, PlacementRule};
    GridReading {
        threshold,
        levels: &AGREEMENT_LEVELS,
        placement: PlacementRule::ByClass.of(slot_class),
        candidates: Candidates::EveryReading,
    }
}

/// The episodes most probes measure on, read from the next three arguments `[EPISODES] [SEED]
/// [CONFIG]`: by default the selection seed (50 test episodes of seed 2, configuration A), on
/// which the shipped choices were made, with OBM-Net's shipped filter for the configuration.
pub struct Selection {
    pub episodes: u64,
    pub seed: u64,
    pub config: obm_world::sim::Configuration,
}

impl Selection {
    pub fn read(args: &mut Positional) -> anyhow::Result<Self> {
        Ok(Selection {
            episodes: args.next_or("episodes", 50)?,
            seed: args.next_or("seed", 2)?,
            config: args.next_or("configuration", obm_world::sim::Configuration::A)?,
        })
    }

    /// OBM-Net's shipped weights for the configuration.
    pub fn shipped_filter(&self) -> std::path::PathBuf {
        obm_models::learned::TrainTask::Household(self.config).shipped_weights_of(obm_models::learned::LearnedKind::Obm)
    }

    /// The episodes of `split`.
    pub fn generate(&self, split: obm_world::episode::Split) -> Vec<obm_world::episode::Episode> {
        use obm_world::sim::{HouseholdConfig, TaskSpec};
        TaskSpec::Household(HouseholdConfig::new(self.config)).generate_range(split, self.seed, 0..self.episodes)
    }
}
