//! The simulated household against the properties the task definition promises.

use obm_world::episode::{Split, TruthEntry};
use obm_world::object::ObjectClass;
use obm_world::observation::Observation;
use obm_world::sim::TaskSpec;
use obm_world::sim::dynamics::{Configuration, Motion, StepEvent, TeleportSchedule};
use obm_world::sim::household::{self, HouseholdConfig, SimulatedEpisode};
use obm_world::sim::shapes::{ShapeLibrary, TRAIN_INSTANCES};
use obm_world::{Episode, MAX_OBJECTS_SEEN};

fn episodes(config: Configuration, split: Split, n: u64) -> Vec<SimulatedEpisode> {
    let c = HouseholdConfig::new(config);
    (0..n).map(|i| household::generate(&c, split, 7, i)).collect()
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let spec = TaskSpec::Household(HouseholdConfig::new(Configuration::B));
    let a = serde_json::to_string(&spec.generate_range(Split::Train, 3, 0..4)).unwrap();
    let b = serde_json::to_string(&spec.generate_range(Split::Train, 3, 0..4)).unwrap();
    assert_eq!(a, b);
    let c = serde_json::to_string(&spec.generate_range(Split::Train, 4, 0..4)).unwrap();
    assert_ne!(a, c);
    // An episode does not depend on which other episodes are generated with it.
    let alone = serde_json::to_string(&spec.generate(Split::Train, 3, 2)).unwrap();
    assert!(a.contains(&alone));
}

#[test]
fn without_points_only_the_clouds_differ() {
    let spec = TaskSpec::Household(HouseholdConfig::new(Configuration::A));
    let mut with = spec.generate(Split::Test, 5, 1);
    let without = spec.clone().without_points().generate(Split::Test, 5, 1);
    for step in &mut with.steps {
        if let Observation::Detection { detection, .. } = &mut step.obs {
            assert_eq!(detection.points.as_ref().map(Vec::len), Some(128));
            detection.points = None;
        }
    }
    assert_eq!(with, without);
}

#[test]
fn episodes_round_trip_through_json() {
    for split in [Split::Train, Split::Test] {
        let ep = &episodes(Configuration::C, split, 1)[0].episode;
        let line = serde_json::to_string(ep).unwrap();
        let back: Episode = serde_json::from_str(&line).unwrap();
        assert_eq!(&back, ep);
        assert_eq!(serde_json::to_string(&back).unwrap(), line);
    }
}

#[test]
fn train_and_test_meshes_are_disjoint() {
    let lib = ShapeLibrary::standard();
    for class in ObjectClass::ALL {
        let train = lib.split(class, false);
        let test = lib.split(class, true);
        assert_eq!((train.len(), test.len()), (10, 10));
        for a in train {
            assert!(!a.is_test());
            for b in test {
                assert!(b.is_test());
                assert_ne!(a.id, b.id);
                assert_ne!(a.surface.vertices, b.surface.vertices, "{} and {} are the same shape", a.id, b.id);
            }
        }
    }
    for (split, test) in [(Split::Train, false), (Split::Test, true)] {
        for sim in episodes(Configuration::A, split, 20) {
            for o in &sim.frames[0].objects {
                assert_eq!(o.mesh.index >= TRAIN_INSTANCES, test, "{split}: {}", o.mesh);
            }
        }
    }
}

/// The extra training meshes: new instances of each class (not copies of the standard twenty, which
/// building them leaves as they were), shown only by training episodes that ask for them.
#[test]
fn extra_training_meshes_are_new_training_instances_and_only_where_asked() {
    use obm_world::sim::shapes::{EXTRA_TRAIN_INSTANCES, INSTANCES_PER_CLASS};
    let lib = ShapeLibrary::standard();
    let rebuilt = ShapeLibrary::build(obm_world::sim::shapes::LIBRARY_SEED);
    for class in [ObjectClass::Cushion, ObjectClass::Basket] {
        let extra = lib.extra_training(class);
        assert_eq!(extra.len(), EXTRA_TRAIN_INSTANCES as usize);
        for (i, e) in extra.iter().enumerate() {
            assert_eq!((e.id.class, e.id.index), (class, INSTANCES_PER_CLASS + i as u32));
            assert!(!e.is_test());
            assert_eq!(lib.get(e.id).surface.vertices, e.surface.vertices);
            assert!(
                lib.split(class, false)
                    .iter()
                    .chain(lib.split(class, true))
                    .all(|s| s.surface.vertices != e.surface.vertices)
            );
        }
        // Building the extras does not change the standard instances.
        for (a, b) in lib.split(class, false).iter().zip(rebuilt.split(class, false)) {
            assert_eq!(a.surface.vertices, b.surface.vertices);
        }
    }
    let mut config = HouseholdConfig::new(Configuration::A);
    config.extra_training_meshes = true;
    let mut extra_seen = false;
    for index in 0..20 {
        let train = household::generate(&config, Split::Train, 3, index);
        for o in &train.frames[0].objects {
            assert!(o.mesh.index < TRAIN_INSTANCES || o.mesh.index >= INSTANCES_PER_CLASS, "{}", o.mesh);
            extra_seen |= o.mesh.index >= INSTANCES_PER_CLASS;
        }
        // Test episodes do not change.
        let test = household::generate(&config, Split::Test, 3, index).episode;
        assert_eq!(test, household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, index).episode);
    }
    assert!(extra_seen, "training episodes with the option show extra meshes");
}

