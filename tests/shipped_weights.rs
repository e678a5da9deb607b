//! Quality floor of the shipped weights on small fixed test sets (unseen meshes for the household).
//!
//! The floor sits below what the weights measured on this set when they were committed (see
//! models/weights/README.md), far above chance (1/8 table accuracy): a regression in the model code, the
//! checkpoint format or the simulator that the weights were trained on fails it.

use candle_core::Device;
use obm_models::learned::{LearnedKind, LstmNet, SetTransformerNet, SlotFilter, parameter_count};
use obm_models::learned::{ObmNet, checkpoint};
use obm_models::learned::{TrainTask, Validation, validate};
use obm_models::metrics::VectorReport;
use obm_models::shape::eval::ShapeTally;
use obm_world::episode::Split;
use obm_world::sim::{ClusteringVariant, Configuration, HouseholdConfig, TaskSpec};

const EPISODES: u64 = 48;
const SEED: u64 = 1;

/// Table accuracy at 10 / 25 / 50 observations, and how often the slot a detection is written to shows
/// the detection's table right after the update (None for models without attention), of the shipped
/// `kind` weights of `config`.
fn household_quality<M: SlotFilter>(config: Configuration, kind: LearnedKind) -> ([f64; 3], Option<f64>) {
    let task = TrainTask::Household(config);
    let weights = task.shipped_weights_of(kind);
    assert!(weights.exists(), "{} is shipped", weights.display());
    let (net, _, _) = checkpoint::load::<M>(&weights, &Device::Cpu).expect("the shipped checkpoint loads");
    let episodes = TaskSpec::Household(HouseholdConfig::new(config)).generate_range(Split::Test, SEED, 0..EPISODES);
    let Validation::Household(report) = validate(&net, &task, &episodes, &Device::Cpu).expect("validation runs") else {
        panic!("a household model validates as household")
    };
    let acc = |s| report.tally(s).unwrap().table_accuracy();
    ([acc(10), acc(25), acc(50)], report.updated_slot_table_accuracy())
}

fn assert_household_floor(config: Configuration, floor: [f64; 3]) {
    let (acc, written) = household_quality::<ObmNet>(config, LearnedKind::Obm);
    let written = written.expect("OBM-Net attends");
    println!("household {config}, {EPISODES} test episodes: table accuracy {acc:?}, updated slot's table {written:.3}");
    for (a, f) in acc.iter().zip(floor) {
        assert!(*a >= f, "table accuracy {acc:?} fell below the floor {floor:?}");
    }
    assert!(
        written >= WRITTEN_FLOOR,
        "the slot a detection goes to shows its table {written:.3} of the time (floor {WRITTEN_FLOOR}): the memory no longer holds what it is given"
    );
}

/// Every shipped household filter must write a detection where it reads it back: the slot a detection
/// goes to shows the detection's table at least this often right after the update. The committed
/// weights measure .960 / .943 / .956 (A / B / C) on this set; a memory that stops listening and parks a slot on every table
/// (B's 15,000-iteration run in lab/runs/) measures about .13 (chance: .125) while its table
/// accuracy at 25 and 50 observations still passes, so this is the check that catches it.
const WRITTEN_FLOOR: f64 = 0.75;

#[test]
fn shipped_household_a_weights_keep_their_quality() {
    assert_household_floor(Configuration::A, FLOOR_A);
}

/// Floors at 10 / 25 / 50 observations: the committed weights (the bounded recipe's second run and
/// 2,000 iterations with the association supervised) measured .943 / .969 / .989 on this set (the
/// recipe's first run, shipped before them: .943 / .945 / .948; the unbounded 15,000 iterations: .870
/// / .921 / .927; the 7,500-iteration weights: .771 / .835 / .888); the floors leave about 0.07 for
/// platform differences in float rounding; chance is .125.
const FLOOR_A: [f64; 3] = [0.87, 0.895, 0.915];

#[test]
fn shipped_household_b_weights_keep_their_quality() {
    assert_household_floor(Configuration::B, FLOOR_B);
}

