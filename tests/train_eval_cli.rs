//! End-to-end: `obm train` writes a resumable checkpoint that `obm eval` reads; the oracle evaluates.
//!
//! Over 600 lines on purpose: one test binary for every round trip of training and evaluation through
//! the CLI, so that they share one scratch-directory helper and one link of the test harness.

use std::process::{Command, Output};

fn obm(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_obm")).args(args).output().expect("the obm binary runs");
    assert!(
        out.status.success(),
        "obm {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `obm` with `args`, which must fail with `message` in its error output.
fn obm_refused(args: &[&str], message: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_obm")).args(args).output().expect("the obm binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "obm {args:?} should fail");
    assert!(stderr.contains(message), "obm {args:?} should say {message:?}:\n{stderr}");
}

/// A directory for one test's files, removed when the test ends (pass or fail).
fn scratch_dir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("obm-train-tests-").tempdir().unwrap()
}

#[test]
fn train_resume_and_evaluate_a_checkpoint() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let weights = scratch("tiny.safetensors");
    let w = weights.to_str().unwrap();
    let base = ["train", "--task", "household", "--config", "B", "--batch", "2", "--validate-every", "2", "--out", w];
    let rrd = scratch("tiny.rrd");
    let mut first = base.to_vec();
    first.extend(["--iterations", "2", "--record", rrd.to_str().unwrap()]);
    obm(&first);
    let mut file = std::fs::File::open(&rrd).unwrap();
    let stores = rerun::ChunkStore::from_rrd_reader(&rerun::ChunkStoreConfig::default(), &mut file).unwrap();
    let store = stores.values().find(|s| s.id().kind() == rerun::StoreKind::Recording).unwrap();
    let entities: Vec<String> = store.all_entities_sorted().iter().map(|e| e.to_string()).collect();
    for e in ["/train/loss/total", "/train/grad_norm", "/train/validation/table_accuracy_25"] {
        assert!(entities.iter().any(|x| x == e), "{e} in {entities:?}");
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap();
    assert_eq!(meta["training"]["iteration"], 2);
    assert!(meta["training"]["command"].as_str().unwrap().contains("train"));

    // Without --resume or --force an existing checkpoint is never overwritten.
    obm_refused(&first, "already holds a checkpoint");

    let mut resumed = base.to_vec();
    resumed.extend(["--iterations", "3", "--resume"]);
    obm(&resumed);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap();
    assert_eq!(meta["training"]["iteration"], 3, "the resumed run continues from iteration 2");

    let json = scratch("eval.json");
    let out = obm(&[
        "eval",
        "--config",
        "B",
        "--model",
        "obm",
        "--weights",
        w,
        "--episodes",
        "4",
        "--json",
        json.to_str().unwrap(),
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| obm |"), "{table}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["model"], "obm");
    assert_eq!(report["episodes"], 4);
    // The figures are those of the library's evaluation of the same weights on the same episodes
    // (the default seed, 1): the CLI wrote the report of the checkpoint it was given. (The CLI sums
    // episodes in parallel, in another order: equal to the last few digits.)
    use obm_world::sim::{Configuration, HouseholdConfig, household};
    let net = obm_models::learned::LearnedNet::load(obm_models::learned::LearnedKind::Obm, &weights).unwrap();
    let config = HouseholdConfig::new(Configuration::B);
    let episodes: Vec<_> =
        (0..4).map(|i| household::generate(&config, obm_world::episode::Split::Test, 1, i).episode).collect();
    let want = obm_models::metrics::evaluate_household(&episodes, |_| net.estimator().unwrap()).unwrap().figures();
    for (key, want) in
        [("table_accuracy", &want.table_accuracy), ("position_error", &want.position_error), ("gospa", &want.gospa)]
    {
        assert_eq!(want.len(), 3, "{key} at 10, 25 and 50 observations");
        for (steps, want) in want {
            let got = report[key][steps.to_string()].as_f64().unwrap();
            assert!((got - want).abs() < 1e-9, "{key} at {steps}: the CLI wrote {got}, the library gives {want}");
        }
    }
}

/// A run stopped after 2 of 4 iterations and resumed ends with the weights and optimiser state of
/// the run that never stopped, to the bit (one thread: the matrix products' sums in one order).
#[test]
fn a_stopped_and_resumed_run_ends_where_the_uninterrupted_run_ends_to_the_bit() {
    let tmp = scratch_dir();
    let run = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(format!("{name}.safetensors"));
        let mut args = vec!["train", "--task", "household", "--config", "A", "--batch", "2", "--iterations", "4"];
        args.extend(["--validate-every", "4", "--seed", "5", "--out", out.to_str().unwrap()]);
        args.extend(extra);
        let done = Command::new(env!("CARGO_BIN_EXE_obm")).args(&args).env("RAYON_NUM_THREADS", "1").output().unwrap();
        assert!(done.status.success(), "{args:?}: {}", String::from_utf8_lossy(&done.stderr));
        out
    };
    let straight = run("straight", &[]);
    let stopped = run("stopped", &["--stop-after", "2"]);
    let meta = |w: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(w.with_extension("json")).unwrap()).unwrap()
    };
    assert_eq!(meta(&stopped)["training"]["iteration"], 2);
    let halfway = std::fs::read(&stopped).unwrap();
    assert_ne!(halfway, std::fs::read(&straight).unwrap(), "two iterations short is not the end");
    run("stopped", &["--resume"]);
    assert_eq!(meta(&stopped)["training"]["iteration"], 4);
    let bytes = |w: &std::path::Path| std::fs::read(w).unwrap();
    assert!(bytes(&stopped) == bytes(&straight), "the weights differ from the uninterrupted run's");
    let optimizer = |w: &std::path::Path| bytes(&w.with_extension("optimizer.safetensors"));
    assert!(optimizer(&stopped) == optimizer(&straight), "the optimiser state differs");
}

