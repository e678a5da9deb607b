//! Object classes and object states.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::house::TableId;

/// An object's id within one problem (stable for the whole episode).
pub type ObjectId = u32;

/// The semantic classes of the simulated household (the paper's, plus the kitchen scenario's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    Plant,
    Cushion,
    Basket,
    TableLamp,
    TrashCan,
    Bowl,
    Mug,
}

// `ObjectClass::ALL`'s order is the order of class indices in model outputs: append, never reorder.
crate::named_enum!(ObjectClass, "object class", {
    Plant => "plant",
    Cushion => "cushion",
    Basket => "basket",
    TableLamp => "table_lamp",
    TrashCan => "trash_can",
    Bowl => "bowl",
    Mug => "mug",
});

impl ObjectClass {
    /// Position of the class in [`ObjectClass::ALL`].
    pub fn index(self) -> usize {
        ObjectClass::ALL.iter().position(|&c| c == self).expect("every class is in ALL")
    }

    /// A display colour (sRGB), shared by every view of the class.
    pub fn color(self) -> [u8; 3] {
        match self {
            ObjectClass::Plant => [76, 175, 80],
            ObjectClass::Cushion => [233, 30, 99],
            ObjectClass::Basket => [255, 152, 0],
            ObjectClass::TableLamp => [255, 235, 59],
            ObjectClass::TrashCan => [96, 125, 139],
            ObjectClass::Bowl => [33, 150, 243],
            ObjectClass::Mug => [156, 39, 176],
        }
    }
}

/// One shape instance of a class: `index` 0..10 are training meshes, 10..20 test meshes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MeshId {
    pub class: ObjectClass,
    pub index: u32,
}

impl fmt::Display for MeshId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}-{}", self.class, self.index)
    }
}

impl FromStr for MeshId {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (class, index) = s.rsplit_once('-').ok_or_else(|| format!("mesh id {s:?} is not CLASS-INDEX"))?;
        let index = index.parse().map_err(|_| format!("mesh id {s:?} has no numeric index"))?;
        Ok(MeshId { class: class.parse()?, index })
    }
}

impl Serialize for MeshId {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for MeshId {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = String::deserialize(deserializer)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// The true state of one object at one time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectState {
    pub id: ObjectId,
    pub class: ObjectClass,
    pub mesh: MeshId,
    pub table: TableId,
    /// Position on the table top, in the table frame.
    pub offset: [f64; 2],
    /// Heading of the object about the table's z axis (objects translate, they do not turn).
    pub yaw: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_names_round_trip() {
        for c in ObjectClass::ALL {
            assert_eq!(c.name().parse::<ObjectClass>().unwrap(), c);
            assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{}\"", c.name()));
        }
        assert!("sofa".parse::<ObjectClass>().unwrap_err().contains("known: plant"));
    }

    #[test]
    fn mesh_id_round_trip() {
        let m = MeshId { class: ObjectClass::TableLamp, index: 13 };
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(json, "\"table_lamp-13\"");
        assert_eq!(serde_json::from_str::<MeshId>(&json).unwrap(), m);
    }
}
