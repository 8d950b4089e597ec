//! Weight files: reading safetensors (PyTorch layout) into layers with every shape checked, and
//! writing them.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use super::linear::Linear;

/// A weights file that does not match what the model expects.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct WeightsError {
    pub file: String,
    pub message: String,
}

/// Named f32 tensors from a safetensors file, each taken (and shape-checked) once.
pub struct Tensors {
    file: String,
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
}

impl Tensors {
    pub fn load(path: &Path) -> Result<Self, WeightsError> {
        let file = path.display().to_string();
        let err = |m: String| WeightsError {
            file: file.clone(),
            message: m,
        };
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| err(format!("not a valid safetensors file: {e}")))?;
        let mut tensors = HashMap::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(err(format!(
                    "tensor '{name}' is {:?}; only F32 is supported",
                    view.dtype()
                )));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(err(format!(
                    "tensor '{name}' has a non-finite value at {i}"
                )));
            }
            tensors.insert(name, (view.shape().to_vec(), data));
        }
        Ok(Self { file, tensors })
    }

    fn err(&self, m: String) -> WeightsError {
        WeightsError {
            file: self.file.clone(),
            message: m,
        }
    }

    pub fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// Removes tensor `name`, which must have exactly `shape`.
    pub fn take(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        let (s, d) = self
            .tensors
            .remove(name)
            .ok_or_else(|| self.err(format!("missing tensor '{name}' (shape {shape:?})")))?;
        if s != shape {
            return Err(self.err(format!(
                "tensor '{name}' has shape {s:?}; the manifest's architecture needs {shape:?}"
            )));
        }
        Ok(d)
    }

    /// `{prefix}.weight` `[d_out, d_in]` and `{prefix}.bias` `[d_out]`.
    pub fn linear(
        &mut self,
        prefix: &str,
        d_out: usize,
        d_in: usize,
    ) -> Result<Linear, WeightsError> {
        let w = self.take(&format!("{prefix}.weight"), &[d_out, d_in])?;
        let b = self.take(&format!("{prefix}.bias"), &[d_out])?;
        Ok(Linear::from_torch(&w, &b, d_out, d_in))
    }

    /// Fails if tensors are left that the model did not use (a file for another model).
    pub fn finish(self) -> Result<(), WeightsError> {
        if self.tensors.is_empty() {
            return Ok(());
        }
        let mut left: Vec<_> = self.tensors.keys().cloned().collect();
        left.sort();
        Err(self.err(format!(
            "{} tensor(s) the architecture does not have: {}",
            left.len(),
            left.join(", ")
        )))
    }
}

/// Dtype and shape of every tensor of a safetensors file, from its header alone (multi-GB
/// files are checked without reading their data).
pub fn read_shapes(path: &Path) -> Result<HashMap<String, (String, Vec<usize>)>, WeightsError> {
    use std::io::Read;
    let file = path.display().to_string();
    let err = |m: String| WeightsError {
        file: file.clone(),
        message: m,
    };
    let mut f = std::fs::File::open(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let size = f.metadata().map(|m| m.len()).unwrap_or(0);
    let mut n = [0u8; 8];
    f.read_exact(&mut n)
        .map_err(|_| err("not a valid safetensors file: shorter than its header".into()))?;
    let n = u64::from_le_bytes(n);
    if n > 100_000_000 || 8 + n > size {
        return Err(err(format!(
            "not a valid safetensors file: header of {n} bytes in a {size}-byte file"
        )));
    }
    let mut h = vec![0u8; n as usize];
    f.read_exact(&mut h)
        .map_err(|e| err(format!("not a valid safetensors file: {e}")))?;
    let v: serde_json::Value = serde_json::from_slice(&h)
        .map_err(|e| err(format!("not a valid safetensors file: header: {e}")))?;
    let obj = v
        .as_object()
        .ok_or_else(|| err("not a valid safetensors file: header is not an object".into()))?;
    let mut out = HashMap::new();
    for (name, meta) in obj {
        if name == "__metadata__" {
            continue;
        }
        let dtype = meta["dtype"].as_str().unwrap_or("?").to_string();
        let shape = meta["shape"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|d| d.as_u64().map(|d| d as usize))
                    .collect()
            })
            .unwrap_or_default();
        out.insert(name.clone(), (dtype, shape));
    }
    Ok(out)
}