#[test]
fn the_oracle_evaluates_near_its_bound() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let json = scratch("oracle.json");
    obm(&["eval", "--model", "oracle", "--episodes", "50", "--json", json.to_str().unwrap()]);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report["table_accuracy"]["25"].as_f64().unwrap() > 0.9, "{report}");
}

#[test]
fn a_missing_checkpoint_is_a_clear_error() {
    obm_refused(
        &["eval", "--model", "obm", "--weights", "/nonexistent/w.safetensors", "--episodes", "1"],
        "cannot load OBM-Net from /nonexistent/w.safetensors",
    );
}

#[test]
fn a_place_target_without_a_place_loss_or_of_an_unknown_kind_is_refused_before_training() {
    let dir = scratch_dir();
    let out_file = dir.path().join("w.safetensors");
    let out = out_file.to_str().unwrap();
    obm_refused(
        &["train", "--iterations", "1", "--detection-place-target", "most-attended", "--out", out],
        "needs --detection-place-weight above 0",
    );
    obm_refused(
        &[
            "train",
            "--iterations",
            "1",
            "--detection-place-weight",
            "0.3",
            "--detection-place-target",
            "nearest",
            "--out",
            out,
        ],
        "known: attended, most-attended",
    );
    assert!(!out_file.exists(), "nothing is written");
}

#[test]
fn a_commitment_or_association_loss_for_a_model_without_attention_or_of_negative_weight_is_refused_before_training() {
    let dir = scratch_dir();
    let out_file = dir.path().join("w.safetensors");
    let out = out_file.to_str().unwrap();
    obm_refused(
        &["train", "--iterations", "1", "--model", "lstm", "--detection-commit-weight", "0.1", "--out", out],
        "has no attention",
    );
    obm_refused(&["train", "--iterations", "1", "--detection-commit-weight=-0.1", "--out", out], "must be 0 or more");
    obm_refused(
        &[
            "train",
            "--iterations",
            "1",
            "--model",
            "set-transformer",
            "--detection-association-weight",
            "0.3",
            "--out",
            out,
        ],
        "has no attention",
    );
    assert!(!out_file.exists(), "nothing is written");
}

#[test]
fn a_teleport_probability_trains_household_episodes_with_it_and_is_refused_elsewhere() {
    let dir = scratch_dir();
    let out_file = dir.path().join("w.safetensors");
    let out = out_file.to_str().unwrap();
    obm_refused(&["train", "--iterations", "1", "--teleport-probability", "1.5", "--out", out], "must be in [0, 1]");
    obm_refused(
        &["train", "--task", "clustering", "--iterations", "1", "--teleport-probability", "0.2", "--out", out],
        "needs --task household",
    );
    assert!(!out_file.exists(), "nothing is written");
    obm(&["train", "--iterations", "1", "--batch", "2", "--teleport-probability", "0.2", "--out", out]);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_file.with_extension("json")).unwrap()).unwrap();
    assert_eq!(meta["training"]["train_config"]["teleport_probability"], 0.2, "the checkpoint records it");
}

