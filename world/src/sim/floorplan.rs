//! The floor plan of the simulated house: six rooms joined by doors and sixteen places a table can stand.
//!
//! As in the paper, every problem uses the same floor plan and draws 8 of the candidate table locations.
//! The house spans [-4, 4]^2 metres (the scale of the paper's iGibson version). Each candidate location
//! has an approach direction: the side from which the robot looks at it.

use crate::house::{Pose2, Room};

/// A place where a table may stand, and where the robot stands to look at it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateLocation {
    pub room: u32,
    /// Table pose if a table is drawn here (its yaw faces the room centre).
    pub pose: Pose2,
    /// Direction from the table towards where the robot stands to look at it (radians).
    pub approach: f64,
}

/// Rooms, their doors, and the candidate table locations.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorPlan {
    pub rooms: Vec<Room>,
    pub locations: Vec<CandidateLocation>,
}

impl FloorPlan {
    /// The house of every simulated household problem.
    pub fn standard() -> FloorPlan {
        // (name, min corner, max corner, rooms behind its doors)
        type RoomSpec = (&'static str, [f64; 2], [f64; 2], &'static [u32]);
        let rooms_spec: [RoomSpec; 6] = [
            ("living room", [-4.0, 0.5], [-1.0, 4.0], &[1, 3]),
            ("dining room", [-1.0, 0.5], [1.5, 4.0], &[0, 2, 4]),
            ("kitchen", [1.5, 0.5], [4.0, 4.0], &[1, 5]),
            ("bedroom", [-4.0, -4.0], [-1.5, 0.5], &[0, 4]),
            ("study", [-1.5, -4.0], [1.0, 0.5], &[1, 3, 5]),
            ("playroom", [1.0, -4.0], [4.0, 0.5], &[2, 4]),
        ];
        let rooms: Vec<Room> = rooms_spec
            .iter()
            .enumerate()
            .map(|(id, (name, min, max, neighbors))| Room {
                id: id as u32,
                name: name.to_string(),
                min: *min,
                max: *max,
                neighbors: neighbors.to_vec(),
            })
            .collect();
        let spots: [(u32, [f64; 2]); 16] = [
            (0, [-3.3, 3.3]),
            (0, [-1.7, 3.3]),
            (0, [-3.3, 1.2]),
            (1, [-0.3, 3.3]),
            (1, [0.9, 2.2]),
            (1, [-0.3, 1.2]),
            (2, [2.2, 3.4]),
            (2, [3.4, 3.4]),
            (2, [3.4, 1.2]),
            (3, [-3.4, -0.2]),
            (3, [-3.4, -3.4]),
            (4, [-0.8, -3.4]),
            (4, [0.4, -1.0]),
            (4, [0.4, -3.4]),
            (5, [3.4, -0.2]),
            (5, [2.0, -3.4]),
        ];
        let locations = spots
            .iter()
            .map(|&(room, [x, y])| {
                let c = rooms[room as usize].center();
                // Rounded to 0.1 mrad so that house files stay readable.
                let approach = super::rng::quantize((c[1] - y).atan2(c[0] - x), 1e-4);
                CandidateLocation { room, pose: Pose2::new(x, y, approach), approach }
            })
            .collect();
        FloorPlan { rooms, locations }
    }

    /// The candidate locations in a room.
    pub fn locations_in(&self, room: u32) -> impl Iterator<Item = usize> + '_ {
        self.locations.iter().enumerate().filter(move |(_, l)| l.room == room).map(|(i, _)| i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_is_consistent() {
        let plan = FloorPlan::standard();
        assert!((5..=6).contains(&plan.rooms.len()));
        assert!(plan.locations.len() >= 16);
        for room in &plan.rooms {
            for &n in &room.neighbors {
                assert!(plan.rooms[n as usize].neighbors.contains(&room.id), "doors go both ways");
            }
            assert!(plan.locations_in(room.id).count() >= 2, "{} has table locations", room.name);
        }
        for l in &plan.locations {
            let room = &plan.rooms[l.room as usize];
            assert!(room.contains([l.pose.x, l.pose.y]));
            // The robot, 0.9 m away on the approach side, is still in the room.
            let p = [l.pose.x + 0.9 * l.approach.cos(), l.pose.y + 0.9 * l.approach.sin()];
            assert!(room.contains(p), "{l:?}");
        }
        // Rooms do not overlap.
        for a in &plan.rooms {
            for b in plan.rooms.iter().filter(|b| b.id > a.id) {
                let overlap_x = a.min[0].max(b.min[0]) < a.max[0].min(b.max[0]);
                let overlap_y = a.min[1].max(b.min[1]) < a.max[1].min(b.max[1]);
                assert!(!(overlap_x && overlap_y), "{} overlaps {}", a.name, b.name);
            }
        }
    }
}
