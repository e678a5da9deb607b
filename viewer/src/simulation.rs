//! Recording a simulated household episode, so that anyone can look at the simulation.
//!
//! Entity tree (timelines: `step`, and `time` in seconds of simulated time):
//! ```text
//! world                          view coordinates (right-handed, z up)
//! world/house/rooms/{id}         floor outline of each room, labelled (static)
//! world/house/tables/{id}        table tops, labelled (static)
//! world/objects/{id}             each object's pose (per step); its mesh below it (static)
//! world/objects/{id}/mesh        the object's triangle mesh in its own frame, coloured by class
//! world/objects/{id}/label       "id: class mesh" above the object
//! world/robot                    the camera position (per step)
//! world/robot/path               the trajectory so far
//! world/robot/view               the line of sight to what the camera looked at
//! world/observations             the observation's point cloud, placed on its table (per step)
//! log                            one line per step: what was observed, teleports
//! ```

use std::path::Path;

use crate::error::{Error, Result};
use obm_models::OnFile;
use obm_world::Observation;
use obm_world::episode::Episode;
use obm_world::house::House;
use obm_world::sim::dynamics::{DynamicsParams, StepEvent};
use obm_world::sim::household::SimulatedEpisode;
use obm_world::sim::shapes::ShapeLibrary;
use rerun::external::glam::{Quat, Vec3};
use rerun::{RecordingStream, RecordingStreamBuilder};

/// The application id every OBM recording carries.
pub const APPLICATION_ID: &str = "obm";

/// Writes a recording of `sim` to `path` (finalised when this returns).
pub fn record_household_episode(sim: &SimulatedEpisode, dynamics: &DynamicsParams, path: &Path) -> Result<()> {
    let rec = RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_id(format!("simulate-{}-{}-{}", sim.episode.split, sim.episode.seed, sim.episode.episode))
        .send_properties(true)
        .save(path)
        .on_file("write the recording", path)?;
    log_household_episode(&rec, sim, dynamics)?;
    rec.flush_blocking().map_err(|e| Error::Flush(e.to_string()))?;
    Ok(())
}

fn rgba([r, g, b]: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(r, g, b)
}

fn albedo([r, g, b]: [u8; 3]) -> rerun::Rgba32 {
    rerun::Rgba32::from_rgb(r, g, b)
}

fn v3(p: [f64; 3]) -> [f32; 3] {
    p.map(|v| v as f32)
}

/// Logs the house: rooms and tables, as static data.
pub fn log_house(rec: &RecordingStream, house: &House) -> Result<()> {
    rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    for room in &house.rooms {
        let [x0, y0] = room.min.map(|v| v as f32);
        let [x1, y1] = room.max.map(|v| v as f32);
        rec.log_static(
            format!("world/house/rooms/{}", room.id),
            &rerun::LineStrips3D::new([[[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0], [x0, y0, 0.0]]])
                .with_colors([rerun::Color::from_rgb(150, 150, 150)])
                .with_labels([room.name.as_str()]),
        )?;
    }
    for table in &house.tables {
        let thickness = 0.02;
        let center = table.to_world([0.0, 0.0, -thickness / 2.0]);
        rec.log_static(
            format!("world/house/tables/{}", table.id),
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [v3(center)],
                [[table.size[0] as f32 / 2.0, table.size[1] as f32 / 2.0, thickness as f32 / 2.0]],
            )
            .with_quaternions([Quat::from_rotation_z(table.pose.yaw as f32)])
            .with_colors([rerun::Color::from_rgb(141, 110, 99)])
            .with_fill_mode(rerun::FillMode::Solid)
            .with_labels([format!("table {}", table.id)]),
        )?;
    }
    Ok(())
}

