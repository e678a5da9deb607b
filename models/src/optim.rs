//! AdamW with gradient-norm clipping and a state that checkpoints, so that `--resume` continues the
//! same optimisation (candle_nn's AdamW keeps its moments private).

use std::collections::HashMap;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use serde::{Deserialize, Serialize};

/// How gradients are clipped to `clip_norm`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Clipping {
    /// The global norm over all variables (the usual rule): one exploding variable scales every
    /// other variable's gradient down with it.
    #[default]
    Global,
    /// Each variable's (tensor's) norm on its own: an exploding recurrence is bounded without
    /// starving the heads. OBM-Net's household runs clip norms of 10^3-10^5 coming from the slot
    /// state's initial value and the GRU transition (BPTT over 50 steps).
    PerTensor,
}

obm_world::named_enum!(Clipping, "clipping", { Global => "global", PerTensor => "per-tensor" });

/// The learning rate `share` (0 to 1) of the way along a cosine from `from` down to `to`: the schedule
/// both the filters' and the shape heads' training use.
pub fn cosine_decay(from: f64, to: f64, share: f64) -> f64 {
    to + 0.5 * (from - to) * (1.0 + (std::f64::consts::PI * share).cos())
}

pub struct AdamW {
    /// Variables by name (sorted), so the state can be saved and restored by name.
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    pub step: u64,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl AdamW {
    pub fn new(varmap: &candle_nn::VarMap, lr: f64, weight_decay: f64) -> Result<Self> {
        let data = varmap.data().lock().expect("varmap lock");
        let mut vars: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let zeros = |v: &Var| v.as_tensor().zeros_like();
        let m = vars.iter().map(|(_, v)| zeros(v)).collect::<Result<_>>()?;
        let v = vars.iter().map(|(_, v)| zeros(v)).collect::<Result<_>>()?;
        Ok(AdamW { vars, m, v, step: 0, lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay })
    }

    /// The variables' names, in the order of [`AdamW::clip_reporting`]'s squared norms.
    pub fn var_names(&self) -> impl Iterator<Item = &str> {
        self.vars.iter().map(|(name, _)| name.as_str())
    }

    /// Rescales the gradients to a global norm of at most `max_norm`; returns the norm before.
    pub fn clip(&self, grads: &mut GradStore, max_norm: f64) -> Result<f64> {
        Ok(self.clip_reporting(grads, max_norm, Clipping::Global)?.0)
    }

    /// Clips by `rule`; returns the global norm before and each variable's squared gradient norm
    /// before clipping (in the order of [`AdamW::var_names`]; 0 for a variable without a gradient), so
    /// that training can say which parameters a large norm comes from.
    pub fn clip_reporting(&self, grads: &mut GradStore, max_norm: f64, rule: Clipping) -> Result<(f64, Vec<f64>)> {
        let mut squared = Vec::with_capacity(self.vars.len());
        for (_, var) in &self.vars {
            squared.push(match grads.get(var.as_tensor()) {
                Some(g) => f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?),
                None => 0.0,
            });
        }
        let norm = squared.iter().sum::<f64>().sqrt();
        for ((_, var), sq) in self.vars.iter().zip(&squared) {
            let this = match rule {
                Clipping::Global => norm,
                Clipping::PerTensor => sq.sqrt(),
            };
            if this > max_norm
                && this.is_finite()
                && let Some(g) = grads.remove(var.as_tensor())
            {
                grads.insert(var.as_tensor(), (g * (max_norm / this))?);
            }
        }
        Ok((norm, squared))
    }

