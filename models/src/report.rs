//! The comparison report of `obm eval --model all`: every method's metrics on the same episodes, in
//! the paper's Table I layout (markdown) and as JSON, beside the paper's own numbers.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::metrics::{GOSPA_ALPHA, GOSPA_CUTOFF, GOSPA_ORDER, HouseholdReport, REPORT_STEPS};

pub use crate::metrics::RecoveryPoint;

/// One method's results. Maps are keyed by the number of observations ("10", "25", "50").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    pub method: String,
    pub table_accuracy: BTreeMap<String, f64>,
    pub position_error: BTreeMap<String, f64>,
    pub gospa: BTreeMap<String, f64>,
    /// Table accuracy with the paper's cost matched one-to-one ([`crate::metrics::correct_one_to_one`]);
    /// absent in reports written before it.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub table_accuracy_one_to_one: BTreeMap<String, f64>,
    /// The share of the scored slots no object is matched to, and of those the share beside a matched
    /// slot ([`crate::metrics::IdleSlots`]); absent in reports written before them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub idle_slot_share: BTreeMap<String, f64>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub idle_beside_matched_share: BTreeMap<String, f64>,
    /// The share of the objects whose matched slot is another object's match too, and their mean
    /// position error ([`crate::metrics::Tally::shared_objects`]); absent in reports written before them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub shared_slot_share: BTreeMap<String, f64>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub shared_slot_position_error: BTreeMap<String, f64>,
    /// The per-axis reading of the paper's position error (`metrics::Tally::position_error_per_axis`);
    /// absent in reports written before it.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub position_error_per_axis: BTreeMap<String, f64>,
    /// Standard errors over episodes of table accuracy and position error
    /// ([`crate::metrics::EpisodeMean`]); absent in reports written before them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub table_accuracy_standard_error: BTreeMap<String, f64>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub position_error_standard_error: BTreeMap<String, f64>,
    /// Objects scored at each report step (the denominators).
    pub objects: BTreeMap<String, usize>,
    pub recovery: Vec<RecoveryPoint>,
    /// CPU time the method took over all episodes (summed over threads).
    pub seconds: f64,
}

impl MethodResult {
    pub fn from_report(method: &str, report: &HouseholdReport, seconds: f64) -> Self {
        let by_step = |f: &dyn Fn(&crate::metrics::Tally) -> f64| {
            report.at.iter().map(|(s, t)| (s.to_string(), f(t))).collect::<BTreeMap<_, _>>()
        };
        MethodResult {
            method: method.to_string(),
            table_accuracy: by_step(&|t| t.table_accuracy()),
            position_error: by_step(&|t| t.position_error()),
            position_error_per_axis: by_step(&|t| t.position_error_per_axis()),
            gospa: by_step(&|t| t.gospa()),
            table_accuracy_one_to_one: by_step(&|t| t.table_accuracy_one_to_one()),
            idle_slot_share: by_step(&|t| t.idle_slot_share()),
            idle_beside_matched_share: by_step(&|t| t.idle_beside_matched_share()),
            shared_slot_share: by_step(&|t| t.shared_slot_share()),
            shared_slot_position_error: by_step(&|t| t.shared_slot_position_error()),
            table_accuracy_standard_error: by_step(&|t| t.table_accuracy_standard_error()),
            position_error_standard_error: by_step(&|t| t.position_error_standard_error()),
            objects: report.at.iter().map(|(s, t)| (s.to_string(), t.objects)).collect(),
            recovery: report.recovery_curve(),
            seconds,
        }
    }
}

/// GOSPA's parameters, recorded with every report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GospaSettings {
    pub cutoff: f64,
    pub order: f64,
    pub alpha: f64,
}

impl Default for GospaSettings {
    fn default() -> Self {
        GospaSettings { cutoff: GOSPA_CUTOFF, order: GOSPA_ORDER, alpha: GOSPA_ALPHA }
    }
}

/// A household comparison: one configuration, one set of episodes, every method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HouseholdComparison {
    pub config: String,
    pub episodes: u64,
    pub seed: u64,
    /// The command line that produced the report.
    pub command: String,
    pub weights: String,
    pub gospa: GospaSettings,
    /// Wall-clock seconds of the whole evaluation.
    pub seconds: f64,
    pub methods: Vec<MethodResult>,
}

/// Table accuracy and position error at 10 / 25 / 50 observations.
pub type PaperCell = ([f64; 3], [f64; 3]);

