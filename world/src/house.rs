//! Houses: rooms with an adjacency graph, and the tables objects rest on.

use serde::{Deserialize, Serialize};

/// A table's id within one house (in simulated problems, `0..8` in the order teleports follow).
pub type TableId = u32;

/// A planar pose: position on the floor and heading (radians, counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    /// Maps a point given in this pose's frame into the parent (world) frame.
    pub fn transform_point(&self, local: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [self.x + c * local[0] - s * local[1], self.y + s * local[0] + c * local[1]]
    }

    /// Maps a world point into this pose's frame (the inverse of [`Pose2::transform_point`]).
    pub fn inverse_transform_point(&self, world: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (world[0] - self.x, world[1] - self.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }
}

/// A table: where objects live. Offsets of objects are given in its frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub id: TableId,
    /// Pose of the table top's centre on the floor plan.
    pub pose: Pose2,
    /// Extent of the table top along its own x and y axes.
    pub size: [f64; 2],
    /// Height of the table top above the floor.
    pub height: f64,
    /// The room the table stands in, if the house has rooms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room: Option<u32>,
    /// Index of the floor plan's candidate location it was drawn at (simulated houses only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub location: Option<u32>,
}

impl Table {
    /// Half the table top's extent per axis.
    pub fn half_size(&self) -> [f64; 2] {
        [self.size[0] / 2.0, self.size[1] / 2.0]
    }

    /// True when a 2D offset lies on the table top (within `margin` beyond its edge).
    pub fn contains_offset(&self, offset: [f64; 2], margin: f64) -> bool {
        let h = self.half_size();
        offset[0].abs() <= h[0] + margin && offset[1].abs() <= h[1] + margin
    }

    /// World position of a point given in the table frame (z measured from the table top).
    pub fn to_world(&self, local: [f64; 3]) -> [f64; 3] {
        let [x, y] = self.pose.transform_point([local[0], local[1]]);
        [x, y, self.height + local[2]]
    }

    /// Table-frame coordinates of a world point (the inverse of [`Table::to_world`]).
    pub fn to_local(&self, world: [f64; 3]) -> [f64; 3] {
        let [x, y] = self.pose.inverse_transform_point([world[0], world[1]]);
        [x, y, world[2] - self.height]
    }
}

/// A room: an axis-aligned rectangle of floor, and the rooms a door leads to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    pub id: u32,
    pub name: String,
    pub min: [f64; 2],
    pub max: [f64; 2],
    /// Rooms reachable through a door from this one.
    pub neighbors: Vec<u32>,
}

impl Room {
    pub fn center(&self) -> [f64; 2] {
        [(self.min[0] + self.max[0]) / 2.0, (self.min[1] + self.max[1]) / 2.0]
    }

    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }
}

/// A household: its rooms (possibly none, for a bare set of tables) and its tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct House {
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rooms: Vec<Room>,
    pub tables: Vec<Table>,
}

impl House {
    pub fn table(&self, id: TableId) -> Option<&Table> {
        self.tables.iter().find(|t| t.id == id)
    }

    /// The position of table `id` in [`House::tables`] (the order of every table distribution).
    pub fn table_index(&self, id: TableId) -> Option<usize> {
        self.tables.iter().position(|t| t.id == id)
    }

    /// One more than the largest table id: the width of a distribution indexed by table id
    /// (every method's `table_probs`).
    pub fn table_id_bound(&self) -> usize {
        self.tables.iter().map(|t| t.id as usize + 1).max().unwrap_or(0)
    }

    pub fn room(&self, id: u32) -> Option<&Room> {
        self.rooms.iter().find(|r| r.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip() {
        let pose = Pose2::new(1.0, -2.0, 0.7);
        let w = pose.transform_point([0.1, 0.2]);
        let l = pose.inverse_transform_point(w);
        assert!((l[0] - 0.1).abs() < 1e-12 && (l[1] - 0.2).abs() < 1e-12);
    }

    #[test]
    fn table_frame_round_trip() {
        let t = Table {
            id: 0,
            pose: Pose2::new(0.5, 0.5, std::f64::consts::FRAC_PI_2),
            size: [0.3, 0.3],
            height: 0.5,
            room: None,
            location: None,
        };
        let w = t.to_world([0.1, 0.0, 0.02]);
        assert!((w[0] - 0.5).abs() < 1e-12 && (w[1] - 0.6).abs() < 1e-12 && (w[2] - 0.52).abs() < 1e-12);
        let l = t.to_local(w);
        assert!((l[0] - 0.1).abs() < 1e-12 && l[1].abs() < 1e-12);
    }
}