#[test]
fn the_house_has_the_papers_shape() {
    for sim in episodes(Configuration::A, Split::Train, 10) {
        let house = sim.episode.house.as_ref().unwrap();
        assert!((5..=6).contains(&house.rooms.len()));
        assert_eq!(house.tables.len(), 8);
        let mut locations: Vec<_> = house.tables.iter().map(|t| t.location.unwrap()).collect();
        locations.sort();
        locations.dedup();
        assert_eq!(locations.len(), 8, "tables stand at distinct locations");
        let objects = &sim.frames[0].objects;
        assert_eq!(objects.len(), 16);
        for t in &house.tables {
            assert_eq!(objects.iter().filter(|o| o.table == t.id).count(), 2);
            assert!((t.size[0] - 0.3).abs() < 1e-12);
        }
        let allowed: Vec<_> = Configuration::A.classes().iter().map(|d| d.class).collect();
        assert!(objects.iter().all(|o| allowed.contains(&o.class)));
        assert_eq!(sim.episode.steps.len(), 50);
    }
}

#[test]
fn about_half_the_looks_are_empty() {
    for config in Configuration::ALL {
        let (mut empty, mut total) = (0, 0);
        for sim in episodes(config, Split::Train, 100) {
            empty += sim.episode.steps.iter().filter(|s| s.obs.is_empty()).count();
            total += sim.episode.steps.len();
        }
        let share = empty as f64 / total as f64;
        assert!((0.35..=0.65).contains(&share), "config {config}: empty share {share}");
    }
}

#[test]
fn truth_grows_monotonically_and_never_exceeds_k() {
    let mut saw_the_cap = false;
    for config in Configuration::ALL {
        for sim in episodes(config, Split::Test, 60) {
            let mut previous: Vec<u32> = Vec::new();
            for (step, frame) in sim.episode.steps.iter().zip(&sim.frames) {
                let ids: Vec<u32> = step.truth.iter().map(TruthEntry::object).collect();
                assert!(ids.windows(2).all(|w| w[0] < w[1]), "truth is sorted by object id");
                assert!(previous.iter().all(|p| ids.contains(p)), "truth only grows");
                assert!(ids.len() <= MAX_OBJECTS_SEEN);
                assert!(ids.len() <= previous.len() + 1, "one observation adds at most one object");
                assert_eq!(step.observed, frame.observed.map(|i| i as u32));
                assert_eq!(step.observed.is_none(), step.obs.is_empty());
                if let Some(i) = step.observed {
                    assert!(ids.contains(&i), "the observed object is in the truth");
                }
                // The truth is the objects' current state.
                for entry in &step.truth {
                    let TruthEntry::Object { object, table, offset, class, mesh, .. } = entry else { panic!() };
                    let o = &frame.objects[*object as usize];
                    assert_eq!((o.table, o.class, o.mesh), (*table, *class, *mesh));
                    assert!((o.offset[0] - offset[0]).abs() < 1e-6 && (o.offset[1] - offset[1]).abs() < 1e-6);
                }
                saw_the_cap |= ids.len() == MAX_OBJECTS_SEEN;
                previous = ids;
            }
        }
    }
    assert!(saw_the_cap, "the cap of K objects is reached in some episodes, so the test tests it");
}