/// The paper's Table I row of a method in one configuration.
pub fn paper_row(method: &str, config: &str) -> Option<PaperCell> {
    let rows: &[(&str, [PaperCell; 3])] = &[
        (
            "clustering",
            [
                ([0.761, 0.695, 0.485], [0.053, 0.070, 0.103]),
                ([0.761, 0.695, 0.488], [0.053, 0.070, 0.103]),
                ([0.761, 0.695, 0.488], [0.053, 0.069, 0.103]),
            ],
        ),
        (
            "strands",
            [
                ([0.900, 0.733, 0.610], [0.033, 0.057, 0.085]),
                ([0.940, 0.841, 0.737], [0.023, 0.048, 0.087]),
                ([0.973, 0.832, 0.774], [0.031, 0.055, 0.086]),
            ],
        ),
        (
            "ds-slam",
            [
                ([0.953, 0.769, 0.641], [0.020, 0.045, 0.080]),
                ([0.924, 0.858, 0.775], [0.021, 0.047, 0.083]),
                ([0.971, 0.898, 0.776], [0.032, 0.053, 0.083]),
            ],
        ),
        (
            "daf",
            [
                ([0.959, 0.807, 0.670], [0.022, 0.043, 0.081]),
                ([0.937, 0.871, 0.787], [0.021, 0.047, 0.084]),
                ([0.974, 0.914, 0.803], [0.030, 0.053, 0.083]),
            ],
        ),
        (
            "set-transformer",
            [
                ([0.883, 0.619, 0.476], [0.034, 0.066, 0.089]),
                ([0.919, 0.771, 0.542], [0.024, 0.052, 0.093]),
                ([0.885, 0.745, 0.649], [0.037, 0.056, 0.089]),
            ],
        ),
        (
            "lstm",
            [
                ([0.839, 0.661, 0.406], [0.058, 0.093, 0.126]),
                ([0.875, 0.716, 0.514], [0.053, 0.094, 0.123]),
                ([0.892, 0.717, 0.519], [0.052, 0.091, 0.130]),
            ],
        ),
        (
            "obm",
            [
                ([0.984, 0.926, 0.809], [0.019, 0.041, 0.078]),
                ([0.989, 0.924, 0.795], [0.021, 0.046, 0.082]),
                ([0.988, 0.932, 0.873], [0.027, 0.052, 0.080]),
            ],
        ),
    ];
    let column = match config {
        "A" => 0,
        "B" => 1,
        "C" => 2,
        _ => return None,
    };
    rows.iter().find(|(m, _)| *m == method).map(|(_, r)| r[column])
}