/// The committed weights (9,000 iterations of the paper's loss with the bounded slot update)
/// measured .959 / .986 / 1.000 on this set, the updated slot's table .943 (their first 4,500
/// iterations: .944 / .986 / .998, .910); the unbounded 20,000-iteration weights before those
/// measured .718 / .773 / .793 and fail it (the ones before them, whose memory stopped listening:
/// .369 / .670 / .726, and they fail [`WRITTEN_FLOOR`]); about A's margin.
const FLOOR_B: [f64; 3] = [0.89, 0.915, 0.93];

#[test]
fn shipped_household_c_weights_keep_their_quality() {
    assert_household_floor(Configuration::C, FLOOR_C);
}

/// The committed weights (household A's shipped weights fine-tuned on C) measured .934 / .977 / .998
/// on this set (the ones before them, A's first run fine-tuned the same way: .913 / .911 / .922; the
/// unbounded 15,000 iterations on C: .791 / .844 / .855, which fail it; the 7,500-iteration ones:
/// .602 / .753 / .757); the same margin as A's.
const FLOOR_C: [f64; 3] = [0.865, 0.905, 0.925];

/// The learned baselines' shipped household weights, on the same episodes: floors at 10 / 25 / 50
/// observations for the LSTM and the Set Transformer of A, B and C, about .07 below what the committed
/// weights measured on this set: the LSTM (15,000 iterations each) .927 / .921 / .936 on A, .954 /
/// .932 / .891 on B, .903 / .839 / .818 on C; the Set Transformer .911 / .950 / .955 on A (8,000
/// iterations), .908 / .873 / .874 on B (8,000; at 4,000 .821 / .854 / .868), .898 / .939 / .956
/// on C (8,000; at 4,000 .852 / .939 / .960). Chance is .125.
#[test]
fn shipped_learned_baselines_keep_their_quality() {
    let floors: [(LearnedKind, Configuration, [f64; 3]); 6] = [
        (LearnedKind::Lstm, Configuration::A, [0.85, 0.85, 0.86]),
        (LearnedKind::Lstm, Configuration::B, [0.88, 0.86, 0.82]),
        (LearnedKind::Lstm, Configuration::C, [0.83, 0.77, 0.74]),
        (LearnedKind::SetTransformer, Configuration::A, [0.84, 0.88, 0.88]),
        (LearnedKind::SetTransformer, Configuration::B, [0.83, 0.80, 0.80]),
        (LearnedKind::SetTransformer, Configuration::C, [0.82, 0.86, 0.88]),
    ];
    for (kind, config, floor) in floors {
        let (acc, _) = match kind {
            LearnedKind::Lstm => household_quality::<LstmNet>(config, kind),
            LearnedKind::SetTransformer => household_quality::<SetTransformerNet>(config, kind),
            LearnedKind::Obm => unreachable!("OBM-Net has its own tests"),
        };
        println!("{kind:?} household {config}, {EPISODES} test episodes: table accuracy {acc:?}");
        for (a, f) in acc.iter().zip(floor) {
            assert!(*a >= f, "{kind:?} {config}: table accuracy {acc:?} fell below the floor {floor:?}");
        }
    }
}

/// The shipped weights of a vector task (clustering, tracking) validated on the first 200 test
/// episodes of `spec`.
fn vector_report(task: TrainTask, spec: TaskSpec) -> VectorReport {
    vector_report_of::<ObmNet>(task, spec)
}

/// [`vector_report`] for the shipped weights of any learned model.
fn vector_report_of<M: SlotFilter>(task: TrainTask, spec: TaskSpec) -> VectorReport {
    let kind = M::KIND;
    let (net, varmap, _) =
        checkpoint::load::<M>(&task.shipped_weights_of(kind), &Device::Cpu).expect("the shipped checkpoint loads");
    if kind != LearnedKind::Obm {
        // Issue 4: the learned baselines have about OBM-Net's 50,000 parameters on every task.
        let n = parameter_count(&varmap);
        assert!((40_000..=60_000).contains(&n), "{kind:?} {task:?}: {n} parameters, not within 20% of 50,000");
    }
    let episodes = spec.generate_range(Split::Test, SEED, 0..200);
    let Validation::Vector(report) = validate(&net, &task, &episodes, &Device::Cpu).expect("validation runs") else {
        panic!("{task:?} validates as a vector task")
    };
    report
}

