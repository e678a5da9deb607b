//! OBM-Net's step against an independent implementation of the same math: plain f64 loops over the
//! weights read by name from the VarMap, sharing no code with `ObmNet::step` (no candle op, no
//! `Mlp2`, no `suppress`). Each step starts the reference from the estimator's own memory (its
//! snapshot), so a disagreement points at one step and the tolerance stays tight: f32 against f64.

use std::collections::HashMap;

use candle_core::Device;
use obm_models::estimator::{Estimator, MemorySnapshot, Step};
use obm_models::features::{FeatureDims, observation_features};
use obm_models::learned::obm_net::build;
use obm_models::learned::{LearnedNet, ObmConfig};
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};

/// Every variable of a VarMap as f64 numbers, row-major, by name.
struct Weights(HashMap<String, (Vec<usize>, Vec<f64>)>);

impl Weights {
    fn of(varmap: &candle_nn::VarMap) -> Self {
        let data = varmap.data().lock().unwrap();
        Weights(
            data.iter()
                .map(|(name, var)| {
                    let t = var.as_tensor();
                    let values = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                    (name.clone(), (t.dims().to_vec(), values.into_iter().map(f64::from).collect()))
                })
                .collect(),
        )
    }

    fn get(&self, name: &str) -> &(Vec<usize>, Vec<f64>) {
        self.0.get(name).unwrap_or_else(|| panic!("no variable {name}"))
    }

    /// `W x + b` of the dense layer `name` (weight [out, in]).
    fn dense(&self, name: &str, x: &[f64]) -> Vec<f64> {
        let (shape, w) = self.get(&format!("{name}.weight"));
        let (_, b) = self.get(&format!("{name}.bias"));
        let (out, input) = (shape[0], shape[1]);
        assert_eq!(x.len(), input, "{name}");
        (0..out).map(|o| b[o] + (0..input).map(|i| w[o * input + i] * x[i]).sum::<f64>()).collect()
    }

    /// Two dense layers with a ReLU between (and after, when `relu_out`).
    fn mlp2(&self, name: &str, x: &[f64], relu_out: bool) -> Vec<f64> {
        let h = relu(&self.dense(&format!("{name}.l1"), x));
        let y = self.dense(&format!("{name}.l2"), &h);
        if relu_out { relu(&y) } else { y }
    }

    /// One GRU step (PyTorch's gate order: reset, update, candidate).
    fn gru(&self, name: &str, x: &[f64], h: &[f64]) -> Vec<f64> {
        let (shape, w_ih) = self.get(&format!("{name}.weight_ih_l0"));
        let (_, w_hh) = self.get(&format!("{name}.weight_hh_l0"));
        let (_, b_ih) = self.get(&format!("{name}.bias_ih_l0"));
        let (_, b_hh) = self.get(&format!("{name}.bias_hh_l0"));
        let (d, input) = (shape[0] / 3, shape[1]);
        let row = |w: &[f64], b: &[f64], v: &[f64], r: usize, width: usize| {
            b[r] + (0..width).map(|i| w[r * width + i] * v[i]).sum::<f64>()
        };
        (0..d)
            .map(|j| {
                let reset = sigmoid(row(w_ih, b_ih, x, j, input) + row(w_hh, b_hh, h, j, d));
                let update = sigmoid(row(w_ih, b_ih, x, d + j, input) + row(w_hh, b_hh, h, d + j, d));
                let candidate =
                    (row(w_ih, b_ih, x, 2 * d + j, input) + reset * row(w_hh, b_hh, h, 2 * d + j, d)).tanh();
                update * h[j] + (1.0 - update) * candidate
            })
            .collect()
    }
}