#[test]
fn eval_all_writes_the_comparison_report() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let dir = scratch("report");
    let out = obm(&["eval", "--model", "all", "--episodes", "12", "--seed", "3", "--report", dir.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&out.stdout);
    for method in ["clustering", "strands", "ds-slam", "daf", "jpda", "set-transformer", "lstm", "obm", "oracle"] {
        assert!(table.contains(&format!("| {method} |")), "{method} missing:\n{table}");
    }
    let md = std::fs::read_to_string(dir.join("household-A.md")).unwrap();
    assert!(md.contains("| daf |") && md.contains("0.959 0.807 0.670"), "the paper's DAF row beside ours:\n{md}");
    let report: obm_models::report::HouseholdComparison =
        serde_json::from_str(&std::fs::read_to_string(dir.join("household-A.json")).unwrap()).unwrap();
    // Every method of the paper's table: the learned baselines' weights are shipped.
    assert_eq!(report.methods.len(), 9);
    assert_eq!(report.episodes, 12);
    let png = std::fs::read(dir.join("recovery-A.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn learned_baselines_train_and_evaluate_through_the_cli() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    for model in ["lstm", "set-transformer"] {
        let weights = scratch(&format!("{model}.safetensors"));
        let w = weights.to_str().unwrap();
        obm(&[
            "train",
            "--model",
            model,
            "--config",
            "A",
            "--batch",
            "2",
            "--iterations",
            "2",
            "--validate-every",
            "2",
            "--out",
            w,
        ]);
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap();
        assert_eq!(meta["model"], model);
        let params = meta["training"]["parameters"].as_u64().unwrap();
        assert!((40_000..=60_000).contains(&params), "{model}: {params} parameters");
        let out = obm(&["eval", "--model", model, "--weights", w, "--episodes", "4"]);
        assert!(String::from_utf8_lossy(&out.stdout).contains(&format!("| {model} |")));
        // A baseline's checkpoint is not OBM-Net's.
        obm_refused(
            &["eval", "--model", "obm", "--weights", w, "--episodes", "1"],
            &format!("holds a {model} model, not obm"),
        );
    }
}

#[test]
fn fetch_eval_plays_queries_and_refuses_methods_without_classes() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let json = scratch("fetch.json");
    obm(&[
        "eval",
        "--task",
        "fetch",
        "--model",
        "oracle",
        "--episodes",
        "30",
        "--seed",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["queries"], 30);
    // The oracle knows where every seen object is and of what class: it nearly always finds one.
    let success = report["success_rate"].as_f64().unwrap();
    assert!(success >= 0.8, "oracle fetch success {success}");
    // And it looks where the object is first: about one slot visited when found (a plan in another
    // order visits several of the ten).
    let visits = report["mean_visits"].as_f64().unwrap();
    assert!((1.0..1.5).contains(&visits), "the oracle visits {visits} slots when it finds the object");
    obm_refused(&["eval", "--task", "fetch", "--model", "daf", "--episodes", "1"], "daf predicts no classes");
}

#[test]
fn the_kitchen_trains_and_evaluates() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let weights = scratch("kitchen.safetensors");
    let w = weights.to_str().unwrap();
    obm(&["train", "--task", "kitchen", "--batch", "2", "--iterations", "2", "--validate-every", "2", "--out", w]);
    let json = scratch("kitchen.json");
    let out = obm(&[
        "eval",
        "--task",
        "kitchen",
        "--model",
        "obm,ds-slam",
        "--weights",
        w,
        "--episodes",
        "20",
        "--json",
        json.to_str().unwrap(),
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| obm |") && table.contains("| ds-slam |"), "{table}");
    let runs: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let accuracy = runs[1]["object_accuracy"].as_array().unwrap();
    assert_eq!(accuracy.len(), 5, "one figure per look");
    // DS-SLAM holds what it saw at the first look.
    assert!(accuracy[0].as_f64().unwrap() > 0.9, "{accuracy:?}");
    obm_refused(&["eval", "--task", "kitchen", "--model", "oracle", "--episodes", "1"], "does not run on the kitchen");
}

#[test]
fn grasp_eval_accounts_for_every_test_mesh_and_refuses_models_without_shapes() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    // A learned model's reconstructions: one top grasp (or none) per true object after the episodes.
    let learned = scratch("grasp-obm.json");
    obm(&["eval", "--task", "grasp", "--model", "obm", "--episodes", "2", "--json", learned.to_str().unwrap()]);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&learned).unwrap()).unwrap();
    let spec =
        obm_world::sim::TaskSpec::Household(obm_world::sim::HouseholdConfig::new(obm_world::sim::Configuration::A));
    let objects: usize =
        spec.generate_range(obm_world::episode::Split::Test, 1, 0..2).iter().map(|e| e.steps[49].truth.len()).sum();
    assert_eq!(report["meshes"], objects as u64, "one reconstruction per true object");
    let levels: Vec<f64> = report["grasp_levels"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let default = [0.15, 0.25, 0.5, 0.7];
    assert!(
        levels.len() == 4 && levels.iter().zip(default).all(|(a, b)| (a - b).abs() < 1e-6),
        "ranked by agreement on {default:?} by default, not {levels:?}"
    );
    assert_eq!(report["grasp_placement"], "by-class", "placed by the slot's class by default");
    assert_eq!(report["grasp_candidates"], "every-reading", "planned on every reading by default");
    // On the threshold's reading alone the same objects go without a grasp as often or more.
    let on_threshold = scratch("grasp-obm-threshold.json");
    obm(&[
        "eval",
        "--task",
        "grasp",
        "--model",
        "obm",
        "--episodes",
        "2",
        "--grasp-candidates",
        "threshold",
        "--json",
        on_threshold.to_str().unwrap(),
    ]);
    let alone: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&on_threshold).unwrap()).unwrap();
    assert_eq!(alone["grasp_candidates"], "threshold");
    let no_grasp = |r: &serde_json::Value| -> u64 {
        r["by_class"].as_object().unwrap().values().map(|t| t["no_grasp"].as_u64().unwrap()).sum()
    };
    assert!(no_grasp(&report) <= no_grasp(&alone), "{} > {}", no_grasp(&report), no_grasp(&alone));
    obm_refused(
        &["eval", "--task", "grasp", "--model", "obm", "--episodes", "1", "--grasp-candidates", "fatter"],
        "unknown grasp candidates",
    );
    for (class, t) in report["by_class"].as_object().unwrap() {
        let right = t["slot_class_right"].as_u64().unwrap();
        assert!(right <= t["meshes"].as_u64().unwrap(), "{class}");
        assert!(t["held_where_the_slot_class_is_right"].as_u64().unwrap() <= right.min(t["held"].as_u64().unwrap()));
        assert!(t["held_on_the_class_template"].as_u64().unwrap() <= t["meshes"].as_u64().unwrap(), "{class}");
    }
    obm_refused(
        &["eval", "--task", "grasp", "--model", "obm", "--episodes", "1", "--grasp-levels", "0.2,1.5"],
        "strictly between 0 and 1",
    );

    let json = scratch("grasp.json");
    obm(&["eval", "--task", "grasp", "--model", "oracle", "--json", json.to_str().unwrap()]);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let again = scratch("grasp-again.json");
    obm(&["eval", "--task", "grasp", "--model", "oracle", "--json", again.to_str().unwrap()]);
    let mut second: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&again).unwrap()).unwrap();
    let mut first = report.clone();
    for r in [&mut first, &mut second] {
        r.as_object_mut().unwrap().remove("command"); // names the output file
    }
    assert_eq!(first, second, "deterministic");
    let robust = scratch("grasp-robust.json");
    obm(&[
        "eval",
        "--task",
        "grasp",
        "--model",
        "oracle",
        "--grasp-placement",
        "robust",
        "--json",
        robust.to_str().unwrap(),
    ]);
    let robust: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&robust).unwrap()).unwrap();
    assert_eq!(robust["grasp_placement"], "robust");
    obm_refused(
        &["eval", "--task", "grasp", "--model", "oracle", "--grasp-placement", "lowest"],
        "invalid value 'lowest'",
    );
    assert_eq!(report["meshes"], 70, "10 unseen meshes of each of 7 classes");
    // The planner's floor on the true grids (0.63 measured, lab/NOTEBOOK.md; 0.29 before the
    // ray-cast planner): a regression in planning or checking shows here.
    let rate = report["success_rate"].as_f64().unwrap();
    assert!(rate >= 0.55, "top grasps holding on the true grids: {rate}");
    let classes = report["by_class"].as_object().unwrap();
    assert_eq!(classes.len(), 7);
    for (class, t) in classes {
        let failures: u64 = t["failures"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
        let accounted = t["held"].as_u64().unwrap() + t["no_grasp"].as_u64().unwrap() + failures;
        assert_eq!(accounted, t["meshes"].as_u64().unwrap(), "{class}: every mesh held, failed or had no grasp");
    }
    obm_refused(&["eval", "--task", "grasp", "--model", "daf"], "shape head");
}

