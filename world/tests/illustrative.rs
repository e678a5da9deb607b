//! The illustrative generators and the kitchen scenario against the paper's parameters.

use std::f64::consts::PI;

use obm_world::Episode;
use obm_world::episode::{Split, TruthEntry};
use obm_world::object::ObjectClass;
use obm_world::observation::Observation;
use obm_world::sim::clustering::{self, ClusteringConfig, ClusteringVariant};
use obm_world::sim::kitchen::{self, KitchenConfig};
use obm_world::sim::tracking::{self, TrackingConfig};

fn value(obs: &Observation) -> &[f64] {
    match obs {
        Observation::Vector { value, .. } => value,
        other => panic!("not a vector observation: {other:?}"),
    }
}

fn truth_value(truth: &[TruthEntry], object: u32) -> Vec<f64> {
    truth
        .iter()
        .find_map(|t| match t {
            TruthEntry::Vector { object: o, value } if *o == object => Some(value.clone()),
            _ => None,
        })
        .expect("object in the truth")
}

struct Moments {
    n: f64,
    sum: f64,
    sum_sq: f64,
}

impl Moments {
    fn new() -> Self {
        Moments { n: 0.0, sum: 0.0, sum_sq: 0.0 }
    }
    fn push(&mut self, x: f64) {
        self.n += 1.0;
        self.sum += x;
        self.sum_sq += x * x;
    }
    fn mean(&self) -> f64 {
        self.sum / self.n
    }
    fn std(&self) -> f64 {
        (self.sum_sq / self.n - self.mean().powi(2)).sqrt()
    }
}

/// Residuals of observations from their component's mean (the component is the latest truth entry
/// when the truth grows, else found by elimination: we use the nearest mean for the check).
fn clustering_episodes(variant: ClusteringVariant, n: u64) -> Vec<Episode> {
    let c = ClusteringConfig::new(variant);
    (0..n).map(|i| clustering::generate(&c, Split::Train, 11, i)).collect()
}

#[test]
fn clustering_normal_matches_the_spec() {
    let eps = clustering_episodes(ClusteringVariant::Normal, 300);
    let mut residual = Moments::new();
    let mut means = Moments::new();
    for ep in &eps {
        assert_eq!(ep.steps.len(), 30);
        let last = &ep.steps.last().unwrap().truth;
        assert!(last.len() <= 3);
        for t in last {
            let TruthEntry::Vector { value, .. } = t else { panic!() };
            assert!(value.iter().all(|v| v.abs() <= 1.0));
            value.iter().for_each(|&v| means.push(v));
        }
        // An observation that makes the truth grow comes from the component it adds: unbiased residuals.
        let mut known: Vec<u32> = Vec::new();
        for s in &ep.steps {
            let ids: Vec<u32> = s.truth.iter().map(TruthEntry::object).collect();
            if let Some(&new) = ids.iter().find(|o| !known.contains(o)) {
                let m = truth_value(&s.truth, new);
                let v = value(&s.obs);
                residual.push(v[0] - m[0]);
                residual.push(v[1] - m[1]);
            }
            known = ids;
        }
    }
    assert!((residual.std() - 0.2).abs() < 0.02, "sigma {}", residual.std());
    assert!(residual.mean().abs() < 0.02);
    // U(-1, 1): mean 0, std 1/sqrt(3).
    assert!(means.mean().abs() < 0.05 && (means.std() - 1.0 / 3f64.sqrt()).abs() < 0.03, "{}", means.std());
}