fn relu(x: &[f64]) -> Vec<f64> {
    x.iter().map(|v| v.max(0.0)).collect()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn softmax(x: &[f64]) -> Vec<f64> {
    let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = x.iter().map(|v| (v - max).exp()).collect();
    let total: f64 = e.iter().sum();
    e.iter().map(|v| v / total).collect()
}

/// What the reference computes for one step.
struct Reference {
    attention_raw: Vec<f64>,
    attention: Vec<f64>,
    relevance: f64,
    confidence: Vec<f64>,
    table_probs: Vec<Vec<f64>>,
    offset: Vec<[f64; 2]>,
    class_probs: Vec<Vec<f64>>,
    /// The memory for the next step: slot states after the transition, soft counts.
    s: Vec<Vec<f64>>,
    n: Vec<f64>,
}

/// SPEC's step 1-7 for one session, from slot states `s` [K][D] and counts `n` [K].
fn reference_step(
    w: &Weights,
    c: &ObmConfig,
    s: &[Vec<f64>],
    n: &[f64],
    f: &obm_models::features::ObsFeatures,
) -> Reference {
    const SCALE: f64 = 10.0; // the inputs' scale: offsets and points in decimetres
    let dims = c.dims;
    // 1. Encode: per-point MLP, max-pooled (zeros without a cloud), with the table one-hot and offset.
    let mut pooled = vec![0.0; c.point_hidden[1]];
    if f.valid > 0.0 {
        pooled.fill(f64::NEG_INFINITY);
        for p in f.points.chunks(3) {
            let point: Vec<f64> = p.iter().map(|&v| f64::from(v) * SCALE).collect();
            for (m, v) in pooled.iter_mut().zip(w.mlp2("point_mlp", &point, true)) {
                *m = m.max(v);
            }
        }
    }
    let mut x = pooled;
    x.extend(f.table.iter().map(|&v| f64::from(v)));
    x.extend(f.offset.iter().map(|&v| f64::from(v) * SCALE));
    let e = w.mlp2("encoder", &x, true);

    let k = s.len();
    let inputs: Vec<Vec<f64>> = (0..k)
        .map(|i| {
            let mut x = s[i].clone();
            x.push(1.0 / (1.0 + n[i]));
            x.extend(&e);
            x
        })
        .collect();
    // 2. Attention and top-M suppression. With the geometric term, each logit also gets a learnt
    // linear function of how well the slot's belief before the update explains the detection: the
    // log-probability of its table (at least -10), the offset distance in units of 2 cm, its square.
    let mut logits: Vec<f64> = inputs.iter().map(|x| w.mlp2("attend", x, false)[0]).collect();
    if c.attend_geometry {
        const GEOMETRY_SCALE: f64 = 0.02;
        for (logit, slot) in logits.iter_mut().zip(s) {
            let y = w.mlp2("decoder", slot, false);
            let table_logits = &y[..dims.tables];
            let max = table_logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let log_total = max + table_logits.iter().map(|v| (v - max).exp()).sum::<f64>().ln();
            let fit: f64 = table_logits.iter().zip(&f.table).map(|(l, &t)| (l - log_total) * f64::from(t)).sum();
            let (dx, dy) =
                (y[dims.tables] / SCALE - f64::from(f.offset[0]), y[dims.tables + 1] / SCALE - f64::from(f.offset[1]));
            let distance = (dx * dx + dy * dy + 1e-8).sqrt() / GEOMETRY_SCALE;
            *logit += w.dense("attend_geometry", &[fit.clamp(-10.0, 0.0), distance, distance * distance])[0];
        }
    }
    let attention_raw = softmax(&logits);
    let mut sorted = attention_raw.clone();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let threshold = sorted[c.top_m.min(k) - 1];
    let kept: Vec<f64> = attention_raw.iter().map(|&a| if a >= threshold { a } else { 0.0 }).collect();
    let kept_total: f64 = kept.iter().sum();
    let attention: Vec<f64> = kept.iter().map(|a| a / kept_total).collect();
    // 3. The update candidates.
    let u: Vec<Vec<f64>> = inputs
        .iter()
        .map(|x| {
            let u = w.mlp2("update", x, false);
            if c.bounded_update { u.iter().map(|v| v.tanh()).collect() } else { u }
        })
        .collect();
    // 4. Relevance: the mean over slots of NN1, then NN2 and a sigmoid; 0 for an empty look.
    let mut hidden = vec![0.0; c.relevance_hidden];
    for x in &inputs {
        for (h, v) in hidden.iter_mut().zip(w.mlp2("relevance_in", x, true)) {
            *h += v / k as f64;
        }
    }
    let relevance = sigmoid(w.mlp2("relevance_out", &hidden, false)[0]) * f64::from(f.valid);
    // 5. The write, the counts and the confidence.
    let written: Vec<Vec<f64>> = (0..k)
        .map(|i| s[i].iter().zip(&u[i]).map(|(&si, &ui)| si + relevance * attention[i] * (ui - si)).collect())
        .collect();
    let counts: Vec<f64> = (0..k).map(|i| n[i] + attention[i] * f64::from(f.valid)).collect();
    let total: f64 = counts.iter().sum();
    let confidence = counts.iter().map(|v| v / total).collect();
    // 6. Decode each slot.
    let (mut table_probs, mut offset, mut class_probs) = (Vec::new(), Vec::new(), Vec::new());
    for slot in &written {
        let y = w.mlp2("decoder", slot, false);
        table_probs.push(softmax(&y[..dims.tables]));
        offset.push([y[dims.tables] / SCALE, y[dims.tables + 1] / SCALE]);
        class_probs.push(softmax(&y[dims.tables + 2..dims.tables + 2 + dims.classes]));
    }
    // 7. The learned transition.
    let next = written.iter().map(|slot| w.gru("transition", slot, slot)).collect();
    Reference { attention_raw, attention, relevance, confidence, table_probs, offset, class_probs, s: next, n: counts }
}

fn close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= tol * (1.0 + w.abs()), "{what}[{i}]: model {g}, reference {w}");
    }
}