/// Checks a file's tensors against `expected` (name, shape): all present, F32 or F16, right shape,
/// nothing else.
pub fn check_shapes(path: &Path, expected: &[(String, Vec<usize>)]) -> Result<(), WeightsError> {
    let mut have = read_shapes(path)?;
    let err = |m: String| WeightsError {
        file: path.display().to_string(),
        message: m,
    };
    for (name, shape) in expected {
        match have.remove(name) {
            None => return Err(err(format!("missing tensor '{name}' (shape {shape:?})"))),
            Some((d, _)) if d != "F32" && d != "F16" => {
                return Err(err(format!(
                    "tensor '{name}' is {d}; only F32 and F16 are supported"
                )))
            }
            Some((_, s)) if &s != shape => {
                return Err(err(format!(
                    "tensor '{name}' has shape {s:?}; the manifest's architecture needs {shape:?}"
                )))
            }
            Some(_) => {}
        }
    }
    if !have.is_empty() {
        let mut left: Vec<_> = have.keys().cloned().collect();
        left.sort();
        return Err(err(format!(
            "{} tensor(s) the architecture does not have: {}",
            left.len(),
            left.join(", ")
        )));
    }
    Ok(())
}

/// Collects named tensors and writes them as one safetensors file.
#[derive(Default)]
pub struct TensorWriter {
    tensors: Vec<(String, Vec<usize>, Vec<u8>)>,
}

impl TensorWriter {
    pub fn add(&mut self, name: &str, shape: &[usize], data: &[f32]) {
        assert_eq!(shape.iter().product::<usize>(), data.len(), "{name}");
        let bytes = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.tensors.push((name.to_string(), shape.to_vec(), bytes));
    }

    pub fn add_linear(&mut self, prefix: &str, l: &Linear) {
        self.add(
            &format!("{prefix}.weight"),
            &[l.d_out, l.d_in],
            &l.weight_torch(),
        );
        self.add(&format!("{prefix}.bias"), &[l.d_out], l.bias());
    }

    /// The tensors as (name, shape, f32 values), in the order added.
    pub fn tensors_f32(&self) -> impl Iterator<Item = (&str, &[usize], Vec<f32>)> + '_ {
        self.tensors.iter().map(|(n, s, d)| {
            let v = d
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (n.as_str(), s.as_slice(), v)
        })
    }

    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let views: Vec<(String, TensorView)> = self
            .tensors
            .iter()
            .map(|(n, s, d)| Ok((n.clone(), TensorView::new(Dtype::F32, s.clone(), d)?)))
            .collect::<Result<_, safetensors::SafeTensorError>>()?;
        safetensors::serialize_to_file(views, None, path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_roundtrip_and_shape_errors_name_the_tensor() {
        let dir = std::env::temp_dir().join(format!("daji-nn-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("w.safetensors");
        let mut rng = daji_msgs::Rng::new(1);
        let l = Linear::xavier(5, 3, 1.0, &mut rng);
        let mut w = TensorWriter::default();
        w.add_linear("layer", &l);
        w.add("extra", &[2], &[1.0, 2.0]);
        w.write(&f).unwrap();
        let mut t = Tensors::load(&f).unwrap();
        let e = t.linear("layer", 5, 4).unwrap_err().to_string();
        assert!(
            e.contains("'layer.weight' has shape [5, 3]") && e.contains("[5, 4]"),
            "{e}"
        );
        let mut t = Tensors::load(&f).unwrap();
        assert_eq!(t.linear("layer", 5, 3).unwrap(), l);
        let e = t.finish().unwrap_err().to_string();
        assert!(e.contains("extra"), "{e}");
        std::fs::write(&f, b"not a model").unwrap();
        let e = Tensors::load(&f).err().unwrap().to_string();
        assert!(e.contains("not a valid safetensors file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
