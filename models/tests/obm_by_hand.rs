//! OBM-Net's step on a model small enough to work out on paper: K = 3 slots of width 2, M = 2, every
//! weight set by hand so that each part of the step has a value a reader can check with a calculator:
//!
//! - attention logit `l_k = relu(s_k0) + relu(1 / (1 + n_k))` (the slot's first number, and how few
//!   observations it holds), softmax over the slots, then the top-M suppression;
//! - the slot's proposed state `u_k = relu(e)` (the observation's encoding, the same for every slot);
//! - relevance `r = sigmoid(ln 3) = 3/4` (the relevance networks zero but the last bias);
//! - the update `s'_k = s_k + a_k r (u_k - s_k)`, the counts `n'_k = n_k + a_k`, the confidence
//!   `n'_k / sum n'`;
//! - the decoder reads the slot's position back as `relu(s'_k)` (identity layers);
//! - the transition is a GRU with zero weights: reset and update gates sigmoid(0) = 1/2, candidate
//!   tanh(0) = 0, so the next state is `s'_k / 2`.
//!
//! The encoder is not involved: the step is handed an encoding `e` directly. Where
//! tests/obm_reference.rs checks the same step against a second implementation on random weights,
//! this one checks it against numbers derived here, in the comments.

use candle_core::{DType, Device, Tensor};
use obm_models::features::FeatureDims;
use obm_models::learned::encoder::EncodedStep;
use obm_models::learned::obm_net::{ObmNet, SlotState, build};
use obm_models::learned::{ObmConfig, SlotFilter, StepOutput};

const TOLERANCE: f64 = 1e-6;

/// The hand-set model: its memory starts at s = [[1, 0], [0, 0], [2, 0]], n = 0.01 each.
fn tiny_net() -> ObmNet {
    let config = ObmConfig {
        slots: 3,
        top_m: 2,
        slot_dim: 2,
        hidden: 2,
        point_hidden: [2, 2],
        relevance_hidden: 2,
        // A vector task: no tables or classes, positions decoded as they are (no centimetre scale).
        dims: FeatureDims::vector(2, 3),
        initial_count: 0.01,
        bounded_update: false,
        attend_geometry: false,
    };
    let (net, varmap) = build(config, 7, &Device::Cpu).unwrap();
    // The model reports the architecture it was built with (what the estimator sizes its inputs by).
    assert_eq!((net.config(), net.dims()), (&config, config.dims));
    let data = varmap.data().lock().unwrap();
    for (name, var) in data.iter() {
        if !name.starts_with("encoder") {
            var.set(&var.zeros_like().unwrap()).unwrap();
        }
    }
    let set = |name: &str, rows: &[&[f32]]| {
        let var = data.get(name).unwrap_or_else(|| panic!("no variable {name}"));
        let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        var.set(&Tensor::from_vec(flat, var.shape(), &Device::Cpu).unwrap()).unwrap();
    };
    // Each slot's input row x_k = [s_k0, s_k1, 1 / (1 + n_k), e_0, e_1].
    set("attend.l1.weight", &[&[1., 0., 0., 0., 0.], &[0., 0., 1., 0., 0.]]);
    set("attend.l2.weight", &[&[1., 1.]]);
    set("update.l1.weight", &[&[0., 0., 0., 1., 0.], &[0., 0., 0., 0., 1.]]);
    set("update.l2.weight", &[&[1., 0.], &[0., 1.]]);
    set("relevance_out.l2.bias", &[&[3f32.ln()]]);
    set("decoder.l1.weight", &[&[1., 0.], &[0., 1.]]);
    set("decoder.l2.weight", &[&[1., 0.], &[0., 1.]]);
    set("slots.init", &[&[1., 0.], &[0., 0.], &[2., 0.]]);
    drop(data);
    net
}

fn step(net: &ObmNet, state: &SlotState, e: [f32; 2]) -> (SlotState, StepOutput) {
    let obs = EncodedStep {
        e: Tensor::new(&[e], &Device::Cpu).unwrap(),
        valid: Tensor::ones((1, 1), DType::F32, &Device::Cpu).unwrap(),
        place: None,
    };
    net.step(state, &obs, None).unwrap()
}

