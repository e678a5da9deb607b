//! The household domain of OBM and its simulator.
//!
//! The domain types ([`House`], [`Table`], [`ObjectClass`], [`ObjectState`], [`Observation`]) are what
//! every other crate speaks: the server parses robot detections into [`Observation`]s, the estimators
//! consume them, the viewer draws them. [`sim`] generates episodes of the paper's tasks with ground truth;
//! [`episode`] is the JSON Lines dataset format that `obm simulate` writes.
//!
//! ```
//! use obm_world::Observation;
//!
//! let obs: Observation = serde_json::from_str(r#"{"t":3,"table":1,"offset":[0.02,-0.05],"class":"mug"}"#).unwrap();
//! assert_eq!(obs.detection().unwrap().table, 1);
//! assert!(serde_json::from_str::<Observation>(r#"{"t":3,"table":1}"#).is_err());
//! ```
//!
//! Conventions: metres, right-handed, z up. A table's frame has its origin at the centre of the table top,
//! x along the table's first size component; an object's 2D offset is its position in that frame.

pub mod episode;
pub mod house;
mod names;
pub mod object;
pub mod observation;
pub mod sim;

pub use episode::{Episode, EpisodeStep, RobotView, Task, TruthEntry};
pub use house::{House, Pose2, Room, Table, TableId};
pub use object::{ObjectClass, ObjectId, ObjectState};
pub use observation::{Observation, ObservationError, Point3};

/// The number of memory slots K of the paper; the simulator never shows a problem more distinct objects.
pub const MAX_OBJECTS_SEEN: usize = 10;
