//! Adam with global gradient-norm clipping whose moments can be saved and restored (candle's
//! optimiser keeps them private), so training checkpoints resume exactly.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{backprop::GradStore, DType, Device, Result, Tensor, Var};

pub struct Adam {
    /// (name, variable, first moment, second moment), in name order.
    params: Vec<(String, Var, Tensor, Tensor)>,
    pub step: u64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    pub fn new(vars: &HashMap<String, Var>) -> Result<Self> {
        let mut names: Vec<&String> = vars.keys().collect();
        names.sort();
        let params = names
            .into_iter()
            .map(|n| {
                let v = vars[n].clone();
                let z = v.zeros_like()?;
                Ok((n.clone(), v, z.clone(), z))
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            params,
            step: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
    }

    /// One update at learning rate `lr`, gradients scaled so their global norm is at most
    /// `clip`. Returns the norm before clipping.
    pub fn apply(&mut self, grads: &GradStore, lr: f64, clip: f64) -> Result<f64> {
        let mut sq = 0.0f64;
        for (_, v, _, _) in &self.params {
            if let Some(g) = grads.get(v.as_tensor()) {
                sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            }
        }
        let norm = sq.sqrt();
        let scale = if norm > clip { clip / norm } else { 1.0 };
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let c1 = 1.0 - b1.powi(t);
        let c2 = 1.0 - b2.powi(t);
        for (_, v, m, s) in &mut self.params {
            let Some(g) = grads.get(v.as_tensor()) else {
                continue;
            };
            let g = (g * scale)?;
            *m = ((&*m * b1)? + (&g * (1.0 - b1))?)?;
            *s = ((&*s * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let upd = ((&*m / c1)? / ((&*s / c2)?.sqrt()? + self.eps)?)?;
            v.set(&(v.as_tensor() - (upd * lr)?)?)?;
        }
        Ok(norm)
    }

    /// Writes the moments and the step count as safetensors.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (n, _, m, s) in &self.params {
            map.insert(format!("m.{n}"), m.clone());
            map.insert(format!("v.{n}"), s.clone());
        }
        map.insert(
            "step".into(),
            Tensor::new(&[self.step as f32], &Device::Cpu)?,
        );
        candle_core::safetensors::save(&map, path)
    }

    /// Restores what [`Self::save`] wrote (same parameter names and shapes).
    pub fn load(&mut self, path: &Path) -> Result<()> {
        let map = candle_core::safetensors::load(path, &Device::Cpu)?;
        let get = |k: &str| {
            map.get(k)
                .cloned()
                .ok_or_else(|| candle_core::Error::Msg(format!("{}: no {k}", path.display())))
        };
        for (n, v, m, s) in &mut self.params {
            let (mm, ss) = (get(&format!("m.{n}"))?, get(&format!("v.{n}"))?);
            if mm.dims() != v.dims() || ss.dims() != v.dims() {
                return Err(candle_core::Error::Msg(format!(
                    "{}: moment of {n} has the wrong shape",
                    path.display()
                )));
            }
            *m = mm.to_dtype(DType::F32)?;
            *s = ss.to_dtype(DType::F32)?;
        }
        self.step = get("step")?.to_vec1::<f32>()?[0] as u64;
        Ok(())
    }
}
