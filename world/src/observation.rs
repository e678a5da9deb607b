//! Observations: what a robot reports at one time, in exactly the JSON it POSTs to the server.
//!
//! Three kinds share one wire shape (see docs/dataset.md):
//! - an empty look: `{"t":12,"empty":true}`
//! - a detection: `{"t":12,"table":3,"offset":[0.03,-0.05],"class":"mug","points":[[x,y,z],...]}`, where
//!   `class` and `points` are optional (household observations carry points but no class, kitchen ones both);
//!   points are in the table frame, in metres;
//! - a vector observation of the illustrative tasks: `{"t":12,"value":[0.4,-0.2]}`.
//!
//! Parsing checks the structure (which fields belong together, finite numbers); checks that need a
//! house (known table, offset on the table) live with the session that owns the house.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::house::TableId;
use crate::object::ObjectClass;

/// A point of a point cloud, in the table frame (metres).
pub type Point3 = [f32; 3];

/// A detection of one object on one table.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub table: TableId,
    /// The object's position on the table top, in the table frame.
    pub offset: [f64; 2],
    /// The detector's class label, when it gives one (the kitchen scenario); household detections do not.
    pub class: Option<ObjectClass>,
    /// The segmented partial point cloud of the object, in the table frame.
    pub points: Option<Vec<Point3>>,
}

/// One observation at time `t`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ObservationWire", into = "ObservationWire")]
pub enum Observation {
    /// The robot looked and saw no object.
    Empty { t: u64 },
    /// The robot saw one object on a table.
    Detection { t: u64, detection: Detection },
    /// A point in R^d (the illustrative clustering and tracking tasks).
    Vector { t: u64, value: Vec<f64> },
}

impl Observation {
    /// The observation's time, in simulation steps (must not decrease within a session).
    pub fn t(&self) -> u64 {
        match self {
            Observation::Empty { t } | Observation::Detection { t, .. } | Observation::Vector { t, .. } => *t,
        }
    }

    pub fn is_empty(&self) -> bool {
        matches!(self, Observation::Empty { .. })
    }

    pub fn detection(&self) -> Option<&Detection> {
        match self {
            Observation::Detection { detection, .. } => Some(detection),
            _ => None,
        }
    }

    /// Checks the invariants the wire format cannot express (finite numbers, non-empty clouds).
    pub fn validate(&self) -> Result<(), ObservationError> {
        match self {
            Observation::Empty { .. } => Ok(()),
            Observation::Vector { value, .. } => {
                if value.is_empty() {
                    return Err(ObservationError::EmptyValue);
                }
                if let Some(i) = value.iter().position(|v| !v.is_finite()) {
                    return Err(ObservationError::NotFinite(format!("value[{i}]")));
                }
                Ok(())
            }
            Observation::Detection { detection, .. } => {
                if let Some(i) = detection.offset.iter().position(|v| !v.is_finite()) {
                    return Err(ObservationError::NotFinite(format!("offset[{i}]")));
                }
                if let Some(points) = &detection.points {
                    if points.is_empty() {
                        return Err(ObservationError::EmptyPoints);
                    }
                    for (i, p) in points.iter().enumerate() {
                        if let Some(j) = p.iter().position(|v| !v.is_finite()) {
                            return Err(ObservationError::NotFinite(format!("points[{i}][{j}]")));
                        }
                    }
                }
                Ok(())
            }
        }
    }
}

/// Why an observation was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ObservationError {
    #[error("an observation needs one of: \"empty\": true; \"table\" with \"offset\"; or \"value\" (got {0})")]
    Shape(String),
    #[error("\"empty\" may only be true; leave it out for a detection")]
    EmptyFalse,
    #[error("field {0} is not a finite number")]
    NotFinite(String),
    #[error("\"points\" must hold at least one point")]
    EmptyPoints,
    #[error("\"value\" must hold at least one number")]
    EmptyValue,
}

/// The flat JSON shape all observation kinds share; [`Observation`] is its validated form.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObservationWire {
    t: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    empty: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    table: Option<TableId>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    offset: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    class: Option<ObjectClass>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    points: Option<Vec<Point3>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    value: Option<Vec<f64>>,
}

impl TryFrom<ObservationWire> for Observation {
    type Error = ObservationError;

