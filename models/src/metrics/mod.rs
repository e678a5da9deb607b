//! The paper's metrics, one task a module: the [`matching`] of true objects to slots that every
//! household figure is read through, the [`household`] report (table accuracy, position error, object
//! recovery), [`gospa`], the [`kitchen`] report and the [`vector`] tasks' errors.
//!
//! Matching (the paper's): each true object i is matched to the slot k minimising
//! `|y_i^o - m_k^o| + CE(y_i^t, m_k^t)`, among the slots used for evaluation: the J most confident,
//! J being the number of true objects (the supplement evaluates the most confident slots). Table
//! accuracy is the share of objects whose matched slot's most likely table is right; position error
//! is the Euclidean offset error of the match, or 0.15 (half a table) when the table is wrong.
//!
//! The paper calls the position error "the mean absolute error between y_i^o and m_k^o", where its
//! matching writes the norm `||y_i^o - m_k^o||`. Read literally, a mean absolute error of a 2D offset
//! averages the two coordinates' absolute errors, which is 0.5-0.71 of the Euclidean distance (0.5
//! for an error along one axis, 0.71 along the diagonal). Which one the paper's figures (and the
//! issue's bars drawn from them) are is not said; the Euclidean one is the headline here, and the
//! per-axis reading is reported beside it ([`Tally::position_error_per_axis`]).

mod gospa;
mod household;
mod kitchen;
mod matching;
#[cfg(test)]
mod tests;
mod vector;

pub use gospa::{GOSPA_ALPHA, GOSPA_CUTOFF, GOSPA_ORDER, gospa};
pub use household::{
    ByStep, HouseholdFigures, HouseholdReport, HouseholdStandardErrors, LastSeen, RecoveryPoint, Tally, UpdatedSlots,
    evaluate_household, observed_class,
};
pub use kitchen::{KitchenFigures, KitchenReport, KitchenTableFigures, evaluate_kitchen};
pub(crate) use matching::assign_min;
pub use matching::{IdleSlots, ObjectScore, correct_one_to_one, idle_slot_ids, idle_slots, score};
pub use vector::{
    EpisodeMean, VectorErrors, VectorFigures, VectorReport, VectorRow, VectorScore, evaluate_vector, vector_score,
};

/// The position error charged for a wrong table: half the 0.3 table.
pub const WRONG_TABLE_PENALTY: f64 = 0.15;

/// The observation counts the paper reports at.
pub const REPORT_STEPS: [usize; 3] = [10, 25, 50];