fn row(t: &Tensor) -> Vec<f64> {
    t.flatten_all().unwrap().to_dtype(DType::F64).unwrap().to_vec1().unwrap()
}

#[track_caller]
fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: {got:?}");
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < TOLERANCE, "{what}: {got:?}, worked out {want:?}");
    }
}

#[test]
fn two_steps_of_a_hand_set_obm_net_give_the_numbers_worked_out_by_hand() {
    let net = tiny_net();
    let start = net.initial_state(1).unwrap();
    assert_close("initial slots", &row(&start.s), &[1., 0., 0., 0., 2., 0.]);
    assert_close("initial counts", &row(&start.n), &[0.01, 0.01, 0.01]);

    // Step 1, e = [0.4, 0.2]. Logits l = s_k0 + 1/1.01 = [1.990099, 0.990099, 2.990099]; the common
    // 1/1.01 cancels in the softmax: [e, 1, e^2] / (1 + e + e^2) = [0.244728, 0.090031, 0.665241].
    let (after, out) = step(&net, &start, [0.4, 0.2]);
    let raw = row(out.attention_raw.as_ref().unwrap());
    assert_close("step 1 attention before suppression", &raw, &[0.244728471, 0.090030573, 0.665240956]);
    // M = 2 keeps slots 0 and 2: [e, 0, e^2] / (e + e^2) = [1/(1+e), 0, e/(1+e)].
    let a = row(out.attention.as_ref().unwrap());
    assert_close("step 1 attention", &a, &[0.268941421, 0.0, 0.731058579]);
    assert_close("step 1 relevance", &row(&out.relevance), &[0.75]);
    // s'_0 = [1, 0] + 0.268941 * 0.75 * ([0.4, 0.2] - [1, 0]) = [1 - 0.201706 * 0.6, 0.201706 * 0.2];
    // s'_1 = [0, 0] (no attention); s'_2 = [2, 0] + 0.548294 * [-1.6, 0.2].
    let updated = [0.878976360, 0.040341213, 0.0, 0.0, 1.122729706, 0.109658787];
    assert_close("step 1 updated slots (their features)", &row(&out.slot_features), &updated);
    // A slot's feature is its state (2 wide; a vector task decodes no classes to add to it), and the
    // model says so to the shape head it would feed.
    assert_eq!((out.slot_features.dims(), net.slot_feature_dim()), (&[1, 3, 2][..], 2));
    assert_close("step 1 decoded positions", &row(&out.offset), &updated);
    // n' = 0.01 + a = [0.278941, 0.01, 0.741059], summing to 1.03.
    assert_close("step 1 counts", &row(&after.n), &[0.278941421, 0.01, 0.741058579]);
    assert_close("step 1 confidence", &row(&out.confidence), &[0.270816914, 0.009708738, 0.719474348]);
    // The zero GRU halves the state for the next step.
    let halved: Vec<f64> = updated.iter().map(|v| v / 2.0).collect();
    assert_close("step 1 transition", &row(&after.s), &halved);

    // Step 2, e = [0.1, 0.5]. Now the counts differ: l = s_k0 + 1/(1 + n_k) =
    // [0.439488 + 0.781897, 0 + 0.990099, 0.561365 + 0.574363] = [1.221385, 0.990099, 1.135728].
    let (after2, out2) = step(&net, &after, [0.1, 0.5]);
    let raw2 = row(out2.attention_raw.as_ref().unwrap());
    assert_close("step 2 attention before suppression", &raw2, &[0.368810182, 0.292655541, 0.338534276]);
    // The unused slot's low count lifts it, but it is still the smallest: suppressed.
    // [0.368810, 0, 0.338534] / 0.707344.
    let a2 = row(out2.attention.as_ref().unwrap());
    assert_close("step 2 attention", &a2, &[0.521401105, 0.0, 0.478598895]);
    // s'_0 = [0.439488, 0.020171] + 0.521401 * 0.75 * ([0.1, 0.5] - [0.439488, 0.020171]), and so on.
    let updated2 = [0.306731046, 0.207808289, 0.0, 0.0, 0.395758321, 0.214623014];
    assert_close("step 2 updated slots", &row(&out2.slot_features), &updated2);
    assert_close("step 2 counts", &row(&after2.n), &[0.800342526, 0.01, 1.219657474]);
    // 2.03 observations' worth of counts in all: n' / 2.03.
    assert_close("step 2 confidence", &row(&out2.confidence), &[0.394257402, 0.004926108, 0.600816490]);
}