fn memory(snapshot: &MemorySnapshot, d: usize) -> (Vec<Vec<f64>>, Vec<f64>) {
    let s = snapshot.s.chunks(d).map(|row| row.iter().map(|&v| f64::from(v)).collect()).collect();
    (s, snapshot.n.iter().map(|&v| f64::from(v)).collect())
}

fn check_against_the_reference(config: ObmConfig, seed: u64) {
    let (net, varmap) = build(config, seed, &Device::Cpu).unwrap();
    let weights = Weights::of(&varmap);
    let mut estimator = LearnedNet::Obm(net).estimator().unwrap();
    let mut sim = HouseholdConfig::new(Configuration::A);
    sim.steps = 16;
    let episode = household::generate(&sim, Split::Test, 11, 3).episode;
    let dims = FeatureDims::default();
    let mut detections = 0;
    for step in &episode.steps {
        let before = estimator.snapshot().unwrap().expect("OBM-Net keeps snapshots");
        let (s, n) = memory(&before, config.slot_dim);
        let f = observation_features(&step.obs, &dims).unwrap();
        detections += usize::from(f.valid > 0.0);
        let want = reference_step(&weights, &config, &s, &n, &f);
        let got: Step = estimator.observe(&step.obs).unwrap();
        let t = step.obs.t();
        close(&format!("t={t} raw attention"), &got.attention_raw, &want.attention_raw, 1e-5);
        close(&format!("t={t} attention"), &got.attention, &want.attention, 1e-5);
        close(&format!("t={t} relevance"), &[got.relevance], &[want.relevance], 1e-5);
        assert_eq!(got.hypotheses.len(), config.slots);
        for (k, h) in got.hypotheses.iter().enumerate() {
            assert_eq!(h.slot, k);
            close(&format!("t={t} slot {k} confidence"), &[h.confidence], &[want.confidence[k]], 1e-5);
            close(&format!("t={t} slot {k} tables"), &h.table_probs, &want.table_probs[k], 1e-5);
            close(&format!("t={t} slot {k} offset"), &h.offset, &want.offset[k], 1e-5);
            close(&format!("t={t} slot {k} classes"), &h.class_probs, &want.class_probs[k], 1e-5);
        }
        let after = estimator.snapshot().unwrap().expect("OBM-Net keeps snapshots");
        let (s_next, n_next) = memory(&after, config.slot_dim);
        close(&format!("t={t} counts"), &n_next, &want.n, 1e-5);
        for (k, (got, want)) in s_next.iter().zip(&want.s).enumerate() {
            close(&format!("t={t} slot {k} state"), got, want, 1e-4);
        }
    }
    assert!(detections >= 4 && detections < episode.steps.len(), "detections and empty looks both stepped");
}

#[test]
fn obm_net_steps_as_an_independent_implementation_of_the_spec() {
    check_against_the_reference(ObmConfig::default(), 3);
}

#[test]
fn the_bounded_update_steps_as_the_reference_too() {
    check_against_the_reference(ObmConfig { bounded_update: true, ..ObmConfig::default() }, 4);
}

#[test]
fn the_geometric_attention_term_steps_as_the_reference_too() {
    check_against_the_reference(ObmConfig { attend_geometry: true, ..ObmConfig::default() }, 5);
}