#[test]
fn unknown_methods_are_a_clear_error() {
    obm_refused(&["eval", "--model", "daf,kalman", "--episodes", "1"], "unknown method \"kalman\" (known: clustering");
}

/// Each task's options belong to it: given to another task they would be ignored without a word.
#[test]
fn an_option_of_another_task_is_refused() {
    obm_refused(
        &["eval", "--task", "fetch", "--report", "/nonexistent"],
        "--report applies to the household task only",
    );
    obm_refused(
        &["eval", "--task", "kitchen", "--teleport-probability", "0.1"],
        "--teleport-probability applies to the household task only",
    );
    obm_refused(
        &["eval", "--task", "household", "--shape-weights", "/nonexistent.safetensors"],
        "--shape-weights applies to the shape and grasp tasks only",
    );
}

#[test]
fn a_shape_head_trains_on_a_frozen_filter_and_evaluates_beside_the_class_template() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let head = scratch("shape-tiny.safetensors");
    let h = head.to_str().unwrap();
    let args = ["train-shape", "--iterations", "3", "--validation-episodes", "1", "--out", h];
    let out = obm(&args);
    assert!(String::from_utf8_lossy(&out.stdout).contains("class template"));
    // An existing head is not overwritten by accident.
    obm_refused(&args, "--force");
    // Paired with the slots that hold the objects, on the extra training meshes too: recorded beside
    // the head; only OBM-Net has the attention to tell which slot holds what.
    let holding = scratch("shape-holding.safetensors");
    let paired = [
        "--pairing",
        "holding",
        "--extra-meshes",
        "--lr-min",
        "1e-5",
        "--hidden",
        "16",
        "--out",
        holding.to_str().unwrap(),
    ];
    obm(&[&["train-shape", "--iterations", "2", "--validation-episodes", "1"][..], &paired].concat());
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(holding.with_extension("json")).unwrap()).unwrap();
    assert_eq!(meta["training"]["train_config"]["pairing"], "holding", "{meta}");
    assert_eq!(meta["training"]["train_config"]["extra_meshes"], true, "{meta}");
    assert_eq!(meta["training"]["train_config"]["lr_min"], 1e-5, "{meta}");
    assert_eq!(meta["config"]["hidden"], 16, "the head is as wide as asked: {meta}");
    obm_refused(&["train-shape", "--hidden", "0"], "--hidden");
    obm_refused(&["train-shape", "--lr", "1e-3", "--lr-min", "2e-3"], "--lr-min must lie between 0 and --lr");
    obm_refused(&["train-shape", "--lr", "0"], "--lr must be a positive number");
    obm_refused(&["train-shape", "--model", "lstm", "--pairing", "holding"], "--pairing holding needs slot attention");
    obm_refused(&["train-shape", "--pairing", "nearest"], "unknown pairing \"nearest\"");

    let evaluate = |head: &str, name: &str| -> serde_json::Value {
        let json = scratch(name);
        let args = ["eval", "--task", "shape", "--model", "obm", "--shape-weights", head, "--episodes", "2", "--json"];
        obm(&[&args[..], &[json.to_str().unwrap()]].concat());
        let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        run["report"]["at"]["50"].clone()
    };
    let (at50, other_head) = (evaluate(h, "shape.json"), evaluate(holding.to_str().unwrap(), "holding.json"));
    let spec =
        obm_world::sim::TaskSpec::Household(obm_world::sim::HouseholdConfig::new(obm_world::sim::Configuration::A));
    let objects: usize =
        spec.generate_range(obm_world::episode::Split::Test, 1, 0..2).iter().map(|e| e.steps[49].truth.len()).sum();
    assert_eq!(at50["objects"], objects as u64, "every true object after 50 observations is scored");
    // The class template's scores depend on the true meshes alone: the same beside either head.
    for key in ["class_template_voxel_accuracy", "class_template_iou", "class_template_any_pose_iou"] {
        assert_eq!(at50[key], other_head[key], "{key} does not depend on the head");
    }
    // Two or three iterations leave a head that marks every voxel occupied: its voxel accuracy is the
    // share of occupied voxels, which is then its IoU too, and a template beats it. (What a trained
    // head scores is tested on the shipped heads, tests/shipped_weights.rs.)
    for head in [&at50, &other_head] {
        assert_eq!(head["voxel_accuracy"], head["iou"], "{head}");
        assert!(head["iou"].as_f64().unwrap() < head["class_template_iou"].as_f64().unwrap(), "{head}");
    }

    obm_refused(&["eval", "--task", "shape", "--model", "daf"], "no shape head");
}