    pub fn apply(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let correction1 = 1.0 - b1.powi(t);
        let correction2 = 1.0 - b2.powi(t);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let m = ((&self.m[i] * b1)? + (g * (1.0 - b1))?)?;
            let v = ((&self.v[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let m_hat = (&m / correction1)?;
            let v_hat = (&v / correction2)?;
            let decayed = (var.as_tensor() * (1.0 - self.lr * self.weight_decay))?;
            let update = (m_hat / (v_hat.sqrt()? + self.eps)?)?;
            var.set(&(decayed - (update * self.lr)?)?)?;
            // Detach: the moments must not keep the autograd graph of past iterations alive.
            self.m[i] = m.detach();
            self.v[i] = v.detach();
        }
        Ok(())
    }

    /// Saves the moments (and the step count, as a one-element tensor) as safetensors.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut tensors: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            tensors.insert(format!("m.{name}"), self.m[i].clone());
            tensors.insert(format!("v.{name}"), self.v[i].clone());
        }
        let device = self.m.first().map(|t| t.device().clone()).unwrap_or(candle_core::Device::Cpu);
        tensors.insert("step".into(), Tensor::new(&[self.step as f32], &device)?);
        candle_core::safetensors::save(&tensors, path)
    }

    pub fn load(&mut self, path: &Path) -> Result<()> {
        let device = self.m.first().map(|t| t.device().clone()).unwrap_or(candle_core::Device::Cpu);
        let tensors = candle_core::safetensors::load(path, &device)?;
        for (i, (name, _)) in self.vars.iter().enumerate() {
            if let (Some(m), Some(v)) = (tensors.get(&format!("m.{name}")), tensors.get(&format!("v.{name}"))) {
                self.m[i] = m.clone();
                self.v[i] = v.clone();
            }
        }
        if let Some(step) = tensors.get("step") {
            self.step = step.to_vec1::<f32>()?[0] as u64;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    /// Two variables, `big` with gradient norm 10 and `small` with 0.5, clipped to 1.
    fn clipped(rule: Clipping) -> (f64, f32, f32) {
        let varmap = VarMap::new();
        let big = varmap.get((2,), "big", candle_nn::Init::Const(1.0), DType::F32, &Device::Cpu).unwrap();
        let small = varmap.get((1,), "small", candle_nn::Init::Const(1.0), DType::F32, &Device::Cpu).unwrap();
        // d/dbig of 6 big_0 + 8 big_1 = (6, 8): norm 10; d/dsmall of 0.5 small = 0.5.
        let weights = Tensor::new(&[6f32, 8.], &Device::Cpu).unwrap();
        let loss = (big.mul(&weights).unwrap().sum_all().unwrap() + (small * 0.5).unwrap().sum_all().unwrap()).unwrap();
        let mut grads = loss.backward().unwrap();
        let opt = AdamW::new(&varmap, 1e-3, 0.0).unwrap();
        let (norm, squared) = opt.clip_reporting(&mut grads, 1.0, rule).unwrap();
        assert!((norm - (100.25f64).sqrt()).abs() < 1e-4);
        assert_eq!(opt.var_names().collect::<Vec<_>>(), ["big", "small"]);
        assert!((squared[0] - 100.0).abs() < 1e-3 && (squared[1] - 0.25).abs() < 1e-6);
        let norm_of = |t: &Tensor| t.sqr().unwrap().sum_all().unwrap().sqrt().unwrap().to_scalar::<f32>().unwrap();
        let varmap_data = varmap.data().lock().unwrap();
        let g = |name: &str| norm_of(grads.get(varmap_data[name].as_tensor()).unwrap());
        (norm, g("big"), g("small"))
    }

    #[test]
    fn global_clipping_scales_every_gradient_by_the_global_norm() {
        let (norm, big, small) = clipped(Clipping::Global);
        assert!((big - (10.0 / norm) as f32).abs() < 1e-5, "{big}");
        assert!((small - (0.5 / norm) as f32).abs() < 1e-5, "{small}");
    }

    #[test]
    fn per_tensor_clipping_bounds_the_large_gradient_and_leaves_the_small_one() {
        let (_, big, small) = clipped(Clipping::PerTensor);
        assert!((big - 1.0).abs() < 1e-5, "{big}");
        assert!((small - 0.5).abs() < 1e-6, "{small}");
    }
}