#[test]
fn clustering_variants_match_the_spec() {
    let c = ClusteringConfig::new(ClusteringVariant::Mixed);
    let mut rng = obm_world::sim::rng::stream(1, "test", 0);
    let mut mixed = Vec::new();
    let mut elongated_ratio = Moments::new();
    for _ in 0..2000 {
        for comp in clustering::draw_components(&c, &mut rng) {
            assert_eq!(comp.sigma[0], comp.sigma[1], "mixed components are isotropic");
            mixed.push(comp.sigma[0]);
        }
        let e = ClusteringConfig::new(ClusteringVariant::Elongated);
        for comp in clustering::draw_components(&e, &mut rng) {
            assert!(comp.sigma.iter().all(|s| (0.04..0.4).contains(s)));
            elongated_ratio.push((comp.sigma[0] / comp.sigma[1]).ln());
        }
    }
    assert!(mixed.iter().all(|s| (0.04..0.4).contains(s)));
    let mean = mixed.iter().sum::<f64>() / mixed.len() as f64;
    assert!((mean - 0.22).abs() < 0.01, "U(0.04, 0.4) has mean 0.22, got {mean}");
    assert!(elongated_ratio.std() > 0.5, "elongated components differ per dimension");

    for ep in clustering_episodes(ClusteringVariant::Angular, 50) {
        for s in &ep.steps {
            assert!(value(&s.obs).iter().all(|v| *v > -PI && *v <= PI), "wrapped angles");
            for t in &s.truth {
                let TruthEntry::Vector { value, .. } = t else { panic!() };
                assert!(value.iter().all(|v| v.abs() > 2.0 * PI / 3.0 && v.abs() < PI));
            }
        }
    }

    let mut distractor = Moments::new();
    for ep in clustering_episodes(ClusteringVariant::Noise, 50) {
        for s in &ep.steps {
            let v = value(&s.obs);
            assert_eq!(v.len(), 32);
            v[2..].iter().for_each(|&x| distractor.push(x));
            assert!(s.truth.iter().all(|t| matches!(t, TruthEntry::Vector { value, .. } if value.len() == 2)));
        }
    }
    assert!(distractor.mean().abs() < 0.02 && (distractor.std() - 1.0 / 3f64.sqrt()).abs() < 0.01);
}

#[test]
fn wrapping_stays_in_range() {
    for a in [-7.0, -PI, -0.1, 0.0, PI, 3.5, 10.0] {
        let w = clustering::wrap_angle(a);
        assert!(w > -PI && w <= PI && ((w - a) / (2.0 * PI)).fract().abs() < 1e-9, "{a} -> {w}");
    }
}

#[test]
fn tracking_matches_the_spec() {
    let c = TrackingConfig::default();
    let (mut position, mut velocity, mut noise) = (Moments::new(), Moments::new(), Moments::new());
    for i in 0..400 {
        let ep = tracking::generate(&c, Split::Train, 2, i);
        assert_eq!(ep.steps.len(), 40);
        let first = &ep.steps[0];
        let o = first.truth[0].object();
        truth_value(&first.truth, o).iter().for_each(|&p| position.push(p));
        noise.push(value(&first.obs)[0] - truth_value(&first.truth, o)[0]);
        // The first step's displacement: the initial velocity plus a little process noise (sd 0.0058).
        let p1 = truth_value(&ep.steps[1].truth, o);
        velocity.push(p1[0] - truth_value(&first.truth, o)[0]);
        for s in &ep.steps {
            assert!(s.truth.len() <= 3);
        }
    }
    assert!((position.std() - 1.5).abs() < 0.1, "initial position sigma {}", position.std());
    assert!(
        (velocity.std() - (0.02f64.powi(2) + 1e-4 / 3.0).sqrt()).abs() < 0.002,
        "velocity sigma {}",
        velocity.std()
    );
    assert!((noise.std() - c.observation_sigma).abs() < 0.1 * c.observation_sigma, "observation sigma {}", noise.std());
    assert_eq!(c.observation_sigma, 0.2, "the calibrated noise (docs/dataset.md)");
}

#[test]
fn kitchen_follows_the_papers_protocol() {
    let c = KitchenConfig::default();
    for i in 0..50 {
        let ep = kitchen::generate(&c, Split::Test, 3, i);
        let house = ep.house.as_ref().unwrap();
        assert_eq!(house.tables.len(), 3);
        let mut looked = Vec::new();
        for s in &ep.steps {
            let t = s.obs.t() as usize;
            if looked.len() <= t {
                looked.push(t);
            }
            if let Observation::Detection { detection, .. } = &s.obs {
                assert_eq!(detection.table, c.look_order[t], "time step {t} looks at its table");
                let class = detection.class.expect("kitchen detections carry their class");
                assert!(matches!(class, ObjectClass::Bowl | ObjectClass::Mug));
                assert_eq!(detection.points.as_ref().map(Vec::len), Some(128));
            }
        }
        assert_eq!(looked, vec![0, 1, 2, 3, 4], "five time steps in order");
        assert!(ep.steps.windows(2).all(|w| w[0].obs.t() <= w[1].obs.t()));
        // Mugs only ever hop between adjacent tables; bowls stay on theirs.
        for w in ep.steps.windows(2) {
            for a in &w[0].truth {
                let TruthEntry::Object { object, class, table, .. } = a else { panic!() };
                if let Some(TruthEntry::Object { table: t2, .. }) = w[1].truth.iter().find(|b| b.object() == *object) {
                    match class {
                        ObjectClass::Bowl => assert_eq!(table, t2),
                        _ => assert!(table.abs_diff(*t2) <= 1),
                    }
                }
            }
        }
    }
}