#[test]
fn an_invalid_observation_leaves_slots_and_counts_as_they_were_before_the_transition() {
    // An empty look (valid = 0): relevance and the counts' increment are multiplied by 0, so the
    // update changes nothing and only the transition (here: halving) acts.
    let net = tiny_net();
    let start = net.initial_state(1).unwrap();
    let obs = EncodedStep {
        e: Tensor::new(&[[0.4f32, 0.2]], &Device::Cpu).unwrap(),
        valid: Tensor::zeros((1, 1), DType::F32, &Device::Cpu).unwrap(),
        place: None,
    };
    let (after, out) = net.step(&start, &obs, None).unwrap();
    assert_close("relevance of an empty look", &row(&out.relevance), &[0.0]);
    assert_close("slots after an empty look", &row(&out.slot_features), &[1., 0., 0., 0., 2., 0.]);
    assert_close("counts after an empty look", &row(&after.n), &[0.01, 0.01, 0.01]);
    assert_close("confidence after an empty look", &row(&out.confidence), &[1. / 3., 1. / 3., 1. / 3.]);
    assert_close("transition after an empty look", &row(&after.s), &[0.5, 0., 0., 0., 1., 0.]);
}

#[test]
fn a_household_slot_feature_is_its_state_then_its_class_distribution() {
    // The shipped household architecture (48-wide slots, seven classes) on any encoding.
    let config = ObmConfig::default();
    let (net, _) = build(config, 3, &Device::Cpu).unwrap();
    let obs = EncodedStep {
        e: Tensor::ones((1, config.hidden), DType::F32, &Device::Cpu).unwrap(),
        valid: Tensor::ones((1, 1), DType::F32, &Device::Cpu).unwrap(),
        place: None,
    };
    let (_, out) = net.step(&net.initial_state(1).unwrap(), &obs, None).unwrap();
    let (d, classes) = (config.slot_dim, config.dims.classes);
    assert_eq!(net.slot_feature_dim(), d + classes);
    assert_eq!(out.slot_features.dims(), &[1, config.slots, d + classes]);
    let features = out.slot_features.get(0).unwrap().to_dtype(DType::F64).unwrap().to_vec2::<f64>().unwrap();
    let class_logits = out.class_logits.get(0).unwrap().to_dtype(DType::F64).unwrap().to_vec2::<f64>().unwrap();
    for (feature, logits) in features.iter().zip(&class_logits) {
        // The last seven numbers are the softmax of the slot's class logits.
        let total: f64 = logits.iter().map(|l| l.exp()).sum();
        let softmax: Vec<f64> = logits.iter().map(|l| l.exp() / total).collect();
        assert_close("the class part of a slot feature", &feature[d..], &softmax);
    }
}

#[test]
fn training_noise_is_added_to_the_attention_logits() {
    // Gumbel noise g = [0, 2, 0] on step 1's logits [1.990099, 0.990099, 2.990099]: slot 1 ties slot
    // 2, and the softmax is [e^-1, 1, 1] / (e^-1 + 2) = [0.155362, 0.422319, 0.422319].
    let net = tiny_net();
    let obs = EncodedStep {
        e: Tensor::new(&[[0.4f32, 0.2]], &Device::Cpu).unwrap(),
        valid: Tensor::ones((1, 1), DType::F32, &Device::Cpu).unwrap(),
        place: None,
    };
    let noise = Tensor::new(&[[0f32, 2.0, 0.0]], &Device::Cpu).unwrap();
    let (_, out) = net.step(&net.initial_state(1).unwrap(), &obs, Some(&noise)).unwrap();
    let raw = row(out.attention_raw.as_ref().unwrap());
    assert_close("attention with noise", &raw, &[0.155362403, 0.422318798, 0.422318798]);
}