/// The error and the matched error after 30 observations of `kind`'s shipped weights of a clustering
/// `variant` on 200 fixed test problems.
fn clustering_quality(variant: ClusteringVariant, kind: LearnedKind) -> (f64, f64) {
    let task = TrainTask::Clustering(variant);
    let mut spec = task.spec();
    if let TaskSpec::Clustering(c) = &mut spec {
        c.steps = 30;
    }
    let report = match kind {
        LearnedKind::Obm => vector_report_of::<ObmNet>(task, spec),
        LearnedKind::Lstm => vector_report_of::<LstmNet>(task, spec),
        LearnedKind::SetTransformer => vector_report_of::<SetTransformerNet>(task, spec),
    };
    let (error, matched, _) = report.errors(30).unwrap();
    println!(
        "{} clustering-{variant}, 200 test problems: error {error:.3}, matched {matched:.3} after 30 observations",
        kind.title()
    );
    (error, matched)
}

fn assert_clustering_ceilings(kind: LearnedKind, ceilings: &[(ClusteringVariant, f64, f64)]) {
    for &(variant, error_ceiling, matched_ceiling) in ceilings {
        let (error, matched) = clustering_quality(variant, kind);
        let name = kind.title();
        assert!(
            error <= error_ceiling,
            "{name} {variant}: error after 30 observations {error} rose above {error_ceiling}"
        );
        assert!(
            matched <= matched_ceiling,
            "{name} {variant}: matched error after 30 observations {matched} rose above {matched_ceiling}"
        );
    }
}

/// Ceilings of the error and the matched error after 30 observations, per variant with shipped
/// weights, about .02 (angular: .1) above what the committed weights measured on this set: normal
/// .131 / .195 (the 48-wide weights before them: .149 / .232; an untrained model scores about .76),
/// elongated .187 / .271, mixed .135 / .152, noise .277 / .295, angular .864 / 2.141 (seed 2 of
/// the recipe, level with the LSTM; seed 1's weights before them: 1.170 / 2.399, seed 0's: 1.747 /
/// 2.727; lab/NOTEBOOK.md).
const CLUSTERING_CEILINGS: [(ClusteringVariant, f64, f64); 5] = [
    (ClusteringVariant::Normal, 0.15, 0.22),
    (ClusteringVariant::Elongated, 0.21, 0.29),
    (ClusteringVariant::Mixed, 0.155, 0.17),
    (ClusteringVariant::Noise, 0.30, 0.32),
    (ClusteringVariant::Angular, 0.965, 2.24),
];

#[test]
fn shipped_clustering_weights_keep_their_quality() {
    assert_clustering_ceilings(LearnedKind::Obm, &CLUSTERING_CEILINGS);
}

#[test]
fn shipped_clustering_baselines_keep_their_quality() {
    assert_clustering_ceilings(LearnedKind::Lstm, &LSTM_CLUSTERING_CEILINGS);
    assert_clustering_ceilings(LearnedKind::SetTransformer, &SET_TRANSFORMER_CLUSTERING_CEILINGS);
}

/// As [`CLUSTERING_CEILINGS`], for the LSTM's shipped clustering weights (h = 68), which measured
/// here: normal .276 / .372, elongated .314 / .447, mixed .302 / .404, noise .470 / .668, angular
/// .885 / 2.218.
const LSTM_CLUSTERING_CEILINGS: [(ClusteringVariant, f64, f64); 5] = [
    (ClusteringVariant::Normal, 0.30, 0.39),
    (ClusteringVariant::Elongated, 0.335, 0.47),
    (ClusteringVariant::Mixed, 0.32, 0.425),
    (ClusteringVariant::Noise, 0.49, 0.69),
    (ClusteringVariant::Angular, 0.985, 2.32),
];