impl HouseholdComparison {
    /// The paper's Table I layout for this configuration, with the paper's numbers beside ours.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        let steps: Vec<String> = REPORT_STEPS.iter().map(|s| s.to_string()).collect();
        let head = steps.join(" / ");
        out.push_str(&format!(
            "Household, configuration {}: {} test episodes (seed {}, unseen meshes).\n\n",
            self.config, self.episodes, self.seed
        ));
        out.push_str(&format!(
            "| method | table accuracy {head} | position error {head} | GOSPA {head} | paper: table accuracy | paper: position error | CPU time |\n"
        ));
        out.push_str("|---|---|---|---|---|---|---|\n");
        let three = |map: &BTreeMap<String, f64>| {
            steps.iter().map(|s| map.get(s).map_or("-".into(), |v| format!("{v:.3}"))).collect::<Vec<_>>().join(" ")
        };
        // The paper's table accuracy and position error of a method, as printed figures ("-": none).
        let paper = |method: &str| {
            let printed = |v: &[f64]| v.iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(" ");
            paper_row(method, &self.config).map_or(("-".into(), "-".into()), |(a, e)| (printed(&a), printed(&e)))
        };
        for m in &self.methods {
            let (paper_acc, paper_err) = paper(&m.method);
            out.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {:.1} s |\n",
                m.method,
                three(&m.table_accuracy),
                three(&m.position_error),
                three(&m.gospa),
                paper_acc,
                paper_err,
                m.seconds
            ));
        }
        out.push_str(&format!(
            "\nStandard errors over the episodes (each episode one sample: its objects share its hard \
             moments); figures of two methods that differ by less than about two of them are not told \
             apart by these episodes:\n\n\
             | method | table accuracy {head} | position error {head} |\n\
             |---|---|---|\n"
        ));
        for m in &self.methods {
            out.push_str(&format!(
                "| {} | {} | {} |\n",
                m.method,
                three(&m.table_accuracy_standard_error),
                three(&m.position_error_standard_error)
            ));
        }
        if self.methods.iter().any(|m| !m.position_error_per_axis.is_empty()) {
            out.push_str(&format!(
                "\nThe position error read per axis: the paper calls it \"the mean absolute error\" of the \
                 offsets, which for two coordinates may be the mean of their absolute errors, (|dx| + |dy|) / 2, \
                 rather than the Euclidean distance of the tables above (0.15 on a wrong table either way; \
                 models/src/metrics.rs):\n\n\
                 | method | Euclidean {head} | per axis {head} | paper {head} |\n\
                 |---|---|---|---|\n"
            ));
            for m in &self.methods {
                out.push_str(&format!(
                    "| {} | {} | {} | {} |\n",
                    m.method,
                    three(&m.position_error),
                    three(&m.position_error_per_axis),
                    paper(&m.method).1
                ));
            }
        }
        out.push_str(&format!(
            "\nTable accuracy with the same cost matched one-to-one (each of the J most confident slots \
             stands for one object at most; Hungarian assignment), beside the paper's many-to-one; and the \
             share of the J slots the paper's matching gives no object (idle), with the share of those \
             within half a table of a matched slot on its table (a second slot on one object); and the share \
             of the objects whose matched slot is matched to another object too, with their mean position \
             error:\n\n\
             | method | many-to-one {head} | one-to-one {head} | idle slots {head} | of them beside a matched one {head} \
             | objects sharing a slot {head} | their position error {head} |\n\
             |---|---|---|---|---|---|---|\n"
        ));
        for m in &self.methods {
            out.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} |\n",
                m.method,
                three(&m.table_accuracy),
                three(&m.table_accuracy_one_to_one),
                three(&m.idle_slot_share),
                three(&m.idle_beside_matched_share),
                three(&m.shared_slot_share),
                three(&m.shared_slot_position_error)
            ));
        }
        out.push_str(&format!(
            "\nGOSPA: cut-off c = {}, order p = {}, alpha = {}; base distance: offset distance on the same table, \
             c on another table; the J most confident slots against the J true objects.\n\nCommand: `{}` \
             ({:.0} s wall clock).\n",
            self.gospa.cutoff, self.gospa.order, self.gospa.alpha, self.command, self.seconds
        ));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::Hypothesis;
    use obm_world::episode::TruthEntry;
    use obm_world::object::{MeshId, ObjectClass};

    fn comparison() -> HouseholdComparison {
        let truth = |object, table, offset| {
            let class = ObjectClass::Plant;
            TruthEntry::Object { object, class, table, offset, mesh: MeshId { class, index: 0 }, yaw: 0.0 }
        };
        let house = obm_world::sim::household::default_house();
        let hyp = |slot, confidence, table| Hypothesis::on_table(slot, confidence, table, &house, [0.0, 0.01]);
        let mut report = HouseholdReport::new();
        let hs = vec![hyp(0, 0.6, 1), hyp(1, 0.4, 3)];
        let ts = vec![truth(0, 1, [0.0, 0.0]), truth(1, 2, [0.0, 0.0])];
        for count in 1..=50 {
            report.add(count, &hs, &ts, |o| o as usize * count / 10);
        }
        report.episodes = 1;
        HouseholdComparison {
            config: "A".into(),
            episodes: 1,
            seed: 7,
            command: "obm eval --model all".into(),
            weights: "models/weights/household-a.safetensors".into(),
            gospa: GospaSettings::default(),
            seconds: 1.5,
            methods: vec![MethodResult::from_report("daf", &report, 0.25)],
        }
    }

    #[test]
    fn the_json_schema_round_trips() {
        let c = comparison();
        let json = serde_json::to_string(&c).unwrap();
        let back: HouseholdComparison = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
        let value: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(value["methods"][0]["table_accuracy"]["25"], 0.5);
        assert_eq!(value["methods"][0]["objects"]["50"], 2);
    }

    #[test]
    fn the_markdown_sets_our_numbers_beside_the_papers() {
        let md = comparison().markdown();
        assert!(md.contains("| daf | 0.500 0.500 0.500 | 0.080 0.080 0.080 |"), "{md}");
        assert!(md.contains("0.959 0.807 0.670"), "the paper's DAF row of configuration A: {md}");
        // Objects on tables 1 and 2, slots on 1 and 3: one right either way. Many-to-one both objects
        // take slot 0 (table 1; the object on table 2 ties), so slot 1, on table 3, is idle, and both
        // objects share their slot, with the position error of all objects.
        assert!(
            md.contains(
                "| daf | 0.500 0.500 0.500 | 0.500 0.500 0.500 | 0.500 0.500 0.500 | 0.000 0.000 0.000 \
                 | 1.000 1.000 1.000 | 0.080 0.080 0.080 |\n"
            ),
            "the one-to-one table: {md}"
        );
        assert!(md.contains("c = 0.15"), "{md}");
        // The right object is 1 cm off along one axis: 0.005 per axis, so (0.005 + 0.15) / 2 = 0.0775.
        assert!(md.contains("| daf | 0.080 0.080 0.080 | 0.077 0.077 0.077 | 0.022 0.043 0.081 |"), "{md}");
    }
}