#[test]
fn classes_move_only_along_their_axis_and_teleports_follow_the_table_order() {
    let mut teleports = 0;
    for config in Configuration::ALL {
        for sim in episodes(config, Split::Train, 30) {
            let house = sim.episode.house.as_ref().unwrap();
            for pair in sim.frames.windows(2) {
                let (now, next) = (&pair[0], &pair[1]);
                for (i, (a, b)) in now.objects.iter().zip(&next.objects).enumerate() {
                    let habit = config.dynamics_of(a.class).expect("class of the configuration");
                    match now.events[i] {
                        StepEvent::Teleported { from, to } => {
                            assert!(habit.teleports, "{} does not teleport in {config}", a.class);
                            assert_eq!((from, to), (a.table, b.table));
                            assert_eq!(to, (from + 1) % house.tables.len() as u32, "teleports go to the next table");
                            teleports += 1;
                            continue;
                        }
                        StepEvent::Blocked => {
                            assert_eq!(a.offset, b.offset, "a blocked object stops")
                        }
                        StepEvent::Moved => {}
                    }
                    assert_eq!(a.table, b.table, "objects only change tables by teleporting");
                    let (dx, dy) = (b.offset[0] - a.offset[0], b.offset[1] - a.offset[1]);
                    let step = 0.6 / 60.0;
                    match habit.motion {
                        Motion::Horizontal => {
                            assert!(dy == 0.0 && dx.abs() <= step + 1e-12, "{dx} {dy}")
                        }
                        Motion::Vertical => {
                            assert!(dx == 0.0 && dy.abs() <= step + 1e-12, "{dx} {dy}")
                        }
                        Motion::Diagonal => {
                            assert!(dx.abs() <= step / 2.0 + 1e-12 && dy.abs() <= step / 2.0 + 1e-12);
                            // Away from the edges (no bounce this step) the motion is exactly diagonal.
                            let lim = 0.15 - 0.075 - 0.006;
                            if a.offset.iter().chain(&b.offset).all(|v| v.abs() < lim) {
                                assert!((dx.abs() - dy.abs()).abs() < 1e-12, "{dx} {dy}");
                            }
                        }
                    }
                    let table = house.table(b.table).unwrap();
                    assert!(table.contains_offset(b.offset, 0.0), "objects stay on their table");
                }
            }
        }
    }
    assert!(teleports > 50, "teleports happen ({teleports})");
}

#[test]
fn deterministic_teleports_happen_on_schedule() {
    let mut c = HouseholdConfig::new(Configuration::A);
    c.dynamics.teleport = TeleportSchedule::Every { period: 10 };
    let sim = household::generate(&c, Split::Train, 1, 0);
    for (t, frame) in sim.frames.iter().enumerate() {
        for (i, e) in frame.events.iter().enumerate() {
            let teleporter = frame.objects[i].class == ObjectClass::Basket;
            if !teleporter || (t + 1) % 10 != 0 {
                assert!(!matches!(e, StepEvent::Teleported { .. }), "step {t}: {e:?}");
            }
        }
    }
}

#[test]
fn point_clouds_lie_on_the_observed_objects_surface() {
    let lib = ShapeLibrary::standard();
    let sigma = HouseholdConfig::new(Configuration::A).camera.depth_noise;
    let (mut within, mut total) = (0usize, 0usize);
    for config in Configuration::ALL {
        for sim in episodes(config, Split::Test, 10) {
            let house = sim.episode.house.as_ref().unwrap();
            for (step, frame) in sim.episode.steps.iter().zip(&sim.frames) {
                let Observation::Detection { detection, .. } = &step.obs else {
                    continue;
                };
                let o = &frame.objects[frame.observed.unwrap()];
                assert_eq!(detection.table, o.table);
                assert!((detection.offset[0] - o.offset[0]).hypot(detection.offset[1] - o.offset[1]) < 0.03);
                let table = house.table(o.table).unwrap();
                let shape = lib.get(o.mesh);
                let (s, c) = o.yaw.sin_cos();
                for p in detection.points.as_ref().unwrap() {
                    // Table frame -> object frame.
                    let (dx, dy) = (f64::from(p[0]) - o.offset[0], f64::from(p[1]) - o.offset[1]);
                    let local = parry3d::math::Vector::new((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32, p[2]);
                    let d = f64::from(shape.distance_to_surface(local));
                    assert!(d < 6.0 * sigma + 1e-3, "{} point {p:?} is {d} m off the surface ({})", o.mesh, table.id);
                    within += usize::from(d < 3.0 * sigma);
                    total += 1;
                }
            }
        }
    }
    assert!(total > 10_000);
    assert!(within as f64 / total as f64 > 0.99, "{within} of {total} within 3 sigma");
}