/// As [`CLUSTERING_CEILINGS`], for the Set Transformer's shipped clustering weights (4,500
/// iterations, warm restarts of 2,000-iteration runs), which measured here: normal
/// .136 / .179 (at 2,000: .157 / .202), elongated .181 / .251 (at 2,000: .189 / .256), mixed .177 /
/// .256 (at 2,000: .191 / .291), noise .477 / .703 (at 2,000: .503 / .681: the warm restart lowered
/// the paper's error and raised the matched one), angular .754 / 2.089 (at 2,000: .774 / 2.145).
const SET_TRANSFORMER_CLUSTERING_CEILINGS: [(ClusteringVariant, f64, f64); 5] = [
    (ClusteringVariant::Normal, 0.155, 0.20),
    (ClusteringVariant::Elongated, 0.20, 0.27),
    (ClusteringVariant::Mixed, 0.195, 0.275),
    (ClusteringVariant::Noise, 0.50, 0.725),
    (ClusteringVariant::Angular, 0.855, 2.19),
];

/// The shipped shape head of `config`'s `kind` filter on 8 fixed test episodes after 50
/// observations: voxel accuracy and IoU.
fn shape_quality<M: SlotFilter>(config: Configuration, kind: LearnedKind) -> ShapeTally {
    use obm_models::shape;
    use obm_models::shape::eval::evaluate_shapes;
    let weights = TrainTask::Household(config).shipped_weights_of(kind);
    let (net, _, _) = checkpoint::load::<M>(&weights, &Device::Cpu).expect("the filter loads");
    let head = shape::load(&shape::head_beside(&weights), &Device::Cpu).expect("the head loads").0;
    let episodes = TaskSpec::Household(HouseholdConfig::new(config)).generate_range(Split::Test, SEED, 0..8);
    let report = evaluate_shapes(&net, &head, &episodes, &[50], &Device::Cpu, |_| ()).expect("evaluation runs");
    let t = report.last();
    println!(
        "shape head of {kind} {config:?}, 8 test episodes, after 50 observations: voxel accuracy {:.4}, IoU {:.3} ({} objects)",
        t.accuracy(),
        t.iou(),
        t.objects
    );
    t
}

/// OBM-Net's shipped shape head of `config`, checked against floors. An all-empty grid scores
/// accuracy about .96 and IoU 0, so the IoU floor is the one that catches a regression.
fn assert_shape_floor(config: Configuration, iou_floor: f64) {
    let t = shape_quality::<ObmNet>(config, LearnedKind::Obm);
    assert!(t.iou() >= iou_floor && t.accuracy() >= SHAPE_ACCURACY_FLOOR, "{t:?}");
}

const SHAPE_ACCURACY_FLOOR: f64 = 0.94;

#[test]
fn shipped_shape_head_a_keeps_its_quality() {
    assert_shape_floor(Configuration::A, SHAPE_IOU_FLOOR_A);
}

/// The committed head (6,000 iterations on the shipped household A filter, reading the slot state and
/// the slot's cloud memory, on the extra training meshes too, 128 wide) measured IoU .562 and voxel
/// accuracy .9769 on this set (75 objects; the same 64 wide, now `runs/shape-household-a-extra-6k`,
/// .558 and .9756; 3,000 iterations on the ten training meshes,
/// now `runs/shape-household-a-assoc05`, .526 and .9745; the head of the filter shipped before, now `runs/shape-household-a-clouds`, .505 and .9721; the
/// paper's head on that filter's slot state alone, now `runs/shape-household-a-slot-state`,
/// .467 and .9686; the head of the unbounded filter before it .447 and .9690, of the 7,500-iteration
/// one .366 and .9553).
const SHAPE_IOU_FLOOR_A: f64 = 0.46;

#[test]
fn shipped_shape_head_b_keeps_its_quality() {
    assert_shape_floor(Configuration::B, SHAPE_IOU_FLOOR_B);
}