/// Logs a whole simulated episode into `rec`.
pub fn log_household_episode(rec: &RecordingStream, sim: &SimulatedEpisode, dynamics: &DynamicsParams) -> Result<()> {
    let Episode { house: Some(house), steps, .. } = &sim.episode else {
        return Err(Error::Invalid("only episodes with a house can be recorded".into()));
    };
    log_house(rec, house)?;
    let lib = ShapeLibrary::standard();

    // Meshes once, in each object's own frame; the per-step transforms move them.
    if let Some(first) = sim.frames.first() {
        for o in &first.objects {
            let shape = lib.get(o.mesh);
            let s = &shape.surface;
            rec.log_static(
                format!("world/objects/{}/mesh", o.id),
                &rerun::Mesh3D::new(s.vertices.iter().map(|v| [v.x, v.y, v.z]))
                    .with_triangle_indices(s.triangles.iter().copied())
                    .with_vertex_normals(s.vertex_normals().into_iter().map(|n| [n.x, n.y, n.z]))
                    .with_albedo_factor(albedo(o.class.color())),
            )?;
            rec.log_static(
                format!("world/objects/{}/label", o.id),
                &rerun::Points3D::new([[0.0, 0.0, shape.height + 0.02]])
                    .with_radii([0.004])
                    .with_colors([rgba(o.class.color())])
                    .with_labels([format!("{}: {} {}", o.id, o.class, o.mesh)]),
            )?;
        }
    }

    let seconds_per_step = dynamics.seconds_per_observation();
    let mut path: Vec<[f32; 3]> = Vec::new();
    for (step, (frame, ep_step)) in sim.frames.iter().zip(steps).enumerate() {
        rec.set_time_sequence("step", step as i64);
        rec.set_duration_secs("time", ep_step.obs.t() as f64 * seconds_per_step);
        for o in &frame.objects {
            let table = house.table(o.table).ok_or_else(|| Error::Invalid("object on an unknown table".into()))?;
            let origin = table.to_world([o.offset[0], o.offset[1], 0.0]);
            rec.log(
                format!("world/objects/{}", o.id),
                &rerun::Transform3D::from_translation_rotation(
                    Vec3::from(v3(origin)),
                    Quat::from_rotation_z((table.pose.yaw + o.yaw) as f32),
                ),
            )?;
        }
        let eye = v3(frame.view.eye);
        path.push(eye);
        rec.log(
            "world/robot",
            &rerun::Points3D::new([eye]).with_radii([0.05]).with_colors([rerun::Color::from_rgb(30, 30, 30)]),
        )?;
        rec.log(
            "world/robot/path",
            &rerun::LineStrips3D::new([path.clone()]).with_colors([rerun::Color::from_rgb(90, 90, 90)]),
        )?;
        rec.log(
            "world/robot/view",
            &rerun::LineStrips3D::new([[eye, v3(frame.view.target)]])
                .with_colors([rerun::Color::from_rgb(255, 87, 34)]),
        )?;

        let mut line = format!("step {step}: ");
        match (&ep_step.obs, frame.observed) {
            (Observation::Detection { detection, .. }, Some(i)) => {
                let o = &frame.objects[i];
                let table = house
                    .table(detection.table)
                    .ok_or_else(|| Error::Invalid("detection on an unknown table".into()))?;
                line += &format!("table {} object {} ({}, {})", detection.table, o.id, o.class, o.mesh);
                match &detection.points {
                    Some(points) => {
                        let world: Vec<[f32; 3]> = points
                            .iter()
                            .map(|p| v3(table.to_world([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])))
                            .collect();
                        line += &format!(", {} points", world.len());
                        rec.log(
                            "world/observations",
                            &rerun::Points3D::new(world).with_radii([0.002]).with_colors([rgba(o.class.color())]),
                        )?;
                    }
                    None => rec.log("world/observations", &rerun::Clear::flat())?,
                }
            }
            _ => {
                line += "empty";
                rec.log("world/observations", &rerun::Clear::flat())?;
            }
        }
        for (i, e) in frame.events.iter().enumerate() {
            if let StepEvent::Teleported { from, to } = e {
                line += &format!("; object {i} teleports from table {from} to table {to}");
            }
        }
        rec.log("log", &rerun::TextLog::new(line))?;
    }
    Ok(())
}