#[test]
fn slot_dim_widens_obm_net_and_is_refused_for_the_baselines() {
    let tmp = scratch_dir();
    let weights = tmp.path().join("wide.safetensors");
    let w = weights.to_str().unwrap();
    let run = ["train", "--task", "clustering", "--batch", "2", "--iterations", "1", "--validate-every", "1"];
    let mut wide = run.to_vec();
    wide.extend(["--slot-dim", "20", "--out", w]);
    obm(&wide);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap();
    assert_eq!(meta["config"]["slot_dim"], 20, "{meta}");
    assert_eq!(meta["config"]["bounded_update"], false, "the vector tasks keep the linear update: {meta}");

    let lstm_weights = tmp.path().join("lstm.safetensors");
    let mut lstm = run.to_vec();
    lstm.extend(["--model", "lstm", "--slot-dim", "20", "--out", lstm_weights.to_str().unwrap()]);
    obm_refused(&lstm, "--slot-dim sets OBM-Net's slot width");
}

#[test]
fn width_widens_the_baselines_and_a_resume_keeps_it() {
    let tmp = scratch_dir();
    let meta_of = |weights: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap()
    };
    let run = |model: &str, out: &std::path::Path, iterations: &str, extra: &[&str]| {
        let mut args = vec!["train", "--task", "clustering", "--model", model, "--batch", "2", "--validate-every", "1"];
        args.extend(["--iterations", iterations, "--out", out.to_str().unwrap()]);
        args.extend(extra);
        Command::new(env!("CARGO_BIN_EXE_obm")).args(&args).output().unwrap()
    };
    let lstm = tmp.path().join("lstm.safetensors");
    assert!(run("lstm", &lstm, "1", &["--width", "20"]).status.success());
    assert_eq!(meta_of(&lstm)["config"]["hidden"], 20);
    // Without --width a resume keeps the checkpoint's 20, not the default 56; another width is refused.
    let resumed = run("lstm", &lstm, "2", &["--resume"]);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    assert_eq!(
        (meta_of(&lstm)["config"]["hidden"].clone(), meta_of(&lstm)["training"]["iteration"].clone()),
        (20.into(), 2.into())
    );
    let refused = run("lstm", &lstm, "3", &["--resume", "--width", "24"]);
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("is 20 wide"));
    assert_eq!(meta_of(&lstm)["training"]["iteration"], 2, "a refused resume writes nothing");

    let st = tmp.path().join("st.safetensors");
    assert!(run("set-transformer", &st, "1", &["--width", "24"]).status.success());
    assert_eq!(meta_of(&st)["config"]["width"], 24);
    let odd = tmp.path().join("odd.safetensors");
    let refused = run("set-transformer", &odd, "1", &["--width", "22"]);
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("multiple of"));
    assert!(!odd.exists());
    let refused = run("obm", &odd, "1", &["--width", "24"]);
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("--slot-dim"));
}