/// The committed head (6,000 iterations on the shipped household B filter, 9,000 bounded iterations,
/// with the cloud memory, paired with the slots that hold the objects, on the extra training meshes
/// too, 128 wide) measured IoU .387 and voxel accuracy .9785 on this set (76 objects; the same 64 wide,
/// `runs/shape-household-b-holding-extra-6k`, .379 and .9776; at 3,000 iterations,
/// `runs/shape-household-b-holding-extra`, .354 and .9778; without the extra meshes, `runs/shape-household-b-holding`, .349 and .9760; the head before that, paired with the
/// matched slots, `runs/shape-household-b-clouds`, .339 and .9768; the paper's head on the slot state alone .334 and
/// .9787; the head of the filter's first
/// 4,500 iterations: .284 and .9776; of the unbounded 20,000-iteration filter: .250 and .9638). B's
/// slots often lack their object's class, so its heads blend the classes' shapes (lab/NOTEBOOK.md,
/// Shapes).
const SHAPE_IOU_FLOOR_B: f64 = 0.295;

#[test]
fn shipped_shape_head_c_keeps_its_quality() {
    assert_shape_floor(Configuration::C, SHAPE_IOU_FLOOR_C);
}

/// The committed head (6,000 iterations on the shipped household C filter, A's fine-tuned on C, with
/// the cloud memory, paired with the slots that hold the objects, on the extra training meshes too,
/// 128 wide) measured IoU .505 and voxel accuracy .9770 on this set (80 objects; the same 64 wide,
/// `runs/shape-household-c-holding-extra`, .497 and .9755; with the matched
/// pairing, `runs/shape-household-c-extra-6k`, .483 and .9767; at 3,000 iterations,
/// `runs/shape-household-c-extra`, .462 and .9757; 3,000 on the ten training meshes,
/// `runs/shape-household-c-assoc05`, .456 and .9745; the head of the C filter shipped before, now
/// `runs/shape-household-c-clouds`, .443 and .9729; the paper's head on that filter's slot state alone
/// .412 and .9702; the head of the unbounded C filter: .387 and .9639).
const SHAPE_IOU_FLOOR_C: f64 = 0.40;

/// The learned baselines' shipped shape heads (each on its filter's slot features alone: they have no
/// slot attention to gather a cloud memory with) on the same 8 episodes: IoU floors about .07 below
/// what the committed heads (3,000 iterations each) measured on this set, IoU and voxel accuracy: the
/// LSTM's .412 and .9623 (A, 75 objects), .275 and .9773 (B, 76), .381 and .9598 (C, 80); the Set
/// Transformer's .439 and .9680, .313 and .9787, .408 and .9704.
#[test]
fn shipped_baseline_shape_heads_keep_their_quality() {
    let floors: [(LearnedKind, Configuration, f64); 6] = [
        (LearnedKind::Lstm, Configuration::A, 0.34),
        (LearnedKind::Lstm, Configuration::B, 0.21),
        (LearnedKind::Lstm, Configuration::C, 0.31),
        (LearnedKind::SetTransformer, Configuration::A, 0.37),
        (LearnedKind::SetTransformer, Configuration::B, 0.25),
        (LearnedKind::SetTransformer, Configuration::C, 0.34),
    ];
    for (kind, config, iou_floor) in floors {
        let t = match kind {
            LearnedKind::Lstm => shape_quality::<LstmNet>(config, kind),
            LearnedKind::SetTransformer => shape_quality::<SetTransformerNet>(config, kind),
            LearnedKind::Obm => unreachable!("OBM-Net's heads have their own tests"),
        };
        assert!(t.iou() >= iou_floor && t.accuracy() >= SHAPE_ACCURACY_FLOOR, "{kind} {config}: {t:?}");
    }
}

#[test]
fn shipped_tracking_weights_keep_their_quality() {
    let report = vector_report(TrainTask::Tracking, TrainTask::Tracking.spec());
    let (_, _, mse_20) = report.errors(20).unwrap();
    let (_, _, mse_40) = report.errors(40).unwrap();
    println!("tracking, 200 test episodes: matched MSE {mse_20:.3} after 20 observations, {mse_40:.3} after 40");
    assert!(mse_20 <= TRACKING_MSE_FLOOR[0], "matched MSE after 20 observations {mse_20} rose above the floor");
    assert!(mse_40 <= TRACKING_MSE_FLOOR[1], "matched MSE after 40 observations {mse_40} rose above the floor");
}

