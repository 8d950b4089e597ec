//! Adam with global gradient-norm clipping whose moments can be saved and restored (candle's
//! optimiser keeps them private), so training checkpoints resume exactly.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{backprop::GradStore, DType, Device, Result, Tensor, Var};

pub struct Adam {
    /// (name, variable, first moment, second moment), in name order.
    params: Vec<(String, Var, Tensor, Tensor)>,
    /// Learning-rate multiplier of each parameter (1 unless [`Self::scale_lr`] set it).
    lr_mult: Vec<f64>,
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
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            lr_mult: vec![1.0; params.len()],
            params,
            step: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
    }

    /// Multiplies the learning rate of the parameters whose names start with `prefix`;
    /// returns how many there are.
    pub fn scale_lr(&mut self, prefix: &str, mult: f64) -> usize {
        let mut n = 0;
        for ((name, ..), m) in self.params.iter().zip(&mut self.lr_mult) {
            if name.starts_with(prefix) {
                *m = mult;
                n += 1;
            }
        }
        n
    }

    /// Leaves the parameters whose names start with `prefix` out of every update (and of the
    /// saved moments); returns how many there are.
    pub fn freeze(&mut self, prefix: &str) -> usize {
        let before = self.params.len();
        let keep: Vec<bool> = self
            .params
            .iter()
            .map(|(n, ..)| !n.starts_with(prefix))
            .collect();
        let mut k = keep.iter();
        self.params.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        self.lr_mult.retain(|_| *k.next().unwrap_or(&true));
        before - self.params.len()
    }

    /// One update at learning rate `lr` (times each parameter's multiplier), gradients
    /// scaled so their global norm is at most `clip`. Returns the norm before clipping.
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
        for ((_, v, m, s), &mult) in self.params.iter_mut().zip(&self.lr_mult) {
            let Some(g) = grads.get(v.as_tensor()) else {
                continue;
            };
            let g = (g * scale)?;
            *m = ((&*m * b1)? + (&g * (1.0 - b1))?)?;
            *s = ((&*s * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let upd = ((&*m / c1)? / ((&*s / c2)?.sqrt()? + self.eps)?)?;
            v.set(&(v.as_tensor() - (upd * (lr * mult))?)?)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Two parameters [1, −2] with these names.
    fn two_vars(names: [&str; 2]) -> HashMap<String, Var> {
        names
            .iter()
            .map(|n| {
                let v = Var::from_tensor(&Tensor::new(&[1.0f32, -2.0], &Device::Cpu).unwrap());
                (n.to_string(), v.unwrap())
            })
            .collect()
    }

    /// Σ v² over every parameter.
    fn sum_of_squares(vars: &HashMap<String, Var>) -> Tensor {
        let mut it = vars
            .values()
            .map(|v| v.as_tensor().sqr().unwrap().sum_all().unwrap());
        let first = it.next().unwrap();
        it.fold(first, |a, b| (a + b).unwrap())
    }

    #[test]
    fn a_scaled_learning_rate_moves_only_its_parameters_further() {
        let vars = two_vars(["text.w", "body.w"]);
        let mut adam = Adam::new(&vars).unwrap();
        assert_eq!(adam.scale_lr("text.", 3.0), 1);
        let loss = sum_of_squares(&vars);
        adam.apply(&loss.backward().unwrap(), 0.1, 1e9).unwrap();
        let moved = |n: &str| {
            let v = vars[n].as_tensor().to_vec1::<f32>().unwrap();
            [(1.0 - v[0]).abs(), (-2.0 - v[1]).abs()]
        };
        // Adam's first step moves every coordinate by lr (times its multiplier).
        for (t, b) in moved("text.w").into_iter().zip(moved("body.w")) {
            assert!((b - 0.1).abs() < 1e-5 && (t - 0.3).abs() < 1e-5, "{t} {b}");
        }
    }

    #[test]
    fn frozen_parameters_keep_their_values_and_are_not_saved() {
        let vars = two_vars(["enc.w", "dec.w"]);
        let mut adam = Adam::new(&vars).unwrap();
        assert_eq!(adam.freeze("enc."), 1);
        let loss = sum_of_squares(&vars);
        adam.apply(&loss.backward().unwrap(), 0.1, 1e9).unwrap();
        let v = |n: &str| vars[n].as_tensor().to_vec1::<f32>().unwrap();
        assert_eq!(v("enc.w"), vec![1.0, -2.0]);
        assert!((v("dec.w")[0] - 0.9).abs() < 1e-5, "{:?}", v("dec.w"));
        let file = std::env::temp_dir().join(format!("daji-adam-freeze-{}.st", std::process::id()));
        adam.save(&file).unwrap();
        let saved = candle_core::safetensors::load(&file, &Device::Cpu).unwrap();
        let _ = std::fs::remove_file(&file);
        assert!(saved.contains_key("m.dec.w") && !saved.contains_key("m.enc.w"));
    }
}