    fn try_from(w: ObservationWire) -> Result<Self, Self::Error> {
        let present = |name: &'static str, is: bool| is.then_some(name);
        let fields: Vec<&str> = [
            present("empty", w.empty.is_some()),
            present("table", w.table.is_some()),
            present("offset", w.offset.is_some()),
            present("class", w.class.is_some()),
            present("points", w.points.is_some()),
            present("value", w.value.is_some()),
        ]
        .into_iter()
        .flatten()
        .collect();
        let describe = || {
            if fields.is_empty() { "only \"t\"".to_string() } else { format!("fields {}", fields.join(", ")) }
        };
        let obs = match (w.empty, w.table, w.offset, w.value) {
            (Some(false), ..) => return Err(ObservationError::EmptyFalse),
            (Some(true), None, None, None) if w.class.is_none() && w.points.is_none() => Observation::Empty { t: w.t },
            (None, Some(table), Some(offset), None) => Observation::Detection {
                t: w.t,
                detection: Detection { table, offset, class: w.class, points: w.points },
            },
            (None, None, None, Some(value)) if w.class.is_none() && w.points.is_none() => {
                Observation::Vector { t: w.t, value }
            }
            _ => return Err(ObservationError::Shape(describe())),
        };
        obs.validate()?;
        Ok(obs)
    }
}

impl From<Observation> for ObservationWire {
    fn from(obs: Observation) -> Self {
        match obs {
            Observation::Empty { t } => ObservationWire { t, empty: Some(true), ..Default::default() },
            Observation::Detection { t, detection } => ObservationWire {
                t,
                table: Some(detection.table),
                offset: Some(detection.offset),
                class: detection.class,
                points: detection.points,
                ..Default::default()
            },
            Observation::Vector { t, value } => ObservationWire { t, value: Some(value), ..Default::default() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(obs: &Observation) -> String {
        let json = serde_json::to_string(obs).unwrap();
        let back: Observation = serde_json::from_str(&json).unwrap();
        assert_eq!(&back, obs, "{json}");
        json
    }

    #[test]
    fn every_kind_round_trips() {
        assert_eq!(round_trip(&Observation::Empty { t: 4 }), r#"{"t":4,"empty":true}"#);
        let household = Observation::Detection {
            t: 7,
            detection: Detection {
                table: 3,
                offset: [0.0312, -0.0451],
                class: None,
                points: Some(vec![[0.01, -0.02, 0.0301], [0.0125, -0.0199, 0.05]]),
            },
        };
        assert_eq!(
            round_trip(&household),
            r#"{"t":7,"table":3,"offset":[0.0312,-0.0451],"points":[[0.01,-0.02,0.0301],[0.0125,-0.0199,0.05]]}"#
        );
        let kitchen = Observation::Detection {
            t: 2,
            detection: Detection { table: 1, offset: [0.1, 0.2], class: Some(ObjectClass::Mug), points: None },
        };
        assert_eq!(round_trip(&kitchen), r#"{"t":2,"table":1,"offset":[0.1,0.2],"class":"mug"}"#);
        assert_eq!(
            round_trip(&Observation::Vector { t: 0, value: vec![0.5, -1.25] }),
            r#"{"t":0,"value":[0.5,-1.25]}"#
        );
    }

    #[test]
    fn malformed_observations_are_refused_with_a_reason() {
        let err = |json: &str| serde_json::from_str::<Observation>(json).unwrap_err().to_string();
        assert!(err(r#"{"t":1}"#).contains("only \"t\""));
        assert!(err(r#"{"t":1,"table":2}"#).contains("fields table"));
        assert!(err(r#"{"t":1,"empty":true,"table":2,"offset":[0,0]}"#).contains("needs one of"));
        assert!(err(r#"{"t":1,"empty":false}"#).contains("may only be true"));
        assert!(err(r#"{"t":1,"table":2,"offset":[0,0],"points":[]}"#).contains("at least one point"));
        assert!(err(r#"{"t":1,"table":2,"offset":[0,0],"colour":"red"}"#).contains("unknown field"));
        assert!(err(r#"{"t":-1,"empty":true}"#).contains("invalid value"));
        assert!(err(r#"{"t":1,"table":2,"offset":[0,0],"class":"sofa"}"#).contains("unknown variant"));
    }

    #[test]
    fn non_finite_numbers_are_refused() {
        let obs = Observation::Vector { t: 0, value: vec![1.0, f64::NAN] };
        assert_eq!(obs.validate(), Err(ObservationError::NotFinite("value[1]".into())));
    }
}