/// Matched MSE after 20 and 40 observations on the 200 fixed episodes: measured .121 / .156 when
/// committed (32,000 iterations, the last 20,000 with the geometric attention term and the
/// association supervised); the floor after 20 is about 12% above, the one after 40 is kept where the
/// weights before set it. The same run at 28,000 (`runs/tracking-geometry-28k`) scored .137 / .144
/// here, at 24,000 (`runs/tracking-geometry-assoc1`) .153 / .122, and the 12,000-iteration weights
/// before the term (`runs/tracking-64-long`) .195 / .348: all three fail it.
const TRACKING_MSE_FLOOR: [f64; 2] = [0.136, 0.16];

/// The grasp pipeline on the shipped household filter of `config` and its shape head (`obm eval --task
/// grasp`), 8 fixed test episodes: the share of true objects whose top-ranked grasp, planned on the
/// matched slot's reconstruction, holds on the true mesh, checked against a floor.
fn assert_grasp_floor(config: &str, floor: f64) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("grasp.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_obm"))
        .args(["eval", "--task", "grasp", "--config", config, "--model", "obm", "--episodes", "8", "--seed", "1"])
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rate = report["success_rate"].as_f64().unwrap();
    println!(
        "grasps on the shipped {config} reconstructions, 8 test episodes: {rate:.3} of {} objects",
        report["meshes"]
    );
    assert!(rate >= floor, "top grasps holding: {rate} (floor {floor})");
}

#[test]
fn shipped_shape_head_a_keeps_its_grasps() {
    assert_grasp_floor("A", GRASP_FLOOR_A);
}

/// Measured .77 on this set (75 objects) with the shipped filter and head, the grasps planned on every
/// reading of the head's grid, ranked by agreement across them and placed by the slot's class (plants
/// low; the defaults); .79 planned on the threshold's reading and, where it offers none, the nearest
/// level's (`--grasp-candidates nearest-with-grasps`), .71 on the threshold's alone (`threshold`).
/// Earlier heads and rankings scored .45-.72 here (lab/WEIGHTS-HISTORY.md). The floor is about 1.5
/// standard errors (.048 on 75 objects) below the figure; B's and C's floors are the ones the
/// threshold's reading alone fails.
const GRASP_FLOOR_A: f64 = 0.70;

#[test]
fn shipped_shape_head_c_keeps_its_grasps() {
    assert_grasp_floor("C", GRASP_FLOOR_C);
}

/// Measured .62 on this set (80 objects) with the shipped head (the holding pairs, 128 wide) and the
/// defaults, .57 nearest with grasps (`--grasp-candidates nearest-with-grasps`), and .36 on the
/// threshold's reading alone (`--grasp-candidates threshold`), which fails the floor, two standard
/// errors (about .054 each) below. On the threshold alone the 64-wide head before it
/// (`runs/shape-household-c-holding-extra`) measured .42 here, and the head of the matched pairs
/// before that (`runs/shape-household-c-extra-6k`) .40 (.45 and .39 on 100 episodes).
const GRASP_FLOOR_C: f64 = 0.51;

#[test]
fn shipped_shape_head_b_keeps_its_grasps() {
    assert_grasp_floor("B", GRASP_FLOOR_B);
}

/// Measured .66 on this set (76 objects) with the shipped head, 128 wide, and the defaults, .61 nearest
/// with grasps (`--grasp-candidates nearest-with-grasps`), and .47 on the threshold's reading alone
/// (`--grasp-candidates threshold`), which fails the floor, two
/// standard errors (about .054 each) below. On the threshold alone: .53 here with the 64-wide head
/// before it (`runs/shape-household-b-holding-extra-6k`;
/// placed by class or by robustness alike: B has no plants), trained on the slots that hold the
/// objects (`--pairing holding`) and the extra training meshes for 6,000 iterations; .55 at 3,000
/// (`runs/shape-household-b-holding-extra`, .50 on 100 episodes), and the same without the extra
/// meshes (`runs/shape-household-b-holding`, .48 on 100 episodes); the head trained on the matched
/// slots (`runs/shape-household-b-clouds`) .39 here (.38 on 100 episodes).
const GRASP_FLOOR_B: f64 = 0.55;