#[test]
fn household_runs_default_to_the_bounded_update_and_a_resume_keeps_its_checkpoints() {
    let tmp = scratch_dir();
    let meta_of = |weights: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap()
    };
    let run = |out: &std::path::Path, iterations: &str, extra: &[&str]| {
        let mut args =
            vec!["train", "--task", "household", "--batch", "2", "--validate-every", "1", "--iterations", iterations];
        args.extend(["--out", out.to_str().unwrap()]);
        args.extend(extra);
        Command::new(env!("CARGO_BIN_EXE_obm")).args(&args).output().unwrap()
    };
    let bounded = tmp.path().join("bounded.safetensors");
    assert!(run(&bounded, "1", &[]).status.success());
    assert_eq!(meta_of(&bounded)["config"]["bounded_update"], true, "the household default");

    // A run of the linear update (the household architecture before) resumes as one without the flag.
    let linear = tmp.path().join("linear.safetensors");
    assert!(run(&linear, "1", &["--linear-update"]).status.success());
    assert_eq!(meta_of(&linear)["config"]["bounded_update"], false);
    let resumed = run(&linear, "2", &["--resume"]);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    assert!(String::from_utf8_lossy(&resumed.stderr).contains("with its linear slot update"));
    let meta = meta_of(&linear);
    assert_eq!(
        (meta["config"]["bounded_update"].clone(), meta["training"]["iteration"].clone()),
        (false.into(), 2.into())
    );

    // Asking a resumed run for another architecture is refused, and the checkpoint stays as it was.
    let refused = run(&linear, "3", &["--resume", "--bounded-update"]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("was trained with the linear slot update"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert_eq!(meta_of(&linear)["training"]["iteration"], 2);
}

#[test]
fn a_warm_start_adds_the_geometric_attention_term_and_continues_the_run() {
    let tmp = scratch_dir();
    let meta_of = |weights: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap()).unwrap()
    };
    // Whether a checkpoint has the term, and the iteration it reached.
    let term_and_iteration = |weights: &std::path::Path| {
        let meta = meta_of(weights);
        (meta["config"]["attend_geometry"].as_bool().unwrap(), meta["training"]["iteration"].as_u64().unwrap())
    };
    let base = tmp.path().join("base.safetensors");
    let geometric = tmp.path().join("geometric.safetensors");
    let (b, g) = (base.to_str().unwrap(), geometric.to_str().unwrap());
    let household = ["train", "--task", "household", "--batch", "2", "--validate-every", "1"];
    let with = |extra: &[&'static str]| -> Vec<&str> { household.iter().chain(extra).copied().collect() };
    let mut first = with(&["--iterations", "1"]);
    first.extend(["--out", b]);
    obm(&first);
    assert_eq!(meta_of(&base)["config"]["attend_geometry"], false);

    // Refused before anything is written: the term on a resumed run, a missing source, the source as
    // --out, a model without it.
    let mut resumed = with(&["--iterations", "2", "--resume", "--attend-geometry"]);
    resumed.extend(["--out", b]);
    obm_refused(&resumed, "has no geometric attention term");
    let mut missing = with(&["--iterations", "2", "--attend-geometry", "--warm-start", "nowhere.safetensors"]);
    missing.extend(["--out", g]);
    obm_refused(&missing, "no such checkpoint");
    let mut itself = with(&["--iterations", "2", "--attend-geometry"]);
    itself.extend(["--warm-start", b, "--out", b]);
    obm_refused(&itself, "is --out itself");
    obm_refused(
        &["train", "--model", "lstm", "--task", "household", "--attend-geometry", "--out", g],
        "adds a term to OBM-Net's attention",
    );
    assert!(!geometric.exists());
    assert_eq!(meta_of(&base)["training"]["iteration"], 1);

    // The warm start continues the base run's iteration into a new checkpoint with the term, and that
    // one resumes as usual.
    let mut warm = with(&["--iterations", "2", "--attend-geometry"]);
    warm.extend(["--warm-start", b, "--out", g]);
    obm(&warm);
    assert_eq!(term_and_iteration(&geometric), (true, 2));
    let mut again = with(&["--iterations", "3", "--resume"]);
    again.extend(["--out", g]);
    obm(&again);
    assert_eq!(term_and_iteration(&geometric), (true, 3));
    assert_eq!(meta_of(&base)["training"]["iteration"], 1, "the source is left as it was");

    // The vector tasks take the term too: there it weighs the distance from a slot's point alone.
    let tracking = tmp.path().join("tracking.safetensors");
    let tracking_geometric = tmp.path().join("tracking-geometric.safetensors");
    let (t, tg) = (tracking.to_str().unwrap(), tracking_geometric.to_str().unwrap());
    let vector = ["train", "--task", "tracking", "--batch", "2", "--validate-every", "1"];
    let with = |extra: &[&'static str]| -> Vec<&str> { vector.iter().chain(extra).copied().collect() };
    let mut first = with(&["--iterations", "1"]);
    first.extend(["--out", t]);
    obm(&first);
    let mut warm = with(&["--iterations", "2", "--attend-geometry", "--detection-association-weight", "1"]);
    warm.extend(["--warm-start", t, "--out", tg]);
    obm(&warm);
    assert_eq!(term_and_iteration(&tracking_geometric), (true, 2));
}
